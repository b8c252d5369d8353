"""Is the learner learning? ``python -m sim.studies.learner_compare``: RevDE, random search and CMA-ES at
the same budget on the same bodies, start vectors and seeds (docs/reproduction.md).

Bodies: ``--bodies`` random generation-0 bodies with at least ``--min-hinges`` hinges (seeded
CPPNs, as generation 0 grows them) with a uniform random brain genotype, and, with
``--from-db``, the best robot of the last committed generation of every run in those databases
(an evolved body, with the brain genotype it inherited as the start). Every body learns on
every ``--terrains`` kind with every ``--learners`` learner and ``--seeds`` seeds, all through
:func:`sim.evolution.learn_all` (lock-step, the same budget accounting as evolution), with the
preset's protocol and budget (``--preset``: ``study`` by default; ``paper`` = 280 x 60 s).

Results are appended to ``OUT/results.jsonl`` one (body, terrain, learner, seed) at a time, in
groups of one learn_all call; a rerun of the same command skips what is there (resumable,
deterministic: the learner's generator derives from (seed, body, terrain)). At the end (and with
``--summary`` alone) it writes ``OUT/learners.md`` and ``OUT/learners.csv``: per source,
terrain and learner the mean fitness before and after learning, and for every pair of learners
the paired wins over (body, seed), the Wilcoxon signed-rank p-value and Vargha-Delaney A.
Run it niced: ``nice -n 19 python -m sim.studies.learner_compare --out results/learners``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
import time
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import stats

from shared_cpg.cli import OneLineParser, integer, output_folder, workers
from shared_cpg.cli import seed as seed_range
from sim.evolution import PRESETS, LearningJob, learn_all, storage
from sim.genome.body_genotype import develop, genotype_from_dict, random_body_genotype
from sim.genome.brain_genotype import random_brain_genotype
from sim.learning.learners import LEARNERS
from sim.physics.terrain import Terrain
from sim.report import analysis


@dataclasses.dataclass(frozen=True)
class Subject:
    """A body and the brain genotype learning starts from."""

    name: str
    source: str  # "generation-0" | "evolved"
    body_genotype: object
    start: np.ndarray
    hinges: int


def generation0_subjects(count: int, *, min_hinges: int, seed: int) -> list[Subject]:
    out, k = [], 0
    while len(out) < count:
        rng = np.random.default_rng([seed, 1000 + k])
        genotype = random_body_genotype(rng)
        k += 1
        hinges = len(develop(genotype).hinges)
        if hinges >= min_hinges:
            out.append(Subject(f"g0-{k - 1}", "generation-0", genotype, random_brain_genotype(rng), hinges))
    return out


def evolved_subjects(paths: Sequence[Path], *, min_hinges: int) -> list[Subject]:
    """The best member of the last committed generation of every run (with enough hinges)."""
    out = []
    for path in paths:
        connection = storage.connect(path)
        try:
            for run in storage.runs(connection):
                last = run["last_generation"]
                if last < 0:
                    continue
                members = sorted(storage.population(connection, run["run_id"], last), key=lambda m: -m["fitness_after"])
                for m in members:
                    robot = storage.robot(connection, run["run_id"], m["robot_id"])
                    if robot["n_hinges"] >= min_hinges:
                        out.append(
                            Subject(
                                f"{path.stem}#{run['run_id']}-r{m['robot_id']}", "evolved",
                                genotype_from_dict(robot["body_genotype"]), robot["brain_inherited"],
                                int(robot["n_hinges"]),
                            )
                        )  # fmt: skip
                        break
        finally:
            connection.close()
    return out


def _key(subject: str, terrain: str, learner: str, seed: int) -> str:
    return f"{subject}|{terrain}|{learner}|{seed}"


def _load(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def run(args: argparse.Namespace) -> int:
    config = PRESETS[args.preset]
    subjects = generation0_subjects(args.bodies, min_hinges=args.min_hinges, seed=args.seed)
    if args.from_db:
        dbs = sorted(p for d in args.from_db for p in (Path(d).glob("*.sqlite") if Path(d).is_dir() else [Path(d)]))
        subjects += evolved_subjects(dbs, min_hinges=args.min_hinges)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.jsonl"
    from sim.evolution import config_to_dict
    from sim.physics.model import PhysicsSettings

    setup = {"config": config_to_dict(config), "default_physics": repr(PhysicsSettings()), "seed": args.seed,
             "min_hinges": args.min_hinges}  # fmt: skip
    setup_path = out / "setup.json"
    if setup_path.exists():
        if json.loads(setup_path.read_text(encoding="utf-8")) != json.loads(json.dumps(setup)):
            print(f"python -m sim.studies.learner_compare: error: {setup_path}: made with another preset, physics default, "
                  "seed or --min-hinges; expected the same to resume (or use another --out)", file=sys.stderr)  # fmt: skip
            return 2
    else:
        setup_path.write_text(json.dumps(setup, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    done = {r["key"] for r in _load(results_path)}
    groups = [(t, learner, s) for t in args.terrains for s in range(args.seeds) for learner in args.learners]
    total = len(groups) * len(subjects)
    print(f"learner comparison: {len(subjects)} bodies x {len(args.terrains)} terrains x {len(args.learners)} learners "
          f"x {args.seeds} seeds, {config.learning.budget} assessments of {config.evaluation_duration_s:g} s each "
          f"(preset {args.preset}); {len(done)}/{total} done -> {results_path}", file=sys.stderr)  # fmt: skip
    started, finished = time.monotonic(), 0
    executor = None
    if args.workers > 1:
        from sim.physics.parallel import process_pool

        executor = process_pool(args.workers)  # workers die with this process, even after kill -9
    try:
        for terrain_kind, learner, seed in groups:
            todo = [s for s in subjects if _key(s.name, terrain_kind, learner, seed) not in done]
            if not todo:
                continue
            jobs = [
                LearningJob(
                    ("birth", k), s.body_genotype, s.start,
                    np.random.Generator(np.random.PCG64(np.random.SeedSequence(
                        args.seed, spawn_key=(seed, ("flat", "rugged").index(terrain_kind), zlib.crc32(s.name.encode()))))),
                )
                for k, s in enumerate(todo)
            ]  # fmt: skip
            outcomes = learn_all(
                jobs,
                terrain=Terrain(terrain_kind, seed=config.terrain_seed),
                config=dataclasses.replace(config, learner=learner),
                executor=executor,
            )
            with results_path.open("a", encoding="utf-8") as f:
                for s, o in zip(todo, outcomes, strict=True):
                    curve = np.maximum.accumulate(np.asarray(o.rewards))
                    f.write(json.dumps({
                        "key": _key(s.name, terrain_kind, learner, seed), "body": s.name, "source": s.source,
                        "hinges": s.hinges, "terrain": terrain_kind, "learner": learner, "seed": seed,
                        "before": o.fitness_before, "after": o.fitness_after, "evaluations": o.evaluations,
                        "best_so_far": [float(curve[min(k, len(curve) - 1)]) for k in _checkpoints(len(curve))],
                    }) + "\n")  # fmt: skip
            finished += len(todo)
            rate = finished / max(time.monotonic() - started, 1e-9)
            left = total - len(done) - finished
            best = max(o.fitness_after for o in outcomes)
            print(f"  {terrain_kind:<6} {learner:<6} seed {seed}: {len(todo)} learners, {len(done) + finished}/{total} "
                  f"done, ETA {left / rate / 60:.0f} min, best this group {best:.3f}", file=sys.stderr, flush=True)  # fmt: skip
    finally:
        if executor is not None:
            executor.shutdown(cancel_futures=True)
    return summarise(out)


def _checkpoints(n: int) -> list[int]:
    return sorted({0, n // 4, n // 2, 3 * n // 4, n - 1})


def summarise(out: Path) -> int:
    rows = _load(out / "results.jsonl")
    if not rows:
        print(f"{out / 'results.jsonl'}: no results yet", file=sys.stderr)
        return 2
    by = {}
    for r in rows:
        by.setdefault((r["source"], r["terrain"]), {}).setdefault(r["learner"], {})[(r["body"], r["seed"])] = r
    table = ["| bodies | terrain | learner | n | before | after (mean [95 % CI]) | learning delta |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    pairs = ["| bodies | terrain | first vs second | paired n | first ahead | p (Wilcoxon) | A (Vargha-Delaney, first vs second) | mean after first / second |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    csv_rows = []
    for (source, terrain), per in sorted(by.items()):
        for learner in [name for name in LEARNERS if name in per]:
            after = [r["after"] for r in per[learner].values()]
            before = [r["before"] for r in per[learner].values()]
            m, lo, hi, n = (float(v[0]) for v in analysis.confidence_band(np.asarray(after)[:, None]))
            delta = float(np.mean(np.subtract(after, before)))
            table.append(f"| {source} | {terrain} | {learner} | {int(n)} | {np.mean(before):.3f} | "
                         f"{m:.3f} [{lo:.3f}, {hi:.3f}] | {delta:.3f} |")  # fmt: skip
            csv_rows.append((source, terrain, learner, int(n), float(np.mean(before)), m, lo, hi, delta))
        for a, b in itertools.combinations([name for name in LEARNERS if name in per], 2):
            common = sorted(set(per[a]) & set(per[b]))
            if not common:
                continue
            xa = np.array([per[a][k]["after"] for k in common])
            xb = np.array([per[b][k]["after"] for k in common])
            ahead = int(np.sum(xa > xb))
            p = float(stats.wilcoxon(xa, xb).pvalue) if len(common) >= 2 and np.any(xa != xb) else math.nan
            pairs.append(f"| {source} | {terrain} | {a} vs {b} | {len(common)} | {ahead} | {p:.2g} | "
                         f"{analysis.vargha_delaney_a(xa, xb):.2f} | {xa.mean():.3f} / {xb.mean():.3f} |")  # fmt: skip
    text = "\n".join(table) + "\n\n" + "\n".join(pairs) + "\n"
    (out / "learners.md").write_text(text, encoding="utf-8")
    with (out / "learners.csv").open("w", encoding="utf-8") as f:
        f.write("source,terrain,learner,n,mean_before,mean_after,ci95_low,ci95_high,mean_delta\n")
        for row in csv_rows:
            f.write(",".join(str(v) for v in row) + "\n")
    print(text)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m sim.studies.learner_compare", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out", type=output_folder, default=Path("results/learners"), help="results folder (resumable)"
    )
    parser.add_argument("--preset", choices=tuple(PRESETS), default="study", help="protocol and learning budget")
    parser.add_argument("--bodies", type=integer(1, 10_000), default=6, help="random generation-0 bodies")
    parser.add_argument("--min-hinges", type=integer(0, 9), default=3, help="bodies with fewer hinges are skipped")
    parser.add_argument("--from-db", nargs="*", default=[], help="databases (or folders) for evolved bodies")
    parser.add_argument("--terrains", type=lambda t: t.split(","), default=["flat", "rugged"])
    parser.add_argument("--learners", type=lambda t: t.split(","), default=list(LEARNERS))
    parser.add_argument("--seeds", type=integer(1, 1000), default=2, help="learning seeds per body")
    parser.add_argument("--seed", type=seed_range(), default=0, help="seed of the bodies and learners")
    parser.add_argument("--workers", type=workers(), default=1, help="worker processes")
    parser.add_argument("--summary", action="store_true", help="only summarise OUT/results.jsonl")
    args = parser.parse_args(argv)
    unknown = [x for x in args.learners if x not in LEARNERS] + [
        t for t in args.terrains if t not in ("flat", "rugged")
    ]
    if unknown:
        print(f"python -m sim.studies.learner_compare: error: {unknown[0]!r}: expected learners from {', '.join(LEARNERS)} "
              "and terrains flat, rugged", file=sys.stderr)  # fmt: skip
        return 2
    return summarise(args.out) if args.summary else run(args)


if __name__ == "__main__":
    sys.exit(main())
