"""Inheritance as a strategy: what a robot passes on to its children (SPEC 8).

The two systems differ in this one decision and nowhere else. Lamarckian: the brain learned in
the robot's lifetime is written back into its genotype (:func:`sim.genome.brain_genotype.inverse`)
and passed on; Darwinian: the robot passes on the genotype it inherited. A survivor that learns
again at a change of terrain follows the same rule with its re-learned brain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Inheritance:
    """One system's rule. ``writes_back``: whether learned brains enter the genotype."""

    name: str
    writes_back: bool

    def heritable(self, inherited: np.ndarray, learned: np.ndarray) -> np.ndarray:
        """The brain genotype the robot passes on, given what it inherited and what it learned."""
        return learned if self.writes_back else inherited


LAMARCKIAN = Inheritance("lamarckian", writes_back=True)
DARWINIAN = Inheritance("darwinian", writes_back=False)
INHERITANCE = {s.name: s for s in (LAMARCKIAN, DARWINIAN)}


def inheritance(system: str) -> Inheritance:
    """The strategy of a system name (``lamarckian`` or ``darwinian``)."""
    try:
        return INHERITANCE[system]
    except KeyError:
        raise ValueError(f"system: expected one of {', '.join(INHERITANCE)}, got {system!r}") from None
