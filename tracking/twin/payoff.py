"""``python -m tracking.twin.payoff``: the sim-to-real loop's payoff, measured on the twin.

    python -m tracking.twin.payoff --out data/payoff        # the declared protocol, resumable

The protocol, declared before it ran: docs/records/2026-12-24-payoff-declaration.md. In one
reality outside the model (the benchmark's hidden physics, every robot a build of its own drawn
from the declared distribution, :data:`REALITY_SEED`; rugged runs on a floor of its own,
:data:`TERRAIN_SEED`), filmed by the twin and scored by the tracker:

* **A, the paper's validation**: the best robot of each system among the confirmatory study's
  cells of the environments that start flat, and of those that start rugged (its cell evolved
  again from its seed and exported), each run :data:`RUNS_A` times on both terrains; each
  system's loss, 1 - sum of real means / sum of simulated fitnesses, beside the paper's 35 %
  (Lamarckian) and 47 % (Darwinian).
* **B, the payoff**: the three example robots tracked :data:`CALIBRATION_RUNS` times each on
  flat ground and the physics fitted to them (``sim.calibrate``'s defaults); then the study
  preset evolved :data:`EVOLUTION_RUNS` times a Lamarckian run on each static environment in
  three arms, the default physics, the calibrated physics, and the calibrated physics with
  ``--randomize 0.2``; each run's best robot run :data:`CARRIED_RUNS` times in the reality on
  its environment's terrain. Per environment, each arm's real fitness and gap against the
  default arm's: the difference of means with a bootstrap 95 % interval and Hedges' g; the
  verdict as declared.

Both parts score the carried robots on the physical protocol's targets, as first declared. Two
later declarations score the same robots on the task they were evolved for (the preset's time
and targets, in the simulator and in the reality): ``--part A-task`` and ``--part B-task``.
The default, ``--part all``, runs every part.

Every stage keeps its outputs in ``--out`` and is skipped when they exist: run it again to
resume. Progress goes to stderr, the tables to stdout and ``--out``/results.json.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared_cpg import Robot, load_robot, robot_sha256
from shared_cpg.cli import OneLineParser, output_folder, workers
from shared_cpg.files import write_json_atomic
from shared_cpg.fitness import PHYSICAL_TARGETS
from tracking.twin.reality_runs import HIDDEN, ROBOTS, Build, draw_builds, record_runs, robot_file

REALITY_SEED = 21
TERRAIN_SEED = 1021
RUNS_A = 10
CALIBRATION_RUNS = 5
ENVIRONMENTS_B = ("flat_0", "rugged_0")
SYSTEM_B = "lamarckian"
EVOLUTION_RUNS = 5
EVOLUTION_SEED = 2
RANDOMIZE = 0.2
CARRIED_RUNS = 5
ARMS = ("default", "calibrated", "randomized")
#: The paper's losses on the floor (Discussion): Lamarckian about 35 %, Darwinian about 47 %.
PAPER_LOSS = {"lamarckian": 0.35, "darwinian": 0.47}
BOOTSTRAP = 10_000
STUDY_SEED, STUDY_PRESET = 1, "study"
#: ``--part`` values that name several parts; any other names one.
PARTS = {"both": {"A", "B"}, "all": {"A", "A-task", "B", "B-task"}}


@dataclass(frozen=True)
class Sizes:
    """The protocol's sizes (the declared ones by default; smaller only to try the command)."""

    runs_a: int = RUNS_A
    calibration_runs: int = CALIBRATION_RUNS
    evolution_runs: int = EVOLUTION_RUNS
    carried_runs: int = CARRIED_RUNS
    preset: str = STUDY_PRESET
    duration_s: float = 24.0
    fit: tuple[tuple[str, int], ...] = ()  # keyword arguments of the fit beyond sim.calibrate's defaults


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def build_of(robot: Robot) -> Build:
    """The robot's build in the reality: drawn from the declared distribution with a stream keyed
    by the robot's description, so the same robot always has the same build."""
    key = hashlib.sha256(f"{REALITY_SEED}:{robot_sha256(robot)}".encode()).digest()
    return draw_builds([robot], int.from_bytes(key[:4], "big"))[robot.id]


def _record(robot: Robot, terrain: str, folder: Path, runs: int, executor, duration_s: float, *,
            targets=PHYSICAL_TARGETS) -> Path:  # fmt: skip
    """The robot's runs in the reality on ``terrain``, filmed and tracked (kept: resumable)."""
    record_runs(
        [robot], folder, hidden=HIDDEN, runs=runs, fps=15.0, seed=REALITY_SEED, executor=executor, duration_s=duration_s,
        builds={robot.id: build_of(robot)}, terrain=terrain, terrain_seed=TERRAIN_SEED if terrain != "flat" else 0,
        targets=targets,
    )  # fmt: skip
    return folder


def _entry(robot: Robot, terrain: str, folder: Path, physics=None):
    """sim.gap's comparison of the robot's tracked runs with its simulation (``physics``: settings)."""
    from sim.reality.gap import compare, find_real_runs

    runs = find_real_runs(folder, robot, (terrain,))[terrain]
    return compare(robot, terrain, runs, physics=physics)


def _evolve(folder: Path, env: str, system: str, *, seed: int, first: int, runs: int, extra: list[str], w: int,
            preset: str) -> None:  # fmt: skip
    """``sim.evolve`` with ``preset`` into ``folder`` (resumed where it stopped)."""
    if (folder / "done.json").exists():
        return
    command = [sys.executable, "-m", "sim.evolve", "--preset", preset, "--env", env, "--system", system,
               "--seed", str(seed), "--first-run", str(first), "--runs", str(runs), "--workers", str(w),
               "--out", str(folder), "--no-plot", *extra]  # fmt: skip
    if folder.exists():
        command.append("--resume")
    code = subprocess.run(command).returncode
    if code != 0:
        raise RuntimeError(f"tracking.twin.payoff: sim.evolve stopped with exit code {code} in {folder}")
    write_json_atomic(folder / "done.json", {"command": command[1:]})


def _exported(folder: Path, env: str, system: str, k: int) -> Robot:
    found = sorted(folder.rglob(f"{env}-{system}-run{k}.robot.json"))
    if not found:
        raise RuntimeError(f"tracking.twin.payoff: {folder}: no exported best robot of {env} {system} run {k}")
    return load_robot(found[0])


# ------------------------------------------------------------------------------------- part A


def best_cells(cells_dir: Path) -> dict[tuple[str, str], tuple[str, int, float]]:
    """Per (system, start terrain): the cell whose final best fitness is highest (env, run, fitness)."""
    best: dict[tuple[str, str], tuple[str, int, float]] = {}
    for cell in sorted(p for p in cells_dir.iterdir() if p.is_dir()):
        env, system, run = cell.name.rsplit("-", 2)
        final = _final_best(cell)
        key = (system, env.split("_")[0])
        if key not in best or final > best[key][2]:
            best[key] = (env, int(run), final)
    return best


def part_a(out: Path, cells_dir: Path, executor, w: int, sizes: Sizes) -> list[dict]:
    """The paper's validation: each best robot on both terrains in the reality."""
    rows = []
    chosen = best_cells(cells_dir)
    for system, start in sorted(chosen):
        label = f"{system}-best-{start}"
        folder = out / "A" / label
        env, k, final = _chosen_cell(folder, chosen[(system, start)], cells_dir, system)
        _say(f"tracking.twin.payoff: A: {label} is {env} run {k} (final best {final:.3f}); evolving it again")
        _evolve(folder / "evolve", env, system, seed=STUDY_SEED, first=k, runs=1, extra=[], w=w, preset=sizes.preset)
        robot = _exported(folder / "evolve", env, system, k)
        for terrain in ("flat", "rugged"):
            _say(f"tracking.twin.payoff: A: {label} on {terrain}: {sizes.runs_a} runs in the reality")
            real = _record(robot, terrain, folder / "real", sizes.runs_a, executor, sizes.duration_s)
            entry = _entry(robot, terrain, real)
            rows.append({"system": system, "robot": label, "cell": f"{env} run {k}", "cell_best": final,
                         "terrain": terrain, "sim_fitness": entry.sim_fitness, "real_mean": entry.real_mean,
                         "real": [r.fitness for r in entry.runs]})  # fmt: skip
    return rows


def _chosen_cell(folder: Path, best: tuple[str, int, float], cells_dir: Path, system: str) -> tuple[str, int, float]:
    """The cell part A chose for this robot when it first ran (kept in ``cell.json``, so a resume
    keeps it while the study's cells grow); ``best`` on the first run. A folder from before
    ``cell.json`` was kept names its cell in the command of its ``evolve/done.json``."""
    if (kept := _kept_cell(folder)) is not None:
        return kept
    done = folder / "evolve" / "done.json"
    if done.exists():
        command = json.loads(done.read_text(encoding="utf-8"))["command"]
        env, k = command[command.index("--env") + 1], int(command[command.index("--first-run") + 1])
        best = (env, k, _final_best(cells_dir / f"{env}-{system}-{k:02d}"))
    write_json_atomic(folder / "cell.json", {"env": best[0], "run": best[1], "cell_best": best[2]})
    return best


def _kept_cell(folder: Path) -> tuple[str, int, float] | None:
    """The cell kept in a part A folder's ``cell.json`` (env, run, its final best), or None."""
    kept = folder / "cell.json"
    if not kept.exists():
        return None
    doc = json.loads(kept.read_text(encoding="utf-8"))
    return doc["env"], doc["run"], doc["cell_best"]


def _final_best(cell: Path) -> float:
    """A cell's best fitness in its last generation."""
    with open(cell / "generations.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    return float(max(rows, key=lambda r: int(r["generation"]))["best_fitness"])


def _loss(row: dict) -> float:
    """One robot and terrain's loss, 1 - real mean / simulated fitness (nan where that is not
    above zero)."""
    return 1 - row["real_mean"] / row["sim_fitness"] if row["sim_fitness"] > 0 else math.nan


def losses(rows: list[dict]) -> dict[str, float]:
    """Per system: 1 - sum of real means / sum of simulated fitnesses over its robots and terrains."""
    out = {}
    for system in sorted({r["system"] for r in rows}):
        mine = [r for r in rows if r["system"] == system]
        sim = sum(r["sim_fitness"] for r in mine)
        out[system] = 1.0 - sum(r["real_mean"] for r in mine) / sim if sim > 0 else math.nan
    return out


# --------------------------------------------------------------- part A on the robots' own task


def evolved_task(sizes: Sizes) -> tuple[float, tuple[tuple[float, float], ...]]:
    """The task part A's robots were evolved for: the preset's targets, for the preset's time (the
    study preset's 24 s; ``--try-small``'s shorter runs keep their own time)."""
    from sim.evolution.config import PRESETS

    config = PRESETS[sizes.preset]
    duration_s = config.evaluation_duration_s if sizes.preset == STUDY_PRESET else sizes.duration_s
    return duration_s, tuple(tuple(t) for t in config.targets)


def part_a_task(out: Path, executor, sizes: Sizes) -> list[dict]:
    """Part A's robots scored on the task they were evolved for (declared on its own after part
    A's loss came out undefined): the same robots, reality and run count, the study preset's
    time and targets in the simulator and in the reality."""
    duration_s, targets = evolved_task(sizes)
    rows = []
    for folder in sorted(p for p in (out / "A").iterdir() if (p / "cell.json").exists()):
        env, k, _ = _kept_cell(folder)
        system = folder.name.split("-")[0]
        robot = _exported(folder / "evolve", env, system, k)
        for terrain in ("flat", "rugged"):
            _say(f"tracking.twin.payoff: A on the robots' task: {folder.name} on {terrain}: {sizes.runs_a} runs")
            real = out / "A-task" / folder.name / "real"
            _record(robot, terrain, real, sizes.runs_a, executor, duration_s, targets=targets)
            entry = _entry(robot, terrain, real)
            rows.append({"system": system, "robot": folder.name, "cell": f"{env} run {k}",
                         "terrain": terrain, "sim_fitness": entry.sim_fitness, "real_mean": entry.real_mean,
                         "real": [r.fitness for r in entry.runs],
                         "untracked_share": [untracked_share(r.path) for r in entry.runs]})  # fmt: skip
    return rows


def untracked_share(run: Path) -> float:
    """The share of a tracked run's 5 Hz samples inside a gap (the robot not seen: occluded or out
    of the camera's view)."""
    with open(run / "trajectory.csv", newline="", encoding="utf-8") as f:
        gaps = [row["gap"] != "0" for row in csv.DictReader(f)]
    return sum(gaps) / len(gaps) if gaps else math.nan


# ------------------------------------------------------------------------------------- part B


def calibrated_physics(out: Path, executor, sizes: Sizes) -> Path:
    """The physics fitted to the example robots' tracked runs in the reality (kept once made)."""
    from sim.physics.robot_physics import save_physics
    from sim.reality.calibrate import calibrate, physics_file, run_groups

    path = out / "B" / "calibrated.physics.json"
    if path.exists():
        return path
    robots = [load_robot(robot_file(n)) for n in ROBOTS]
    runs = out / "B" / "calibration-runs"
    for robot in robots:
        _say(f"tracking.twin.payoff: B: {robot.id}: {sizes.calibration_runs} calibration runs in the reality")
        _record(robot, "flat", runs, sizes.calibration_runs, executor, sizes.duration_s)
    groups = run_groups(robots, [runs], ("flat",))
    _say("tracking.twin.payoff: B: fitting the physics to them (sim.calibrate's defaults)")
    fit = calibrate(groups, executor=executor, store=out / "B" / "calibration-evaluations.jsonl", **dict(sizes.fit))
    save_physics(physics_file(fit, groups, settings={"tool": "tracking.twin.payoff"}), path)
    return path


def part_b(out: Path, executor, w: int, sizes: Sizes, *, own_task: bool = False) -> list[dict]:
    """Evolve each arm on each static environment and carry every run's best robot to the reality
    (the physical protocol's task; ``own_task``: the task the robots were evolved for, declared on
    its own after part B, into ``real-task-runK``: the evolutions must exist)."""
    from sim.physics.robot_physics import load_physics, settings_with

    cal = calibrated_physics(out, executor, sizes)
    calibrated = settings_with(load_physics(cal).parameters)
    extras = {"default": [], "calibrated": ["--physics", str(cal)],
              "randomized": ["--physics", str(cal), "--randomize", str(RANDOMIZE)]}  # fmt: skip
    duration_s, targets = evolved_task(sizes) if own_task else (sizes.duration_s, PHYSICAL_TARGETS)
    rows = []
    for env in ENVIRONMENTS_B:
        terrain = env.split("_")[0]
        for arm in ARMS:
            folder = out / "B" / f"{arm}-{env}"
            if own_task:
                _say(f"tracking.twin.payoff: B on the robots' task: {arm} on {env}")
            else:
                _say(f"tracking.twin.payoff: B: evolving {arm} on {env} ({sizes.evolution_runs} runs)")
                _evolve(folder / "evolve", env, SYSTEM_B, seed=EVOLUTION_SEED, first=0, runs=sizes.evolution_runs,
                        extra=extras[arm], w=w, preset=sizes.preset)  # fmt: skip
            for k in range(sizes.evolution_runs):
                robot = _exported(folder / "evolve", env, SYSTEM_B, k)
                real = folder / (f"real-task-run{k}" if own_task else f"real-run{k}")
                _record(robot, terrain, real, sizes.carried_runs, executor, duration_s, targets=targets)
                physics = None if arm == "default" else calibrated
                entry = _entry(robot, terrain, real, physics=physics)
                rows.append({"env": env, "arm": arm, "run": k, "sim_fitness": entry.sim_fitness,
                             "real_mean": entry.real_mean, "gap": entry.sim_fitness - entry.real_mean})  # fmt: skip
    return rows


def _hedges_g(a: np.ndarray, b: np.ndarray) -> float:
    n1, n2 = len(a), len(b)
    pooled = math.sqrt(((n1 - 1) * a.var(ddof=1) + (n2 - 1) * b.var(ddof=1)) / (n1 + n2 - 2))
    d = (a.mean() - b.mean()) / pooled if pooled > 0 else math.nan
    return d * (1 - 3 / (4 * (n1 + n2) - 9))


def runs_for_power(g: float, power: float = 0.8) -> int | None:
    """Evolution runs an arm for ``power`` to see an effect of size ``g`` (two-sided 5 %, normal
    approximation: 2 ((z_0.975 + z_power) / g)^2): the scale the measured variance asks for.
    None where there is no effect to see."""
    from statistics import NormalDist

    if not math.isfinite(g) or g == 0:
        return None
    z = NormalDist().inv_cdf(0.975) + NormalDist().inv_cdf(power)
    return math.ceil(2 * (z / abs(g)) ** 2)


def compare_arms(rows: list[dict], measure: str) -> list[dict]:
    """Per environment and arm against the default arm: the difference of the means of
    ``measure`` over evolution runs, its bootstrap 95 % interval, Hedges' g and the verdict."""
    rng = np.random.default_rng(0)
    out = []
    for env in ENVIRONMENTS_B:
        base = np.array([r[measure] for r in rows if r["env"] == env and r["arm"] == "default"])
        for arm in ARMS[1:]:
            mine = np.array([r[measure] for r in rows if r["env"] == env and r["arm"] == arm])
            if len(base) < 2 or len(mine) < 2:
                continue
            diffs = (mine[rng.integers(len(mine), size=(BOOTSTRAP, len(mine)))].mean(axis=1)
                     - base[rng.integers(len(base), size=(BOOTSTRAP, len(base)))].mean(axis=1))  # fmt: skip
            lo, hi = (float(v) for v in np.percentile(diffs, [2.5, 97.5]))
            out.append({"env": env, "arm": arm, "measure": measure, "difference": float(mine.mean() - base.mean()),
                        "interval": [lo, hi], "hedges_g": (g := _hedges_g(mine, base)),
                        "runs_for_power": runs_for_power(g), "verdict": _verdict(measure, lo, hi)})  # fmt: skip
    return out


def _verdict(measure: str, lo: float, hi: float) -> str:
    """As declared: the arm helps when the interval lies wholly on its side of 0 (real fitness up,
    or |gap| down: the gap is compared as its absolute value), harms when wholly on the other."""
    better_up = measure == "real_mean"
    if lo > 0:
        return "pays off" if better_up else "harms"
    if hi < 0:
        return "harms" if better_up else "pays off"
    return "inconclusive"


def report(a_rows: list[dict], b_rows: list[dict], a_task: list[dict] = (), b_task: list[dict] = ()) -> list[str]:
    lines = ["A: the best robots in the reality (sim: default physics, physical protocol)"]
    lines.append(f"{'robot':<26}{'cell':<18}{'terrain':<9}{'sim':>8}{'real mean':>11}{'loss':>8}")
    for r in a_rows:
        loss = _loss(r)
        lines.append(f"{r['robot']:<26}{r['cell']:<18}{r['terrain']:<9}{r['sim_fitness']:>8.3f}"
                     f"{r['real_mean']:>11.3f}{100 * loss:>7.0f}%")  # fmt: skip
    for system, loss in losses(a_rows).items():
        lines.append(f"loss of the {system} system: {100 * loss:.0f} % (the paper: {100 * PAPER_LOSS[system]:.0f} %)")
    if a_task:
        lines.append("")
        lines.append("A on the robots' own task (the study preset's time and targets, simulated and real)")
        lines.append(f"{'robot':<26}{'cell':<18}{'terrain':<9}{'sim':>8}{'real mean':>11}{'loss':>8}{'untracked':>11}")
        for r in a_task:
            loss = _loss(r)
            lost = max(r["untracked_share"])
            lines.append(f"{r['robot']:<26}{r['cell']:<18}{r['terrain']:<9}{r['sim_fitness']:>8.3f}"
                         f"{r['real_mean']:>11.3f}{100 * loss:>7.0f}%{100 * lost:>10.0f}%")  # fmt: skip
        for system, loss in losses(a_task).items():
            lines.append(f"loss of the {system} system on its task: {100 * loss:.0f} % "
                         f"(the paper: {100 * PAPER_LOSS[system]:.0f} %)")  # fmt: skip
    for title, rows in (("B", b_rows), ("B on the robots' own task", b_task)):
        if not rows:
            continue
        lines.append("")
        lines.append(f"{title}: each arm against the default physics (difference of means over evolution runs; "
                     "runs an arm for 80 % power at that effect size)")  # fmt: skip
        lines += _arm_lines(rows)
    return lines


def _runs_text(runs: int | None) -> str:
    """The runs an arm for the table: "-" where there is no effect, ">1e4" past what any study
    here would run (the figure itself stays in results.json)."""
    return "-" if runs is None else ">1e4" if runs > 10_000 else str(runs)


def _arm_lines(rows: list[dict]) -> list[str]:
    lines = []
    for c in compare_arms(rows, "real_mean") + compare_arms([{**r, "abs_gap": abs(r["gap"])} for r in rows], "abs_gap"):
        lines.append(f"{c['env']:<10}{c['arm']:<12}{c['measure']:<10}{c['difference']:>+9.3f}  "
                     f"[{c['interval'][0]:+.3f}, {c['interval'][1]:+.3f}]  g {c['hedges_g']:+.2f}  "
                     f"n80 {_runs_text(c['runs_for_power']):>5}  {c['verdict']}")  # fmt: skip
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m tracking.twin.payoff", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=output_folder, required=True, help="folder of the protocol (resumable)")
    parser.add_argument("--cells", type=Path, default=Path("data/confirmatory/cells"),
                        help="the confirmatory study's cells, for part A (default data/confirmatory/cells)")  # fmt: skip
    parser.add_argument("--part", choices=("A", "A-task", "B", "B-task", "both", "all"), default="all",
                        help="which part: A, A on the robots' own task (A-task, needs A's robots), B, B on the "
                        "robots' own task (B-task, needs B's evolutions), both (A and B) or all (default)")  # fmt: skip
    parser.add_argument("--workers", type=workers(), default=2, help="processes (default 2)")
    parser.add_argument("--try-small", action="store_true",
                        help="not the declared protocol: 2 runs of 6 s everywhere and the micro preset, to try the "
                        "command in minutes")  # fmt: skip
    args = parser.parse_args(argv)
    small_fit = (("budget", 12), ("bootstrap", 0), ("refine_budget", 0), ("latency_budget", 0))
    sizes = Sizes(2, 2, 2, 2, "micro", 6.0, small_fit) if args.try_small else Sizes()
    parts = PARTS.get(args.part, {args.part})
    if "A" in parts and not args.cells.is_dir():
        print(f"--cells {args.cells}: expected the confirmatory study's cells folder", file=sys.stderr)
        return 2
    from sim.physics.parallel import process_pool

    args.out.mkdir(parents=True, exist_ok=True)
    with process_pool(args.workers) as pool:
        executor = pool if args.workers > 1 else None
        a_rows = part_a(args.out, args.cells, executor, args.workers, sizes) if "A" in parts else []
        a_task = part_a_task(args.out, executor, sizes) if "A-task" in parts else []
        b_rows = part_b(args.out, executor, args.workers, sizes) if "B" in parts else []
        b_task = part_b(args.out, executor, args.workers, sizes, own_task=True) if "B-task" in parts else []
    lines = report(a_rows, b_rows, a_task, b_task)
    print("\n".join(lines))
    results = {"A": a_rows, "A_task": a_task, "B": b_rows, "B_task": b_task, "losses": losses(a_rows),
               "losses_task": losses(a_task), "table": lines}  # fmt: skip
    write_json_atomic(args.out / "results.json", _json_safe(results))
    print(f"tracking.twin.payoff: results in {args.out / 'results.json'}")
    return 0


def _json_safe(value):
    """``value`` with NaN and infinities as null (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


if __name__ == "__main__":
    sys.exit(main())
