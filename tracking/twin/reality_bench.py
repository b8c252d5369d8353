"""``python -m tracking.twin.reality_bench``: calibration validated without hardware.

A *reality* whose physics differs from the simulator's defaults in ways only this module knows
(:data:`HIDDEN`: a more slippery floor, weaker and slower servos, two ticks of control latency;
each run varies a little more, :data:`RUN_VARIATION`, as batteries and floors do) produces
tracked runs through the real tracking code: every run is simulated with the hidden physics,
rendered as the overhead camera's video by the digital twin (:mod:`tracking.twin`: lens
distortion, noise, blur, uneven light, the robot started at a random place and heading), its
floor calibrated from the video (:mod:`tracking.floor_calibration`) and tracked by
:func:`tracking.track.track_source` into ``tracking.track``'s files. Then
:func:`sim.reality.calibrate.calibrate` fits the parameters from those files alone, and
:mod:`sim.gap` compares the fitness gap before and after.

It prints the hidden against the recovered parameters with the tolerances of
:data:`TOLERANCES`, the trajectory errors and the fitness gap per robot, and the share of the
gap calibration removes (the issue asks for at least 70 %), and the verdict of the criterion of
docs/physics.md (:func:`criterion`). ``--seed`` draws another reality of the same hidden physics
(every run's variation, start and camera noise): an independent replicate. The full run (three example robots,
ten 24 s runs each, 1280 x 720 at 30 fps) costs over an hour of CPU (docs/physics.md, "What the
video benchmark costs"): run it niced in the background with ``--out`` in a folder you can
commit, and ``--resume`` where it stopped (finished runs are kept as small files, without the
videos; each fit's evaluations are stored as they are made and replayed). ``--quick`` is the
small version the tests use. ``--no-video`` writes the same runs straight from the simulation
(no video, no tracker) and fits those: a diagnostic of the fit alone, minutes instead of hours.
"""

from __future__ import annotations

import math
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from shared_cpg import PHYSICAL_TARGETS, Robot, load_robot
from shared_cpg.cli import OneLineParser, integer, number, output_folder, seed, workers
from shared_cpg.protocol import PHYSICAL_PROTOCOL
from sim.physics.robot_physics import NAMES, PhysicalParameters, settings_with
from sim.reality.calibrate import (
    CONFIDENCE,
    LATENCY,
    WINDOW_S,
    curvature_text,
    interval_text,
    resolved_refine_budget,
    search_lines,
    uncertainty_text,
)

ROOT = Path(__file__).resolve().parents[2]
#: The reality: what the simulator does not know (defaults: friction 1.0, kp 5, kd 0.05,
#: 0.948 N m, 6.34 rad/s, no latency).
HIDDEN = PhysicalParameters(
    sliding_friction=0.6,
    servo_kp=5.0,
    servo_kd=0.05,
    servo_effort_nm=0.65,
    servo_speed_rad_s=4.5,
    control_latency_ticks=2,
)
#: Each run's friction, torque and speed are the hidden ones times 1 + U(-v, v).
RUN_VARIATION = 0.03
#: How close a recovered parameter must be to the hidden one (relative; latency: ticks). The
#: servo gains are held to theirs only where the fit says it identified them. Besides, every
#: identified parameter's 95 % interval must cover the hidden value (:attr:`Validation.covered`:
#: an interval that misses it would have the fit trusted wrongly), and the report says which
#: intervals are narrower than the tolerance (:attr:`Validation.resolved`: the runs can meet it).
TOLERANCES = {
    "sliding_friction": 0.15,
    "servo_kp": 0.25,
    "servo_kd": 0.25,
    "servo_effort_nm": 0.15,
    "servo_speed_rad_s": 0.20,
    "control_latency_ticks": 0,
}
#: The issue's target for the share of the fitness gap calibration removes.
MIN_GAP_CUT = 0.70
ROBOTS = ("spider", "gecko", "snake")


def robot_file(name: str) -> Path:
    return ROOT / "examples" / f"{name}.robot.json"


@dataclass(frozen=True)
class _RunTask:
    robot_document: dict
    index: int
    physics: PhysicalParameters
    start: tuple[float, float, float]
    folder: str | None  # tracked from the first motion (None: not wanted)
    duration_s: float
    targets: tuple[tuple[float, float], ...]
    fps: float
    image_size: tuple[int, int]
    seed: int
    floor_path: str
    synchronized_folder: str | None = None  # tracked from the controller's first tick


_RENDERERS: dict = {}


def _renderer(image_size: tuple[int, int], seed: int):
    """One renderer per process and arena (drawing the floor takes seconds)."""
    from tracking.twin import Imaging, TwinRenderer, default_arena

    key = (image_size, seed)
    if key not in _RENDERERS:
        _RENDERERS[key] = TwinRenderer(default_arena(image_size=image_size), Imaging(seed=seed))
    return _RENDERERS[key]


def _finished(folder: str | None) -> bool:
    """A tracked run folder is finished once its ``fitness.json`` (written last) exists."""
    return folder is None or (Path(folder) / "fitness.json").exists()


#: The stages of recording a run, as :func:`_record_one` times them (CPU seconds of its process).
STAGES = ("simulate", "render", "encode", "track", "write")


def _record_one(task: _RunTask) -> tuple[float, dict[str, float]]:
    """Simulate, film and track one run of the reality; returns its tracked fitness (the first
    wanted folder's) and the CPU seconds of each of :data:`STAGES`."""
    from shared_cpg import robot_from_dict, robot_sha256
    from tracking.calibration_files import load_floor
    from tracking.track import TrackSettings, track_source, write_outputs
    from tracking.twin import Pose, place_on_floor, simulated_poses, video_writer

    cpu = dict.fromkeys(STAGES, 0.0)
    clock = time.process_time()

    def lap(stage: str) -> None:
        nonlocal clock
        now = time.process_time()
        cpu[stage] += now - clock
        clock = now

    robot = robot_from_dict(task.robot_document)
    renderer = _renderer(task.image_size, task.seed)
    renderer.rng = np.random.default_rng([task.seed, task.index])  # fresh sensor noise per run
    local = simulated_poses(
        robot, duration_s=task.duration_s + 1.0, fps=task.fps, targets=task.targets, physics=settings_with(task.physics)
    )
    poses = place_on_floor(local, start=Pose(0.0, *task.start))
    lead_in = round(LEAD_IN_S * task.fps)
    floor = load_floor(task.floor_path)
    settings = TrackSettings(duration_s=task.duration_s, targets=task.targets)
    provenance = {
        "robot_id": robot.id,
        "robot_sha256": robot_sha256(robot),
        "terrain": "flat",
        "source": "tracking.twin.reality_bench reality (tracking.twin video)",
        "camera": "twin",
        "floor": Path(task.floor_path).name,
    }
    lap("simulate")
    wanted = [(k, f) for k, f in (("motion", task.folder), ("synchronized", task.synchronized_folder)) if f]
    fitness = math.nan
    with tempfile.TemporaryDirectory(prefix="reality-") as tmp:
        # One rendering, up to two videos: with a still lead-in (tracked from the first motion, as
        # a lab does by default) and from the controller's first tick (a synchronised start).
        size = renderer.arena.camera.image_size
        paths = {kind: Path(tmp) / f"{kind}.avi" for kind, _ in wanted}
        writers = {kind: video_writer(path, task.fps, size) for kind, path in paths.items()}
        try:
            first = renderer.render(poses[0])  # rendered (and its noise drawn) with or without the lead-in
            lap("render")
            if "motion" in writers:
                for _ in range(lead_in):
                    writers["motion"].write(first)
            lap("encode")
            for pose in poses:
                frame = renderer.render(pose)
                lap("render")
                for w in writers.values():
                    w.write(frame)
                lap("encode")
        finally:
            for w in writers.values():
                w.release()
        lap("encode")
        for kind, folder in wanted:
            start = "motion" if kind == "motion" else "now"
            run = track_source(str(paths[kind]), renderer.arena.camera, floor, replace(settings, start=start))
            lap("track")
            extra = {} if kind == "motion" else {"start_signal": "controller start (synchronised)"}
            write_outputs(run, folder, provenance={**provenance, **extra}, media=False)
            lap("write")
            fitness = run.fitness if math.isnan(fitness) else fitness
    return fitness, cpu


#: Seconds the robot stands still in view before its controller starts.
LEAD_IN_S = 0.6


def record_runs(
    robots: Sequence[Robot],
    out: Path,
    *,
    hidden: PhysicalParameters = HIDDEN,
    runs: int = 10,
    duration_s: float = PHYSICAL_PROTOCOL.duration_s,
    targets: Sequence[tuple[float, float]] = PHYSICAL_TARGETS,
    fps: float = 30.0,
    image_size: tuple[int, int] = (1280, 720),
    variation: float = RUN_VARIATION,
    seed: int = 0,
    executor=None,
    synchronized: Path | None = None,
    motion: bool = True,
    progress: Callable[[str], None] | None = None,
) -> list[PhysicalParameters]:
    """Film and track ``runs`` runs of every robot in the hidden reality; writes ``out/floor.json``
    (the floor calibrated from the twin's video) and, unless ``motion=False``,
    ``out/<robot id>/flat/runNN/`` (``tracking.track``'s files without the media: tracked from the
    first motion). With ``synchronized``, the same runs tracked from the controller's first tick
    (``--start now`` on a video without the still lead-in) go there.

    Resumable: a run whose folders are finished (their ``fitness.json`` exists) is not recorded
    again, and an existing ``floor.json`` is kept; every run's physics, start and sensor noise
    come from ``seed`` and its index alone, so the runs recorded in pieces are those recorded in
    one go. Returns each run's physics."""
    from shared_cpg import robot_to_dict
    from tracking.calibration_files import save_floor, save_layout
    from tracking.floor_calibration import calibrate_floor_from_source
    from tracking.twin import Pose, render_video

    say = progress or (lambda line: None)
    rng = np.random.default_rng(seed)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "floor.json").exists():
        renderer = _renderer(tuple(image_size), seed)
        with tempfile.TemporaryDirectory(prefix="reality-floor-") as tmp:
            still = render_video(Path(tmp) / "floor.avi", renderer, [Pose(0.0, 0.0, 0.0, 0.0)] * 12, fps=fps)
            save_layout(renderer.arena.layout, Path(tmp) / "floor_layout.json")
            from tracking.calibration_files import load_layout

            floor = calibrate_floor_from_source(
                str(still.path), renderer.arena.camera, load_layout(Path(tmp) / "floor_layout.json")
            )
        save_floor(floor, out / "floor.json")
    tasks = []
    for robot in robots:
        for k in range(runs):
            f, e, s = 1.0 + variation * rng.uniform(-1.0, 1.0, size=3)
            physics = replace(
                hidden,
                sliding_friction=hidden.sliding_friction * f,
                servo_effort_nm=hidden.servo_effort_nm * e,
                servo_speed_rad_s=hidden.servo_speed_rad_s * s,
            )
            start = (rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(-math.pi, math.pi))
            name = f"{robot.id}/flat/run{k + 1:02d}"
            tasks.append(
                _RunTask(
                    robot_to_dict(robot), len(tasks), physics, start, str(out / name) if motion else None,
                    duration_s, tuple(tuple(t) for t in targets), fps, tuple(image_size), seed, str(out / "floor.json"),
                    None if synchronized is None else str(synchronized / name),
                )
            )  # fmt: skip
    todo = [t for t in tasks if not (_finished(t.folder) and _finished(t.synchronized_folder))]
    if len(todo) < len(tasks):
        say(f"reality: {len(tasks) - len(todo)} of {len(tasks)} runs already recorded, {len(todo)} to go")
    started = time.perf_counter()
    results = map(_record_one, todo) if executor is None else executor.map(_record_one, todo)
    total = dict.fromkeys(STAGES, 0.0)
    for k, (task, (fitness, cpu)) in enumerate(zip(todo, results, strict=True)):
        rate = (k + 1) / (time.perf_counter() - started)
        total = {stage: total[stage] + cpu[stage] for stage in STAGES}
        where = Path(task.folder or task.synchronized_folder)
        say(
            f"reality: {where.parts[-3]} {where.name}: tracked fitness {fitness:.3f} "
            f"({k + 1}/{len(todo)} runs, {rate * 60:.1f} runs/min, ETA {(len(todo) - k - 1) / rate:.0f} s; CPU s "
            + ", ".join(f"{stage} {cpu[stage]:.1f}" for stage in STAGES)
            + ")"
        )
    if todo:
        say("reality: CPU s over the runs recorded: " + ", ".join(f"{st} {total[st]:.0f}" for st in STAGES))
    return [t.physics for t in tasks]


def simulate_runs(
    robots: Sequence[Robot],
    out: Path,
    *,
    hidden: PhysicalParameters = HIDDEN,
    runs: int = 10,
    duration_s: float = PHYSICAL_PROTOCOL.duration_s,
    targets: Sequence[tuple[float, float]] = PHYSICAL_TARGETS,
    variation: float = RUN_VARIATION,
    seed: int = 0,
) -> list[PhysicalParameters]:
    """The runs of :func:`record_runs` (the same physics per run, drawn from the same seed)
    written straight from the simulation, without video or tracker: ``out/<robot id>/flat/runNN/``
    in ``tracking.track``'s format, t = 0 at the controller's first tick (fit with ``--align
    none``). A diagnostic of the fit alone (``--no-video``): the tracker's own error, 0.1-0.3 mm
    on the twin's runs (docs/physics.md), is left out. Resumable as :func:`record_runs` (a run
    whose ``fitness.json`` exists is kept). Returns each run's physics."""
    import json

    from shared_cpg import point_navigation_fitness, robot_sha256
    from shared_cpg.files import write_text_atomic
    from sim.physics.evaluator import Protocol, evaluate

    rng = np.random.default_rng(seed)
    physics = []
    targets = tuple(tuple(t) for t in targets)
    for robot in robots:
        for k in range(runs):
            f, e, s = 1.0 + variation * rng.uniform(-1.0, 1.0, size=3)
            (rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(-math.pi, math.pi))  # record_runs' start
            p = replace(
                hidden,
                sliding_friction=hidden.sliding_friction * f,
                servo_effort_nm=hidden.servo_effort_nm * e,
                servo_speed_rad_s=hidden.servo_speed_rad_s * s,
            )
            physics.append(p)
            folder = out / robot.id / "flat" / f"run{k + 1:02d}"
            if _finished(str(folder)):
                continue
            path = np.asarray(
                evaluate(robot, protocol=Protocol(duration_s, targets), physics=settings_with(p)).trajectory
            )
            lines = ["t_s,x_m,y_m,heading_rad,floor_x_m,floor_y_m,floor_heading_rad,gap"]
            lines += [f"{t:.1f},{x},{y},0,{x},{y},0,0" for t, x, y in path[:, :3]]
            write_text_atomic(folder / "trajectory.csv", "\n".join(lines) + "\n")
            score = point_navigation_fitness([(x, y) for x, y in path[:, 1:3]], targets)
            doc = {"format": "tracked-run", "version": 1, "fitness": score.fitness,
                   "targets_reached": score.targets_reached, "targets": [list(t) for t in targets],
                   "duration_s": duration_s, "robot_id": robot.id, "terrain": "flat",
                   "robot_sha256": robot_sha256(robot), "source": "tracking.twin.reality_bench --no-video"}  # fmt: skip
            write_text_atomic(folder / "fitness.json", json.dumps(doc, indent=2) + "\n")
    return physics


@dataclass(frozen=True)
class Validation:
    """What the benchmark measured."""

    calibration: object  # sim.reality.calibrate.Calibration
    within: dict[str, bool | None]  # None: not held to a tolerance (not identified)
    before: list  # sim.reality.gap.GapEntry per robot, default physics
    after: list  # the same with the fitted physics
    gap_cut: float | None
    hidden_error_m: float = float("nan")  # the objective at the hidden physics
    hidden: list = ()  # sim.reality.gap.GapEntry per robot with the hidden physics (no run variation)
    hidden_gap_cut: float | None = None  # what the hidden physics itself would remove
    covered: dict = None  # per identified parameter: the hidden value inside its 95 % interval
    resolved: dict = None  # per identified parameter: its 95 % interval within the tolerance


def validate(
    robots: Sequence[Robot],
    runs_dir: Path,
    *,
    hidden: PhysicalParameters = HIDDEN,
    names: Sequence[str] = NAMES,
    budget: int = 240,
    bootstrap: int = 8,
    bootstrap_budget: int = 60,
    max_latency: int = 4,
    refine_budget: int | None = None,
    executor=None,
    align: str = "motion",
    window_s: float | None = WINDOW_S,
    quiet: bool = False,
    store: Path | None = None,
) -> Validation:
    """Calibrate from the tracked runs in ``runs_dir`` and compare with the hidden physics.
    ``store``: the fit's evaluation store (:class:`sim.reality.calibrate.Objective`): a fit interrupted
    and started again replays what it had simulated."""
    from sim.reality.calibrate import ALIGNMENTS, Objective, calibrate, run_groups
    from sim.reality.gap import compare, gap_cut

    groups = run_groups(robots, [runs_dir], ("flat",))
    c = calibrate(
        groups,
        names=names,
        budget=budget,
        bootstrap=bootstrap,
        bootstrap_budget=bootstrap_budget,
        max_latency=max_latency,
        refine_budget=refine_budget,
        executor=executor,
        align=align,
        window_s=window_s,
        quiet=quiet,
        store=store,
    )
    # what the hidden physics itself scores on the same objective: a fit that stops above it has
    # not found the optimum; one below it fits these runs' scatter
    hidden_error = Objective(groups, shifts_s=ALIGNMENTS[align], window_s=window_s, executor=executor, store=store)(
        [hidden]
    )[0]
    within: dict[str, bool | None] = {}
    for name in c.names:
        true, got = getattr(hidden, name), getattr(c.fitted, name)
        if not c.identified[name]:
            within[name] = None
        elif name == "control_latency_ticks":
            within[name] = abs(got - true) <= TOLERANCES[name]
        else:
            within[name] = abs(got - true) <= TOLERANCES[name] * abs(true)
    covered, resolved = coverage(c, hidden)
    before = [compare(g.robot, g.terrain, list(g.runs)) for g in groups]
    fitted = settings_with(c.fitted)
    after = [compare(g.robot, g.terrain, list(g.runs), physics=fitted) for g in groups]
    # the gap left with the true physics: the part of the gap the run-to-run variation makes
    # (the mean of runs that vary is not the run of the mean physics), which no fit can remove
    truth = [compare(g.robot, g.terrain, list(g.runs), physics=settings_with(hidden)) for g in groups]
    return Validation(
        c, within, before, after, gap_cut(before, after), hidden_error, truth, gap_cut(before, truth), covered, resolved
    )


def coverage(c, hidden: PhysicalParameters = HIDDEN) -> tuple[dict[str, bool | None], dict[str, bool | None]]:
    """Per fitted parameter the fit reports identified: whether its :data:`sim.reality.calibrate.CONFIDENCE`
    interval covers the hidden value (the latency: whether the single tick it pins is the hidden
    one), and whether that interval lies within :data:`TOLERANCES` of the fitted value; None
    where not identified."""
    covered: dict[str, bool | None] = {}
    resolved: dict[str, bool | None] = {}
    for name in c.names:
        true, got = getattr(hidden, name), getattr(c.fitted, name)
        if not c.identified[name]:
            covered[name] = resolved[name] = None
        elif name == "control_latency_ticks":
            covered[name], resolved[name] = got == true, True
        else:
            lo, hi = (c.interval or {})[name]
            covered[name] = bool(lo <= true <= hi)
            resolved[name] = bool(max(hi / got - 1.0, 1.0 - lo / got) <= TOLERANCES[name])
    return covered, resolved


#: The parameters the criterion holds to their tolerances only where the fit reports them identified.
CONDITIONAL = ("servo_kp", "servo_kd")


def criterion(v: Validation) -> tuple[bool, list[str]]:
    """The benchmark's verdict by the criterion of docs/physics.md (amended for kp and kd on
    23 December 2026, before the seed-7 replicate): (met, what fails, one phrase each).

    Every fitted parameter but kp and kd must be reported identified, within :data:`TOLERANCES`,
    with a 95 % interval that covers the hidden value. kp and kd, where reported identified: the
    interval covers the hidden value, and the estimate is within the tolerance or the interval is
    wider than it (the tool says itself that the runs do not hold the value that tightly); not
    identified, they are a finding, not a failure. The fitness gap is cut by :data:`MIN_GAP_CUT`."""
    failures = []
    for name in v.calibration.names:
        identified, within = v.calibration.identified[name], v.within[name]
        covered = (v.covered or {}).get(name)
        resolved = (v.resolved or {}).get(name)
        if not identified:
            if name not in CONDITIONAL:
                failures.append(f"{name} not identified")
            continue
        if not covered:
            failures.append(f"{name}'s interval misses the hidden value")
        if not within and (name not in CONDITIONAL or resolved):
            failures.append(f"{name} outside its tolerance")
    if v.gap_cut is None or v.gap_cut < MIN_GAP_CUT:
        cut = "n/a" if v.gap_cut is None else f"{100 * v.gap_cut:.0f} %"
        failures.append(f"gap cut {cut} < {100 * MIN_GAP_CUT:.0f} %")
    return not failures, failures


def report(v: Validation, hidden: PhysicalParameters = HIDDEN) -> list[str]:
    c = v.calibration
    lines = [
        f"{'parameter':<24}{'default':>9}{'hidden':>9}{'recovered':>11}{'+- boot':>9}{'+- curv':>9}"
        f"{f'{100 * CONFIDENCE:.0f} % interval':>16}{'tolerance':>11}  verdict",
    ]
    default = PhysicalParameters()
    for name in NAMES:
        d, h, got = getattr(default, name), getattr(hidden, name), getattr(c.fitted, name)
        if name not in c.names:
            lines.append(f"{name:<24}{d:>9.4g}{h:>9.4g}{'not fitted':>11}")
            continue
        tol = f"{TOLERANCES[name]} tick" if name == "control_latency_ticks" else f"{100 * TOLERANCES[name]:.0f} %"
        verdict = {
            True: "within",
            False: "OUTSIDE",
            None: "not identified (" + c.notes.get(name, "").removeprefix("not identified: ") + ")",
        }[v.within[name]]
        if v.covered and v.covered.get(name) is not None:
            verdict += ", interval " + ("covers" if v.covered[name] else "MISSES") + " the hidden value"
            verdict += "" if v.resolved[name] else ", wider than the tolerance"
        boot = uncertainty_text(name, got, (c.bootstrap_std or {}).get(name, math.nan))
        curv = curvature_text(got, (c.curvature or {}).get(name, math.nan))
        span = "" if name == "control_latency_ticks" else interval_text(*(c.interval or {}).get(name, (math.nan,) * 2))
        lines.append(f"{name:<24}{d:>9.4g}{h:>9.4g}{got:>11.4g}{boot:>9}{curv:>9} {span:>15}{tol:>11}  {verdict}")
    what = "whole runs" if c.window_s is None else f"displacements in {c.window_s:g} s windows"
    lines.append(
        f"trajectory error (mean distance at the 5 Hz samples, {what}): {1000 * c.error_before_m:.1f} mm with the "
        f"default physics, {1000 * c.error_after_m:.1f} mm calibrated, {1000 * v.hidden_error_m:.1f} mm with the "
        "hidden physics"
    )
    lines += search_lines(c)
    lines.append(
        f"{'robot':<10}{'real mean':>10}{'sim before':>11}{'gap before':>11}{'sim after':>10}{'gap after':>10}"
        f"{'final err before/after (m)':>28}{'DTW before/after (m)':>24}"
    )
    for b, a in zip(v.before, v.after, strict=True):
        eb, ea = b.trajectory_error, a.trajectory_error
        lines.append(
            f"{b.robot_id:<10}{b.real_mean:>10.3f}{b.sim_fitness:>11.3f}{b.gap:>+11.3f}{a.sim_fitness:>10.3f}{a.gap:>+10.3f}"
            f"{eb['final_m']:>17.3f} / {ea['final_m']:.3f}{eb['dtw_m']:>15.3f} / {ea['dtw_m']:.3f}"
        )
    cut = "n/a" if v.gap_cut is None else f"{100 * v.gap_cut:.0f} %"
    lines.append(
        f"fitness gap removed by calibration (1 - sum|gap after| / sum|gap before|): {cut} (target {100 * MIN_GAP_CUT:.0f} %)"
    )
    if v.hidden:
        truth = "n/a" if v.hidden_gap_cut is None else f"{100 * v.hidden_gap_cut:.0f} %"
        gaps = ", ".join(f"{e.robot_id} {e.gap:+.3f}" for e in v.hidden)
        lines.append(f"the hidden physics itself would remove {truth} (its gap: {gaps})")
    met, failures = criterion(v)
    lines.append(
        "criterion (docs/physics.md, kp and kd as amended on 23 December 2026): "
        + ("met" if met else "NOT met: " + "; ".join(failures))
    )
    return lines


def parse_slice(text: str) -> tuple[str, tuple[float, ...]] | str:
    """``NAME=V1,V2,...`` as (name, values), or a one-line problem."""
    from sim.physics.robot_physics import RANGES

    name, sep, values = text.partition("=")
    if not sep or name not in NAMES:
        return f"expected NAME=V1,V2,... with NAME one of {', '.join(NAMES)}, got {text!r}"
    try:
        numbers = tuple(float(v) for v in values.split(","))
    except ValueError:
        return f"expected comma-separated numbers after {name}=, got {values!r}"
    lo, hi = RANGES[name]
    bad = [v for v in numbers if not lo <= v <= hi or (name == LATENCY and v != int(v))]
    if bad:
        whole = " whole" if name == LATENCY else ""
        return f"{name}: expected{whole} values in [{lo:g}, {hi:g}], got {bad[0]:g}"
    return name, tuple(int(v) if name == LATENCY else v for v in numbers)


def slice_objective(
    robots: Sequence[Robot],
    runs_dir: Path,
    name: str,
    values: Sequence[float],
    *,
    hidden: PhysicalParameters = HIDDEN,
    align: str = "none",
    window_s: float | None = WINDOW_S,
    executor=None,
    out: Path | None = None,
) -> list[str]:
    """The fit's objective (:class:`sim.reality.calibrate.Objective`) on the runs in ``runs_dir`` at each
    of ``values`` of ``name``, the other parameters at the hidden ones: how sharply, and where, the
    runs hold that parameter. With ``out``: ``out.txt`` (the table), ``out.png`` (the curve, the
    hidden value marked) and ``out.jsonl`` (the evaluations, replayed when run again)."""
    from sim.reality.calibrate import ALIGNMENTS, Objective, run_groups

    groups = run_groups(robots, [runs_dir], ("flat",))
    store = None if out is None else out.with_suffix(".jsonl")
    objective = Objective(groups, shifts_s=ALIGNMENTS[align], window_s=window_s, executor=executor, store=store)
    sets = [replace(hidden, **{name: v}) for v in values]
    errors = objective(sets)
    per_group = objective.run_errors(sets)
    best = int(np.argmin(errors))
    runs = ", ".join(f"{g.robot.id} {len(g.runs)}" for g in groups)
    lines = [
        f"the objective along {name} on the runs in {runs_dir} ({runs} runs), the others at the hidden values; "
        f"hidden {name} {getattr(hidden, name):g}",
        f"{name:>24}{'objective (mm)':>16}" + "".join(f"{g.robot.id:>10}" for g in groups),
    ]
    for v, e, pg in zip(values, errors, per_group, strict=True):
        mark = "  <- lowest" if v == values[best] else ""
        lines.append(f"{v:>24g}{1000 * e:>16.4f}" + "".join(f"{1000 * float(np.mean(x)):>10.4f}" for x in pg) + mark)
    if out is not None:
        from shared_cpg.files import write_text_atomic

        write_text_atomic(out.with_suffix(".txt"), "\n".join(lines) + "\n")
        _slice_plot(out.with_suffix(".png"), name, values, errors, per_group, groups, getattr(hidden, name))
    return lines


def _slice_plot(path: Path, name, values, errors, per_group, groups, hidden_value) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from shared_cpg.files import write_bytes_atomic
    from sim.reality.gap import figure_png

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for k, g in enumerate(groups):
        ax.plot(values, [1000 * float(np.mean(pg[k])) for pg in per_group], "o-", lw=1, ms=3, alpha=0.6,
                label=g.robot.id)  # fmt: skip
    ax.plot(values, [1000 * e for e in errors], "ko-", lw=2, ms=4, label="objective (mean of the robots)")
    ax.axvline(hidden_value, color="tab:red", ls="--", label=f"hidden {hidden_value:g}")
    ax.set_xlabel(name)
    ax.set_ylabel("trajectory error (mm)")
    ax.set_title(f"the fit's objective along {name}, the others at the hidden values", fontsize=9)
    ax.legend(fontsize=8)
    write_bytes_atomic(path, figure_png(fig))


#: The settings that decide which runs are recorded: a resumed ``--out`` must have been started with them.
RECORDING = ("robots", "runs", "duration", "fps", "size", "no_video", "align", "seed")
MANIFEST = "reality.json"


def _manifest(args) -> dict:
    doc = {name: getattr(args, name) for name in RECORDING}
    doc["motion"] = not args.no_video and args.align != "none"
    doc["hidden"] = {n: getattr(HIDDEN, n) for n in NAMES}
    doc["run_variation"] = RUN_VARIATION
    return {"format": "reality-bench", "version": 1, **doc}


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m tracking.twin.reality_bench", description=__doc__.split("\n\n")[1])
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS), help="example robots (default: %(default)s)")
    parser.add_argument("--runs", type=integer(1, 1000), default=10, help="tracked runs per robot (default 10)")
    parser.add_argument(
        "--duration",
        type=number(1.0, 600.0),
        default=PHYSICAL_PROTOCOL.duration_s,
        help=f"seconds per run (default {PHYSICAL_PROTOCOL.duration_s:g}, SPEC 9)",
    )
    parser.add_argument("--fps", type=number(1.0, 120.0), default=15.0, help="video frame rate (default 15)")
    parser.add_argument(
        "--budget", type=integer(1, 100000), default=240, help="parameter sets the fit may simulate (default 240)"
    )
    parser.add_argument("--bootstrap", type=integer(0, 1000), default=6, help="bootstrap refits (default 6)")
    parser.add_argument(
        "--bootstrap-budget", type=integer(1, 100000), default=50, help="parameter sets per refit (default 50)"
    )
    parser.add_argument(
        "--refine-budget",
        type=integer(0, 100000),
        help="parameter sets of the fit's refinement (sim.calibrate --refine-budget; default twice --budget; 0: "
        "none, as in the benchmarks committed before it, 23 December 2026)",
    )
    parser.add_argument("--workers", type=workers(), default=2, help="processes that film and simulate (default 2)")
    parser.add_argument(
        "--out",
        type=output_folder,
        help="keep everything here: the tracked runs (small files, no video), each fit's evaluations, physics "
        "file and report (default: a temp folder, removed at the end)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the benchmark in --out where it stopped: finished runs are kept, a fit replays the "
        "evaluations it stored (the settings that decide the runs must be the same)",
    )
    parser.add_argument("--size", default="1280x720", help="video size WxH (default 1280x720)")
    parser.add_argument(
        "--align",
        choices=("both", "none", "motion"),
        default="both",
        help="which fits: the synchronised runs (none), the motion-started ones (motion), or both (default); "
        "with none, the motion-started runs are not tracked at all",
    )
    parser.add_argument(
        "--window",
        type=number(0.0, 600.0),
        default=WINDOW_S,
        help=f"seconds per window of the fit's objective; 0: whole runs (default {WINDOW_S:g})",
    )
    parser.add_argument(
        "--no-video",
        action="store_true",
        help="write the runs straight from the simulation (no video, no tracker) and fit them with --align none: "
        "a diagnostic of the fit alone",
    )
    parser.add_argument(
        "--seed",
        type=seed(),
        default=0,
        help="the reality's draws: each run's physics, start place and heading, and the camera's noise (default 0; "
        "another seed is an independent replicate of the benchmark)",
    )
    parser.add_argument(
        "--slice",
        metavar="NAME=V1,V2,...",
        help="instead of fitting: the fit's objective on the runs at each value of one parameter, the others at the "
        "hidden values (a diagnostic of how sharply the runs hold it); a table and a plot go to --out",
    )
    parser.add_argument("--quick", action="store_true", help="small: 2 robots, 3 runs of 8 s, small budget")
    args = parser.parse_args(argv)
    try:
        size = tuple(int(v) for v in args.size.lower().split("x"))
        if len(size) != 2:
            raise ValueError
    except ValueError:
        parser.error(f"--size: expected WxH like 1280x720, got {args.size!r}")
    if args.quick:
        args.robots, args.runs, args.duration, args.fps = ["spider", "gecko"], 3, 8.0, 15.0
        args.budget, args.bootstrap, args.bootstrap_budget = 160, 2, 24
    if args.no_video:
        args.align = "none"
    cut = None
    if args.slice is not None:
        cut = parse_slice(args.slice)
        if isinstance(cut, str):
            parser.error(f"--slice: {cut}")
    import json

    from shared_cpg.files import write_json_atomic, write_text_atomic
    from sim.physics.parallel import process_pool
    from sim.physics.robot_physics import PhysicsFile, save_physics

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    manifest = _manifest(args)
    refine_budget = resolved_refine_budget(args.budget, args.refine_budget)
    if args.out is not None:
        found = args.out / MANIFEST
        if found.exists():
            if not args.resume:
                say(f"tracking.twin.reality_bench: --out {args.out}: holds a benchmark; pass --resume to continue it")
                return 2
            if json.loads(found.read_text(encoding="utf-8")) != manifest:
                say(
                    f"tracking.twin.reality_bench: {found}: recorded with other settings than these "
                    f"({', '.join(RECORDING)}); resume with the same ones or choose another --out"
                )
                return 2
        elif args.out.exists() and any(args.out.iterdir()):
            say(f"tracking.twin.reality_bench: --out {args.out}: expected a new or empty folder, or a benchmark")
            return 2
    robots = [load_robot(robot_file(name)) for name in args.robots]
    out = args.out or Path(tempfile.mkdtemp(prefix="calibrate-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / MANIFEST, manifest)
    started = time.perf_counter()
    validations = {}
    window = args.window or None
    try:
        with process_pool(args.workers) as pool:
            executor = pool if args.workers > 1 else None
            if args.no_video:
                simulate_runs(robots, out / "simulated", runs=args.runs, duration_s=args.duration, seed=args.seed)
            else:
                record_runs(
                    robots, out / "runs", runs=args.runs, duration_s=args.duration, fps=args.fps, executor=executor,
                    image_size=size, synchronized=out / "synchronized", motion=manifest["motion"], progress=say,
                    seed=args.seed,
                )  # fmt: skip
            recorded = time.perf_counter()
            fits = [("none", "simulated")] if args.no_video else [("none", "synchronized"), ("motion", "runs")]
            for align, folder in [f for f in fits if args.align in ("both", f[0])]:
                tag = f"{folder}-window{window or 0:g}"
                if cut is not None:
                    say(f"tracking.twin.reality_bench: the objective along {cut[0]} on the runs in {out / folder}")
                    lines = slice_objective(robots, out / folder, *cut, align=align, window_s=window,
                                            executor=executor, out=out / f"slice-{tag}-{cut[0]}")  # fmt: skip
                    print("\n".join(lines))
                    continue
                say(f"tracking.twin.reality_bench: fitting the runs in {out / folder} (--align {align})")
                v = validate(
                    robots, out / folder, budget=args.budget, bootstrap=args.bootstrap,
                    bootstrap_budget=args.bootstrap_budget, refine_budget=refine_budget, executor=executor,
                    align=align, window_s=window,
                    store=out / f"evaluations-{tag}.jsonl",
                )  # fmt: skip
                c = v.calibration
                save_physics(
                    PhysicsFile(
                        c.fitted,
                        {n: u for n, u in c.uncertainty.items() if math.isfinite(u)},
                        dict(c.identified),
                    ),
                    out / f"physics-{folder}.json",
                )
                settings = (
                    f"budget {args.budget}, refine budget {refine_budget}, {args.bootstrap} bootstrap refits of "
                    f"{args.bootstrap_budget}"
                )
                write_text_atomic(
                    out / f"report-{tag}.txt", f"--align {align}, {settings}\n" + "\n".join(report(v)) + "\n"
                )
                validations[align] = v
    finally:
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)
    if cut is not None:
        if args.out is not None:
            print(f"\ntables, plots and evaluations in {out}")
        return 0
    print(
        f"tracking.twin.reality_bench: {len(robots)} robots x {args.runs} tracked runs of {args.duration:g} s "
        f"({'simulated, no video' if args.no_video else f'{args.fps:g} fps {args.size} twin videos'}) recorded in {recorded - started:.0f} s; fits (budget {args.budget}, "
        f"refine budget {refine_budget}, {args.bootstrap} bootstrap refits of {args.bootstrap_budget}) in {time.perf_counter() - recorded:.0f} s "
        f"on {args.workers} worker(s)"
    )
    titles = {
        "motion": "runs tracked from the first motion (tracking.track --start motion; sim.calibrate --align motion)",
        "none": "the same runs tracked from the controller's first tick (synchronised start; --align none)",
    }
    if args.no_video:
        titles["none"] = (
            "the runs written straight from the simulation (--no-video: no video, no tracker; --align none)"
        )
    for align, v in validations.items():
        print(f"\n== {titles[align]}: {v.calibration.evaluations} parameter sets simulated")
        for line in report(v):
            print(line)
    if args.out is not None:
        print(f"\nruns, evaluations, physics files and reports in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
