"""The physics file (``physics.json``): the simulator parameters least known on a real robot.

A robot's masses and sizes are measured (SPEC 1); what a real floor and real servos do is not.
This file holds the numbers a lab cannot read off a data sheet, as fitted by
``python -m sim.calibrate`` from tracked runs (or written by hand):

* ``sliding_friction``: the sliding friction coefficient of every robot-ground contact;
* ``servo_kp``, ``servo_kd``: the servo's position and velocity gains (N m / rad, N m s / rad);
* ``servo_effort_nm``: its stall torque; ``servo_speed_rad_s``: its no-load speed;
* ``module_mass_scale``: every module's mass times this (printed parts, screws, servo horns
  and cables weigh more than SPEC 1's boxes; weigh the robot and divide by
  ``sim.physics.model.body_mass_kg``). Fitted only when asked (``sim.calibrate --fit``): it
  trades off against the servo torque, so a measured value is better;
* ``control_latency_s``: seconds between reading the pose and the servos acting on the targets
  computed from it (camera, CPU, I2C and servo dead band together), a multiple of
  :data:`LATENCY_STEP_S` (one tick of the protocol's 20 Hz control rate: the simulator delays by
  whole ticks). In memory it is ``control_latency_ticks``, the count of those steps.

Version 1 files held the latency in control ticks (``control_latency_ticks``); they still read,
as ticks of the 20 Hz rate every version-1 file was fitted at. Version 2 (written since
2026-12-24) holds seconds, so the file says a physical constant, not a count of some robot's
ticks. Version 1 had no mass scale (1.0); version 2 files without it read as 1.0.

Every command that simulates takes it with one option, ``--physics FILE`` (``sim.evaluate``,
``sim.evolve``, ``sim.gap``, ``sim.calibrate --start``, ``firmware_pi/run.py --plant sim``).
Reading is strict, like the robot and hardware files: unknown fields, missing fields, numbers
out of range and NaN are refused with one line ``<file>: <field>: <expected>``
(:class:`PhysicsFileError`). A fitted file also carries ``uncertainty`` (bootstrap standard
deviations), ``identified`` (whether the fit could pin each parameter down) and free-form
``fit`` provenance; only ``parameters`` changes a simulation.

:class:`Randomization` draws parameters from ranges around a file's values for domain
randomization in ``sim.evolve --randomize``; the generator is always passed in.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from shared_cpg.files import write_text_atomic
from shared_cpg.protocol import DEFAULT_CONTROL_HZ
from shared_cpg.strict_json import DataFileError, FieldReader, describe, first_non_finite, is_int, parse

FORMAT = "physics-parameters"
VERSION = 2
SUPPORTED_VERSIONS = (1, 2)
#: The latency's resolution: one tick of the protocol's control rate (0.05 s).
LATENCY_STEP_S = 1.0 / DEFAULT_CONTROL_HZ


class PhysicsFileError(DataFileError):
    """A physics file that cannot be used; the message is one line."""


@dataclass(frozen=True)
class PhysicalParameters:
    """The fitted (or default) values; the defaults are the simulator's SPEC 1 numbers."""

    sliding_friction: float = 1.0
    servo_kp: float = 5.0
    servo_kd: float = 0.05
    servo_effort_nm: float = 0.948
    servo_speed_rad_s: float = 6.34
    control_latency_ticks: int = 0  # in steps of LATENCY_STEP_S (control ticks at 20 Hz)
    module_mass_scale: float = 1.0

    @property
    def control_latency_s(self) -> float:
        return round(self.control_latency_ticks * LATENCY_STEP_S, 9)


#: What the reader accepts for each parameter (low, high); the fit searches inside these too.
#: Wide on purpose: a factor of about 3-5 either side of the defaults, all physically possible.
RANGES: dict[str, tuple[float, float]] = {
    "sliding_friction": (0.05, 3.0),
    "servo_kp": (0.5, 50.0),
    "servo_kd": (0.0, 1.0),
    "servo_effort_nm": (0.1, 5.0),
    "servo_speed_rad_s": (0.5, 30.0),
    "control_latency_ticks": (0, 20),
    "module_mass_scale": (0.5, 2.0),
}
NAMES = tuple(f.name for f in fields(PhysicalParameters))
#: What ``sim.calibrate`` fits unless told otherwise (the mass scale is measured, or fitted on request).
FITTED = NAMES[:6]
#: The continuous parameters domain randomization draws (the mass scale is a measurement: kept).
RANDOMIZED = ("sliding_friction", "servo_kp", "servo_kd", "servo_effort_nm", "servo_speed_rad_s")
#: Version-1 files hold these.
_V1_NAMES = FITTED
DEFAULT = PhysicalParameters()
#: The names in the file (version 2): the latency in seconds.
FILE_NAMES = tuple("control_latency_s" if n == "control_latency_ticks" else n for n in NAMES)
_OPTIONAL_IN_FILE = ("module_mass_scale",)
_IN_FILE = dict(zip(NAMES, FILE_NAMES, strict=True))
_IN_MEMORY = {v: k for k, v in _IN_FILE.items()}


@dataclass(frozen=True)
class PhysicsFile:
    """A parsed physics file: the parameters and what a fit said about them."""

    parameters: PhysicalParameters = DEFAULT
    uncertainty: dict[str, float] | None = None
    identified: dict[str, bool] | None = None
    fit: dict[str, Any] | None = None
    source: str = "<defaults>"


def physics_to_dict(physics: PhysicsFile | PhysicalParameters) -> dict[str, Any]:
    """The canonical document (what :func:`save_physics` writes)."""
    if isinstance(physics, PhysicalParameters):
        physics = PhysicsFile(physics)
    parameters = asdict(physics.parameters)
    parameters["control_latency_ticks"] = physics.parameters.control_latency_s
    doc: dict[str, Any] = {"format": FORMAT, "version": VERSION, "parameters": _file_keys(parameters)}
    if physics.uncertainty is not None:
        u = dict(physics.uncertainty)
        if "control_latency_ticks" in u:
            u["control_latency_ticks"] = round(u["control_latency_ticks"] * LATENCY_STEP_S, 9)
        doc["uncertainty"] = _file_keys(u)
    if physics.identified is not None:
        doc["identified"] = _file_keys(dict(physics.identified))
    if physics.fit is not None:
        doc["fit"] = physics.fit
    return doc


def _file_keys(values: dict[str, Any]) -> dict[str, Any]:
    return {_IN_FILE[k]: v for k, v in values.items()}


def _latency_ticks(r: FieldReader, value: Any, field: str) -> int:
    """A version-2 latency in seconds as steps of :data:`LATENCY_STEP_S`."""
    high = RANGES["control_latency_ticks"][1] * LATENCY_STEP_S
    seconds = r.number(value, field, low=0.0, high=high)
    ticks = round(seconds / LATENCY_STEP_S)
    if abs(ticks * LATENCY_STEP_S - seconds) > 1e-6:
        raise r.fail(
            field,
            f"expected a multiple of {LATENCY_STEP_S:g} s (the simulator delays by whole ticks of the "
            f"{DEFAULT_CONTROL_HZ:g} Hz control rate), got {seconds:g}",
        )
    return ticks


def _parameters(r: FieldReader, value: Any, where: str, names: tuple[str, ...]) -> PhysicalParameters:
    required = tuple(n for n in names if n not in _OPTIONAL_IN_FILE)
    p = r.obj(value, where, allowed=set(names), required=required)
    values: dict[str, Any] = {}
    for name in names:
        if name not in p:
            continue
        field = f"{where}.{name}"
        if name == "control_latency_s":
            values["control_latency_ticks"] = _latency_ticks(r, p[name], field)
            continue
        low, high = RANGES[name]
        if name == "control_latency_ticks":
            values[name] = r.integer(p[name], field, low=int(low), high=int(high))
        else:
            values[name] = r.number(p[name], field, low=low, high=high)
    return PhysicalParameters(**values)


def physics_from_dict(data: Any, *, source: str = "<physics>") -> PhysicsFile:
    """Validate a parsed physics document.

    Raises:
        PhysicsFileError: one line naming ``source``, the field and what was expected.
    """
    r = FieldReader(source, PhysicsFileError)
    top = r.obj(
        data,
        "",
        allowed={"format", "version", "parameters", "uncertainty", "identified", "fit"},
        required=("format", "version", "parameters"),
    )
    if top["format"] != FORMAT:
        raise r.fail(
            "format", f"expected {FORMAT!r} (written by python -m sim.calibrate), got {describe(top['format'])}"
        )
    if not is_int(top["version"]) or top["version"] not in SUPPORTED_VERSIONS:
        raise r.fail("version", f"expected one of {SUPPORTED_VERSIONS}, got {describe(top['version'])}")
    names = _V1_NAMES if top["version"] == 1 else FILE_NAMES
    parameters = _parameters(r, top["parameters"], "parameters", names)
    uncertainty = None
    if "uncertainty" in top:
        u = r.obj(top["uncertainty"], "uncertainty", allowed=set(names))
        uncertainty = {}
        for k, v in u.items():
            value = r.number(v, f"uncertainty.{k}", low=0.0)
            uncertainty[_IN_MEMORY.get(k, k)] = value / LATENCY_STEP_S if k == "control_latency_s" else value
    identified = None
    if "identified" in top:
        ident = r.obj(top["identified"], "identified", allowed=set(names))
        identified = {}
        for k, v in ident.items():
            if not isinstance(v, bool):
                raise r.fail(f"identified.{k}", f"expected true or false, got {describe(v)}")
            identified[_IN_MEMORY.get(k, k)] = v
    fit = None
    if "fit" in top:
        fit = r.obj(top["fit"], "fit")
        if bad := first_non_finite(fit, "fit"):
            raise r.fail(bad, "expected a finite number (physics.json is strict JSON)")
    return PhysicsFile(parameters, uncertainty, identified, fit, source)


def loads_physics(text: str, *, source: str = "<physics>") -> PhysicsFile:
    return physics_from_dict(
        parse(text, source=source, error=PhysicsFileError, what="physics parameters"), source=source
    )


def load_physics(path: str | Path) -> PhysicsFile:
    """Read and validate a physics file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PhysicsFileError(str(path), "file", "expected an existing physics file (not found)") from None
    except (OSError, UnicodeDecodeError) as error:
        raise PhysicsFileError(
            str(path), "file", f"expected a readable UTF-8 text file ({error.__class__.__name__})"
        ) from None
    return loads_physics(text, source=str(path))


def dumps_physics(physics: PhysicsFile | PhysicalParameters) -> str:
    return json.dumps(physics_to_dict(physics), indent=2, allow_nan=False) + "\n"


def save_physics(physics: PhysicsFile | PhysicalParameters, path: str | Path) -> None:
    """Write a physics file atomically (temp file + rename: never half a file)."""
    write_text_atomic(path, dumps_physics(physics))


def settings_with(parameters: PhysicalParameters, base=None):
    """``base`` (a :class:`sim.physics.model.PhysicsSettings`, default: the defaults) with these
    parameters: sliding friction, servo model, control latency and mass scale replaced, the rest kept."""
    from sim.physics.model import PhysicsSettings, ServoModel

    base = base or PhysicsSettings()
    p = parameters
    return replace(
        base,
        friction=(p.sliding_friction, *base.friction[1:]),
        servo=ServoModel(p.servo_kp, p.servo_kd, p.servo_effort_nm, p.servo_speed_rad_s),
        latency_ticks=p.control_latency_ticks,
        mass_scale=p.module_mass_scale,
    )


def parameters_of(settings) -> PhysicalParameters:
    """The physics-file parameters of a :class:`sim.physics.model.PhysicsSettings`."""
    s = settings.servo
    return PhysicalParameters(
        float(settings.friction[0]),
        s.kp,
        s.kd,
        s.effort_nm,
        s.speed_rad_s,
        int(settings.latency_ticks),
        float(settings.mass_scale),
    )


@dataclass(frozen=True)
class Randomization:
    """Domain randomization around a set of parameters.

    Every continuous parameter is drawn log-uniformly from ``[value / (1 + spread), value *
    (1 + spread)]`` (``servo_kd`` of 0 stays 0); the latency uniformly from ``latency -
    latency_spread .. latency + latency_spread`` (never below 0).
    """

    spread: float = 0.2
    latency_spread: int = 1

    def __post_init__(self) -> None:
        if not (0.0 <= self.spread <= 2.0) or not math.isfinite(self.spread):
            raise ValueError(f"spread: expected a number in [0, 2], got {self.spread!r}")
        if not is_int(self.latency_spread) or not 0 <= self.latency_spread <= 5:
            raise ValueError(f"latency_spread: expected an integer in [0, 5], got {self.latency_spread!r}")

    def draw(self, around: PhysicalParameters, rng: np.random.Generator) -> PhysicalParameters:
        """One draw; always consumes the same number of random numbers from ``rng``."""
        u = rng.uniform(-1.0, 1.0, size=len(RANDOMIZED))
        k = int(rng.integers(-self.latency_spread, self.latency_spread + 1))
        scale = math.log1p(self.spread)
        values = {}
        for name, ui in zip(RANDOMIZED, u, strict=True):
            low, high = RANGES[name]
            values[name] = float(min(max(getattr(around, name) * math.exp(scale * ui), low), high))
        values["control_latency_ticks"] = int(
            min(max(around.control_latency_ticks + k, 0), RANGES["control_latency_ticks"][1])
        )
        return replace(around, **values)

    def to_dict(self) -> dict[str, Any]:
        return {"spread": self.spread, "latency_spread": self.latency_spread}
