"""Servo outputs: calibrated joint angles -> PCA9685 pulses, slew limiting, and a watchdog.

Mapping (SPEC 9, ``docs/hardware-json.md``)::

    pulse_us = centre_us + direction * us_per_rad * angle_rad,  clamped to [min_pulse_us, max_pulse_us]

The clamp uses the calibrated limits of the hardware file whatever the robot file asks for: the
hardware file knows where this servo would hit its own body. The PCA9685 divides each PWM
period into 4096 counts; a pulse is written as the OFF count (ON at 0) through the Adafruit
driver's 16-bit ``duty_cycle``, computed from the chip's *actual* frequency (read back from
its prescaler), so the written pulse is within half a PWM step (about 2.4 us at 50 Hz) of the
requested one.

Threads: the Adafruit register library shares one module-wide buffer between all register
accesses, so it is not thread-safe. :class:`ServoBank` serialises every access with its own
lock; the :class:`Watchdog` thread goes through the same lock.

The I2C bus is injected (``busio.I2C`` on the Pi, :class:`firmware_pi.fake_bus.FakeI2CBus` in
tests and in software in the loop); nothing here opens hardware by itself.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from .hardware import PULSE_RANGE_US, Hardware, ServoCalibration

COUNTS = 4096


class ServoBusError(RuntimeError):
    """The servo controller cannot be reached or set up; the message is one line."""


def pulse_for_angle(servo: ServoCalibration, angle_rad: float) -> float:
    """The calibrated pulse (us) for a joint angle, clamped to the servo's calibrated limits."""
    pulse = servo.centre_us + servo.direction * servo.us_per_rad * angle_rad
    return min(max(pulse, servo.min_pulse_us), servo.max_pulse_us)


def angle_for_pulse(servo: ServoCalibration, pulse_us: float) -> float:
    """The joint angle (rad) a pulse stands for: the inverse of :func:`pulse_for_angle`'s map."""
    return (pulse_us - servo.centre_us) / (servo.direction * servo.us_per_rad)


def counts_for_pulse(pulse_us: float, *, frequency_hz: float) -> int:
    """The PCA9685 OFF count (0..4095) whose high time is nearest ``pulse_us``."""
    counts = round(pulse_us * 1e-6 * frequency_hz * COUNTS)
    return min(max(counts, 1), COUNTS - 1)


def pulse_for_counts(counts: int, *, frequency_hz: float) -> float:
    return counts * 1e6 / (frequency_hz * COUNTS)


def pwm_step_us(frequency_hz: float) -> float:
    """One PCA9685 count in microseconds (about 4.9 us at 50 Hz)."""
    return 1e6 / (frequency_hz * COUNTS)


class SlewLimiter:
    """Limits how fast the commanded angles may change: at most ``rate_rad_s * dt_s`` per tick.

    Starts from ``initial`` (the neutral pose, 0 rad, by default): the first ticks of a run ease
    the servos from neutral towards the brain's first targets instead of jumping.
    """

    def __init__(self, rate_rad_s: float, *, dt_s: float, n: int, initial: Sequence[float] | None = None):
        self.max_step_rad = rate_rad_s * dt_s
        self.current = list(initial) if initial is not None else [0.0] * n

    def step(self, targets: Sequence[float]) -> list[float]:
        m = self.max_step_rad
        self.current = [c + min(max(t - c, -m), m) for c, t in zip(self.current, targets, strict=True)]
        return list(self.current)


class ServoBank:
    """The robot's servos on one PCA9685, in hinge order.

    Use :func:`open_servo_bank` to make one. All writes are serialised by an internal lock.
    After :meth:`trip` (the watchdog), angle and pulse commands are refused until the bank is
    closed, so a stalled loop that wakes up cannot re-energise the servos.
    """

    def __init__(self, pca: Any, servos: Sequence[ServoCalibration], *, frequency_hz: float):
        self.pca = pca
        self.servos = tuple(servos)
        self.frequency_hz = frequency_hz
        self._lock = threading.Lock()
        self.tripped = False
        self.trip_reason = ""

    @property
    def channels(self) -> tuple[int, ...]:
        return tuple(s.channel for s in self.servos)

    @property
    def pwm_step_us(self) -> float:
        return pwm_step_us(self.frequency_hz)

    def _write_counts(self, channel: int, counts: int) -> None:
        # duty_cycle is 16 bit; the driver keeps the top 12 bits as the OFF count.
        self.pca.channels[channel].duty_cycle = counts << 4

    def write_pulses(self, pulses_us: Sequence[float]) -> bool:
        """Write one pulse per servo (hinge order); returns False if the watchdog has tripped."""
        with self._lock:
            if self.tripped:
                return False
            for servo, pulse in zip(self.servos, pulses_us, strict=True):
                self._write_counts(servo.channel, counts_for_pulse(pulse, frequency_hz=self.frequency_hz))
            return True

    def command_angles(self, angles_rad: Sequence[float]) -> list[float]:
        """Clamp each angle through its calibration and write it; returns the pulses (us)."""
        pulses = [pulse_for_angle(s, a) for s, a in zip(self.servos, angles_rad, strict=True)]
        self.write_pulses(pulses)
        return pulses

    def write_pulse(self, channel: int, pulse_us: float) -> float:
        """Write a raw pulse to any channel (servo calibration); clamped to 500-2500 us.

        Returns the pulse actually written (after clamping and rounding to a PWM count).
        """
        pulse_us = min(max(pulse_us, PULSE_RANGE_US[0]), PULSE_RANGE_US[1])
        counts = counts_for_pulse(pulse_us, frequency_hz=self.frequency_hz)
        with self._lock:
            if self.tripped:
                raise ServoBusError(f"outputs are off after a watchdog stop ({self.trip_reason})")
            self._write_counts(channel, counts)
        return pulse_for_counts(counts, frequency_hz=self.frequency_hz)

    def neutral(self) -> list[float]:
        """Every servo to its centre pulse (the neutral pose, joint angle 0)."""
        pulses = [s.centre_us for s in self.servos]
        self.write_pulses(pulses)
        return pulses

    def off(self, channels: Sequence[int] | None = None) -> None:
        """PWM off (no pulses: servos go limp) on the robot's channels, or on ``channels``."""
        with self._lock:
            for channel in self.channels if channels is None else channels:
                self.pca.channels[channel].duty_cycle = 0

    def trip(self, reason: str) -> None:
        """Emergency stop: refuse further commands, then turn every output off.

        The refusal takes effect at once; the outputs go off as soon as the bus is free (at
        once, unless the loop is inside an I2C transfer).
        """
        self.tripped = True
        self.trip_reason = reason
        with self._lock:
            for channel in self.channels:
                self.pca.channels[channel].duty_cycle = 0


def open_servo_bank(bus: Any, hardware: Hardware, servos: Sequence[ServoCalibration]) -> ServoBank:
    """Set up the PCA9685 of ``hardware`` on ``bus`` at the hardware file's PWM frequency.

    Raises:
        ServoBusError: one line naming the hardware file and the I2C address when no chip
            answers there, or when the chip cannot be set up.
    """
    import adafruit_pca9685  # lazy: importing it is the only cost on machines without servos

    where = f"{hardware.source}: i2c.address"
    try:
        pca = adafruit_pca9685.PCA9685(
            bus, address=hardware.i2c.address, reference_clock_speed=int(hardware.reference_clock_hz)
        )
        pca.frequency = hardware.pwm_hz
        frequency_hz = pca.frequency
    except ValueError as error:
        if "No I2C device" in str(error):
            raise ServoBusError(
                f"{where}: expected a PCA9685 at 0x{hardware.i2c.address:02x} on I2C bus {hardware.i2c.bus}, none answered"
            ) from None
        raise ServoBusError(f"{where}: PCA9685 at 0x{hardware.i2c.address:02x} could not be set up ({error})") from None
    except OSError as error:
        raise ServoBusError(
            f"{where}: I2C transfer to 0x{hardware.i2c.address:02x} on bus {hardware.i2c.bus} failed ({error.strerror or error})"
        ) from None
    return ServoBank(pca, servos, frequency_hz=frequency_hz)


class Watchdog:
    """Turns the servo outputs off if the control loop stops ticking for more than ``timeout_s``.

    The loop calls :meth:`feed` every tick. A daemon thread checks every ``poll_s``; on a stall it
    calls :meth:`ServoBank.trip`, records the stall and calls ``on_trip(message)`` once.
    ``clock`` must be the loop's clock (wall time on the robot, simulated time in the loop).
    """

    def __init__(
        self,
        bank: ServoBank,
        *,
        timeout_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
        poll_s: float = 0.02,
        on_trip: Callable[[str], None] | None = None,
    ):
        self.bank = bank
        self.timeout_s = timeout_s
        self.clock = clock
        self.poll_s = poll_s
        self.on_trip = on_trip
        self.last_feed_s: float | None = None
        self.tripped_after_s: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="servo-watchdog", daemon=True)

    def start(self) -> Watchdog:
        self.last_feed_s = self.clock()
        self._thread.start()
        return self

    def feed(self) -> None:
        self.last_feed_s = self.clock()

    @property
    def tripped(self) -> bool:
        return self.tripped_after_s is not None

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def _watch(self) -> None:
        while not self._stop.wait(self.poll_s):
            last = self.last_feed_s
            if last is None:
                continue
            stalled_s = self.clock() - last
            if stalled_s > self.timeout_s:
                self.tripped_after_s = stalled_s
                message = (
                    f"watchdog: control loop stalled for {stalled_s:.2f} s (> {self.timeout_s} s), servo outputs off"
                )
                self.bank.trip(message)
                if self.on_trip is not None:
                    self.on_trip(message)
                return
