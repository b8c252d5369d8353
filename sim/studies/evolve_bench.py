"""Throughput of one evolution generation (``python -m sim.studies.evolve_bench``), and what a
paper-scale run costs. Numbers, not tests.

It grows ``--offspring`` random bodies the way generation 0 does (seeded CPPNs), and learns
them all in lock-step through :func:`sim.evolution.learn_all`, exactly as a generation does:

1. reference: those learners in this process, one evaluation after the other;
2. the same learners as a generation on a process pool of ``--workers`` (the ``sim.evolve``
   default), so both measure the same bodies and brains;

and prints evaluations per second of each, the speed-up of the pool over the reference, the
CPU seconds per evaluation, and the projection to one paper-scale run (SPEC 7-8: about 775
learners of 280 assessments of 60 s, plus the survivors' re-learning at terrain changes) in
core-hours. ``--iterations`` shortens RevDE (2 = 10 + 30 assessments per learner) so the
benchmark takes minutes; every assessment is a full-length evaluation.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from shared_cpg.cli import OneLineParser, integer, max_workers, number, output_file_path, seed, workers
from shared_cpg.terrains import TERRAIN_KINDS
from sim.evolution import PRESETS, LearningJob, learn_all, planned_evaluations
from sim.evolution.environments import ENVIRONMENTS, terrain_schedule
from sim.genome.body_genotype import develop, random_body_genotype
from sim.genome.brain_genotype import random_brain_genotype
from sim.learning import revde
from sim.physics.parallel import process_pool
from sim.physics.terrain import Terrain


def jobs(count: int, seed: int) -> list[LearningJob]:
    """``count`` learners with at least one hinge (a hingeless body costs one evaluation)."""
    out, k = [], 0
    while len(out) < count:
        rng = np.random.default_rng([seed, k])
        body = random_body_genotype(rng)
        k += 1
        if not develop(body).hinges:
            continue
        out.append(
            LearningJob(("birth", len(out)), body, random_brain_genotype(rng), np.random.default_rng([seed, k, 1]))
        )
    return out


def planned_by_terrain(config, env: str) -> dict[str, int]:
    """Assessments one run spends in each terrain kind (learners x budget; hingeless bodies
    counted at the full budget, so this is an upper bound)."""
    schedule = terrain_schedule(env, config.generations)
    out = {"flat": 0, "rugged": 0}
    for g, kind in enumerate(schedule):
        learners = config.population_size if g == 0 else config.offspring_size
        if g > 0 and kind != schedule[g - 1]:
            learners += config.survivors
        out[kind] += learners * config.learning.budget
    return out


def project_study(preset: str, envs: list[str], runs: int, *, offspring: int, seed: int) -> int:
    """Measure CPU seconds per assessment at ``preset``'s protocol on flat and rugged ground
    (serial, in this process: CPU time, robust to other load), then project the CPU-hours of
    ``runs`` runs of both systems in each of ``envs``."""
    config = PRESETS[preset]
    cost = {}
    for kind in ("flat", "rugged"):
        batch = fresh(jobs(offspring, seed))
        c0 = time.process_time()
        spent = sum(o.evaluations for o in learn_all(batch, terrain=Terrain(kind), config=config, executor=None))
        cost[kind] = (time.process_time() - c0) / spent
        print(f"{kind:<6}: {spent} assessments of {config.evaluation_duration_s:g} s, "
              f"{cost[kind] * 1e3:.0f} ms CPU per assessment ({offspring} generation-0 learners, "
              f"{config.learning.budget} assessments each)", flush=True)  # fmt: skip
    total = 0.0
    print(f"projection, preset {preset}: {runs} runs x 2 systems per environment")
    for env in envs:
        counts = planned_by_terrain(config, env)
        hours = sum(counts[k] * cost[k] for k in counts) / 3600
        total += hours * runs * 2
        print(f"  {env:<9} {counts['flat']:6d} flat + {counts['rugged']:6d} rugged assessments per run: "
              f"{hours:5.2f} CPU-hours per run, {hours * runs * 2:5.2f} for the environment")  # fmt: skip
    print(f"  total: {total:.2f} CPU-hours ({total / 2:.2f} h wall on 2 idle cores)")
    return 0


def fresh(batch: list[LearningJob]) -> list[LearningJob]:
    return [dataclasses.replace(j, rng=np.random.default_rng(j.key[1])) for j in batch]


def storage_size(path: str, *, learners: int = 775, reevaluations: int = 125, seed: int = 0) -> int:
    """Bytes of a database holding one paper-scale run's rows, written with the real schema and
    encoders: genotypes as evolution makes them (uniform, then mutated: incompressible), 301-sample
    trajectories, 280-reward curves. Scalars are arbitrary; their size is what counts."""
    import json

    from sim.evolution import storage
    from sim.genome.body_genotype import genotype_to_dict
    from sim.genome.brain_genotype import mutate

    rng = np.random.default_rng(seed)
    connection = storage.connect(path, create=True)
    body = json.dumps(genotype_to_dict(random_body_genotype(rng)))
    robot_json = json.dumps(
        {
            "format": "robot.json",
            "body": {"modules": [{"id": k} for k in range(10)]},
            "brain": list(rng.normal(size=40)),
        }
    )
    trajectory = storage.encode_array(
        np.column_stack([np.arange(301) / 5.0, np.cumsum(rng.normal(0, 0.01, (301, 2)), axis=0)])
    )
    with storage.transaction(connection):
        for k in range(learners):
            genotype = mutate(random_brain_genotype(rng), rng)
            row = _robot_row(k, genotype, body=body, robot_json=robot_json, trajectory=trajectory)
            storage.insert_rows(connection, "robots", [row])
            rewards = storage.encode_array(rng.normal(size=280))
            curve = dict(run_id=0, robot_id=k, generation=k // 25, kind="birth", rewards=rewards)
            storage.insert_rows(connection, "learning_curves", [curve])
        for k in range(reevaluations):
            genotype = mutate(random_brain_genotype(rng), rng)
            row = _reevaluation_row(k, genotype, robot_json=robot_json, trajectory=trajectory)
            storage.insert_rows(connection, "reevaluations", [row])
    connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    connection.close()
    return os.path.getsize(path)


def _robot_row(k: int, genotype: np.ndarray, *, body: str, robot_json: str, trajectory: bytes) -> dict:
    """A ``robots`` row of :func:`storage_size`: robot ``k``, its brain learned a little from ``genotype``."""
    from sim.evolution import storage

    learned = genotype.copy()
    learned[:20] += 0.1
    return dict(
        run_id=0,
        robot_id=k,
        generation=k // 25,
        parent1_id=None,
        parent2_id=None,
        fitter_parent_id=None,
        terrain="flat",
        body_genotype=body,
        brain_inherited=storage.encode_array(genotype),
        brain_learned=storage.encode_array(learned),
        robot_json=robot_json,
        n_modules=10,
        n_hinges=5,
        brain_size=20,
        evaluations=280,
        fitness_before=0.1,
        fitness_after=0.2,
        targets_reached=0,
        path_length=1.0,
        trajectory=trajectory,
        **dict.fromkeys(storage.DESCRIPTOR_COLUMNS, 0.5),
    )


def _reevaluation_row(k: int, genotype: np.ndarray, *, robot_json: str, trajectory: bytes) -> dict:
    """A ``reevaluations`` row of :func:`storage_size`: survivor ``k`` at a change from flat to rugged."""
    from sim.evolution import storage

    return dict(
        run_id=0,
        generation=10 + k // 25,
        robot_id=k,
        terrain_old="flat",
        terrain_new="rugged",
        fitness_old=0.1,
        fitness_before=0.1,
        fitness_after=0.2,
        brain_start=storage.encode_array(genotype),
        brain_learned=storage.encode_array(genotype + 0.01),
        robot_json=robot_json,
        evaluations=280,
        targets_reached=0,
        path_length=1.0,
        trajectory=trajectory,
    )


def main(argv: list[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    if args.project:
        return project_study(args.project, args.envs.split(","), args.runs, offspring=args.offspring, seed=args.seed)
    if args.storage:
        size = storage_size(args.storage)
        print(
            f"one paper-scale run (775 robots, 125 re-evaluations): {size / 1e6:.1f} MB ({size / 775 / 1e3:.0f} KB per robot)"
        )
        return 0
    return _benchmark(args)


def _build_parser() -> OneLineParser:
    """The command line: the benchmark's options, ``--storage`` and ``--project``."""
    parser = OneLineParser(prog="python -m sim.studies.evolve_bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--offspring", type=integer(1, 1000), default=6, help="learners in the benchmark generation")
    parser.add_argument(
        "--iterations", type=integer(1, 1000), default=2, help="RevDE iterations per learner (paper: 10)"
    )
    parser.add_argument(
        "--duration",
        type=number(0.0, 3600.0, low_open=True),
        default=60.0,
        help="simulated seconds per assessment (paper: 60)",
    )
    parser.add_argument("--terrain", choices=TERRAIN_KINDS, default="flat")
    parser.add_argument("--workers", type=workers(), default=min(os.cpu_count() or 1, max_workers()))
    parser.add_argument("--seed", type=seed(), default=0)
    parser.add_argument(
        "--storage",
        type=output_file_path,
        metavar="PATH",
        help="only measure the database size of one paper-scale run at PATH",
    )
    parser.add_argument(
        "--project", metavar="PRESET", choices=tuple(PRESETS),
        help="measure CPU per assessment at PRESET's protocol and budget on flat and rugged ground and project "
        "the CPU-hours of --runs runs of both systems in each of --envs",
    )  # fmt: skip
    parser.add_argument("--envs", default=",".join(ENVIRONMENTS), help="environments of --project, comma-separated")
    parser.add_argument(
        "--runs", type=integer(1, 10_000), default=5, help="runs per environment and system for --project"
    )
    return parser


def _benchmark(args: argparse.Namespace) -> int:
    """The throughput benchmark (module docstring): the reference, the pool, and the paper-scale projection."""
    config = dataclasses.replace(
        PRESETS["paper"],
        learning=revde.RevDEParameters(iterations=args.iterations),
        evaluation_duration_s=args.duration,
    )
    terrain = Terrain(args.terrain)
    batch = jobs(args.offspring, args.seed)
    per_learner = config.learning.budget
    print(f"{args.offspring} learners x {per_learner} assessments of {args.duration:g} s on {args.terrain}, "
          f"{args.workers} workers")  # fmt: skip

    reference = fresh(batch)
    t0, c0 = time.perf_counter(), time.process_time()
    learn_all(reference, terrain=terrain, config=config, executor=None)
    serial_s = time.perf_counter() - t0
    serial_cpu = time.process_time() - c0
    serial_rate = len(reference) * per_learner / serial_s
    print(
        f"reference, in-process serial: {serial_rate:6.2f} eval/s ({serial_cpu / (len(reference) * per_learner) * 1e3:.0f} ms CPU per evaluation)"
    )

    with process_pool(args.workers) as pool:
        for future in [pool.submit(abs, -k) for k in range(args.workers)]:
            future.result()
        t0 = time.perf_counter()
        learn_all(fresh(batch), terrain=terrain, config=config, executor=pool)
        pool_s = time.perf_counter() - t0
    pool_rate = len(batch) * per_learner / pool_s
    print(
        f"generation on {args.workers} workers:  {pool_rate:6.2f} eval/s  = {pool_rate / serial_rate:.2f} x the reference"
    )

    # CPU time, not wall time: robust to other load on the machine.
    cpu_per_eval_s = serial_cpu / (len(reference) * per_learner)
    print("projection, paper preset (280 x 60 s per learner), from the reference's CPU seconds per evaluation:")
    paper = PRESETS["paper"]
    scale = paper.evaluation_duration_s / args.duration
    for env in ENVIRONMENTS:
        evaluations = planned_evaluations(paper, env)
        hours = evaluations * cpu_per_eval_s * scale / 3600
        print(f"  {env:<9} {evaluations:7d} evaluations  {hours:6.1f} core-hours per run on {args.terrain} "
              f"({hours / (pool_rate / serial_rate):.1f} h wall on this machine)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
