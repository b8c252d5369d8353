"""A register-level fake I2C bus with PCA9685 chips on it, for tests and software in the loop.

The real Adafruit driver (``adafruit_pca9685``) talks to :class:`FakeI2CBus` exactly as it talks
to Blinka's ``busio.I2C`` on a Pi: ``try_lock``/``unlock``, an empty ``writeto`` as a probe,
``writeto`` for register writes and ``writeto_then_readfrom`` for register reads. Each
:class:`FakePCA9685` models the chip's register file as the datasheet describes it, because the
driver depends on it (it reads MODE1 and PRE_SCALE back; zeros would break ``adafruit_motor``):

* 256 registers with their power-on values (MODE1 0x11: asleep; every LEDn_OFF_H 0x10: full off;
  PRE_SCALE 0x1E);
* a register pointer set by the first byte of a write, advancing after each byte only when MODE1's
  auto-increment bit (AI) is set, wrapping from LED15_OFF_H (0x45) and from 0xFF to MODE1;
* PRE_SCALE writes are ignored unless the chip sleeps (MODE1 SLEEP), as on the chip;
* writes to ALL_LED_* (0xFA-0xFD) go to all 16 channels; they read back as 0;
* an address with no chip raises ``OSError`` (errno 121, as Linux does), so the driver raises
  ``ValueError("No I2C device at address ...")``.

Every write transaction that touches a channel's registers is recorded in :attr:`FakePCA9685.log`
as a :class:`ChannelWrite` (time, channel, decoded pulse), so tests can check what each servo was
told and in which order; :meth:`FakePCA9685.pulse_us` decodes a channel's current output, which
is what the software-in-the-loop plant feeds to the simulated servos. Thread-safe.
"""

from __future__ import annotations

import errno
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

MODE1 = 0x00
MODE2 = 0x01
LED0_ON_L = 0x06
LED15_OFF_H = 0x45
ALL_LED_ON_L = 0xFA
ALL_LED_OFF_H = 0xFD
PRE_SCALE = 0xFE
N_CHANNELS = 16

MODE1_RESTART = 0x80
MODE1_AI = 0x20
MODE1_SLEEP = 0x10
FULL_BIT = 0x10  # bit 4 of LEDn_ON_H / LEDn_OFF_H: full on / full off

OSCILLATOR_HZ = 25_000_000.0
COUNTS = 4096


@dataclass(frozen=True)
class ChannelWrite:
    """One write transaction that touched a channel: what the output became.

    ``pulse_us`` is None when the output is off (full-off bit set, or the chip asleep).
    """

    seq: int
    time_s: float
    channel: int
    on_count: int
    off_count: int
    pulse_us: float | None


class FakePCA9685:
    """The register file of one PCA9685 (see the module docstring for what is modelled)."""

    def __init__(self, *, oscillator_hz: float = OSCILLATOR_HZ, clock: Callable[[], float] = time.monotonic):
        self.oscillator_hz = oscillator_hz
        self.clock = clock
        self.registers = bytearray(256)
        self.registers[MODE1] = 0x11
        self.registers[MODE2] = 0x04
        self.registers[0x02], self.registers[0x03], self.registers[0x04], self.registers[0x05] = 0xE2, 0xE4, 0xE8, 0xE0
        for ch in range(N_CHANNELS):
            self.registers[LED0_ON_L + 4 * ch + 3] = FULL_BIT
        self.registers[PRE_SCALE] = 0x1E
        self.pointer = 0
        self.log: list[ChannelWrite] = []
        self._seq = 0
        self._lock = threading.Lock()

    # -- bus side --------------------------------------------------------------------------
    def _advance(self) -> None:
        if not self.registers[MODE1] & MODE1_AI:
            return
        if self.pointer == LED15_OFF_H or self.pointer == 0xFF:
            self.pointer = MODE1
        else:
            self.pointer += 1

    def _store(self, register: int, value: int) -> set[int]:
        """Write one byte as the chip would; returns the channels it touched."""
        if register == MODE1:
            if value & MODE1_RESTART:
                value &= ~MODE1_RESTART  # writing 1 performs the restart and clears the bit
            self.registers[MODE1] = value
            return set()
        if register == PRE_SCALE:
            if self.registers[MODE1] & MODE1_SLEEP:
                self.registers[PRE_SCALE] = max(value, 3)
            return set()
        if ALL_LED_ON_L <= register <= ALL_LED_OFF_H:
            offset = register - ALL_LED_ON_L
            for ch in range(N_CHANNELS):
                self.registers[LED0_ON_L + 4 * ch + offset] = value
            return set(range(N_CHANNELS))
        self.registers[register] = value
        if LED0_ON_L <= register <= LED15_OFF_H:
            return {(register - LED0_ON_L) // 4}
        return set()

    def write(self, data: bytes) -> None:
        with self._lock:
            if not data:
                return
            self.pointer = data[0]
            touched: set[int] = set()
            for value in data[1:]:
                touched |= self._store(self.pointer, value)
                self._advance()
            now = self.clock()
            for ch in sorted(touched):
                on, off = self._counts(ch)
                self._seq += 1
                self.log.append(ChannelWrite(self._seq, now, ch, on, off, self._pulse_locked(ch)))

    def read(self, n: int) -> bytes:
        with self._lock:
            out = bytearray()
            for _ in range(n):
                register = self.pointer
                out.append(0 if ALL_LED_ON_L <= register <= ALL_LED_OFF_H else self.registers[register])
                self._advance()
            return bytes(out)

    # -- what the outputs do ---------------------------------------------------------------
    @property
    def asleep(self) -> bool:
        return bool(self.registers[MODE1] & MODE1_SLEEP)

    @property
    def prescale(self) -> int:
        return self.registers[PRE_SCALE]

    @property
    def frequency_hz(self) -> float:
        """PWM frequency the chip runs at: oscillator / (4096 * (prescale + 1))."""
        return self.oscillator_hz / (COUNTS * (self.prescale + 1))

    def _counts(self, channel: int) -> tuple[int, int]:
        base = LED0_ON_L + 4 * channel
        r = self.registers
        return r[base] | (r[base + 1] << 8), r[base + 2] | (r[base + 3] << 8)

    def _pulse_locked(self, channel: int) -> float | None:
        on, off = self._counts(channel)
        if self.asleep or off & (FULL_BIT << 8):
            return None
        period_us = 1e6 / self.frequency_hz
        if on & (FULL_BIT << 8):
            return period_us
        counts = ((off & 0x0FFF) - (on & 0x0FFF)) % COUNTS
        return counts * period_us / COUNTS

    def pulse_us(self, channel: int) -> float | None:
        """The high time of ``channel``'s output in microseconds; None when it is off."""
        with self._lock:
            return self._pulse_locked(channel)

    def pulses_us(self) -> list[float | None]:
        with self._lock:
            return [self._pulse_locked(ch) for ch in range(N_CHANNELS)]

    def history(self, channel: int) -> list[ChannelWrite]:
        with self._lock:
            return [w for w in self.log if w.channel == channel]

    def state_dict(self) -> dict[str, Any]:
        """Plain data for a JSON dump: registers, decoded outputs and the write log."""
        with self._lock:
            return {
                "mode1": self.registers[MODE1],
                "prescale": self.prescale,
                "frequency_hz": self.frequency_hz,
                "asleep": self.asleep,
                "pulses_us": [self._pulse_locked(ch) for ch in range(N_CHANNELS)],
                "log": [
                    {"seq": w.seq, "time_s": w.time_s, "channel": w.channel, "pulse_us": w.pulse_us} for w in self.log
                ],
            }


class FakeI2CBus:
    """Stands in for ``busio.I2C``: the calls the Adafruit drivers make, on fake devices.

    Args:
        devices: chip models by 7-bit address; an address not present does not answer.
    """

    def __init__(self, devices: dict[int, FakePCA9685] | None = None):
        self.devices: dict[int, FakePCA9685] = dict(devices or {})
        self._lock = threading.Lock()
        self.deinitialised = False

    def try_lock(self) -> bool:
        return self._lock.acquire(blocking=False)

    def unlock(self) -> None:
        self._lock.release()

    def scan(self) -> list[int]:
        return sorted(self.devices)

    def deinit(self) -> None:
        self.deinitialised = True

    def __enter__(self) -> FakeI2CBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.deinit()

    def _device(self, address: int) -> FakePCA9685:
        device = self.devices.get(address)
        if device is None:
            raise OSError(errno.EREMOTEIO, "Remote I/O error")
        return device

    def writeto(self, address: int, buffer: bytes, *, start: int = 0, end: int | None = None) -> None:
        self._device(address).write(bytes(buffer[start:end]))

    def readfrom_into(self, address: int, buffer: bytearray, *, start: int = 0, end: int | None = None) -> None:
        end = len(buffer) if end is None else end
        buffer[start:end] = self._device(address).read(end - start)

    def writeto_then_readfrom(
        self,
        address: int,
        buffer_out: bytes,
        buffer_in: bytearray,
        *,
        out_start: int = 0,
        out_end: int | None = None,
        in_start: int = 0,
        in_end: int | None = None,
    ) -> None:
        device = self._device(address)
        device.write(bytes(buffer_out[out_start:out_end]))
        in_end = len(buffer_in) if in_end is None else in_end
        buffer_in[in_start:in_end] = device.read(in_end - in_start)


def fake_servo_hat(
    *, address: int = 0x40, clock: Callable[[], float] = time.monotonic
) -> tuple[FakeI2CBus, FakePCA9685]:
    """A bus with one PCA9685 at ``address`` (the servo HAT's default 0x40)."""
    chip = FakePCA9685(clock=clock)
    return FakeI2CBus({address: chip}), chip
