"""One run of a robot on the servos: the session behind ``python -m firmware_pi.run``.

Everything hardware-facing is passed in (the I2C bus, the clock, the camera's frames, the
gpiozero pin factory, a simulated plant), so the same :func:`run` drives the real servo HAT,
the fake bus and the software-in-the-loop plant. The session validates the wiring against the
robot, opens the servo bank (a missing PCA9685 is an :class:`InputError`: nothing moved), starts
camera steering, waits for the start button if asked, runs the control loop
(:mod:`firmware_pi.loop`) and logs every tick to MCAP (:mod:`mcap_log`; without a log path, to
:class:`mcap_log.NullLog`). Whatever happens, the loop leaves the servos neutral and then off.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import math
import shlex
import socket
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared_cpg import Controller, Robot, RobotFileError, dumps_robot, load_robot
from shared_cpg.protocol import PHYSICAL_PROTOCOL
from shared_cpg.provenance import git_version

from .hardware import Hardware, HardwareFileError, ServoCalibration, check_robot_mapping, dumps_hardware, load_hardware
from .loop import Clock, LoopStats, TickRecord, WallClock, run_control_loop
from .servos import ServoBank, ServoBusError, open_servo_bank, pulse_for_angle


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


@dataclass(frozen=True)
class _RunLog:
    """Where a run's records go: the log (stamped with the clock's wall time) and progress lines."""

    log: Any
    clock: Clock
    say: Callable[[str], None]

    def at(self, t_s: float) -> int:
        """The log time (UTC nanoseconds) of loop time ``t_s``."""
        return self.clock.epoch_ns(t_s)

    def event(self, level: str, message: str, t_s: float) -> None:
        """A notable event: a progress line and a text record in the log."""
        self.say(message)
        self.log.text(message, time_ns=self.at(t_s), level=level)


class _Opened:
    """What a run opened and must release whatever happens: the log, the GPIO pins, the camera."""

    def __init__(self, log: Any, frame_source: Any):
        self.log = log
        self.frame_source = frame_source
        self.gpio: _Gpio | None = None
        self.camera: Any = None
        self.started = False

    def close(self) -> None:
        """Stop the camera (or close the unused frame source), free the pins, keep or drop the log."""
        if self.camera is not None:
            self.camera.stop()
        elif self.frame_source is not None:
            self.frame_source.close()
        if self.gpio is not None:
            self.gpio.close()
        self.log.close() if self.started else self.log.abandon()


def run(
    robot: Robot,
    hardware: Hardware,
    *,
    bus: Any,
    clock: Clock | None = None,
    duration_s: float = PHYSICAL_PROTOCOL.duration_s,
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
    servos = check_robot_mapping(hardware, [h.id for h in robot.body.hinges])
    opened = _Opened(_open_log(log_path), frame_source)
    run_log = _RunLog(opened.log, clock, progress or (lambda line: None))
    try:
        bank, gpio = _open_outputs(opened, bus, hardware, servos, pin_factory=pin_factory, wait_start=wait_start)
        opened.log.metadata("run", _run_metadata(robot, hardware, servos, bank, duration_s, metadata))
        if plant is not None:
            plant.attach_log(opened.log, run_log.at)
        steering = _steering(opened, run_log, hardware, steering, image_hz=image_hz, log_images=log_path is not None)
        with _running(gpio, run_log, robot, duration_s=duration_s, wait_start=wait_start, stop=stop, on_start=on_start):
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
                on_tick=_tick_logger(run_log, servos, on_tick),
                on_event=run_log.event,
            )
        return _result(run_log, robot, stats, log_path, plant=plant, camera=opened.camera)
    finally:
        opened.close()


def _open_log(log_path: str | Path | None) -> Any:
    """The run's MCAP log at ``log_path``, or a log that keeps nothing when there is none."""
    if log_path is not None:
        from mcap_log import McapLog

        return McapLog(log_path)
    from mcap_log import NullLog

    return NullLog()


def _open_outputs(
    opened: _Opened,
    bus: Any,
    hardware: Hardware,
    servos: tuple[ServoCalibration, ...],
    *,
    pin_factory: Any,
    wait_start: bool,
) -> tuple[ServoBank, _Gpio]:
    """Open the servo bank and the GPIO pins; a missing PCA9685 is an :class:`InputError`."""
    try:
        bank = open_servo_bank(bus, hardware, servos)
    except ServoBusError as error:
        raise InputError(str(error)) from None
    opened.gpio = gpio = _Gpio(hardware, pin_factory=pin_factory, need_button=wait_start)
    opened.started = True
    return bank, gpio


def _run_metadata(
    robot: Robot,
    hardware: Hardware,
    servos: tuple[ServoCalibration, ...],
    bank: ServoBank,
    duration_s: float,
    metadata: dict[str, Any] | None,
) -> dict[str, Any]:
    """The log's "run" record: robot, hardware, wiring, and where and when it ran (plus ``metadata``)."""
    return {
        "robot_id": robot.id,
        "robot_json": dumps_robot(robot),
        "hardware_file": hardware.source,
        "hardware_json": dumps_hardware(hardware),
        "git_version": git_version(),
        "duration_s": duration_s,
        "control_hz": robot.control_hz,
        "hinge_ids": [s.hinge for s in servos],
        "channels": [s.channel for s in servos],
        "pwm_hz_actual": bank.frequency_hz,
        "host": socket.gethostname(),
        "start_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        **(metadata or {}),
    }


def _steering(
    opened: _Opened, run_log: _RunLog, hardware: Hardware, steering: Any, *, image_hz: float, log_images: bool
) -> Any:
    """The run's steering: ``steering`` if given, else camera steering on the frame source, else None (warned)."""
    if steering is not None:
        return steering
    if opened.frame_source is None:
        run_log.event("WARNING", "no camera: running without steering", run_log.clock.now())
        return None
    from .camera import CameraSteering, RedTargetDetector, encode_jpeg, frame_info

    log, at = run_log.log, run_log.at
    last_image = [-math.inf]

    def on_detection(detection: Any, frame: Any) -> None:
        log.log(
            "/camera/detection",
            {"time_s": detection.time_s, **frame_info(detection)},
            time_ns=at(detection.time_s),
        )
        if image_hz > 0 and detection.time_s - last_image[0] >= 1.0 / image_hz:
            last_image[0] = detection.time_s
            log.image("/camera/image", time_ns=at(detection.time_s), data=encode_jpeg(frame))

    opened.camera = CameraSteering(
        opened.frame_source,
        RedTargetDetector(hardware.camera),
        clock=run_log.clock.now,
        max_age_s=hardware.camera.max_age_s,
        on_detection=on_detection if log_images else None,
    ).start()
    return opened.camera


@contextlib.contextmanager
def _running(
    gpio: _Gpio,
    run_log: _RunLog,
    robot: Robot,
    *,
    duration_s: float,
    wait_start: bool,
    stop: threading.Event,
    on_start: Callable[[], None] | None,
) -> Iterator[None]:
    """Wait for the button if asked (:class:`Stopped` on ``stop``), LED on, log the start; LED off after the block."""
    if wait_start:
        run_log.say("waiting for the start button")
        gpio.waiting()
        if on_start is not None:
            on_start()
        if not gpio.wait_for_start(stop):
            raise Stopped()
    gpio.running()
    run_log.log.text(f"start: robot {robot.id}, {duration_s:g} s", time_ns=run_log.at(run_log.clock.now()))
    try:
        yield
    finally:
        gpio.done()


def _tick_logger(
    run_log: _RunLog, servos: tuple[ServoCalibration, ...], on_tick: Callable[[TickRecord], None] | None
) -> Callable[[TickRecord], None]:
    """The loop's ``on_tick``: log every tick, say a progress line each second, then call ``on_tick``."""
    hinge_ids = [s.hinge for s in servos]
    channels = [s.channel for s in servos]
    next_progress = [0.0]

    def tick(record: TickRecord) -> None:
        _log_tick(run_log.log, record, run_log.at(run_log.clock.now()), hinge_ids=hinge_ids, channels=channels)
        if record.time_s >= next_progress[0]:
            next_progress[0] += 1.0
            theta = "none" if record.theta_rad is None else f"{math.degrees(record.theta_rad):+.1f} deg"
            run_log.say(
                f"t {record.time_s:5.1f} s  tick {record.tick:4d}  theta {theta:>10}  late {1e3 * record.lateness_s:.2f} ms"
            )
        if on_tick is not None:
            on_tick(record)

    return tick


def _log_tick(log: Any, record: TickRecord, t_ns: int, *, hinge_ids: list[int], channels: list[int]) -> None:
    """One tick in the log: joint targets, pulses, steering and loop timing, one topic each."""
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


def _result(
    run_log: _RunLog, robot: Robot, stats: LoopStats, log_path: str | Path | None, *, plant: Any, camera: Any
) -> RunResult:
    """Log the loop's and the plant's summaries and gather the run's :class:`RunResult`."""
    run_log.log.metadata("summary", {"line": stats.line(), **dataclasses.asdict(stats)})
    plant_summary = plant.summary() if plant is not None else {}
    if plant_summary:
        run_log.log.metadata("plant", plant_summary)
    extra = tuple(plant_summary.get("lines", ())) if plant_summary else ()
    if camera is not None:
        extra = (_camera_line(run_log, camera), *extra)
    return RunResult(robot.id, stats, Path(log_path) if log_path is not None else None, extra, plant_summary)


def _camera_line(run_log: _RunLog, camera: Any) -> str:
    """The summary's camera line: frames, frames with the target, and a failure (also logged) or early end."""
    line = f"camera {camera.frames} frames, target in {camera.frames_with_target}"
    if camera.error:
        line += f", camera failed: {camera.error}"
        run_log.event("ERROR", f"camera failed: {camera.error}", run_log.clock.now())
    elif camera.ended:
        line += ", the camera source ended before the run"
    return line


class Stopped(Exception):
    """A signal arrived while waiting for the start button."""
