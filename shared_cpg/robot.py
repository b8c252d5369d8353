"""A complete robot: its placed body, its brain parameters, and its control rate."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .body import Body
from .cpg import BrainParameters

DEFAULT_CONTROL_HZ = 20.0


@dataclass(frozen=True)
class Robot:
    """What ``robot.json`` describes. ``meta`` is free-form data (provenance, fitness, notes)."""

    id: str
    body: Body
    brain: BrainParameters
    control_hz: float = DEFAULT_CONTROL_HZ
    meta: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)
