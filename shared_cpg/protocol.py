"""The robot's contract: what one assessment is, the same on the floor, in the simulator and in
the tracker.

A :class:`Protocol` is a length, the targets in order and the rate at which the core's position
is sampled for the scorer (:mod:`shared_cpg.fitness`). Two are named: the paper's simulated
assessment (SPEC 5: 60 s, targets (1, -1), (0, -2)) and the physical protocol of a run on the
floor (SPEC 9: 24 s, targets (0.4, 0), (0, -0.4)). The robot's default control rate is
:data:`DEFAULT_CONTROL_HZ`. Every command takes its defaults from here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from .fitness import PHYSICAL_TARGETS, REACH_RADIUS_M, SIM_TARGETS
from .robot import DEFAULT_CONTROL_HZ

#: The scorer's sampling rate (Hz): targets count as reached at these instants.
SAMPLE_HZ = 5.0

__all__ = [
    "DEFAULT_CONTROL_HZ",
    "PHYSICAL_PROTOCOL",
    "PHYSICAL_TARGETS",
    "PROTOCOLS",
    "Protocol",
    "REACH_RADIUS_M",
    "SAMPLE_HZ",
    "SIM_PROTOCOL",
    "SIM_TARGETS",
]


def _targets_tuple(targets: Sequence[Sequence[float]]) -> tuple[tuple[float, float], ...]:
    return tuple((float(t[0]), float(t[1])) for t in targets)


@dataclass(frozen=True)
class Protocol:
    """What one assessment measures: its length, its targets in order, its sampling rate.

    ``targets=()`` runs without steering (theta is None at every tick).
    """

    duration_s: float
    targets: tuple[tuple[float, float], ...] = SIM_TARGETS
    sample_hz: float = SAMPLE_HZ

    def __post_init__(self) -> None:
        object.__setattr__(self, "targets", _targets_tuple(self.targets))
        object.__setattr__(self, "duration_s", float(self.duration_s))
        object.__setattr__(self, "sample_hz", float(self.sample_hz))
        if not self.duration_s > 0:
            raise ValueError(f"duration_s: expected a positive number of seconds, got {self.duration_s!r}")
        if not self.sample_hz > 0:
            raise ValueError(f"sample_hz: expected a positive rate, got {self.sample_hz!r}")


#: SPEC 5: the paper's simulated assessment.
SIM_PROTOCOL = Protocol(60.0, SIM_TARGETS)
#: SPEC 9: a run on the floor, filmed by the overhead camera.
PHYSICAL_PROTOCOL = Protocol(24.0, PHYSICAL_TARGETS)
PROTOCOLS = {"sim": SIM_PROTOCOL, "physical": PHYSICAL_PROTOCOL}
