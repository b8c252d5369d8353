"""``python -m sim.evaluate ROBOT.json``: score one robot in MuJoCo and print the result.

Examples::

    python -m sim.evaluate examples/spider.robot.json
    python -m sim.evaluate robot.json --terrain rugged --protocol physical --json
    python -m sim.evaluate robot.json --targets 1,0 1,1 --duration 30 --video run.mp4

Bad input (an unreadable or malformed robot file, an unknown option, a bad number) prints one
line naming what is wrong and exits with code 2. A simulation that went unstable (MuJoCo's bad
acceleration warning, NaN, a runaway or flying core) is reported as such (``UNSTABLE`` line;
``"unstable": true`` and the reason in ``--json``) and exits with code 1: its fitness is the
failure marker, not a score. ``--video`` without an offscreen GL backend
says so on stderr and evaluates without a video (exit 0).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import TYPE_CHECKING, Any, NamedTuple

from shared_cpg.cli import USAGE_ERROR, OneLineParser, existing_file, number, output_file, seed
from shared_cpg.outputs import starts_with
from shared_cpg.terrains import TERRAIN_KINDS
from sim.physics.render import choose_gl_backend

if TYPE_CHECKING:  # mujoco is imported only after choose_gl_backend
    from shared_cpg import Robot
    from shared_cpg.protocol import Protocol
    from sim.physics.evaluator import EvaluationResult
    from sim.physics.model import PhysicsSettings
    from sim.physics.terrain import Terrain

#: Target coordinates lie in the 10 x 10 m arena.
_COORDINATE = number(-5.0, 5.0)
#: An hour of simulated time at most; timesteps the physics runs well (docs/physics.md).
DURATION = number(0.0, 3600.0, low_open=True)
TIMESTEP = number(1e-5, 0.01)
#: Exit code of a run whose simulation went unstable: its fitness is a failure marker, not a score.
UNSTABLE = 1


def _target(text: str) -> tuple[float, float]:
    try:
        x, y = (_COORDINATE.parse(v) for v in text.split(","))
    except (ValueError, argparse.ArgumentTypeError):
        raise argparse.ArgumentTypeError(
            f"expected X,Y in metres inside the arena (-5 to 5, like 1,-1), got {text!r}"
        ) from None
    return x, y


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        formatter_class=argparse.HelpFormatter,
        prog="python -m sim.evaluate",
        description="Simulate one robot (robot.json) on the point-navigation task and print its fitness "
        "(SPEC 5: F = progress to the targets - 0.1 x path length).",
    )
    parser.add_argument("robot", type=existing_file, help="the robot.json file to evaluate")
    parser.add_argument("--terrain", default="flat", choices=TERRAIN_KINDS, help="ground (default: flat)")
    parser.add_argument("--seed", type=seed(), default=0, help="seed of the rugged terrain's bumps (default: 0)")
    parser.add_argument(
        "--protocol",
        default="sim",
        choices=("sim", "physical"),
        help="sim: 60 s, targets (1,-1) (0,-2); physical: 24 s, targets (0.4,0) (0,-0.4), as on the floor (default: sim)",
    )
    parser.add_argument("--duration", type=DURATION, metavar="S", help="simulated seconds (default: the protocol's)")
    parser.add_argument(
        "--targets", type=_target, nargs="+", metavar="X,Y", help="targets in order, metres (default: the protocol's)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")
    parser.add_argument(
        "--video",
        type=output_file("a video", starts_with(b"ftyp", offset=4)),
        metavar="OUT.mp4",
        help="also render the run to a video (needs EGL or OSMesa)",
    )
    parser.add_argument(
        "--physics",
        type=existing_file,
        metavar="FILE",
        help="physics.json of fitted friction, servo and latency parameters (python -m sim.calibrate; default: SPEC 1 values)",
    )
    parser.add_argument(
        "--timestep",
        type=TIMESTEP,
        metavar="S",
        help="physics timestep in seconds, on either terrain (default: 0.0025 on flat, 0.001 on rugged ground)",
    )
    parser.add_argument(
        "--integrator",
        choices=("euler", "implicitfast", "implicit", "rk4"),
        help="MuJoCo integrator (default: the chosen setting)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.video is not None:
        choose_gl_backend()  # must happen before mujoco is imported

    from shared_cpg import RobotFileError, load_robot
    from sim.physics.evaluator import Protocol, evaluate, protocol_by_name
    from sim.physics.render import NoGLBackend, render_evaluation
    from sim.physics.robot_physics import PhysicsFileError
    from sim.physics.terrain import Terrain

    prog = "sim.evaluate"
    try:
        robot = load_robot(args.robot)
    except RobotFileError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return USAGE_ERROR
    if args.video is not None and not args.video.resolve().parent.is_dir():
        print(f"{prog}: --video {args.video}: expected a file in an existing folder", file=sys.stderr)
        return USAGE_ERROR
    base = protocol_by_name(args.protocol)
    protocol = Protocol(
        args.duration if args.duration is not None else base.duration_s,
        tuple(args.targets) if args.targets is not None else base.targets,
        base.sample_hz,
    )
    try:
        physics = _physics(args)
    except PhysicsFileError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return USAGE_ERROR
    terrain = Terrain(args.terrain, args.seed)

    started = time.perf_counter()
    result = None
    video_written = False
    try:
        if args.video is not None:
            try:
                result = render_evaluation(robot, args.video, terrain=terrain, protocol=protocol, physics=physics)
                video_written = True
            except NoGLBackend as error:
                print(f"{prog}: {error}; evaluating without a video", file=sys.stderr)
            except OSError as error:
                print(f"{prog}: cannot write the video: {error}", file=sys.stderr)
                return USAGE_ERROR
        if result is None:
            result = evaluate(robot, terrain=terrain, protocol=protocol, physics=physics)
    except ValueError as error:  # durations, rates and timesteps that do not divide evenly
        print(f"{prog}: {args.robot}: {error}", file=sys.stderr)
        return USAGE_ERROR
    wall_s = time.perf_counter() - started

    run = _Run(args, robot, terrain, protocol, physics, result, wall_s, video_written)
    if args.json:
        print(json.dumps(_document(run), allow_nan=False))
    else:
        _print_summary(run)
    return UNSTABLE if result.unstable else 0


def _physics(args: argparse.Namespace) -> PhysicsSettings:
    """The physics settings: SPEC 1's, or those of ``--physics``, with ``--timestep`` and ``--integrator`` applied.

    Raises:
        PhysicsFileError: the ``--physics`` file cannot be used.
    """
    import dataclasses

    from sim.physics.model import PhysicsSettings
    from sim.physics.robot_physics import load_physics, settings_with

    physics = PhysicsSettings()
    if args.physics is not None:
        physics = settings_with(load_physics(args.physics).parameters, physics)
    if args.timestep is not None:
        physics = dataclasses.replace(physics, timestep_s=args.timestep, flat_timestep_s=None)
    if args.integrator is not None:
        physics = dataclasses.replace(physics, integrator=args.integrator)
    return physics


class _Run(NamedTuple):
    """One evaluation as the command ran it: its options, inputs, result and wall time."""

    args: argparse.Namespace
    robot: Robot
    terrain: Terrain
    protocol: Protocol
    physics: PhysicsSettings
    result: EvaluationResult
    wall_s: float
    video_written: bool


def _document(run: _Run) -> dict[str, Any]:
    """The ``--json`` object: the robot, its settings and its result."""
    import dataclasses

    args, protocol = run.args, run.protocol
    document = {
        "robot": run.robot.id,
        "file": str(args.robot),
        "terrain": run.terrain.name,
        "protocol": {
            "name": args.protocol,
            "duration_s": protocol.duration_s,
            "targets": [list(t) for t in protocol.targets],
            "sample_hz": protocol.sample_hz,
        },
        "physics": dataclasses.asdict(run.physics),
        "physics_file": None if args.physics is None else str(args.physics),
        **run.result.to_dict(),
        "wall_s": run.wall_s,
    }
    if run.video_written:
        document["video"] = str(args.video)
    return document


def _print_summary(run: _Run) -> None:
    """The human-readable result: the robot, the protocol, the fitness (or the instability) and the timing."""
    args, robot, protocol, result = run.args, run.robot, run.protocol, run.result
    final = result.trajectory[-1] if result.trajectory else (0.0, float("nan"), float("nan"))
    targets = " ".join(f"({x:g}, {y:g})" for x, y in protocol.targets) or "none"
    print(
        f"robot {robot.id}: {len(robot.body.modules)} modules, {len(robot.body.hinges)} hinges, {robot.control_hz:g} Hz control"
    )
    print(f"terrain {run.terrain.name}, protocol {args.protocol}: {protocol.duration_s:g} s, targets {targets}")
    if result.unstable:
        print(f"UNSTABLE simulation ({result.reason}) at t = {final[0]:.1f} s: fitness {result.fitness:g} (failed)")
    else:
        print(
            f"fitness {result.fitness:.4f}   targets reached {result.targets_reached}/{len(protocol.targets)}   "
            f"path length {result.path_length:.3f} m   final position ({final[1]:+.3f}, {final[2]:+.3f}) m"
        )
    print(f"{len(result.trajectory)} samples at {protocol.sample_hz:g} Hz, {run.wall_s:.2f} s wall time")
    if run.video_written:
        print(f"video: {args.video}")


if __name__ == "__main__":
    sys.exit(main())
