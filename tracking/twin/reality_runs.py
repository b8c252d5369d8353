"""The reality benchmark's runs: a hidden physics simulated, filmed by the twin and tracked.

:func:`record_runs` films and tracks each robot's runs in a reality of :data:`HIDDEN` physics
(each run varied by up to :data:`RUN_VARIATION`), resumable per run; :func:`simulate_runs` writes
the same runs without video (the tracked files straight from the simulation). Part of
:mod:`tracking.twin.reality_bench`.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from shared_cpg import PHYSICAL_TARGETS, Robot
from shared_cpg.protocol import PHYSICAL_PROTOCOL
from sim.physics.robot_physics import PhysicalParameters, settings_with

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


@dataclass(frozen=True)
class Build:
    """How one robot's real build differs from the model, beyond what one physics file for all
    robots can say: its modules' mass (:attr:`PhysicsSettings.mass_scale`) and each servo's
    stall torque (:attr:`PhysicsSettings.servo_strength`, in hinge order). The default is the
    model's own build."""

    mass_scale: float = 1.0
    servo_strength: tuple[float, ...] = ()

    def settings(self, physics: PhysicalParameters):
        """The simulator settings of a run of this build under ``physics``."""
        return replace(settings_with(physics), mass_scale=self.mass_scale, servo_strength=self.servo_strength)


#: The declared distribution of realities outside the model (``reality_bench --reality
#: outside``), one build per robot, independent uniforms: the modules weigh 1.0-1.4 times SPEC
#: 1's (printed parts, screws, horns and cables; a robot's own figure, so one shared file cannot
#: hold all robots'), and each servo's stall torque is 0.8-1.2 times the reality's (servo-to-servo
#: spread: data sheets give +-10-20 %). Declared 2026-12-24, before any benchmark ran with it.
OUTSIDE_MASS_SCALE = (1.0, 1.4)
OUTSIDE_SERVO_STRENGTH = (0.8, 1.2)


def reality_settings(hidden: PhysicalParameters, builds: dict[str, Build] | None, robot_id: str):
    """The simulator settings of the reality itself for one robot (its build, where it has one)."""
    return (builds or {}).get(robot_id, Build()).settings(hidden)


def draw_builds(robots: Sequence[Robot], seed: int) -> dict[str, Build]:
    """Each robot's build, drawn from the declared distribution with a stream of its own (the
    runs' draws, from ``seed`` alone, stay those of the model's reality)."""
    rng = np.random.default_rng([seed, 0xB11D])
    builds = {}
    for robot in robots:
        mass = float(rng.uniform(*OUTSIDE_MASS_SCALE))
        strength = tuple(float(v) for v in rng.uniform(*OUTSIDE_SERVO_STRENGTH, size=len(robot.body.hinges)))
        builds[robot.id] = Build(round(mass, 6), tuple(round(v, 6) for v in strength))
    return builds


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
    build: Build = Build()
    terrain: str = "flat"
    terrain_seed: int = 0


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
    from sim.physics.terrain import Terrain
    from tracking.calibration_files import load_floor
    from tracking.track import TrackingError, TrackSettings, track_source, write_outputs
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
        robot,
        duration_s=task.duration_s + 1.0,
        fps=task.fps,
        targets=task.targets,
        physics=task.build.settings(task.physics),
        terrain=Terrain(task.terrain, task.terrain_seed),
    )
    poses = place_on_floor(local, start=Pose(0.0, *task.start))
    lead_in = round(LEAD_IN_S * task.fps)
    floor = load_floor(task.floor_path)
    settings = TrackSettings(duration_s=task.duration_s, targets=task.targets)
    provenance = {
        "robot_id": robot.id,
        "robot_sha256": robot_sha256(robot),
        "terrain": task.terrain,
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
            extra = {} if kind == "motion" else {"start_signal": "controller start (synchronised)"}
            try:
                run = track_source(str(paths[kind]), renderer.arena.camera, floor, replace(settings, start=start))
            except TrackingError:
                if start != "motion":
                    raise
                # a robot that never moves has no motion start: its run is scored from the first
                # detection, as a lab would score a robot that stood still (said in the files)
                run = track_source(str(paths[kind]), renderer.arena.camera, floor, replace(settings, start="now"))
                extra = {"start_signal": "first detection: the robot never moved 10 mm"}
            lap("track")
            write_outputs(run, folder, provenance={**provenance, **extra}, media=False)
            lap("write")
            fitness = run.fitness if math.isnan(fitness) else fitness
    return fitness, cpu


#: Seconds the robot stands still in view before its controller starts.
LEAD_IN_S = 0.6


def _draw_run(
    rng: np.random.Generator, hidden: PhysicalParameters, variation: float
) -> tuple[PhysicalParameters, tuple[float, float, float]]:
    """One run's physics (the hidden one varied) and its start place and heading, drawn in that order."""
    f, e, s = 1.0 + variation * rng.uniform(-1.0, 1.0, size=3)
    physics = replace(
        hidden,
        sliding_friction=hidden.sliding_friction * f,
        servo_effort_nm=hidden.servo_effort_nm * e,
        servo_speed_rad_s=hidden.servo_speed_rad_s * s,
    )
    start = (rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(-math.pi, math.pi))
    return physics, start


def _calibrate_twin_floor(path: Path, *, image_size: tuple[int, int], seed: int, fps: float) -> None:
    """Write ``path``, the floor calibrated from a short still video of the twin's arena."""
    from tracking.calibration_files import load_layout, save_floor, save_layout
    from tracking.floor_calibration import calibrate_floor_from_source
    from tracking.twin import Pose, render_video

    renderer = _renderer(tuple(image_size), seed)
    with tempfile.TemporaryDirectory(prefix="reality-floor-") as tmp:
        still = render_video(Path(tmp) / "floor.avi", renderer, [Pose(0.0, 0.0, 0.0, 0.0)] * 12, fps=fps)
        save_layout(renderer.arena.layout, Path(tmp) / "floor_layout.json")
        floor = calibrate_floor_from_source(
            str(still.path), renderer.arena.camera, load_layout(Path(tmp) / "floor_layout.json")
        )
    save_floor(floor, path)


def _record_tasks(tasks: list[_RunTask], *, executor, say: Callable[[str], None]) -> None:
    """Record the tasks (in ``executor``'s processes where given), telling each run's fitness and
    CPU seconds as it finishes and the total at the end."""
    started = time.perf_counter()
    results = map(_record_one, tasks) if executor is None else executor.map(_record_one, tasks)
    total = dict.fromkeys(STAGES, 0.0)
    for k, (task, (fitness, cpu)) in enumerate(zip(tasks, results, strict=True)):
        rate = (k + 1) / (time.perf_counter() - started)
        total = {stage: total[stage] + cpu[stage] for stage in STAGES}
        where = Path(task.folder or task.synchronized_folder)
        say(
            f"reality: {where.parts[-3]} {where.name}: tracked fitness {fitness:.3f} "
            f"({k + 1}/{len(tasks)} runs, {rate * 60:.1f} runs/min, ETA {(len(tasks) - k - 1) / rate:.0f} s; CPU s "
            + ", ".join(f"{stage} {cpu[stage]:.1f}" for stage in STAGES)
            + ")"
        )
    if tasks:
        say("reality: CPU s over the runs recorded: " + ", ".join(f"{st} {total[st]:.0f}" for st in STAGES))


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
    builds: dict[str, Build] | None = None,
    terrain: str = "flat",
    terrain_seed: int = 0,
) -> list[PhysicalParameters]:
    """Film and track ``runs`` runs of every robot in the hidden reality; writes ``out/floor.json``
    (the floor calibrated from the twin's video) and, unless ``motion=False``,
    ``out/<robot id>/flat/runNN/`` (``tracking.track``'s files without the media: tracked from the
    first motion). With ``synchronized``, the same runs tracked from the controller's first tick
    (``--start now`` on a video without the still lead-in) go there.

    Resumable: a run whose folders are finished (their ``fitness.json`` exists) is not recorded
    again, and an existing ``floor.json`` is kept; every run's physics, start and sensor noise
    come from ``seed`` and its index alone, so the runs recorded in pieces are those recorded in
    one go. ``builds``: each robot's :class:`Build` (default: the model's). ``terrain`` and
    ``terrain_seed``: the floor the reality's runs are simulated on (the twin films it flat; a
    rugged floor's heights move the tag by up to the field's height). Returns each run's physics."""
    from shared_cpg import robot_to_dict

    say = progress or (lambda line: None)
    rng = np.random.default_rng(seed)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "floor.json").exists():
        _calibrate_twin_floor(out / "floor.json", image_size=image_size, seed=seed, fps=fps)
    tasks = []
    for robot in robots:
        for k in range(runs):
            physics, start = _draw_run(rng, hidden, variation)
            name = f"{robot.id}/{terrain}/run{k + 1:02d}"
            tasks.append(
                _RunTask(
                    robot_to_dict(robot), len(tasks), physics, start, str(out / name) if motion else None,
                    duration_s, tuple(tuple(t) for t in targets), fps, tuple(image_size), seed, str(out / "floor.json"),
                    None if synchronized is None else str(synchronized / name), (builds or {}).get(robot.id, Build()),
                    terrain, terrain_seed,
                )
            )  # fmt: skip
    todo = [t for t in tasks if not (_finished(t.folder) and _finished(t.synchronized_folder))]
    if len(todo) < len(tasks):
        say(f"reality: {len(tasks) - len(todo)} of {len(tasks)} runs already recorded, {len(todo)} to go")
    _record_tasks(todo, executor=executor, say=say)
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
    builds: dict[str, Build] | None = None,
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
            p, _ = _draw_run(rng, hidden, variation)  # record_runs' draws: its start is not used here
            physics.append(p)
            folder = out / robot.id / "flat" / f"run{k + 1:02d}"
            if _finished(str(folder)):
                continue
            path = np.asarray(
                evaluate(
                    robot,
                    protocol=Protocol(duration_s, targets),
                    physics=(builds or {}).get(robot.id, Build()).settings(p),
                ).trajectory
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
