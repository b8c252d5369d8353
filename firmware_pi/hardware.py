"""The hardware file (``hardware.json``): how one physical robot is wired and calibrated.

A robot file says *what* to do (body, brain, control rate); the hardware file says *how* this
particular robot does it: which I2C bus and address the PCA9685 servo HAT answers on, the PWM
frequency, and for every active hinge (by its module id in ``robot.json``) the PCA9685 channel and
the servo calibration (centre pulse, direction, microseconds per radian, pulse limits). It also
holds the on-board camera settings used for steering (resolution, horizontal field of view, HSV
thresholds of the red target) and the GPIO pins of the start button and status LED.

The format is documented in ``docs/hardware-json.md``. Reading is strict, like ``robot.json``:
anything that is not exactly a valid hardware file raises :class:`HardwareFileError`, whose
message is one line naming the file, the field and what was expected, so the firmware can refuse
to start before any servo moves. Only ``json`` is used (this runs as root on the Pi).

Pulse mapping (SPEC 9): ``pulse_us = centre_us + direction * us_per_rad * angle_rad``, then
clamped to ``[min_pulse_us, max_pulse_us]`` whatever the robot asks for (see
:mod:`firmware_pi.servos`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared_cpg.files import write_text_atomic
from shared_cpg.strict_json import DataFileError, FieldReader, describe, first_non_finite, is_int, parse

FORMAT = "hardware.json"
VERSION = 1
SUPPORTED_VERSIONS = (1,)

#: Pulse widths every hobby servo accepts; calibrated limits must lie inside (issue 6).
PULSE_RANGE_US = (500.0, 2500.0)
#: PCA9685 output frequency range (prescale 3..255 with the 25 MHz oscillator).
PWM_RANGE_HZ = (24.0, 1526.0)
N_CHANNELS = 16
DEFAULT_ADDRESS = 0x40
DEFAULT_PWM_HZ = 50.0
#: Slew-rate limit of the commanded angle; the servo itself manages about 6.34 rad/s (SPEC 1).
DEFAULT_SLEW_RATE_RAD_S = 6.0
#: Pi Camera v2 horizontal field of view.
DEFAULT_HFOV_DEG = 62.2
#: Red wraps around hue 0 in OpenCV's 0-179 hue scale, hence two ranges.
DEFAULT_HSV_RANGES: tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...] = (
    ((0, 120, 70), (10, 255, 255)),
    ((170, 120, 70), (179, 255, 255)),
)


class HardwareFileError(DataFileError):
    """A hardware description that cannot be used; the message is one line."""


@dataclass(frozen=True)
class I2cSettings:
    """Where the PCA9685 answers: Linux I2C bus number (``/dev/i2c-N``) and 7-bit address."""

    bus: int = 1
    address: int = DEFAULT_ADDRESS


@dataclass(frozen=True)
class ServoCalibration:
    """One hinge's servo: its PCA9685 channel and the angle -> pulse calibration.

    ``direction`` is +1 when a positive joint angle (SPEC 1 convention) needs a longer pulse,
    -1 when the servo is mounted the other way round.
    """

    hinge: int
    channel: int
    centre_us: float = 1500.0
    direction: int = 1
    us_per_rad: float = 2000.0 / math.pi
    min_pulse_us: float = 900.0
    max_pulse_us: float = 2100.0


@dataclass(frozen=True)
class CameraSettings:
    """The on-board steering camera and the red-target detector's thresholds.

    ``source`` is ``"auto"`` (picamera2 if installed, else OpenCV device 0), ``"picamera2"``, an
    OpenCV device index, or a path/URL any ``cv2.VideoCapture`` opens (a video file in tests).
    ``hsv_ranges`` are inclusive (low, high) triples in OpenCV's H 0-179, S and V 0-255 scale; a
    pixel is red when it falls in any of them.
    """

    source: str | int = "auto"
    width_px: int = 320
    height_px: int = 240
    fps: float = 15.0
    hfov_deg: float = DEFAULT_HFOV_DEG
    hsv_ranges: tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...] = DEFAULT_HSV_RANGES
    min_area_px: int = 20
    max_age_s: float = 0.5


@dataclass(frozen=True)
class GpioSettings:
    """BCM pin numbers of the start button (to ground) and the status LED; None = not fitted."""

    start_button_pin: int | None = 17
    status_led_pin: int | None = 27


@dataclass(frozen=True)
class Hardware:
    """A parsed hardware file. ``servos`` are in the order the file lists them."""

    servos: tuple[ServoCalibration, ...]
    i2c: I2cSettings = field(default_factory=I2cSettings)
    pwm_hz: float = DEFAULT_PWM_HZ
    reference_clock_hz: float = 25_000_000.0
    slew_rate_rad_s: float = DEFAULT_SLEW_RATE_RAD_S
    camera: CameraSettings = field(default_factory=CameraSettings)
    gpio: GpioSettings = field(default_factory=GpioSettings)
    source: str = field(default="<hardware>", compare=False)

    def servo_for_hinge(self, hinge_id: int) -> ServoCalibration:
        for servo in self.servos:
            if servo.hinge == hinge_id:
                return servo
        raise KeyError(hinge_id)


class _Reader(FieldReader):
    def __init__(self, source: str):
        super().__init__(source, HardwareFileError)

    def optional_pin(self, value: Any, field: str) -> int | None:
        if value is None:
            return None
        return self.integer(value, field, low=0, high=27)


def _address(r: _Reader, value: Any, field: str) -> int:
    """A 7-bit I2C address, as an integer (64) or a hex string ("0x40")."""
    if isinstance(value, str):
        try:
            value = int(value, 16) if value.lower().startswith("0x") else int(value)
        except ValueError:
            raise r.fail(field, f'expected an I2C address like 64 or "0x40", got {describe(value)}') from None
    return r.integer(value, field, low=0x03, high=0x77)


def _hsv_ranges(r: _Reader, value: Any, field: str) -> tuple:
    if not isinstance(value, list) or not value:
        raise r.fail(field, f"expected a non-empty array of [[h, s, v], [h, s, v]] ranges, got {describe(value)}")
    ranges = []
    for i, pair in enumerate(value):
        where = f"{field}[{i}]"
        if not isinstance(pair, list) or len(pair) != 2:
            raise r.fail(where, f"expected [[h, s, v] low, [h, s, v] high], got {describe(pair)}")
        bounds = []
        for j, triple in enumerate(pair):
            if not isinstance(triple, list) or len(triple) != 3:
                raise r.fail(f"{where}[{j}]", f"expected an [h, s, v] triple, got {describe(triple)}")
            limits = (179, 255, 255)
            bounds.append(
                tuple(r.integer(c, f"{where}[{j}][{k}]", low=0, high=limits[k]) for k, c in enumerate(triple))
            )
        low, high = bounds
        if any(lo > hi for lo, hi in zip(low, high, strict=True)):
            raise r.fail(where, f"expected low <= high in every component, got {list(low)} > {list(high)}")
        ranges.append((low, high))
    return tuple(ranges)


def _servo(r: _Reader, value: Any, where: str) -> ServoCalibration:
    keys = {"hinge", "channel", "centre_us", "direction", "us_per_rad", "min_pulse_us", "max_pulse_us"}
    s = r.obj(value, where, allowed=keys, required=tuple(sorted(keys)))
    low_us, high_us = PULSE_RANGE_US
    servo = ServoCalibration(
        hinge=r.integer(s["hinge"], f"{where}.hinge"),
        channel=r.integer(s["channel"], f"{where}.channel", low=0, high=N_CHANNELS - 1),
        centre_us=r.number(s["centre_us"], f"{where}.centre_us", low=low_us, high=high_us),
        direction=s["direction"],
        us_per_rad=r.number(s["us_per_rad"], f"{where}.us_per_rad", low=0.0, high=5000.0, open_low=True),
        min_pulse_us=r.number(s["min_pulse_us"], f"{where}.min_pulse_us", low=low_us, high=high_us),
        max_pulse_us=r.number(s["max_pulse_us"], f"{where}.max_pulse_us", low=low_us, high=high_us),
    )
    if not is_int(servo.direction) or servo.direction not in (1, -1):
        raise r.fail(f"{where}.direction", f"expected 1 or -1, got {describe(servo.direction)}")
    if servo.min_pulse_us >= servo.max_pulse_us:
        raise r.fail(
            f"{where}.max_pulse_us",
            f"expected max_pulse_us > min_pulse_us, got {servo.max_pulse_us!r} <= {servo.min_pulse_us!r}",
        )
    if not servo.min_pulse_us <= servo.centre_us <= servo.max_pulse_us:
        raise r.fail(
            f"{where}.centre_us",
            f"expected the centre pulse within [{servo.min_pulse_us!r}, {servo.max_pulse_us!r}], got {servo.centre_us!r}",
        )
    return servo


def hardware_from_dict(data: Any, *, source: str = "<hardware>") -> Hardware:
    """Validate a parsed hardware document and build :class:`Hardware`.

    Raises:
        HardwareFileError: one line naming ``source``, the field and what was expected; among
            others for a channel used twice, a hinge listed twice, a pulse limit outside
            500-2500 us, or a servo pulse limit longer than the PWM period.
    """
    r = _Reader(source)
    top = _top(r, data)
    i2c = _i2c(r, top.get("i2c", {}))
    pwm_hz = r.number(top.get("pwm_hz", DEFAULT_PWM_HZ), "pwm_hz", low=PWM_RANGE_HZ[0], high=PWM_RANGE_HZ[1])
    reference_clock_hz = r.number(
        top.get("reference_clock_hz", 25_000_000.0), "reference_clock_hz", low=20_000_000.0, high=30_000_000.0
    )
    slew = r.number(
        top.get("slew_rate_rad_s", DEFAULT_SLEW_RATE_RAD_S), "slew_rate_rad_s", low=0.0, high=1000.0, open_low=True
    )
    servos = _servo_list(r, top["servos"], pwm_hz=pwm_hz)
    camera = _camera(r, top.get("camera", {}))
    gpio = _gpio(r, top.get("gpio", {}))
    return Hardware(
        servos=servos,
        i2c=i2c,
        pwm_hz=pwm_hz,
        reference_clock_hz=reference_clock_hz,
        slew_rate_rad_s=slew,
        camera=camera,
        gpio=gpio,
        source=source,
    )


def _top(r: _Reader, data: Any) -> dict[str, Any]:
    """The document's top-level object, with its format, version and meta checked."""
    top_keys = {
        "format",
        "version",
        "i2c",
        "pwm_hz",
        "reference_clock_hz",
        "slew_rate_rad_s",
        "servos",
        "camera",
        "gpio",
        "meta",
    }
    top = r.obj(data, "", allowed=top_keys, required=("format", "version", "servos"))
    if top["format"] != FORMAT:
        raise r.fail("format", f"expected {FORMAT!r}, got {describe(top['format'])}")
    if not is_int(top["version"]) or top["version"] not in SUPPORTED_VERSIONS:
        raise r.fail("version", f"expected one of {SUPPORTED_VERSIONS}, got {describe(top['version'])}")
    if "meta" in top and not isinstance(top["meta"], dict):
        raise r.fail("meta", f"expected an object, got {describe(top['meta'])}")
    return top


def _i2c(r: _Reader, value: Any) -> I2cSettings:
    """The ``i2c`` object: bus number and the PCA9685's address (defaults: bus 1, 0x40)."""
    i2c_obj = r.obj(value, "i2c", allowed={"bus", "address"})
    return I2cSettings(
        bus=r.integer(i2c_obj.get("bus", 1), "i2c.bus", low=0, high=255),
        address=_address(r, i2c_obj.get("address", DEFAULT_ADDRESS), "i2c.address"),
    )


def _servo_list(r: _Reader, value: Any, *, pwm_hz: float) -> tuple[ServoCalibration, ...]:
    """The ``servos`` array: each channel and hinge once, every pulse limit shorter than the PWM period."""
    if not isinstance(value, list):
        raise r.fail("servos", f"expected an array, got {describe(value)}")
    servos: list[ServoCalibration] = []
    channels: dict[int, int] = {}
    hinges: dict[int, int] = {}
    period_us = 1e6 / pwm_hz
    for i, entry in enumerate(value):
        where = f"servos[{i}]"
        servo = _servo(r, entry, where)
        if servo.channel in channels:
            raise r.fail(
                f"{where}.channel",
                f"expected a unique channel, {servo.channel} is already used by servos[{channels[servo.channel]}]",
            )
        if servo.hinge in hinges:
            raise r.fail(
                f"{where}.hinge",
                f"expected each hinge once, hinge {servo.hinge} is already mapped by servos[{hinges[servo.hinge]}]",
            )
        if servo.max_pulse_us >= period_us:
            raise r.fail(
                f"{where}.max_pulse_us",
                f"expected a pulse shorter than the PWM period ({period_us:.0f} us at {pwm_hz} Hz)",
            )
        channels[servo.channel] = i
        hinges[servo.hinge] = i
        servos.append(servo)
    return tuple(servos)


def _camera(r: _Reader, value: Any) -> CameraSettings:
    """The ``camera`` object (every field optional, defaults of :class:`CameraSettings`)."""
    cam = r.obj(
        value,
        "camera",
        allowed={"source", "width_px", "height_px", "fps", "hfov_deg", "hsv_ranges", "min_area_px", "max_age_s"},
    )
    cam_source = cam.get("source", "auto")
    if not (isinstance(cam_source, str) and cam_source) and not (is_int(cam_source) and cam_source >= 0):
        raise r.fail(
            "camera.source", f'expected "auto", "picamera2", a device index or a video path, got {describe(cam_source)}'
        )
    return CameraSettings(
        source=cam_source,
        width_px=r.integer(cam.get("width_px", 320), "camera.width_px", low=16, high=4096),
        height_px=r.integer(cam.get("height_px", 240), "camera.height_px", low=16, high=4096),
        fps=r.number(cam.get("fps", 15.0), "camera.fps", low=0.0, high=240.0, open_low=True),
        hfov_deg=r.number(cam.get("hfov_deg", DEFAULT_HFOV_DEG), "camera.hfov_deg", low=1.0, high=179.0),
        hsv_ranges=_hsv_ranges(r, cam["hsv_ranges"], "camera.hsv_ranges")
        if "hsv_ranges" in cam
        else DEFAULT_HSV_RANGES,
        min_area_px=r.integer(cam.get("min_area_px", 20), "camera.min_area_px", low=1, high=10**8),
        max_age_s=r.number(cam.get("max_age_s", 0.5), "camera.max_age_s", low=0.0, high=60.0, open_low=True),
    )


def _gpio(r: _Reader, value: Any) -> GpioSettings:
    """The ``gpio`` object: start button and status LED pins (null = not fitted), never the same pin."""
    gpio_obj = r.obj(value, "gpio", allowed={"start_button_pin", "status_led_pin"})
    gpio = GpioSettings(
        start_button_pin=r.optional_pin(gpio_obj.get("start_button_pin", 17), "gpio.start_button_pin"),
        status_led_pin=r.optional_pin(gpio_obj.get("status_led_pin", 27), "gpio.status_led_pin"),
    )
    if gpio.start_button_pin is not None and gpio.start_button_pin == gpio.status_led_pin:
        raise r.fail("gpio.status_led_pin", f"expected a pin other than the start button's ({gpio.start_button_pin})")
    return gpio


def loads_hardware(text: str, *, source: str = "<hardware>") -> Hardware:
    data = parse(text, source=source, error=HardwareFileError, what="a hardware description")
    if isinstance(data, dict) and (bad := first_non_finite(data.get("meta"), "meta")):
        raise HardwareFileError(source, bad, "expected a finite number (hardware.json is strict JSON)")
    return hardware_from_dict(data, source=source)


def load_hardware(path: str | Path) -> Hardware:
    """Read and validate a hardware file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise HardwareFileError(str(path), "file", "expected an existing hardware file (not found)") from None
    except (OSError, UnicodeDecodeError) as error:
        raise HardwareFileError(
            str(path), "file", f"expected a readable UTF-8 text file ({error.__class__.__name__})"
        ) from None
    return loads_hardware(text, source=str(path))


def hardware_to_dict(hardware: Hardware) -> dict[str, Any]:
    """The canonical hardware document (what :func:`save_hardware` writes)."""
    cam = hardware.camera
    return {
        "format": FORMAT,
        "version": VERSION,
        "i2c": {"bus": hardware.i2c.bus, "address": hardware.i2c.address},
        "pwm_hz": hardware.pwm_hz,
        "reference_clock_hz": hardware.reference_clock_hz,
        "slew_rate_rad_s": hardware.slew_rate_rad_s,
        "servos": [
            {
                "hinge": s.hinge,
                "channel": s.channel,
                "centre_us": s.centre_us,
                "direction": s.direction,
                "us_per_rad": s.us_per_rad,
                "min_pulse_us": s.min_pulse_us,
                "max_pulse_us": s.max_pulse_us,
            }
            for s in hardware.servos
        ],
        "camera": {
            "source": cam.source,
            "width_px": cam.width_px,
            "height_px": cam.height_px,
            "fps": cam.fps,
            "hfov_deg": cam.hfov_deg,
            "hsv_ranges": [[list(low), list(high)] for low, high in cam.hsv_ranges],
            "min_area_px": cam.min_area_px,
            "max_age_s": cam.max_age_s,
        },
        "gpio": {"start_button_pin": hardware.gpio.start_button_pin, "status_led_pin": hardware.gpio.status_led_pin},
    }


def dumps_hardware(hardware: Hardware) -> str:
    return json.dumps(hardware_to_dict(hardware), indent=2, allow_nan=False) + "\n"


def save_hardware(hardware: Hardware, path: str | Path) -> None:
    """Write a hardware file atomically (temp file + rename: never half a file)."""
    write_text_atomic(path, dumps_hardware(hardware))


def default_hardware(hinge_ids: list[int] | tuple[int, ...]) -> Hardware:
    """An uncalibrated starting point: hinge k on channel k, centre 1500 us, 636.6 us/rad.

    Calibration (``python -m calibration.servo``) refines it on the real robot.
    """
    if len(hinge_ids) > N_CHANNELS:
        raise ValueError(f"a PCA9685 has {N_CHANNELS} channels, the robot has {len(hinge_ids)} hinges")
    return Hardware(servos=tuple(ServoCalibration(hinge=h, channel=k) for k, h in enumerate(hinge_ids)))


def check_robot_mapping(hardware: Hardware, hinge_ids: list[int] | tuple[int, ...]) -> tuple[ServoCalibration, ...]:
    """The servo calibration of every hinge, in the robot's hinge order.

    Raises:
        HardwareFileError: if a hinge of the robot has no servo, or the file maps a module that
            is not one of the robot's hinges (a hardware file for another robot).
    """
    mapped = {s.hinge: s for s in hardware.servos}
    missing = [h for h in hinge_ids if h not in mapped]
    if missing:
        raise HardwareFileError(
            hardware.source,
            "servos",
            f"expected a servo for every hinge of the robot {list(hinge_ids)}; hinge {missing[0]} has none",
        )
    wanted = set(hinge_ids)
    for i, servo in enumerate(hardware.servos):
        if servo.hinge not in wanted:
            raise HardwareFileError(
                hardware.source,
                f"servos[{i}].hinge",
                f"expected one of the robot's hinge module ids {list(hinge_ids)}, got {servo.hinge}",
            )
    return tuple(mapped[h] for h in hinge_ids)
