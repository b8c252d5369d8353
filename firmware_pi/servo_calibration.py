"""Servo calibration from the terminal: centre trim, direction and limits, channel by channel.

    sudo python -m calibration.servo --hardware hardware.json [--robot robot.json]

Steps through the hardware file's servos one at a time, driving each through the firmware's own
servo code (``firmware_pi.servos`` on the Adafruit PCA9685 driver), so what is calibrated here is
exactly what ``firmware_pi/run.py`` will command. Commands (one per line, Enter to send):

    + [US] / - [US]   trim the centre pulse (default step 10 us) and move there
    > [US] / < [US]   jog the test pulse up / down without changing the calibration
    min / max         keep the test pulse as this servo's lower / upper limit
    d                 flip the direction (a positive joint angle needs a longer pulse, or shorter)
    a DEG             go to a joint angle through the calibration (clamped to the limits)
    c                 back to the centre
    n / p             next / previous servo
    w                 write the hardware file and quit;  q  quit without writing;  ?  help

Limits must stay within 500-2500 us around the centre (the hardware file's rules). On quit,
every servo goes to its centre and then limp (PWM off). The file is written atomically and
validated by the firmware's reader before it replaces the old one. With no hardware file yet,
``--robot`` starts from an uncalibrated one (hinge k on channel k). ``--fake-bus`` runs against
the register-level fake PCA9685 (to try the tool off the robot).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from firmware_pi.hardware import FORMAT as HARDWARE_FORMAT
from firmware_pi.hardware import (
    PULSE_RANGE_US,
    Hardware,
    HardwareFileError,
    ServoCalibration,
    default_hardware,
    hardware_from_dict,
    hardware_to_dict,
    load_hardware,
    save_hardware,
)
from firmware_pi.servos import ServoBank, ServoBusError, open_servo_bank, pulse_for_angle
from shared_cpg.cli import OneLineParser, number, output_file
from shared_cpg.outputs import json_of_format

HELP = __doc__.split("Commands (one per line, Enter to send):")[1].split("\n\n")[1]


class _Session:
    """The calibration being edited and the servo bank it drives."""

    def __init__(self, hardware: Hardware, bank: ServoBank, *, step_us: float, say: Callable[[str], None]):
        self.hardware = hardware
        self.servos = list(hardware.servos)
        self.bank = bank
        self.step_us = step_us
        self.say = say
        self.index = 0
        self.pulse_us = self.servos[0].centre_us

    @property
    def servo(self) -> ServoCalibration:
        return self.servos[self.index]

    def status(self) -> str:
        s = self.servo
        return (
            f"[{self.index + 1}/{len(self.servos)}] hinge {s.hinge} on channel {s.channel}: centre {s.centre_us:.0f} us, "
            f"direction {s.direction:+d}, limits {s.min_pulse_us:.0f}-{s.max_pulse_us:.0f} us, now {self.pulse_us:.0f} us"
        )

    def move(self, pulse_us: float) -> None:
        self.pulse_us = self.bank.write_pulse(self.servo.channel, pulse_us)

    def select(self, index: int) -> None:
        self.index = index % len(self.servos)
        self.move(self.servo.centre_us)

    def update(self, **changes: Any) -> str | None:
        """Apply calibration changes if the result is a valid servo; else say why not."""
        candidate = replace(self.servo, **changes)
        low, high = PULSE_RANGE_US
        if not low <= candidate.min_pulse_us < candidate.max_pulse_us <= high:
            return f"limits must satisfy {low:.0f} <= min < max <= {high:.0f} us"
        if not candidate.min_pulse_us <= candidate.centre_us <= candidate.max_pulse_us:
            return f"the centre {candidate.centre_us:.0f} us must lie within the limits {candidate.min_pulse_us:.0f}-{candidate.max_pulse_us:.0f} us"
        self.servos[self.index] = candidate
        return None

    def amount(self, arg: str) -> float:
        return float(arg) if arg else self.step_us

    def handle(self, line: str) -> str | None:
        """Run one command; returns "write" or "quit" to end the session."""
        command, _, arg = line.strip().partition(" ")
        arg = arg.strip()
        if command and command[0] in "+-<>" and len(command) > 1 and not arg:
            command, arg = command[0], command[1:]
        try:
            if command in ("+", "-"):
                sign = 1 if command == "+" else -1
                problem = self.update(centre_us=self.servo.centre_us + sign * self.amount(arg))
                if problem is None:
                    self.move(self.servo.centre_us)
            elif command in (">", "<"):
                self.move(self.pulse_us + (1 if command == ">" else -1) * self.amount(arg))
                problem = None
            elif command in ("min", "max"):
                problem = self.update(**{f"{command}_pulse_us": self.pulse_us})
            elif command == "d":
                problem = self.update(direction=-self.servo.direction)
            elif command == "a":
                self.move(pulse_for_angle(self.servo, math.radians(float(arg))))
                problem = None
            elif command == "c":
                self.move(self.servo.centre_us)
                problem = None
            elif command in ("n", "p"):
                self.select(self.index + (1 if command == "n" else -1))
                problem = None
            elif command == "w":
                return "write"
            elif command == "q":
                return "quit"
            elif command in ("?", "h", "help", ""):
                self.say(HELP)
                return None
            else:
                problem = f"unknown command {command!r}; ? lists the commands"
        except ValueError:
            problem = f"expected a number after {command!r}, got {arg!r}"
        self.say(f"  ! {problem}" if problem else self.status())
        return None

    def result(self) -> Hardware:
        return replace(self.hardware, servos=tuple(self.servos))


def _pi_bus(hardware: Hardware) -> Any:
    """Blinka's I2C bus (lazy: it only works on a Pi)."""
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            import board
            import busio

            return busio.I2C(board.SCL, board.SDA)
    except Exception as error:  # Blinka raises ImportError, RuntimeError, ValueError... off a Pi
        raise ServoBusError(
            f"{hardware.source}: i2c.bus: expected the I2C bus of a Raspberry Pi with I2C enabled "
            f"({error.__class__.__name__}); off the robot use --fake-bus"
        ) from None


def _parser() -> OneLineParser:
    """The command line of ``python -m calibration.servo``."""
    parser = OneLineParser(
        prog="python -m calibration.servo",
        description="Calibrate each servo's centre, direction and limits from the terminal; writes the hardware file.",
        epilog="Commands:\n" + HELP,
    )
    parser.add_argument(
        "--hardware", required=True, help="hardware file to calibrate (created with --robot if missing)"
    )
    parser.add_argument(
        "--robot", help="robot.json: start a new hardware file for its hinges if --hardware does not exist"
    )
    parser.add_argument(
        "--out",
        type=output_file("a hardware file", json_of_format(HARDWARE_FORMAT)),
        help="where to write the result (default: the --hardware file)",
    )
    parser.add_argument(
        "--step",
        type=number(0.0, 500.0, low_open=True),
        default=10.0,
        help="default trim/jog step in microseconds (default 10)",
    )
    parser.add_argument(
        "--fake-bus", action="store_true", help="drive the register-level fake PCA9685 instead of the Pi's I2C bus"
    )
    return parser


def _open(args: argparse.Namespace, path: Path, bus: Any) -> tuple[Hardware, ServoBank]:
    """The hardware file to edit (or a new one for ``--robot``) and its servo bank on ``bus``."""
    if path.exists() or not args.robot:
        hardware = load_hardware(path)
    else:
        from shared_cpg import load_robot

        robot = load_robot(args.robot)
        hardware = replace(default_hardware([h.id for h in robot.body.hinges]), source=str(path))
    if not hardware.servos:
        raise HardwareFileError(str(path), "servos", "expected at least one servo to calibrate")
    if bus is None:
        if args.fake_bus:
            from firmware_pi.fake_bus import fake_servo_hat

            bus, _ = fake_servo_hat(address=hardware.i2c.address)
        else:
            bus = _pi_bus(hardware)
    return hardware, open_servo_bank(bus, hardware, hardware.servos)


def _command_loop(session: _Session, read_line: Callable[[str], str]) -> str:
    """Read and run commands until write, quit or end of input; then every servo to its centre, then limp."""
    hardware, bank = session.hardware, session.bank
    outcome = "quit"
    try:
        print(
            f"calibration.servo: {len(hardware.servos)} servos on the PCA9685 at 0x{hardware.i2c.address:02x}; ? for help"
        )
        session.select(0)
        print(session.status())
        while True:
            try:
                line = read_line("> ")
            except EOFError:
                print("calibration.servo: end of input; quitting without writing")
                break
            outcome = session.handle(line) or ""
            if outcome in ("write", "quit"):
                break
    finally:  # neutral at the (new) centres, then limp
        for servo in session.servos:
            bank.write_pulse(servo.channel, servo.centre_us)
        bank.off([servo.channel for servo in session.servos])
    return outcome


def main(argv: list[str] | None = None, *, bus: Any = None, read_line: Callable[[str], str] = input) -> int:
    """Run the calibration. ``bus`` injects an I2C bus (tests); ``read_line`` reads a command."""
    args = _parser().parse_args(argv)
    path = Path(args.hardware)
    out = Path(args.out or args.hardware)
    try:
        hardware, bank = _open(args, path, bus)
    except (HardwareFileError, ServoBusError, ValueError) as error:
        print(error, file=sys.stderr)
        return 2

    session = _Session(hardware, bank, step_us=args.step, say=print)
    if _command_loop(session, read_line) != "write":
        print(f"calibration.servo: {out} not written")
        return 0
    result = session.result()
    hardware_from_dict(hardware_to_dict(result), source=str(out))  # the firmware's reader must accept it
    save_hardware(result, out)
    print(f"calibration.servo: wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
