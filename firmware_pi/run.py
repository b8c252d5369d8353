"""Run an exported robot on the Raspberry Pi: ``sudo python -m firmware_pi.run robot.json``.

The robot file (``robot.json``, from ``python -m sim.export``) and the hardware file
(``hardware.json``, ``docs/hardware-json.md``) are both read and validated before anything
touches the servo bus; a bad file, a hinge without a servo, a channel used twice, a pulse limit
outside 500-2500 us or a missing PCA9685 gives one line naming the file and field, and exit
code 2, with no servo written. Then the brain runs with :mod:`shared_cpg` at the robot's
control rate (:mod:`firmware_pi.loop`), steered by the on-board camera
(:mod:`firmware_pi.camera`), and everything is logged to an MCAP file that opens in Foxglove.
On exit, Ctrl-C, SIGTERM or any error: neutral pose, then PWM off.

Plants (``--plant``): ``hardware`` (the default) drives the real servo HAT through Blinka's
I2C bus; ``fake`` runs the same loop in real time against the register-level fake bus
(:mod:`firmware_pi.fake_bus`) and can dump the chip's write log (``--bus-log``); ``sim``
(software in the loop, :mod:`firmware_pi.plant_sim`) decodes the pulses written into the fake
chip back to joint targets for MuJoCo, renders the on-board camera in the simulation so the real
detector steers, and scores the run under the physical protocol. Only ``--plant sim`` imports
MuJoCo or :mod:`sim`.

Exit codes: 0 completed, 2 bad input (nothing moved), 1 a failure during the run (the servos
were put neutral and off), 128 + signal number when stopped by SIGINT/SIGTERM.
"""

from __future__ import annotations

if __package__ in (None, ""):
    # Started as a file (python firmware_pi/run.py, the older documented form): run the installed
    # package's module; the file does not put its own checkout on sys.path.
    import importlib.util
    import runpy
    import sys

    if importlib.util.find_spec("firmware_pi") is None:
        print(
            "error: firmware_pi is not importable; run `python -m firmware_pi.run` from the repository root,"
            " or install the toolkit (pip install '.[pi]')",
            file=sys.stderr,
        )
        sys.exit(2)
    runpy.run_module("firmware_pi.run", run_name="__main__", alter_sys=True)
    sys.exit(0)

import argparse
import contextlib
import datetime as _dt
import io
import json
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shared_cpg import Robot
from shared_cpg.cli import OneLineParser, number, output_file, seed
from shared_cpg.files import write_json_atomic
from shared_cpg.outputs import describe_os_error, starts_with
from shared_cpg.protocol import PHYSICAL_PROTOCOL
from shared_cpg.terrains import TERRAIN_KINDS

from .hardware import Hardware
from .loop import Clock, WatchdogStop
from .session import InputError, RunResult, Stopped, load_inputs, plan_lines, run

__all__ = ["PLANTS", "InputError", "RunResult", "load_inputs", "main", "plan_lines", "run"]

PLANTS = ("hardware", "fake", "sim")
#: Ranges of the options (checked before anything moves). A watchdog shorter than 50 ms trips on
#: ordinary scheduling jitter; it must also outlast one control period of the robot.
MAX_DURATION_S = 3600.0
MIN_WATCHDOG_S = 0.05
MAX_WATCHDOG_S = 10.0
MAX_NEUTRAL_HOLD_S = 10.0
MAX_IMAGE_HZ = 30.0


def _is_bus_log(path: Path) -> bool:
    """An earlier --bus-log (the fake PCA9685's state), which a new run may replace."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(data, dict) and {"pulses_us", "log"} <= set(data)


def _parser() -> argparse.ArgumentParser:
    """The command line: the robot and hardware files, run options, plant options, safety options."""
    p = OneLineParser(
        prog="python -m firmware_pi.run",
        description="Run an exported robot's CPG brain on the Raspberry Pi's servos, steered by its camera.",
        epilog=(
            "examples:\n"
            "  sudo python -m firmware_pi.run best.robot.json --hardware hardware.json --log run.mcap --wait-start\n"
            "  python -m firmware_pi.run best.robot.json --hardware hardware.json --dry-run\n"
            "  python -m firmware_pi.run best.robot.json --hardware hardware.json --plant sim --log sil.mcap\n"
            "exit codes: 0 done, 1 failure during the run, 2 bad input (nothing moved), 128+N stopped by signal N"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("robot", help="robot.json of the robot to run (python -m sim.export writes one)")
    p.add_argument(
        "--hardware", default="hardware.json", help="hardware file: wiring and servo calibration (default: %(default)s)"
    )
    p.add_argument(
        "--duration",
        type=number(0.0, MAX_DURATION_S, low_open=True),
        default=PHYSICAL_PROTOCOL.duration_s,
        metavar="S",
        help="run length in seconds (default: %(default)s, the physical protocol)",
    )
    p.add_argument(
        "--log",
        metavar="PATH.mcap|DIR",
        help="write an MCAP log that opens in Foxglove; a directory gets ROBOT-YYYYmmddTHHMMSSZ.mcap (default: no log)",
    )
    p.add_argument(
        "--wait-start", action="store_true", help="wait for the start button (the status LED blinks) before moving"
    )
    p.add_argument(
        "--dry-run", action="store_true", help="validate both files, print the plan and exit without touching hardware"
    )
    _add_plant_options(p)
    _add_safety_options(p)
    p.add_argument("-q", "--quiet", action="store_true", help="print only the summary line")
    return p


def _add_plant_options(p: argparse.ArgumentParser) -> None:
    """The options that pick the plant and its camera, logs and simulation."""
    p.add_argument(
        "--plant",
        choices=PLANTS,
        default="hardware",
        help="hardware: the servo HAT; fake: a fake I2C bus in real time; sim: software in the loop in MuJoCo (default: %(default)s)",
    )
    p.add_argument(
        "--camera",
        metavar="SOURCE",
        help="override camera.source: a device index, a video file, 'picamera2', or 'none'",
    )
    p.add_argument(
        "--image-hz",
        type=number(0.0, MAX_IMAGE_HZ),
        default=2.0,
        metavar="HZ",
        help="camera JPEGs per second in the log, 0 for none (default: %(default)s)",
    )
    p.add_argument(
        "--bus-log",
        type=output_file("a bus log", _is_bus_log),
        metavar="PATH.json",
        help="fake/sim plants: write the fake PCA9685's registers and write log here at the end",
    )
    p.add_argument(
        "--terrain", choices=TERRAIN_KINDS, default="flat", help="sim plant: the ground (default: %(default)s)"
    )
    p.add_argument("--seed", type=seed(), default=0, help="sim plant: terrain seed (default: %(default)s)")
    p.add_argument(
        "--plot",
        type=output_file("a PNG picture", starts_with(b"\x89PNG")),
        metavar="PATH.png",
        help="sim plant: draw the run's path beside sim.evaluate's (pose steering), with the targets",
    )
    p.add_argument(
        "--physics",
        metavar="FILE",
        help="sim plant: physics.json of fitted friction, servo and latency parameters (python -m sim.calibrate)",
    )
    p.add_argument(
        "--no-compare", action="store_true", help="sim plant: skip the sim.evaluate --protocol physical comparison"
    )


def _add_safety_options(p: argparse.ArgumentParser) -> None:
    """The options that say how the outputs are made safe: the watchdog and the neutral hold."""
    p.add_argument(
        "--watchdog",
        type=number(MIN_WATCHDOG_S, MAX_WATCHDOG_S),
        default=0.5,
        metavar="S",
        help="turn outputs off if the loop stalls this long (default: %(default)s)",
    )
    p.add_argument(
        "--neutral-hold",
        type=number(0.0, MAX_NEUTRAL_HOLD_S),
        default=0.5,
        metavar="S",
        help="hold the neutral pose this long before PWM off (default: %(default)s)",
    )


def _hardware_bus(hardware: Hardware) -> Any:
    """Blinka's I2C bus on a Pi (bus 1 via board.SCL/SDA; other buses via adafruit-extended-bus)."""
    try:
        # Blinka prints board-detection warnings off a Pi; the error below says what matters.
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            if hardware.i2c.bus == 1:
                import board
                import busio

                return busio.I2C(board.SCL, board.SDA)
            from adafruit_extended_bus import ExtendedI2C

            return ExtendedI2C(hardware.i2c.bus)
    except Exception as error:  # Blinka raises ImportError, RuntimeError, ValueError... off a Pi
        raise InputError(
            f"{hardware.source}: i2c.bus: expected I2C bus {hardware.i2c.bus} of a Raspberry Pi with I2C enabled "
            f"({error.__class__.__name__}: {error}); off the robot use --dry-run, --plant fake or --plant sim"
        ) from None


@dataclass(frozen=True)
class _Plant:
    """What the chosen plant gives the run: its bus and clock, camera frames and GPIO stand-ins."""

    bus: Any
    clock: Clock | None = None
    frame_source: Any = None
    pin_factory: Any = None
    on_start: Callable[[], None] | None = None
    sim: Any = None  # the SimPlant (--plant sim)
    chip: Any = None  # the fake PCA9685 (--plant fake)


def main(
    argv: list[str] | None = None, *, bus_factory: Callable[[Hardware], Any] | None = None, pin_factory: Any = None
) -> int:
    """The command line. ``bus_factory``/``pin_factory`` replace the hardware ones (tests)."""
    args = _parser().parse_args(argv)
    say = (lambda line: None) if args.quiet else (lambda line: print(line, flush=True))
    stop = threading.Event()
    caught: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        caught.append(signum)
        stop.set()

    try:
        robot, hardware = load_inputs(args.robot, args.hardware)
        _check_watchdog(args.watchdog, robot)
        if args.dry_run:
            _print_plan(robot, hardware, duration_s=args.duration)
            return 0
        args.log = _log_file(args.log, robot.id)
        _check_outputs(args)
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, on_signal)
            signal.signal(signal.SIGINT, on_signal)
        plant = _open_plant(args, robot, hardware, bus_factory=bus_factory, pin_factory=pin_factory, say=say)
        result = _run_on(plant, args, robot, hardware, stop=stop, say=say, argv=argv)
        print(result.summary_line(), flush=True)
        if caught:
            return 128 + caught[0]
        return 0
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except Stopped:
        print("stopped before the start", file=sys.stderr)
        return 128 + (caught[0] if caught else signal.SIGTERM)
    except WatchdogStop as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # stdout piped into `head`: nothing left to tell anyone
        sys.stderr.close()
        return 1
    except OSError as error:  # a full or failing disk under the log: the servos are already neutral and off
        where = f"--log {args.log}" if args.log is not None else "the run"
        part = Path(f"{args.log}.part") if args.log is not None else None
        kept = f"; the partial log is kept as {part}" if part is not None and part.exists() else ""
        print(f"error: {where}: {describe_os_error(error)} (servos neutral, then off){kept}", file=sys.stderr)
        return 1
    except Exception as error:  # the servos are already neutral and off (finally in the loop)
        traceback.print_exc()
        print(f"error: {error.__class__.__name__}: {error} (servos neutral, then off)", file=sys.stderr)
        return 1


def _check_watchdog(watchdog_s: float, robot: Robot) -> None:
    """Refuse a watchdog that does not outlast one control period (it would trip at once)."""
    period_s = 1.0 / robot.control_hz
    if watchdog_s <= period_s:
        raise InputError(
            f"--watchdog: expected more than one control period ({period_s:g} s at {robot.control_hz:g} Hz), "
            f"got {watchdog_s:g}"
        )


def _print_plan(robot: Robot, hardware: Hardware, *, duration_s: float) -> None:
    """--dry-run: print what the run would do, and that nothing was written."""
    for line in plan_lines(robot, hardware, duration_s=duration_s):
        print(line)
    print("dry run: both files are valid; nothing was written to the servos")


def _log_file(log: str | None, robot_id: str) -> str | None:
    """--log as a file name: a folder gets ROBOT-YYYYmmddTHHMMSSZ.mcap inside it."""
    if log is not None and Path(log).is_dir():  # one file per run: 10 runs per robot and terrain
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
        return str(Path(log) / f"{robot_id}-{stamp}.mcap")
    return log


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse output paths that cannot be written, an existing log, and sim-only options on other plants."""
    for option, value in (("--log", args.log), ("--bus-log", args.bus_log), ("--plot", args.plot)):
        if value is not None and not Path(value).resolve().parent.is_dir():
            raise InputError(f"{option}: expected a path in an existing directory, got {value}")
        if value is not None and not os.access(Path(value).resolve().parent, os.W_OK | os.X_OK):
            raise InputError(f"{option} {value}: the folder is not writable")
    if args.log is not None and Path(args.log).exists():
        raise InputError(
            f"--log {args.log}: exists; an earlier run's log is never overwritten (name a new file or a folder)"
        )
    if args.plot is not None and args.plant != "sim":
        raise InputError("--plot: only the sim plant has a trajectory to draw (use --plant sim)")
    if args.physics is not None and args.plant != "sim":
        raise InputError("--physics: only the sim plant simulates (use --plant sim)")


def _open_plant(
    args: argparse.Namespace,
    robot: Robot,
    hardware: Hardware,
    *,
    bus_factory: Callable[[Hardware], Any] | None,
    pin_factory: Any,
    say: Callable[[str], None],
) -> _Plant:
    """Open the --plant's bus (and simulation), mock GPIO off the robot, and the camera unless the plant has one."""
    camera_source = args.camera
    sim = chip = clock = frame_source = on_start = None
    if args.plant == "sim":
        sim = _sim_plant(args, robot, hardware, say=say)
        bus, clock, frame_source = sim.bus, sim.clock, sim.frame_source
    elif args.plant == "fake":
        from .fake_bus import fake_servo_hat

        bus, chip = fake_servo_hat(address=hardware.i2c.address)
    else:
        bus = bus_factory(hardware) if bus_factory is not None else _hardware_bus(hardware)
    if args.plant != "hardware" and pin_factory is None:
        from gpiozero.pins.mock import MockFactory, MockPWMPin

        pin_factory = MockFactory(pin_class=MockPWMPin)
    if args.wait_start and args.plant != "hardware":
        on_start = _button_presser(pin_factory, hardware.gpio.start_button_pin)
    if sim is None and camera_source != "none" and (args.plant == "hardware" or camera_source is not None):
        frame_source = _open_camera(hardware, camera_source)
    return _Plant(
        bus=bus, clock=clock, frame_source=frame_source, pin_factory=pin_factory, on_start=on_start, sim=sim, chip=chip
    )


def _sim_plant(args: argparse.Namespace, robot: Robot, hardware: Hardware, *, say: Callable[[str], None]) -> Any:
    """The software-in-the-loop plant (MuJoCo); a missing simulator or bad physics file is an InputError."""
    from .plant_sim import SimPlant  # the only path that imports MuJoCo and sim/

    try:
        physics = None
        if args.physics is not None:
            from .plant_sim import physics_settings

            try:
                physics = physics_settings(args.physics)
            except ValueError as error:  # sim.physics.robot_physics.PhysicsFileError: one line
                raise InputError(str(error)) from None
        return SimPlant(
            robot,
            hardware,
            duration_s=args.duration,
            terrain=args.terrain,
            seed=args.seed,
            camera=args.camera != "none",
            compare=not args.no_compare,
            plot_path=args.plot,
            progress=say,
            physics=physics,
        )
    except ImportError as error:  # a Pi installed with [pi] only
        raise InputError(f"--plant sim: expected the simulator (pip install '.[sim]'): {error}") from None
    except RuntimeError as error:  # mujoco refuses a bad MUJOCO_GL at import
        raise InputError(f"--plant sim: MuJoCo could not start ({error})") from None


def _button_presser(pin_factory: Any, button_pin: int | None) -> Callable[[], None]:
    """``on_start`` off the robot, where nobody is there to press the button: press it after 0.2 s."""

    def on_start() -> None:
        if button_pin is not None:
            threading.Timer(0.2, pin_factory.pin(button_pin).drive_low).start()

    return on_start


def _open_camera(hardware: Hardware, camera_source: str | None) -> Any:
    """The camera's frames (the hardware file's source, or --camera); a camera that fails is an InputError."""
    from .camera import CameraError, open_frame_source

    try:
        return open_frame_source(hardware.camera, source=camera_source)
    except CameraError as error:
        raise InputError(f"{hardware.source}: {error}" if camera_source is None else f"--camera: {error}") from None


def _run_on(
    plant: _Plant,
    args: argparse.Namespace,
    robot: Robot,
    hardware: Hardware,
    *,
    stop: threading.Event,
    say: Callable[[str], None],
    argv: list[str] | None,
) -> RunResult:
    """Run the session on the plant; then, however it ended, write the --bus-log and close the simulation."""
    try:
        return run(
            robot,
            hardware,
            bus=plant.bus,
            clock=plant.clock,
            duration_s=args.duration,
            frame_source=plant.frame_source,
            log_path=args.log,
            wait_start=args.wait_start,
            pin_factory=plant.pin_factory,
            stop=stop,
            watchdog_timeout_s=args.watchdog,
            neutral_hold_s=args.neutral_hold,
            image_hz=args.image_hz,
            metadata={"plant": args.plant, "argv": sys.argv[1:] if argv is None else list(argv)},
            progress=say,
            on_start=plant.on_start,
            plant=plant.sim,
        )
    finally:
        if args.bus_log is not None and args.plant in ("fake", "sim"):
            state = (plant.sim.chip if plant.sim is not None else plant.chip).state_dict()
            write_json_atomic(Path(args.bus_log), state, indent=1)
        if plant.sim is not None:
            plant.sim.close()


if __name__ == "__main__":
    sys.exit(main())
