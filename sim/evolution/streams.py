"""The random streams of a run: one generator per random choice, derived from where it happens.

The key is ``(environment, run, generation, slot, purpose)`` under the experiment's seed
(``numpy.random.SeedSequence`` spawn keys), so a resumed run re-derives the generators an
uninterrupted one would have used, and no two environments share a stream
(:func:`sim.evolution.environments.stream_key`).
"""

from __future__ import annotations

import numpy as np

from sim.evolution.environments import stream_key

INIT, SELECT, BODY, BRAIN, LEARN, RELEARN, PHYSICS, RELEARN_PHYSICS = range(8)


def stream(seed: int, env: str, run_id: int, generation: int, slot: int, purpose: int) -> np.random.Generator:
    """The generator of one random choice, derived from where it happens (see :mod:`sim.evolution`)."""
    key = (stream_key(env), run_id, generation, slot, purpose)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key)))


def child_streams(seed: int, env: str, run_id: int, generation: int, slot: int) -> dict[str, np.random.Generator]:
    """The generators of the ``slot``-th child of ``generation``: body, brain and learning."""
    return {
        "body": stream(seed, env, run_id, generation, slot, BODY),
        "brain": stream(seed, env, run_id, generation, slot, BRAIN),
        "learn": stream(seed, env, run_id, generation, slot, LEARN),
    }
