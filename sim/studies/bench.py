"""Benchmarks of the evaluator (``python -m sim.studies.bench``) and the physics convergence study
(``python -m sim.studies.bench --convergence``). Numbers, not tests: every speed is printed next to a
reference measured in the same run, so the ratios hold on any machine.

Speed (default): for a 10-module robot on flat and rugged ground, 60 s simulated,

* the default physics against the legacy settings (``sim.physics.model.LEGACY_PHYSICS``),
  CPU seconds per evaluation and their ratio, timed alternately in the same run, and the
  projected core-hours of one paper-scale run in each environment from those CPU seconds
  (``--physics-only`` prints only this);

* wall seconds per evaluation, compile time, and the ratio of the full evaluation to a bare
  loop of ``mj_step(model, data, nstep)`` over the same compiled model replaying the same
  controls (so both simulate the same contacts);
* learning throughput: evaluations per second for one RevDE iteration (30 candidates on one
  body) in-process, on 1 and 2 worker processes (``sim.physics.parallel``), on 2 threads, and with
  ``mujoco.batch`` (:meth:`sim.physics.evaluator.BodyEvaluator.evaluate_many`), with the speed-up of 2
  workers over 1;
* peak resident memory per worker process.

Fidelity (``--fidelity``, :mod:`sim.studies.fidelity`): whether cheaper settings rank random robots and
the candidates of a RevDE iteration as the reference does; resumable (``--cache``), ``--quick``
for a smoke test, ``--first-rows N`` / ``--rows 1-7,21-24`` for some of the settings.

Convergence (``--convergence``): 20 fixed random robots (seeded), each evaluated on flat and
rugged ground with every (integrator, timestep) candidate and with the fine reference (RK4,
0.5 ms); prints per setting the median absolute relative fitness error against the reference
on each terrain, the wall time per evaluation, and picks the fastest setting within 5 % on both.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from shared_cpg import (
    BRICK,
    FACES,
    HINGE,
    BrainParameters,
    Connection,
    ModuleSpec,
    Robot,
    build_body,
    neighbour_pairs,
    robot_to_dict,
)
from shared_cpg.body import child_frame, core_module
from shared_cpg.cli import OneLineParser, integer, number, output_file_path, workers
from shared_cpg.files import write_json_atomic
from shared_cpg.terrains import TERRAIN_KINDS
from sim.physics.evaluator import SIM_PROTOCOL, BodyEvaluator, Protocol
from sim.physics.model import LEGACY_PHYSICS, STAGE1_PHYSICS, PhysicsSettings
from sim.physics.parallel import evaluate_brains, evaluate_payload, process_pool
from sim.physics.terrain import Terrain

REFERENCE = PhysicsSettings(timestep_s=0.0005, integrator="rk4")
CANDIDATES: tuple[tuple[str, float], ...] = tuple(
    (integrator, timestep_s)
    for integrator in ("euler", "implicitfast", "rk4")
    for timestep_s in (0.001, 0.002, 0.0025, 0.005)
)
TOLERANCE = 0.05
PERTURBATION = 1e-9


def random_robot(
    seed: int, *, n_modules: int | None = None, hinge_probability: float = 0.6, weight_scale: float = 1.5
) -> Robot:
    """A random valid robot from a seed: grown breadth-agnostic from the core over random open
    faces (SPEC 1 rules), weights uniform in [-weight_scale, weight_scale]."""
    rng = np.random.default_rng(seed)
    target = int(rng.integers(2, 11)) if n_modules is None else n_modules
    specs = [ModuleSpec(0, "core")]
    occupied = {(0, 0, 0)}
    open_faces = [(core_module(0), face) for face in FACES["core"]]
    while len(specs) < target and open_faces:
        parent, face = open_faces.pop(int(rng.integers(len(open_faces))))
        module_type = HINGE if rng.random() < hinge_probability else BRICK
        rotation = int(rng.choice((0, 90)))
        position, _ = child_frame(parent, face, rotation)
        if position in occupied:
            continue
        spec = ModuleSpec(len(specs), module_type, parent.id, face, rotation)
        specs.append(spec)
        occupied.add(position)
        body = build_body(specs)
        module = body.module(spec.id)
        open_faces.extend((module, f) for f in FACES[module_type])
    body = build_body(specs)
    brain = BrainParameters(
        tuple(float(w) for w in rng.uniform(-weight_scale, weight_scale, len(body.hinges))),
        tuple(Connection(a, b, float(rng.uniform(-weight_scale, weight_scale))) for a, b in neighbour_pairs(body)),
    )
    return Robot(id=f"bench-{seed}", body=body, brain=brain)


def bench_robot() -> Robot:
    """The benchmark's 10-module robot: the first seed giving 10 modules with at least 5 hinges."""
    seed = 0
    while True:
        robot = random_robot(seed, n_modules=10)
        if len(robot.body.modules) == 10 and len(robot.body.hinges) >= 5:
            return robot
        seed += 1


def candidate_brains(robot: Robot, count: int, *, seed: int = 1) -> list[BrainParameters]:
    """``count`` perturbed copies of the robot's brain (as RevDE's candidates are)."""
    rng = np.random.default_rng(seed)
    brains = []
    for _ in range(count):
        brains.append(
            BrainParameters(
                tuple(w + float(rng.normal(0, 0.5)) for w in robot.brain.hinge_weights),
                tuple(Connection(c.a, c.b, c.weight + float(rng.normal(0, 0.5))) for c in robot.brain.connections),
            )
        )
    return brains


def worker_peak_rss_mb() -> float:
    """Peak resident memory of the calling process (MB)."""
    scale = 1024.0 if sys.platform != "darwin" else 1024.0 * 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / scale


def _best_of(fn, repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls."""
    return min(_timed(fn)[0] for _ in range(repeats))


def _timed(fn) -> tuple[float, float]:
    """(wall, CPU) seconds of one call; CPU time is what a busy shared machine cannot inflate."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def _best_of_both(fn, repeats: int) -> tuple[float, float]:
    runs = [_timed(fn) for _ in range(repeats)]
    return min(r[0] for r in runs), min(r[1] for r in runs)


def _evaluation_row(robot: Robot, terrain: Terrain, repeats: int) -> str:
    import mujoco

    start = time.perf_counter()
    evaluator = BodyEvaluator(robot.body, terrain=terrain)
    compile_ms = (time.perf_counter() - start) * 1e3
    controls: list[np.ndarray] = []
    result = evaluator.evaluate(robot.brain, on_tick=lambda k, theta, ctrl: controls.append(ctrl.copy()))
    recorded = np.asarray(controls)
    full_s, full_cpu = _best_of_both(lambda: evaluator.evaluate(robot.brain), repeats)
    model, data = evaluator.model, evaluator.data
    nstep = round(0.05 / model.opt.timestep)

    def bare() -> None:
        mujoco.mj_resetData(model, data)
        for u in recorded:
            data.ctrl[:] = u
            mujoco.mj_step(model, data, nstep)

    bare_s, bare_cpu = _best_of_both(bare, repeats)
    return (
        f"| {terrain.kind} | {compile_ms:.1f} | {full_s:.3f} | {full_cpu:.3f} | {bare_s:.3f} | {bare_cpu:.3f} | "
        f"{full_cpu / bare_cpu:.3f} | {result.unstable} |"
    )


def _physics_table(robot: Robot, terrains: Sequence[str], repeats: int) -> None:
    print(
        f"the default against the legacy settings ({_short(LEGACY_PHYSICS)}) and the stage-1 default, "
        "same robot, same run, timed alternately"
    )
    print(
        "| terrain | physics | evaluation CPU (s) | evaluation wall (s) | fitness | speed-up (CPU) | vs stage 1 (CPU) |"
    )
    print("|---|---|---|---|---|---|---|")
    cpu: dict[str, dict[str, float]] = {}
    for kind in terrains:
        lines, cpu[kind] = _default_rows(robot, Terrain(kind), repeats)
        for line in lines:
            print(line, flush=True)
    if set(cpu) == set(TERRAIN_KINDS):
        print()
        for line in paper_projection(cpu):
            print(line)


#: Runs per experiment in the paper (docs/spec.md: 6 environments x 2 systems, 10 repetitions each).
PAPER_RUNS = 10


def paper_projection(cpu: dict[str, dict[str, float]]) -> list[str]:
    """Projected core-hours of one paper-scale run per environment (SPEC 7-8: the ``paper``
    preset's learners x 280 assessments, each terrain's share from its schedule), from CPU
    seconds per 60 s evaluation ``cpu[terrain][name]`` for ``legacy`` and ``default``."""
    from sim.evolution import PRESETS, SYSTEMS
    from sim.evolution.environments import ENVIRONMENTS
    from sim.studies.evolve_bench import planned_by_terrain

    paper = PRESETS["paper"]
    scale = paper.evaluation_duration_s / 60.0
    lines = [
        "projected core-hours of one paper-scale run, from this robot's CPU seconds per evaluation "
        "(a projection, not a measurement)",
        "| environment | flat evaluations | rugged evaluations | before (core-hours) | default (core-hours) | speed-up |",
        "|---|---|---|---|---|---|",
    ]
    totals = {"legacy": 0.0, "default": 0.0}
    for env in ENVIRONMENTS:
        planned = planned_by_terrain(paper, env)
        hours = {name: sum(planned[kind] * cpu[kind][name] * scale for kind in planned) / 3600 for name in totals}
        for name in totals:
            totals[name] += hours[name]
        lines.append(f"| {env} | {planned['flat']} | {planned['rugged']} | {hours['legacy']:.1f} | "
                     f"{hours['default']:.1f} | {hours['legacy'] / hours['default']:.2f}x |")  # fmt: skip
    lines.append(f"| all {len(ENVIRONMENTS)} environments | | | {totals['legacy']:.1f} | {totals['default']:.1f} | "
                 f"{totals['legacy'] / totals['default']:.2f}x |")  # fmt: skip
    runs = len(SYSTEMS) * PAPER_RUNS
    lines.append(
        f"the paper's campaign ({len(ENVIRONMENTS)} environments x {len(SYSTEMS)} systems x {PAPER_RUNS} runs = "
        f"{len(ENVIRONMENTS) * runs} runs): {totals['legacy'] * runs:,.0f} core-hours before, "
        f"{totals['default'] * runs:,.0f} with the default"
    )
    return lines


def _short(physics: PhysicsSettings) -> str:
    """The settings that differ from the legacy ones, e.g. ``implicitfast 2.5 ms, no islands``."""
    text = f"{physics.integrator} {physics.timestep_s * 1e3:g} ms"
    for f in dataclasses.fields(PhysicsSettings):
        if f.name not in ("integrator", "timestep_s") and getattr(physics, f.name) != getattr(LEGACY_PHYSICS, f.name):
            text += f", {f.name}={getattr(physics, f.name)}"
    return text


def _default_rows(robot: Robot, terrain: Terrain, repeats: int) -> tuple[list[str], dict[str, float]]:
    """Today's default, the stage-1 default and the legacy settings on one robot, timed
    alternately (best of ``repeats``): the table rows, and the CPU seconds per evaluation of each."""
    evaluators = {
        "legacy": BodyEvaluator(robot.body, terrain=terrain, physics=LEGACY_PHYSICS),
        "stage 1": BodyEvaluator(robot.body, terrain=terrain, physics=STAGE1_PHYSICS),
        "default": BodyEvaluator(robot.body, terrain=terrain),
    }
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in evaluators}
    fitness = {name: e.evaluate(robot.brain).fitness for name, e in evaluators.items()}
    for _ in range(repeats):
        for name, evaluator in evaluators.items():
            times[name].append(_timed(lambda e=evaluator: e.evaluate(robot.brain)))
    best = {name: (min(t[0] for t in ts), min(t[1] for t in ts)) for name, ts in times.items()}
    rows = []
    labels = (
        ("legacy", _short(LEGACY_PHYSICS.for_terrain(terrain.kind)) + " (before)"),
        ("stage 1", _short(STAGE1_PHYSICS.for_terrain(terrain.kind)) + " (stage 1)"),
        ("default", _short(PhysicsSettings().for_terrain(terrain.kind))),
    )
    for name, label in labels:
        wall, cpu = best[name]
        rows.append(
            f"| {terrain.kind} | {label} | {cpu:.3f} | {wall:.3f} | {fitness[name]:.4f} | "
            f"{best['legacy'][1] / cpu:.2f}x | {best['stage 1'][1] / cpu:.2f}x |"
        )
    return rows, {name: cpu for name, (_, cpu) in best.items()}


def _throughput_rows(
    robot: Robot, terrain: Terrain, brains: list[BrainParameters], workers: int, peaks: list[float]
) -> list[str]:
    """One row per way of running the candidates: wall time, evaluations/s, and the CPU share
    (CPU seconds used / (wall x cores used)): below 1, other processes took the cores."""
    documents = [robot_to_dict(Robot(id=f"candidate-{i}", body=robot.body, brain=b)) for i, b in enumerate(brains)]

    def pooled(pool) -> tuple[float, float]:
        start = time.perf_counter()
        futures = [pool.submit(_cpu_timed_payload, d, terrain, SIM_PROTOCOL, None) for d in documents]
        cpu = sum(f.result()[1] for f in futures)
        return time.perf_counter() - start, cpu

    rows: list[tuple[str, float, float, int]] = []
    wall, cpu = _timed(lambda: evaluate_brains(robot.body, brains, terrain=terrain))
    rows.append(("in-process, 1 core", wall, cpu, 1))
    for n in (1, workers):
        with process_pool(n) as pool:
            evaluate_brains(robot.body, brains[:n], terrain=terrain, executor=pool)  # warm the caches
            rows.append((f"process pool, {n} worker{'s' if n > 1 else ''}", *pooled(pool), n))
            peaks.extend(pool.submit(worker_peak_rss_mb).result() for _ in range(n))
    with ThreadPoolExecutor(workers) as pool:
        evaluate_brains(robot.body, brains[:workers], terrain=terrain, executor=pool)
        wall, cpu = _timed(lambda: evaluate_brains(robot.body, brains, terrain=terrain, executor=pool))
        rows.append((f"threads, {workers}", wall, cpu, workers))
    evaluator = BodyEvaluator(robot.body, terrain=terrain)
    wall, cpu = _timed(lambda: evaluator.evaluate_many(brains, nthread=workers))
    rows.append((f"mujoco.batch, {workers} threads", wall, cpu, workers))
    serial_s = rows[0][1]
    lines = [
        f"| {terrain.kind} | {name} | {wall:.2f} | {len(brains) / wall:.2f} | {serial_s / wall:.2f}x | {cpu / (wall * n):.0%} | {cpu / len(brains):.3f} |"
        for name, wall, cpu, n in rows
    ]
    one, many = rows[1][1], rows[2][1]
    lines.append(f"| {terrain.kind} | **{workers} workers / 1 worker** | | | **{one / many:.2f}x** | | |")
    return lines


def speed(
    *,
    repeats: int = 3,
    workers: int = 2,
    candidates: int = 30,
    terrains: Sequence[str] = TERRAIN_KINDS,
    physics_only: bool = False,
) -> None:
    robot = bench_robot()
    print(f"robot: {len(robot.body.modules)} modules, {len(robot.body.hinges)} hinges; protocol 60 s at 20 Hz control")
    print(f"physics: {PhysicsSettings()}")
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start; best of {repeats} runs\n")
    if physics_only:
        _physics_table(robot, terrains, repeats)
        return
    print(
        "| terrain | compile (ms) | evaluation wall (s) | evaluation CPU (s) | bare mj_step loop wall (s) | bare CPU (s) | ratio full / bare (CPU) | unstable |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for kind in terrains:
        print(_evaluation_row(robot, Terrain(kind), repeats), flush=True)
    print()
    _physics_table(robot, terrains, repeats)
    print(f"\nlearning throughput: one RevDE iteration, {candidates} candidates on one body, 60 s each")
    print("| terrain | executor | wall (s) | evaluations / s | vs in-process | CPU share | CPU s / evaluation |")
    print("|---|---|---|---|---|---|---|")
    brains = candidate_brains(robot, candidates)
    peaks: list[float] = []
    for kind in terrains:
        for line in _throughput_rows(robot, Terrain(kind), brains, workers, peaks):
            print(line, flush=True)
    print(f"\npeak resident memory per worker process: {max(peaks):.0f} MB (max over workers)")
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


def servo_speeds(paths: Sequence[str], *, physics_rows: Sequence[PhysicsSettings], duration_s: float = 60.0) -> None:
    """How far joints exceed the servo's no-load speed in open-loop gaits (no steering): per
    robot and setting, the peak |joint speed| and the share of (joint, physics step) pairs above
    6.34 rad/s and above 1.1 x that, sampled at every physics step on flat ground."""
    import mujoco

    from shared_cpg import JOINT_RANGE_RAD, load_robot
    from sim.physics.evaluator import cpg_outputs, schedule
    from sim.physics.model import SERVO_SPEED_RAD_S

    print(f"open-loop gaits, {duration_s:g} s on flat ground, joint speeds at every physics step")
    print("| robot | physics | peak joint speed (rad/s) | joint-steps above 6.34 rad/s | above 6.97 rad/s |")
    print("|---|---|---|---|---|")
    protocol = Protocol(duration_s, ())
    for path in paths:
        robot = load_robot(path)
        for physics in physics_rows:
            evaluator = BodyEvaluator(robot.body, terrain=Terrain("flat"), protocol=protocol, physics=physics)
            model, data = evaluator.model, evaluator.data
            plan = schedule(protocol, control_hz=robot.control_hz, timestep_s=evaluator.physics.timestep_s)
            outputs = cpg_outputs(robot.brain, control_hz=robot.control_hz, ticks=plan.ticks)
            mujoco.mj_resetData(model, data)
            speeds = np.empty((plan.ticks * plan.steps_per_tick, model.nu))
            row = 0
            for k in range(plan.ticks):
                data.ctrl[:] = outputs[k] * JOINT_RANGE_RAD
                for _ in range(plan.steps_per_tick):
                    mujoco.mj_step(model, data)
                    speeds[row] = np.abs(data.actuator_velocity)
                    row += 1
            print(f"| {Path(path).stem.removesuffix('.robot')} | {_short(physics.for_terrain('flat'))} | {speeds.max():.2f} | "
                  f"{np.mean(speeds > SERVO_SPEED_RAD_S):.3%} | {np.mean(speeds > 1.1 * SERVO_SPEED_RAD_S):.3%} |",
                  flush=True)  # fmt: skip


def _cpu_timed_payload(robot_document: dict, terrain: Terrain, protocol: Protocol, physics: PhysicsSettings):
    """One evaluation in a worker, with the CPU seconds it took there (immune to a busy machine)."""
    start = time.process_time()
    result = evaluate_payload(robot_document, terrain, protocol, physics)
    return result, time.process_time() - start


def _perturbed(robot: Robot, delta: float) -> Robot:
    brain = robot.brain
    weights = (brain.hinge_weights[0] + delta, *brain.hinge_weights[1:])
    return dataclasses.replace(robot, brain=BrainParameters(weights, brain.connections))


def convergence(
    *, robots: int = 20, workers: int = 2, duration_s: float = 60.0, seed: int = 0, save: str | None = None
) -> None:
    """The physics convergence study (module docstring); ``save`` writes the raw fitnesses as JSON."""
    protocol = Protocol(duration_s, SIM_PROTOCOL.targets)
    population = [random_robot(seed + i, n_modules=None) for i in range(robots)]
    # Robots without hinges cannot move: every setting scores them alike, so they say nothing.
    k = seed + robots
    for i, robot in enumerate(population):
        while not robot.body.hinges:
            robot = random_robot(k)
            k += 1
        population[i] = robot
    # (label, physics, perturbation of one CPG weight): the perturbed rows measure how much a
    # robot's fitness moves for a 1e-9 change of its brain: the chaos floor no setting can beat.
    rows: list[tuple[str, PhysicsSettings, float]] = [
        ("rk4 (reference)", REFERENCE, 0.0),
        ("rk4 (reference), perturbed", REFERENCE, PERTURBATION),
    ]
    rows += [(i, dataclasses.replace(LEGACY_PHYSICS, integrator=i, timestep_s=t), 0.0) for i, t in CANDIDATES]
    rows.append(("implicitfast, perturbed", LEGACY_PHYSICS, PERTURBATION))
    terrains = (Terrain("flat"), Terrain("rugged"))
    print(
        f"{robots} random robots (seeds from {seed}), {duration_s:g} s, reference {REFERENCE.integrator} {REFERENCE.timestep_s * 1e3:g} ms"
    )
    fitness: dict[tuple[int, str], list[float]] = {}
    cpu: dict[tuple[int, str], float] = {}
    with process_pool(workers) as pool:
        for r, (label, physics, delta) in enumerate(rows):
            for terrain in terrains:
                documents = [robot_to_dict(_perturbed(robot, delta)) for robot in population]
                futures = [pool.submit(_cpu_timed_payload, d, terrain, protocol, physics) for d in documents]
                done = [f.result() for f in futures]
                fitness[(r, terrain.kind)] = [result.fitness for result, _ in done]
                cpu[(r, terrain.kind)] = float(np.median([c for _, c in done]))
                unstable = sum(result.unstable for result, _ in done)
                print(f"  {label:>26} {physics.timestep_s * 1e3:4g} ms {terrain.kind:>6}: "
                      f"{cpu[(r, terrain.kind)]:.2f} CPU s/evaluation, {unstable} unstable", file=sys.stderr, flush=True)  # fmt: skip
    if save:
        document = {
            "robots": [robot_to_dict(robot) for robot in population],
            "rows": [{"label": label, "physics": dataclasses.asdict(physics), "perturbation": delta,
                      "fitness": {t.kind: fitness[(r, t.kind)] for t in terrains},
                      "cpu_s": {t.kind: cpu[(r, t.kind)] for t in terrains}} for r, (label, physics, delta) in enumerate(rows)],
        }  # fmt: skip
        write_json_atomic(save, document, indent=None)

    def error(r: int, kind: str) -> tuple[float, float, float]:
        ref = np.asarray(fitness[(0, kind)])
        got = np.asarray(fitness[(r, kind)])
        absolute = np.abs(got - ref)
        relative = absolute / np.maximum(np.abs(ref), 1e-12)
        return float(np.median(relative)), float(np.median(absolute)), float(np.mean(relative <= TOLERANCE))

    print(
        "\nmedian |F_ref| (m): "
        + ", ".join(f"{t.kind} {np.median(np.abs(fitness[(0, t.kind)])):.4f}" for t in terrains)
    )
    print("\n| setting | timestep (ms) | flat: median rel. error | flat: median abs. error | flat: robots within 5 % | "
          "rugged: median rel. error | rugged: median abs. error | rugged: robots within 5 % | CPU s / evaluation flat | rugged | within 5 % |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    chosen = None
    for r, (label, physics, delta) in enumerate(rows):
        flat = error(r, "flat")
        rugged = error(r, "rugged")
        ok = flat[0] <= TOLERANCE and rugged[0] <= TOLERANCE
        cost = cpu[(r, "flat")] + cpu[(r, "rugged")]
        if r > 0 and not delta and ok and (chosen is None or cost < chosen[1]):
            chosen = (physics, cost)
        print(f"| {label} | {physics.timestep_s * 1e3:g} | {flat[0]:.3f} | {flat[1]:.4f} | {flat[2]:.0%} | {rugged[0]:.3f} | {rugged[1]:.4f} | "
              f"{rugged[2]:.0%} | {cpu[(r, 'flat')]:.2f} | {cpu[(r, 'rugged')]:.2f} | {'yes' if ok else 'no'} |")  # fmt: skip
    if chosen is None:
        print(f"\nno candidate is within {TOLERANCE:.0%} of the reference on both terrains")
    else:
        print(
            f"\nfastest setting within {TOLERANCE:.0%} on both terrains: {chosen[0].integrator}, {chosen[0].timestep_s * 1e3:g} ms"
        )


def _row_list(text: str) -> tuple[int, ...]:
    """``1-7,21,23-24`` -> the row numbers (1-based), sorted, without repeats."""
    rows: set[int] = set()
    for part in text.split(","):
        low, _, high = part.strip().partition("-")
        try:
            first, last = int(low), int(high or low)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected row numbers like 1-7,21, got {text!r}") from None
        if not 1 <= first <= last:
            raise argparse.ArgumentTypeError(f"expected row numbers >= 1, low before high, got {text!r}")
        rows.update(range(first, last + 1))
    return tuple(sorted(rows))


def main(argv: Sequence[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    if args.controller:
        from sim.studies.bench_controller import controller

        controller(repeats=args.repeats)
        return 0
    if args.servo_speed:
        servo_speeds(args.servo_speed, physics_rows=(LEGACY_PHYSICS, PhysicsSettings()), duration_s=args.duration)
        return 0
    if args.fidelity:
        from sim.studies.fidelity import main as fidelity_main

        if args.robots is None:
            args.robots = 60
        return fidelity_main(args)
    if args.robots is None:
        args.robots = 20
    if args.convergence:
        convergence(robots=args.robots, workers=args.workers, duration_s=args.duration, save=args.save)
    else:
        speed(
            repeats=args.repeats,
            workers=args.workers,
            terrains=args.terrain or TERRAIN_KINDS,
            physics_only=args.physics_only,
        )
    return 0


def _build_parser() -> OneLineParser:
    """The command line: which study runs (speed by default), and its options."""
    parser = OneLineParser(prog="python -m sim.studies.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--convergence", action="store_true", help="run the physics convergence study instead of the speed benchmark"
    )
    parser.add_argument(
        "--fidelity", action="store_true",
        help="run the fidelity study (ranking agreement of cheaper physics settings; docs/physics.md)",
    )  # fmt: skip
    parser.add_argument("--quick", action="store_true", help="fidelity: a smoke test of a few short evaluations")
    parser.add_argument(
        "--cache", metavar="FILE.jsonl",
        help="fidelity: results file, resumed from and rewritten atomically (default: the committed "
        "data/physics/fidelity.jsonl; --quick: fidelity-quick.jsonl)",
    )  # fmt: skip
    parser.add_argument(
        "--servo-speed", nargs="+", metavar="ROBOT.json",
        help="measure how far joints exceed the servo's no-load speed, at the default and the legacy settings",
    )  # fmt: skip
    parser.add_argument(
        "--physics-only",
        action="store_true",
        help="speed: only the default physics against the legacy settings",
    )
    parser.add_argument(
        "--first-rows", type=integer(1, 1000), metavar="N",
        help="fidelity: only the first N settings of the study (stage 1 is the first 7)",
    )  # fmt: skip
    parser.add_argument(
        "--rows", type=_row_list, metavar="LIST",
        help="fidelity: only these settings, by row number of the study (e.g. 1-7,21-24; row 1, the reference, "
        "is always included)",
    )  # fmt: skip
    parser.add_argument("--workers", type=workers(), default=2, help="worker processes (default: 2)")
    parser.add_argument(
        "--robots", type=integer(3, 10_000),
        help="robots in the convergence study (default: 20) or the fidelity study (default: 60)",
    )  # fmt: skip
    parser.add_argument(
        "--duration", type=number(0.0, 3600.0, low_open=True), default=60.0,
        help="simulated seconds per convergence evaluation (default: 60)",
    )  # fmt: skip
    parser.add_argument("--repeats", type=integer(1, 1000), default=3, help="timing repeats, best taken (default: 3)")
    parser.add_argument(
        "--terrain", choices=TERRAIN_KINDS, action="append", help="speed: only this terrain (repeatable; default: both)"
    )
    parser.add_argument(
        "--save",
        type=output_file_path,
        metavar="FILE.json",
        help="convergence: also write the raw fitnesses to this file",
    )
    parser.add_argument(
        "--controller", action="store_true", help="the controller's cost against its BLAS version and an evaluation"
    )
    return parser


if __name__ == "__main__":
    sys.exit(main())
