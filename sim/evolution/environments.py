"""Evolution environments (SPEC 6): which terrain each generation is evaluated in.

An environment name is ``<start>_<changes>``: the terrain of generation 0 (``flat`` or
``rugged``) and how many times the terrain flips during the run. With G generations and f
changes the terrain flips every ``ceil(G / (f + 1))`` generations, so with G = 30:

* ``flat_0``, ``rugged_0``: static;
* ``flat_2``: flat 0-9, rugged 10-19, flat 20-29;
* ``flat_5``: blocks of 5, starting flat; ``rugged_2`` and ``rugged_5`` start rugged.

A run with fewer generations keeps the same rule (a smoke-scale ``flat_2`` with 6 generations
flips at 2 and 4). The rugged terrain is always the same height field (one seed per
experiment's config), so "the terrain changes" means the kind changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared_cpg.terrains import TERRAIN_KINDS

ENVIRONMENTS = ("flat_0", "rugged_0", "flat_2", "flat_5", "rugged_2", "rugged_5")


@dataclass(frozen=True)
class Environment:
    """A named schedule: start terrain and number of changes."""

    name: str
    start: str
    changes: int

    @property
    def dynamic(self) -> bool:
        return self.changes > 0


def environment(name: str) -> Environment:
    """Parse an environment name such as ``flat_2``.

    Raises:
        ValueError: for a name outside :data:`ENVIRONMENTS`' form ``flat|rugged _ N``.
    """
    start, _, changes = name.partition("_")
    canonical = changes.isascii() and changes.isdigit() and changes == str(int(changes))  # one name each
    if start not in TERRAIN_KINDS or not canonical:
        raise ValueError(f"environment {name!r}: expected one of {', '.join(ENVIRONMENTS)} (form flat_N or rugged_N)")
    return Environment(name, start, int(changes))


def stream_key(name: str) -> int:
    """The environment's entry in the key of every random stream of a run (:func:`sim.evolution.stream`).

    The paper's six keep their place in :data:`ENVIRONMENTS` (0-5), so their databases resume
    with the generators they were started with; any other ``flat_N`` / ``rugged_N`` gets
    ``6 + 2 N`` (+1 when it starts rugged). Distinct names never share a key, so two experiments
    in different environments never draw the same random numbers.
    """
    if name in ENVIRONMENTS:
        return ENVIRONMENTS.index(name)
    env = environment(name)
    return len(ENVIRONMENTS) + 2 * env.changes + TERRAIN_KINDS.index(env.start)


def block_length(changes: int, generations: int) -> int:
    """Generations between flips: ceil(G / (f + 1))."""
    return math.ceil(generations / (changes + 1))


def terrain_schedule(name: str, generations: int) -> tuple[str, ...]:
    """The terrain kind of every generation 0..generations-1."""
    env = environment(name)
    other = "rugged" if env.start == "flat" else "flat"
    if not env.dynamic:
        return (env.start,) * generations
    block = block_length(env.changes, generations)
    return tuple(env.start if (g // block) % 2 == 0 else other for g in range(generations))


def change_generations(name: str, generations: int) -> tuple[int, ...]:
    """Generations whose terrain differs from the previous generation's (survivors re-learn)."""
    schedule = terrain_schedule(name, generations)
    return tuple(g for g in range(1, generations) if schedule[g] != schedule[g - 1])
