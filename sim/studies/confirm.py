"""``python -m sim.studies.confirm``: the confirmatory reproduction of the paper (docs/reproduction.md).

    python -m sim.studies.confirm power                 # the power analysis on the pilot's cells
    python -m sim.studies.confirm run --out data/confirmatory [--runs 20] [--workers 2]
    python -m sim.studies.confirm export DB --run K --out data/confirmatory
    python -m sim.studies.confirm status --out data/confirmatory    # done, left, time left
    python -m sim.studies.confirm analyze --out data/confirmatory   # the declared analysis (sim.studies.confirm_analysis)

``run`` evolves the declared cells one run index at a time (run k of all six environments, both
systems, before run k + 1), each (environment, run) pair as one ``sim.evolve`` into a scratch
folder beside ``--out``; as soon as a pair ends, its two cells are exported as compact CSV files
(:func:`export_cell`) into ``OUT/cells/ENV-SYSTEM-RR/`` and the databases are removed. A cell is
done when its folder is whole (written through a rename), so a killed or interrupted ``run``
continues where it stopped, and a cell already exported is never evolved again. Databases are
never kept: the CSV files hold every number the declared analysis uses. Each pair's cost goes
into ``OUT/cost.csv`` as it ends: the CPU time of ``sim.evolve`` and its pool workers (the
driver's waited-for children, from ``getrusage``) and the wall time; a pair resumed after an
interruption is marked ``resumed`` (its figures hold only the part after the resume).

Per cell, three files:

* ``generations.csv``: per generation, the terrain, the population's mean and best fitness
  (after learning), the newborns' mean fitness before learning and mean learning delta;
* ``children.csv``: per robot born after generation 0, its fitness before and after learning
  and its similarity to its fitter parent (cosine of the learned brain arrays; APTED tree edit
  distance of the bodies);
* ``switches.csv``: per terrain change and survivor, its fitness in the old terrain, after
  re-learning in the new one (what the system does: the paper's transferability), and of its
  unchanged controller in the new terrain (no learning: the same starting point for both
  systems, the declared transferability measure).
"""

from __future__ import annotations

import csv
import io
import math
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from shared_cpg import robot_from_dict
from shared_cpg.cli import OneLineParser, integer, output_folder, seed, workers
from shared_cpg.files import write_text_atomic

#: The declared design (docs/reproduction.md, "Declaration"): root seed, preset and runs.
SEED = 1
PRESET = "study"
RUNS = 20
SYSTEMS = ("lamarckian", "darwinian")
PILOT = Path(__file__).resolve().parents[2] / "data" / "pilot" / "summary.csv"

GENERATIONS_HEADER = ("generation", "terrain", "mean_fitness", "best_fitness", "mean_fitness_before",
                      "mean_learning_delta", "newborns")  # fmt: skip
CHILDREN_HEADER = ("generation", "robot_id", "fitness_before", "fitness_after", "controller_similarity",
                   "tree_distance")  # fmt: skip
SWITCHES_HEADER = ("generation", "terrain_old", "terrain_new", "robot_id", "fitness_old", "fitness_relearned",
                   "fitness_transferred")  # fmt: skip


def _csv(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(["" if isinstance(v, float) and not math.isfinite(v) else repr(v) if isinstance(v, float)
                         else v for v in row])  # fmt: skip
    return buffer.getvalue()


def cell_name(env: str, system: str, run_id: int) -> str:
    return f"{env}-{system}-{run_id:02d}"


def _mean(values: Sequence[float]) -> float:
    return math.fsum(values) / len(values) if values else math.nan


def export_cell(database: Path, run_id: int, cells_dir: Path, *, executor=None) -> Path:
    """Write the three CSV files of one cell (the run ``run_id`` of ``database``) into
    ``cells_dir/ENV-SYSTEM-RR/``, whole (a temporary folder renamed); returns the folder."""
    from sim.evolution import config_from_dict, recorded_physics, storage
    from sim.physics.parallel import evaluate_robots
    from sim.physics.terrain import Terrain
    from sim.report.loading import load_experiment

    e = load_experiment(database)
    run = next(r for r in e.runs if int(r["run_id"]) == run_id)
    if not run.get("finished"):
        raise ValueError(f"{database}: run {run_id} is not finished")
    members = [p for p in e.population if int(p["run_id"]) == run_id]
    born = [r for r in e.robots if int(r["run_id"]) == run_id]
    generations = []
    for g in sorted({int(p["generation"]) for p in members}):
        pop = [p["fitness_after"] for p in members if int(p["generation"]) == g]
        kids = [r for r in born if int(r["generation"]) == g]
        generations.append((
            g, run["schedule"][g], _mean(pop), max(pop), _mean([r["fitness_before"] for r in kids]),
            _mean([r["fitness_after"] - r["fitness_before"] for r in kids]), len(kids),
        ))  # fmt: skip
    children = [
        (int(r["generation"]), int(r["robot_id"]), float(r["fitness_before"]), float(r["fitness_after"]),
         float(r["controller_similarity"]), float(r["tree_distance"]))
        for r in sorted(born, key=lambda r: (r["generation"], r["robot_id"]))
        if r.get("fitter_parent_id") is not None
    ]  # fmt: skip
    config = config_from_dict(run["config"], source=str(database))
    physics = recorded_physics(run["config"])
    switches = sorted(
        (r for r in e.reevaluations if int(r["run_id"]) == run_id), key=lambda r: (r["generation"], r["robot_id"])
    )
    connection = storage.connect(database)
    try:  # each survivor's controller as it was before the change: its latest phenotype before it
        robots = [robot_from_dict(_phenotype_before(connection, r), source=str(database)) for r in switches]
    finally:
        connection.close()
    transferred: list[float] = []
    for r, robot in zip(switches, robots, strict=True):
        (result,) = evaluate_robots([robot], terrain=Terrain(r["terrain_new"], seed=config.terrain_seed),
                                    protocol=config.protocol, physics=physics, executor=executor)  # fmt: skip
        transferred.append(float(result.fitness))
    switch_rows = [
        (int(r["generation"]), r["terrain_old"], r["terrain_new"], int(r["robot_id"]), float(r["fitness_old"]),
         float(r["fitness_after"]), t)
        for r, t in zip(switches, transferred, strict=True)
    ]  # fmt: skip
    final = cells_dir / cell_name(e.env, e.system, run_id)
    partial = cells_dir / f".{final.name}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    write_text_atomic(partial / "generations.csv", _csv(GENERATIONS_HEADER, generations))
    write_text_atomic(partial / "children.csv", _csv(CHILDREN_HEADER, children))
    write_text_atomic(partial / "switches.csv", _csv(SWITCHES_HEADER, switch_rows))
    os.replace(partial, final)
    return final


def _phenotype_before(connection, reevaluation: dict) -> dict:
    """The survivor's robot.json before the change at ``reevaluation["generation"]``."""
    from sim.evolution import storage

    return storage.latest_robot_json(
        connection, reevaluation["run_id"], reevaluation["robot_id"], before_generation=reevaluation["generation"]
    )


# --- the power analysis on the pilot ----------------------------------------------------------


def pilot_endpoint(path: Path = PILOT, *, last: int = 3) -> dict[str, dict[str, np.ndarray]]:
    """Per pilot environment and system: each run's primary endpoint, the population's mean
    fitness averaged over the last ``last`` generations."""
    by: dict[tuple[str, str, int], dict[int, float]] = {}
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            by.setdefault((row["env"], row["system"], int(row["run"])), {})[int(row["generation"])] = float(
                row["mean_fitness"]
            )
    out: dict[str, dict[str, list[float]]] = {}
    for (env, system, _run), curve in sorted(by.items()):
        end = max(curve)
        out.setdefault(env, {}).setdefault(system, []).append(_mean([curve[g] for g in range(end - last + 1, end + 1)]))
    return {env: {s: np.array(v) for s, v in systems.items()} for env, systems in out.items()}


def mann_whitney_power(d: float, n: int, alpha: float, *, draws: int = 4000, seed: int = 0) -> float:
    """Power of the two-sided Mann-Whitney U test at ``alpha`` for normal samples ``d``
    standard deviations apart, ``n`` a side (simulated, ``draws`` studies)."""
    from scipy import stats

    rng = np.random.default_rng(seed)
    a = rng.standard_normal((draws, n)) + d
    b = rng.standard_normal((draws, n))
    p = stats.mannwhitneyu(a, b, axis=1, alternative="two-sided", method="asymptotic").pvalue
    return float(np.mean(p < alpha))


def power_table(*, sizes: Sequence[int] = (5, 10, 20, 30, 40, 60, 80), alpha: float = 0.05 / 6) -> list[str]:
    """The pilot's standardized differences of the primary endpoint and the power they give."""
    pilot = pilot_endpoint()
    lines = [
        f"primary endpoint on the pilot (mean fitness over the last 3 generations), alpha {alpha:.4f} (Holm's first step)"
    ]
    lines.append("| env | Lamarckian | Darwinian | d (pooled SD) | " + " | ".join(f"n={n}" for n in sizes) + " |")
    lines.append("|---|---|---|---|" + "---|" * len(sizes))
    for env, systems in pilot.items():
        lam, dar = systems["lamarckian"], systems["darwinian"]
        sd = math.sqrt((lam.var(ddof=1) + dar.var(ddof=1)) / 2)
        d = (lam.mean() - dar.mean()) / sd
        powers = " | ".join(f"{mann_whitney_power(d, n, alpha):.2f}" for n in sizes)
        lines.append(f"| {env} | {lam.mean():.3f} +- {lam.std(ddof=1):.3f} | {dar.mean():.3f} +- {dar.std(ddof=1):.3f} "
                     f"| {d:.2f} | {powers} |")  # fmt: skip
    for d in (0.5, 0.8):
        powers = " | ".join(f"{mann_whitney_power(d, n, alpha):.2f}" for n in sizes)
        lines.append(f"| (a difference of d = {d}) | | | {d:.2f} | {powers} |")
    return lines


# --- the driver -------------------------------------------------------------------------------


COST_HEADER = ("env", "run", "cpu_s", "wall_s", "resumed")


def _children_cpu_s() -> float:
    """CPU seconds of this process's finished, waited-for children and theirs (0 where the
    platform does not count them)."""
    try:
        import resource
    except ImportError:  # not on POSIX
        return 0.0
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _record_cost(path: Path, env: str, run: int, cpu_s: float, wall_s: float, resumed: bool) -> None:
    """One row of ``cost.csv`` per pair of cells, the whole file rewritten through a rename."""
    text = path.read_text(encoding="utf-8") if path.is_file() else ",".join(COST_HEADER) + "\n"
    write_text_atomic(path, text + f"{env},{run},{cpu_s:.2f},{wall_s:.1f},{int(resumed)}\n")


def planned_cells(runs: int) -> list[tuple[int, str, str]]:
    from sim.evolution.environments import ENVIRONMENTS

    return [(k, env, system) for k in range(runs) for env in ENVIRONMENTS for system in SYSTEMS]


def run_study(out: Path, *, runs: int, workers: int, preset: str = PRESET, say=print) -> int:
    """Evolve and export every declared cell not yet in ``out/cells``; returns 0, or
    ``sim.evolve``'s exit code where it stopped (run again to resume)."""
    from sim.evolution.environments import ENVIRONMENTS

    cells_dir = out / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    plan = planned_cells(runs)
    done = {p.name for p in cells_dir.iterdir() if p.is_dir() and not p.name.startswith(".")}
    started, finished = time.monotonic(), 0
    todo = sum(1 for k, env, system in plan if cell_name(env, system, k) not in done)
    say(f"sim.studies.confirm: {len(plan) - todo} of {len(plan)} cells done, {todo} to go -> {cells_dir}")
    scratch = out.parent / f".{out.name}-scratch"
    for k in range(runs):
        for env in ENVIRONMENTS:
            names = [cell_name(env, s, k) for s in SYSTEMS]
            if all(n in done for n in names):
                continue
            folder = scratch / f"{env}-{k:02d}"
            command = [sys.executable, "-m", "sim.evolve", "--preset", preset, "--env", env, "--system", "both",
                       "--seed", str(SEED), "--first-run", str(k), "--runs", "1", "--workers", str(workers),
                       "--out", str(folder), "--no-export", "--no-plot"]  # fmt: skip
            resumed = folder.exists()
            if resumed:
                command.append("--resume")
            cpu, wall = _children_cpu_s(), time.monotonic()
            code = subprocess.run(command).returncode
            _record_cost(out / "cost.csv", env, k, _children_cpu_s() - cpu, time.monotonic() - wall, resumed)
            if code != 0:
                say(
                    f"sim.studies.confirm: sim.evolve stopped with exit code {code} at {env} run {k}; run again to resume"
                )
                return code
            for system, name in zip(SYSTEMS, names, strict=True):
                if name not in done:
                    export_cell(folder / f"{env}-{system}.sqlite", k, cells_dir)
                    done.add(name)
                    finished += 1
            shutil.rmtree(folder)
            rate = finished / (time.monotonic() - started)
            left = sum(1 for kk, e, s in plan if cell_name(e, s, kk) not in done)
            say(f"sim.studies.confirm: {len(plan) - left}/{len(plan)} cells, {rate * 3600:.1f} cells/h, "
                f"ETA {left / rate / 3600:.1f} h; last {env} run {k}")  # fmt: skip
    return 0


def _left(value: float, pairs_left: int) -> str:
    return "0.0" if not pairs_left else ("-" if math.isnan(value) else f"{value:.1f}")


def study_status(out: Path, *, runs: int = RUNS) -> list[str]:
    """What a running study has done and has left: cells per environment and system, the run
    indices complete everywhere, and the CPU and wall time left at the measured cost a pair."""
    from sim.evolution.environments import ENVIRONMENTS
    from sim.studies.confirm_analysis import Cost

    cells_dir = out / "cells"
    done = {p.name for p in cells_dir.iterdir() if p.is_dir() and not p.name.startswith(".")}
    plan = planned_cells(runs)
    left = [(k, env, s) for k, env, s in plan if cell_name(env, s, k) not in done]
    complete = next((k for k in range(runs) if any(kk == k for kk, _, _ in left)), runs)
    cost = Cost.read(out / "cost.csv")
    lines = [f"sim.studies.confirm: {len(plan) - len(left)} of {len(plan)} cells in {cells_dir}; "
             + (f"runs 0-{complete - 1} complete in every environment and system" if complete else
                "no run complete in every environment and system yet")
             + (f"; next: {left[0][1]} run {left[0][0]}" if left else "; the study is complete")]  # fmt: skip
    lines.append("| env | lamarckian | darwinian | CPU-minutes a pair (pairs measured) | CPU-hours left | hours left |")
    lines.append("|---|---|---|---|---|---|")
    cpu_left = wall_left = 0.0
    unmeasured = []
    for env in ENVIRONMENTS:
        counts = [sum(1 for k in range(runs) if cell_name(env, s, k) in done) for s in SYSTEMS]
        pairs_left = len({k for k, e, _ in left if e == env})
        env_cpu, env_wall = pairs_left * cost.pair_hours(env), pairs_left * cost.pair_hours(env, wall=True)
        if pairs_left:
            if math.isnan(env_cpu + env_wall):
                unmeasured.append(env)
            cpu_left, wall_left = cpu_left + env_cpu, wall_left + env_wall
        measured = f"{cost.pair_hours(env) * 60:.1f} ({len(cost.cpu_s[env])})" if cost.cpu_s[env] else "- (0)"
        lines.append(f"| {env} | {counts[0]}/{runs} | {counts[1]}/{runs} | {measured} | "
                     f"{_left(env_cpu, pairs_left)} | {_left(env_wall, pairs_left)} |")  # fmt: skip
    if unmeasured:
        lines.append(f"left: not yet priced: no pair measured (CPU and wall time) in {', '.join(unmeasured)}")
    else:
        lines.append(f"left: about {cpu_left:.1f} CPU-hours, {wall_left:.1f} hours at the measured wall time a pair")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m sim.studies.confirm", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("power", help="the power analysis on the pilot's cells")
    run = sub.add_parser("run", help="evolve and export the declared cells (resumable)")
    run.add_argument("--out", type=output_folder, required=True, help="study folder (cells/ inside)")
    run.add_argument("--runs", type=integer(1, 1000), default=RUNS, help=f"runs a side (default {RUNS})")
    run.add_argument("--workers", type=workers(), default=2, help="worker processes (default 2)")
    run.add_argument("--preset", default=PRESET, help=f"sim.evolve preset (declared: {PRESET}; others only to try it)")
    export = sub.add_parser("export", help="export one finished run of a database as a cell")
    export.add_argument("database", help="experiment database (.sqlite)")
    export.add_argument("--run", type=seed(), required=True, help="run id")
    export.add_argument("--out", type=output_folder, required=True, help="study folder (cells/ inside)")
    status = sub.add_parser("status", help="cells done and left, and the time left at the measured cost")
    status.add_argument("--out", type=output_folder, required=True, help="study folder (cells/ inside)")
    status.add_argument("--runs", type=integer(1, 1000), default=RUNS, help=f"runs a side (default {RUNS})")
    analysis = sub.add_parser("analyze", help="the declared analysis of the cells so far (into OUT/analysis)")
    analysis.add_argument("--out", type=output_folder, required=True, help="study folder (cells/ inside)")
    args = parser.parse_args(argv)
    if args.command == "analyze":
        from sim.studies.confirm_analysis import analyze

        return analyze(args.out, runs=RUNS)
    if args.command == "status":
        from sim.studies.confirm_analysis import is_study

        if not is_study(args.out):
            return 2
        print("\n".join(study_status(args.out, runs=args.runs)))
        return 0
    if args.command == "power":
        print("\n".join(power_table()))
        return 0
    if args.command == "export":
        from sim.evolution.storage import StorageError
        from sim.report.loading import ReportInputError

        try:
            print(export_cell(Path(args.database), args.run, args.out / "cells"))
        except StopIteration:
            print(f"python -m sim.studies.confirm: error: {args.database}: expected run {args.run}, the database has none",
                  file=sys.stderr)  # fmt: skip
            return 2
        except (ReportInputError, StorageError, ValueError) as error:
            print(f"python -m sim.studies.confirm: error: {error}", file=sys.stderr)
            return 2
        return 0
    return run_study(args.out, runs=args.runs, workers=args.workers, preset=args.preset)


if __name__ == "__main__":
    sys.exit(main())
