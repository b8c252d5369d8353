"""Run an exported robot on the Raspberry Pi: ``sudo python firmware_pi/run.py robot.json``.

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

import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: firmware_pi/ is sys.path[0]; import from the checkout
    _ROOT = str(Path(__file__).resolve().parent.parent)
    if sys.path and Path(sys.path[0]).resolve() == Path(__file__).resolve().parent:
        sys.path[0] = _ROOT
    elif _ROOT not in sys.path:
        sys.path.insert(0, _ROOT)
    __package__ = "firmware_pi"  # noqa: A001 - lets the relative imports below work

import argparse
import contextlib
import dataclasses
import datetime as _dt
import io
import math
import shlex
import signal
import socket
import subprocess
import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from shared_cpg import Controller, Robot, RobotFileError, dumps_robot, load_robot
from shared_cpg.cli import OneLineParser
from shared_cpg.files import write_json_atomic
from shared_cpg.terrains import TERRAIN_KINDS

from .hardware import Hardware, HardwareFileError, check_robot_mapping, dumps_hardware, load_hardware
from .loop import Clock, LoopStats, TickRecord, WallClock, WatchdogStop, run_control_loop
from .servos import ServoBusError, open_servo_bank, pulse_for_angle

PLANTS = ("hardware", "fake", "sim")
REPO_ROOT = Path(__file__).resolve().parent.parent


class InputError(Exception):
    """Bad input found before anything moved: one line, exit code 2."""


@dataclass(frozen=True)
class RunResult:
    """What a run did: loop figures, the log written, and extra summary lines (plants)."""

    robot_id: str
    stats: LoopStats
    log_path: Path | None
    extra: tuple[str, ...] = ()
    plant_summary: dict[str, Any] = field(default_factory=dict)

    def summary_line(self) -> str:
        parts = [f"robot {self.robot_id}: {self.stats.line()}"]
        parts.extend(self.extra)
        if self.log_path is not None:
            parts.append(f"log {self.log_path}")
        return "; ".join(parts)


def git_version() -> str:
    """``git describe --always --dirty`` of the checkout, or "unknown" (installed copy, no git)."""
    try:
        out = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def load_inputs(robot_path: str | Path, hardware_path: str | Path) -> tuple[Robot, Hardware]:
    """Read and cross-check both files. Raises :class:`InputError` (one line) on any problem."""
    try:
        robot = load_robot(robot_path)
        if not Path(hardware_path).exists():
            command = f"sudo python -m calibration.servo --robot {shlex.quote(str(robot_path))} --hardware {shlex.quote(str(hardware_path))}"
            raise InputError(
                f"{hardware_path}: file: expected an existing hardware file (not found); create it by calibrating the "
                f"servos: {command} (docs/tracking.md, servo calibration)"
            )
        hardware = load_hardware(hardware_path)
        check_robot_mapping(hardware, [h.id for h in robot.body.hinges])
    except (RobotFileError, HardwareFileError) as error:
        raise InputError(str(error)) from None
    return robot, hardware


def plan_lines(robot: Robot, hardware: Hardware, *, duration_s: float) -> list[str]:
    """What a run would do: rate, ticks, and per hinge its channel, calibration and first pulse."""
    servos = check_robot_mapping(hardware, [h.id for h in robot.body.hinges])
    first = Controller(robot).tick(None)
    ticks = round(duration_s * robot.control_hz)
    lines = [
        f"robot {robot.id}: {len(servos)} hinges, {robot.control_hz:g} Hz control, {duration_s:g} s = {ticks} ticks",
        f"PCA9685 at 0x{hardware.i2c.address:02x} on I2C bus {hardware.i2c.bus}, {hardware.pwm_hz:g} Hz PWM, "
        f"slew limit {hardware.slew_rate_rad_s:g} rad/s",
        f"camera {hardware.camera.source!r} {hardware.camera.width_px}x{hardware.camera.height_px} "
        f"@ {hardware.camera.fps:g} fps, hfov {hardware.camera.hfov_deg:g} deg",
        "hinge  channel  centre_us  dir  us_per_rad  limits_us      first_target_rad  first_pulse_us",
    ]
    for servo, target in zip(servos, first, strict=True):
        lines.append(
            f"{servo.hinge:5d}  {servo.channel:7d}  {servo.centre_us:9.1f}  {servo.direction:+3d}  {servo.us_per_rad:10.1f}  "
            f"{servo.min_pulse_us:6.0f}-{servo.max_pulse_us:<6.0f}  {target:16.4f}  {pulse_for_angle(servo, target):14.1f}"
        )
    return lines


class _Gpio:
    """Start button and status LED through gpiozero (``pin_factory`` None = gpiozero's default)."""

    def __init__(self, hardware: Hardware, *, pin_factory: Any = None, need_button: bool):
        self.button = None
        self.led = None
        pins = hardware.gpio
        if need_button and pins.start_button_pin is None:
            raise InputError(
                f"{hardware.source}: gpio.start_button_pin: expected a pin number for --wait-start, got null"
            )
        if pins.start_button_pin is None and pins.status_led_pin is None:
            return
        try:
            from gpiozero import LED, Button

            if need_button:
                self.button = Button(pins.start_button_pin, pull_up=True, pin_factory=pin_factory)
            if pins.status_led_pin is not None:
                self.led = LED(pins.status_led_pin, pin_factory=pin_factory)
        except Exception as error:  # gpiozero raises its own hierarchy (BadPinFactory, PinInvalidPin, ...)
            self.close()
            raise InputError(
                f"{hardware.source}: gpio: expected usable GPIO pins ({error.__class__.__name__}: {error})"
            ) from None

    def waiting(self) -> None:
        if self.led is not None:
            self.led.blink(on_time=0.2, off_time=0.2)

    def running(self) -> None:
        if self.led is not None:
            self.led.on()

    def done(self) -> None:
        if self.led is not None:
            self.led.off()

    def wait_for_start(self, stop: threading.Event) -> bool:
        """Block until the button is pressed (True) or ``stop`` is set (False)."""
        if self.button is None:
            return True
        while not stop.is_set():
            if self.button.wait_for_press(timeout=0.1):
                return True
        return False

    def close(self) -> None:
        for device in (self.button, self.led):
            if device is not None:
                device.close()


def run(
    robot: Robot,
    hardware: Hardware,
    *,
    bus: Any,
    clock: Clock | None = None,
    duration_s: float = 24.0,
    frame_source: Any = None,
    steering: Any = None,
    log_path: str | Path | None = None,
    wait_start: bool = False,
    pin_factory: Any = None,
    stop: threading.Event | None = None,
    watchdog_timeout_s: float = 0.5,
    neutral_hold_s: float = 0.5,
    image_hz: float = 2.0,
    metadata: dict[str, Any] | None = None,
    on_tick: Callable[[TickRecord], None] | None = None,
    progress: Callable[[str], None] | None = None,
    on_start: Callable[[], None] | None = None,
    plant: Any = None,
) -> RunResult:
    """Run ``robot`` on the servos behind ``bus`` (everything hardware-facing is injected).

    Args:
        robot: the robot to run.
        hardware: its hardware file (already validated).
        bus: an I2C bus object (``busio.I2C`` or :class:`firmware_pi.fake_bus.FakeI2CBus`).
        clock: the loop's clock; None = :class:`firmware_pi.loop.WallClock`.
        duration_s: run length in seconds.
        frame_source: camera frames (:mod:`firmware_pi.camera`); None = no camera, no steering.
        steering: an already running steering object (simulated plant); overrides ``frame_source``.
        log_path: MCAP file to write; None = no log.
        wait_start: wait for the start button before the first tick.
        pin_factory: gpiozero pin factory (``MockFactory`` in tests); None = gpiozero's choice.
        stop: set it to end the run early (signal handlers do).
        watchdog_timeout_s: stall time after which the outputs go off.
        neutral_hold_s: neutral pose hold time before PWM off.
        image_hz: camera JPEGs per second in the log (0: none).
        metadata: extra fields for the log's "run" metadata record.
        on_tick: called after every tick.
        progress: receives human-readable progress lines.
        on_start: called when the run starts waiting for the button (fake plants press it).
        plant: a simulated plant (:mod:`firmware_pi.plant_sim`); its ``attach_log(log, at)`` is
            called when the log opens and its ``summary()`` (a dict, stored in the log as the
            "plant" metadata record) when the run ends.

    Raises:
        InputError: a problem found before any servo moved (missing I2C device, bad GPIO).
        WatchdogStop: the loop stalled; the outputs are off.
    """
    clock = clock or WallClock()
    stop = stop or threading.Event()
    say = progress or (lambda line: None)
    servos = check_robot_mapping(hardware, [h.id for h in robot.body.hinges])
    hinge_ids = [s.hinge for s in servos]
    channels = [s.channel for s in servos]

    log = None
    if log_path is not None:
        from mcap_log import McapLog

        log = McapLog(log_path)
    started = False
    gpio: _Gpio | None = None
    camera_thread = None
    try:
        try:
            bank = open_servo_bank(bus, hardware, servos)
        except ServoBusError as error:
            raise InputError(str(error)) from None
        gpio = _Gpio(hardware, pin_factory=pin_factory, need_button=wait_start)
        started = True

        def at(t_s: float) -> int:
            return clock.epoch_ns(t_s)

        def event(level: str, message: str, t_s: float) -> None:
            say(message)
            if log is not None:
                log.text(message, time_ns=at(t_s), level=level)

        if log is not None:
            log.metadata(
                "run",
                {
                    "robot_id": robot.id,
                    "robot_json": dumps_robot(robot),
                    "hardware_file": hardware.source,
                    "hardware_json": dumps_hardware(hardware),
                    "git_version": git_version(),
                    "duration_s": duration_s,
                    "control_hz": robot.control_hz,
                    "hinge_ids": hinge_ids,
                    "channels": channels,
                    "pwm_hz_actual": bank.frequency_hz,
                    "host": socket.gethostname(),
                    "start_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                    **(metadata or {}),
                },
            )

        if plant is not None and log is not None:
            plant.attach_log(log, at)

        if steering is None and frame_source is not None:
            from .camera import CameraSteering, RedTargetDetector, encode_jpeg, frame_info

            last_image = [-math.inf]

            def on_detection(detection: Any, frame: Any) -> None:
                if log is None:
                    return
                log.log(
                    "/camera/detection",
                    {"time_s": detection.time_s, **frame_info(detection)},
                    time_ns=at(detection.time_s),
                )
                if image_hz > 0 and detection.time_s - last_image[0] >= 1.0 / image_hz:
                    last_image[0] = detection.time_s
                    log.image("/camera/image", time_ns=at(detection.time_s), data=encode_jpeg(frame))

            camera_thread = CameraSteering(
                frame_source,
                RedTargetDetector(hardware.camera),
                clock=clock.now,
                max_age_s=hardware.camera.max_age_s,
                on_detection=on_detection,
            ).start()
            steering = camera_thread
        elif steering is None:
            event("WARNING", "no camera: running without steering", clock.now())

        if wait_start:
            say("waiting for the start button")
            gpio.waiting()
            if on_start is not None:
                on_start()
            if not gpio.wait_for_start(stop):
                raise _Stopped()
        gpio.running()
        if log is not None:
            log.text(f"start: robot {robot.id}, {duration_s:g} s", time_ns=at(clock.now()))
        next_progress = [0.0]

        def tick(record: TickRecord) -> None:
            if log is not None:
                t_ns = at(clock.now())
                log.log(
                    "/joints",
                    {
                        "tick": record.tick,
                        "t_s": record.time_s,
                        "hinges": hinge_ids,
                        "targets_rad": list(record.targets_rad),
                        "commanded_rad": list(record.commanded_rad),
                    },
                    time_ns=t_ns,
                )
                log.log(
                    "/pulses",
                    {"tick": record.tick, "channels": channels, "pulse_us": list(record.pulses_us)},
                    time_ns=t_ns,
                )
                log.log(
                    "/steering",
                    {"tick": record.tick, "seen": record.theta_rad is not None, "theta_rad": record.theta_rad},
                    time_ns=t_ns,
                )
                log.log(
                    "/loop",
                    {
                        "tick": record.tick,
                        "lateness_ms": 1e3 * record.lateness_s,
                        "compute_ms": 1e3 * record.compute_s,
                        "missed": record.missed,
                    },
                    time_ns=t_ns,
                )
            if record.time_s >= next_progress[0]:
                next_progress[0] += 1.0
                theta = "none" if record.theta_rad is None else f"{math.degrees(record.theta_rad):+.1f} deg"
                say(
                    f"t {record.time_s:5.1f} s  tick {record.tick:4d}  theta {theta:>10}  late {1e3 * record.lateness_s:.2f} ms"
                )
            if on_tick is not None:
                on_tick(record)

        try:
            stats = run_control_loop(
                robot,
                hardware,
                bank,
                clock=clock,
                duration_s=duration_s,
                steering=steering,
                stop=stop,
                watchdog_timeout_s=watchdog_timeout_s,
                neutral_hold_s=neutral_hold_s,
                on_tick=tick,
                on_event=event,
            )
        finally:
            gpio.done()
        if log is not None:
            log.metadata("summary", {"line": stats.line(), **dataclasses.asdict(stats)})
        plant_summary = plant.summary() if plant is not None else {}
        if log is not None and plant_summary:
            log.metadata("plant", plant_summary)
        extra = tuple(plant_summary.get("lines", ())) if plant_summary else ()
        if camera_thread is not None:
            camera_line = f"camera {camera_thread.frames} frames, target in {camera_thread.frames_with_target}"
            if camera_thread.error:
                camera_line += f", camera failed: {camera_thread.error}"
                event("ERROR", f"camera failed: {camera_thread.error}", clock.now())
            elif camera_thread.ended:
                camera_line += ", the camera source ended before the run"
            extra = (camera_line, *extra)
        return RunResult(robot.id, stats, Path(log_path) if log_path is not None else None, extra, plant_summary)
    finally:
        if camera_thread is not None:
            camera_thread.stop()
        elif frame_source is not None:
            frame_source.close()
        if gpio is not None:
            gpio.close()
        if log is not None:
            log.close() if started else log.abandon()


class _Stopped(Exception):
    """A signal arrived while waiting for the start button."""


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="firmware_pi/run.py",
        description="Run an exported robot's CPG brain on the Raspberry Pi's servos, steered by its camera.",
        epilog=(
            "examples:\n"
            "  sudo python firmware_pi/run.py best.robot.json --hardware hardware.json --log run.mcap --wait-start\n"
            "  python firmware_pi/run.py best.robot.json --hardware hardware.json --dry-run\n"
            "  python firmware_pi/run.py best.robot.json --hardware hardware.json --plant sim --log sil.mcap\n"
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
        type=float,
        default=24.0,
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
        type=float,
        default=2.0,
        metavar="HZ",
        help="camera JPEGs per second in the log, 0 for none (default: %(default)s)",
    )
    p.add_argument(
        "--bus-log",
        metavar="PATH.json",
        help="fake/sim plants: write the fake PCA9685's registers and write log here at the end",
    )
    p.add_argument(
        "--terrain", choices=TERRAIN_KINDS, default="flat", help="sim plant: the ground (default: %(default)s)"
    )
    p.add_argument("--seed", type=int, default=0, help="sim plant: terrain seed (default: %(default)s)")
    p.add_argument(
        "--plot",
        metavar="PATH.png",
        help="sim plant: draw the run's path beside sim.evaluate's (pose steering), with the targets",
    )
    p.add_argument(
        "--no-compare", action="store_true", help="sim plant: skip the sim.evaluate --protocol physical comparison"
    )
    p.add_argument(
        "--watchdog",
        type=float,
        default=0.5,
        metavar="S",
        help="turn outputs off if the loop stalls this long (default: %(default)s)",
    )
    p.add_argument(
        "--neutral-hold",
        type=float,
        default=0.5,
        metavar="S",
        help="hold the neutral pose this long before PWM off (default: %(default)s)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="print only the summary line")
    return p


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
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise InputError(f"--duration: expected a positive number of seconds, got {args.duration}")
        robot, hardware = load_inputs(args.robot, args.hardware)
        if args.dry_run:
            for line in plan_lines(robot, hardware, duration_s=args.duration):
                print(line)
            print("dry run: both files are valid; nothing was written to the servos")
            return 0
        if args.log is not None and Path(args.log).is_dir():  # one file per run: 10 runs per robot and terrain
            stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
            args.log = str(Path(args.log) / f"{robot.id}-{stamp}.mcap")
        for option, value in (("--log", args.log), ("--bus-log", args.bus_log), ("--plot", args.plot)):
            if value is not None and not Path(value).resolve().parent.is_dir():
                raise InputError(f"{option}: expected a path in an existing directory, got {value}")
        if args.plot is not None and args.plant != "sim":
            raise InputError("--plot: only the sim plant has a trajectory to draw (use --plant sim)")
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, on_signal)
            signal.signal(signal.SIGINT, on_signal)

        camera_source = args.camera if args.camera is not None else None
        plant = None
        clock: Clock | None = None
        frame_source = None
        on_start = None
        if args.plant == "sim":
            from .plant_sim import SimPlant  # the only path that imports MuJoCo and sim/

            try:
                plant = SimPlant(
                    robot,
                    hardware,
                    duration_s=args.duration,
                    terrain=args.terrain,
                    seed=args.seed,
                    camera=camera_source != "none",
                    compare=not args.no_compare,
                    plot_path=args.plot,
                    progress=say,
                )
            except ImportError as error:  # a Pi installed with [pi] only
                raise InputError(f"--plant sim: expected the simulator (pip install '.[sim]'): {error}") from None
            except RuntimeError as error:  # mujoco refuses a bad MUJOCO_GL at import
                raise InputError(f"--plant sim: MuJoCo could not start ({error})") from None
            bus, clock, frame_source = plant.bus, plant.clock, plant.frame_source
        elif args.plant == "fake":
            from .fake_bus import fake_servo_hat

            bus, chip = fake_servo_hat(address=hardware.i2c.address)
        else:
            bus = bus_factory(hardware) if bus_factory is not None else _hardware_bus(hardware)
        if args.plant != "hardware" and pin_factory is None:
            from gpiozero.pins.mock import MockFactory, MockPWMPin

            pin_factory = MockFactory(pin_class=MockPWMPin)
        if args.wait_start and args.plant != "hardware":
            button_pin = hardware.gpio.start_button_pin

            def on_start() -> None:  # nobody is there to press it: press it after 0.2 s
                if button_pin is not None:
                    threading.Timer(0.2, pin_factory.pin(button_pin).drive_low).start()

        if plant is None and camera_source != "none" and (args.plant == "hardware" or camera_source is not None):
            from .camera import CameraError, open_frame_source

            try:
                frame_source = open_frame_source(hardware.camera, source=camera_source)
            except CameraError as error:
                raise InputError(
                    f"{hardware.source}: {error}" if camera_source is None else f"--camera: {error}"
                ) from None

        try:
            result = run(
                robot,
                hardware,
                bus=bus,
                clock=clock,
                duration_s=args.duration,
                frame_source=frame_source,
                log_path=args.log,
                wait_start=args.wait_start,
                pin_factory=pin_factory,
                stop=stop,
                watchdog_timeout_s=args.watchdog,
                neutral_hold_s=args.neutral_hold,
                image_hz=args.image_hz,
                metadata={"plant": args.plant, "argv": sys.argv[1:] if argv is None else list(argv)},
                progress=say,
                on_start=on_start,
                plant=plant,
            )
        finally:
            if args.bus_log is not None and args.plant in ("fake", "sim"):
                state = (plant.chip if plant is not None else chip).state_dict()
                write_json_atomic(Path(args.bus_log), state, indent=1)
            if plant is not None:
                plant.close()
        print(result.summary_line(), flush=True)
        if caught:
            return 128 + caught[0]
        return 0
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except _Stopped:
        print("stopped before the start", file=sys.stderr)
        return 128 + (caught[0] if caught else signal.SIGTERM)
    except WatchdogStop as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # stdout piped into `head`: nothing left to tell anyone
        sys.stderr.close()
        return 1
    except Exception as error:  # the servos are already neutral and off (finally in the loop)
        traceback.print_exc()
        print(f"error: {error.__class__.__name__}: {error} (servos neutral, then off)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
