"""Command line for robot files: validate them, or print the joint targets their brain produces.

    python -m shared_cpg check ROBOT.json [ROBOT.json ...]
    python -m shared_cpg targets ROBOT.json --seconds 2 [--theta RAD]
    python -m shared_cpg bench ROBOT.json [--ticks 2000]

``check`` reads each file with the same strict reader the simulator and the firmware use and
prints a short summary (modules, hinges with their grid cells, connections, control rate).
``targets`` prints, as CSV, the joint targets (rad, hinge order) of a fresh controller ticking
at the robot's control rate: row k is tick k at t = k / control_hz, unsteered unless ``--theta``
fixes a steering angle. ``bench`` times the brain on this machine (building it, which computes
expm(W dt) once, and one steered tick) against the control period it must fit in, which is
what matters on the Pi. A bad file gives one line on stderr, ``error: <file>: <field>:
<expected>``, and exit code 2; so does a bad option (argparse). Standard library only: this
runs on the Pi.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections import Counter

from .body import BRICK, CORE, HINGE
from .cli import OneLineParser, integer, number
from .controller import Controller
from .robot import Robot
from .robot_json import RobotFileError, load_robot

EXIT_BAD_INPUT = 2


def summary(robot: Robot, *, source: str) -> str:
    """A few human-readable lines about a robot (what ``check`` prints)."""
    counts = Counter(m.type for m in robot.body.modules)
    lines = [
        f"{source}: ok",
        f"  id: {robot.id}",
        f"  modules: {len(robot.body.modules)} "
        f"({counts[CORE]} core, {counts[BRICK]} brick{'s' * (counts[BRICK] != 1)}, "
        f"{counts[HINGE]} hinge{'s' * (counts[HINGE] != 1)})",
        "  hinges (order: module id @ grid cell x,y,z): "
        + (
            ", ".join(f"{h.id} @ ({h.position[0]},{h.position[1]},{h.position[2]})" for h in robot.body.hinges)
            or "none"
        ),
        f"  connections: {len(robot.brain.connections)}",
        f"  control rate: {robot.control_hz:g} Hz",
    ]
    return "\n".join(lines)


def _check(args: argparse.Namespace) -> int:
    status = 0
    for path in args.robot:
        try:
            robot = load_robot(path)
        except RobotFileError as error:
            print(f"error: {error}", file=sys.stderr)
            status = EXIT_BAD_INPUT
            continue
        print(summary(robot, source=path))
    return status


def _targets(args: argparse.Namespace) -> int:
    try:
        robot = load_robot(args.robot)
    except RobotFileError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    controller = Controller(robot)
    ticks = round(args.seconds * robot.control_hz)
    out = sys.stdout
    out.write(",".join(["t_s"] + [f"hinge_{h.id}" for h in robot.body.hinges]) + "\n")
    for k in range(ticks):
        row = controller.tick(args.theta)
        out.write(",".join([repr(k / robot.control_hz)] + [repr(v) for v in row]) + "\n")
    out.flush()
    return 0


def _bench(args: argparse.Namespace) -> int:
    try:
        robot = load_robot(args.robot)
    except RobotFileError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    period_s = 1.0 / robot.control_hz
    start = time.perf_counter()
    controller = Controller(robot)
    build_s = time.perf_counter() - start
    thetas = [math.pi * ((k % 41) - 20) / 21 for k in range(args.ticks)]  # both sides steered
    start = time.perf_counter()
    for theta in thetas:
        controller.tick(theta)
    tick_s = (time.perf_counter() - start) / args.ticks
    n = len(robot.body.hinges)
    print(f"{args.robot}: {n} hinges, {len(robot.brain.connections)} connections, {robot.control_hz:g} Hz")
    print(f"  build (expm of a {2 * n} x {2 * n} matrix, once): {build_s * 1e3:.3f} ms")
    print(f"  one tick (CPG step + steering), mean of {args.ticks}: {tick_s * 1e6:.1f} us")
    print(f"  tick / control period ({period_s * 1e3:g} ms): {tick_s / period_s:.2e}")
    return 0


_ticks = integer(1, 10_000_000)
_seconds = number(0.0, 3600.0)


def _angle(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an angle in radians, got {text!r}") from None
    if not -math.pi < value <= math.pi:
        raise argparse.ArgumentTypeError(f"expected an angle in (-pi, pi] radians, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        formatter_class=argparse.HelpFormatter,
        prog="python -m shared_cpg",
        description="Validate robot.json files and print the joint targets of their CPG brain "
        "(format: docs/robot-json.md).",
        epilog="Exit codes: 0 ok, 2 bad input (one line on stderr naming the file and the field).",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    check = commands.add_parser(
        "check",
        help="validate robot files and summarise them",
        description="Read each robot file strictly and print its modules, hinges (with grid cells), "
        "connections and control rate. Exit 2 if any file is bad.",
    )
    check.add_argument("robot", nargs="+", metavar="ROBOT.json", help="robot files to validate")
    check.set_defaults(run=_check)
    targets = commands.add_parser(
        "targets",
        help="print the joint-target sequence as CSV",
        description="Print t_s and one column per hinge (rad, hinge order) for every control tick "
        "of a fresh controller: row k is tick k at t = k / control_hz.",
    )
    targets.add_argument("robot", metavar="ROBOT.json", help="robot file")
    targets.add_argument(
        "--seconds", type=_seconds, default=2.0, help="length of the sequence in seconds (default: %(default)s)"
    )
    targets.add_argument(
        "--theta",
        type=_angle,
        default=None,
        help="steer with this fixed error angle in rad, > 0 = target on the right (default: no steering)",
    )
    targets.set_defaults(run=_targets)
    bench = commands.add_parser(
        "bench",
        help="time the brain against its control period",
        description="Time building the controller (expm(W dt), once per robot) and one control tick "
        "(CPG step + steering), and print the tick's share of the control period.",
    )
    bench.add_argument("robot", metavar="ROBOT.json", help="robot file")
    bench.add_argument("--ticks", type=_ticks, default=2000, help="ticks to average over (default: %(default)s)")
    bench.set_defaults(run=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except BrokenPipeError:  # e.g. `... targets robot.json | head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
