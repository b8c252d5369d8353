"""Reversible Differential Evolution (RevDE), the learner of SPEC 7, as an ask/tell optimiser.

RevDE (Tomczak, Weglarz-Tomczak and Eiben 2020, "Differential evolution with reversible linear
transformations") perturbs a triplet (w_i, w_j, w_k) of population members into three candidates

    v1 = w_i + F (w_j - w_k);  v2 = w_j + F (w_k - v1);  v3 = w_k + F (v1 - v2)

(an invertible linear map, so the three spread in every direction), then applies uniform
crossover: each element of v1, v2, v3 is kept with probability CR, otherwise it is the same
element of w_i, w_j, w_k. Each iteration draws ``population_size`` triplets (three distinct
members each) and so makes ``3 * population_size`` candidates; the best ``population_size`` of
parents plus candidates survive (ties go to the earlier, parents first). RevDE maximises.

The initial population is the inherited vector plus ``population_size - 1`` copies with
N(0, initial_sigma) noise. With the defaults (10, 10 iterations) a learner spends
10 + 9 x 30 = 280 assessments (SPEC 7).

The state is an immutable :class:`RevDEState`; :func:`ask` and :func:`tell` return new states
and take the random generator explicitly, so any number of learners can advance in lock-step
and a learner's result depends only on its generator, never on how evaluations are scheduled.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class RevDEParameters:
    """RevDE settings (SPEC 7). ``iterations`` counts the initial population as the first."""

    population_size: int = 10
    iterations: int = 10
    scaling_factor: float = 0.5
    crossover_probability: float = 0.9
    initial_sigma: float = 0.5

    @property
    def budget(self) -> int:
        """Assessments one learner spends: population + (iterations - 1) x 3 x population."""
        return self.population_size + (self.iterations - 1) * 3 * self.population_size


@dataclass(frozen=True)
class RevDEState:
    """Where a learner stands. ``population``/``rewards`` are empty before the first tell.

    Attributes:
        population: (population_size, n) current members, best first.
        rewards: their rewards.
        iteration: number of completed tells.
        best_vector: the best vector assessed so far (the learned brain).
        best_reward: its reward.
        history: every reward in assessment order (the learning curve).
        pending: candidates handed out by the last ask, awaiting tell.
    """

    params: RevDEParameters
    x0: np.ndarray
    population: np.ndarray
    rewards: np.ndarray
    iteration: int = 0
    best_vector: np.ndarray | None = None
    best_reward: float = -np.inf
    history: tuple[float, ...] = ()
    pending: np.ndarray | None = field(default=None, repr=False)

    @property
    def done(self) -> bool:
        return self.iteration >= self.params.iterations


def init(x0: np.ndarray, *, params: RevDEParameters = RevDEParameters()) -> RevDEState:
    """A learner that starts from the inherited vector ``x0``."""
    x0 = np.asarray(x0, dtype=float).copy()
    if params.population_size < 3:
        raise ValueError("RevDE needs a population of at least 3 (a triplet)")
    empty = np.empty((0, x0.size))
    return RevDEState(params=params, x0=x0, population=empty, rewards=np.empty(0))


def ask(state: RevDEState, rng: np.random.Generator) -> tuple[RevDEState, np.ndarray]:
    """The next candidates to assess: the initial population first, then 3 per triplet."""
    if state.done:
        raise ValueError("RevDE: the budget is spent; no more candidates")
    if state.pending is not None:
        raise ValueError("RevDE: tell the rewards of the last ask first")
    p = state.params
    n = state.x0.size
    if state.iteration == 0:
        noise = rng.normal(0.0, p.initial_sigma, size=(p.population_size - 1, n))
        candidates = np.vstack([state.x0[None, :], state.x0[None, :] + noise])
    else:
        w = state.population
        blocks = []
        for _ in range(p.population_size):
            i, j, k = rng.choice(len(w), size=3, replace=False)
            wi, wj, wk = w[i], w[j], w[k]
            f = p.scaling_factor
            v1 = wi + f * (wj - wk)
            v2 = wj + f * (wk - v1)
            v3 = wk + f * (v1 - v2)
            keep = rng.random((3, n)) < p.crossover_probability
            blocks.append(np.where(keep, np.stack([v1, v2, v3]), np.stack([wi, wj, wk])))
        candidates = np.vstack(blocks)
    return replace(state, pending=candidates), candidates


def tell(state: RevDEState, rewards: np.ndarray) -> RevDEState:
    """Feed back the rewards of the last :func:`ask`'s candidates (same order)."""
    if state.pending is None:
        raise ValueError("RevDE: tell without a pending ask")
    candidates = state.pending
    rewards = np.asarray(rewards, dtype=float)
    if rewards.shape != (len(candidates),):
        raise ValueError(f"RevDE: expected {len(candidates)} rewards, got shape {rewards.shape}")
    best_vector, best_reward = state.best_vector, state.best_reward
    top = int(np.argmax(rewards))
    if best_vector is None or rewards[top] > best_reward:
        best_vector, best_reward = candidates[top].copy(), float(rewards[top])
    pool = np.vstack([state.population, candidates])
    pool_rewards = np.concatenate([state.rewards, rewards])
    keep = np.argsort(-pool_rewards, kind="stable")[: state.params.population_size]
    return replace(
        state,
        population=pool[keep],
        rewards=pool_rewards[keep],
        iteration=state.iteration + 1,
        best_vector=best_vector,
        best_reward=best_reward,
        history=state.history + tuple(float(r) for r in rewards),
        pending=None,
    )


def learn(
    x0: np.ndarray,
    objective: Callable[[np.ndarray], np.ndarray],
    rng: np.random.Generator,
    *,
    params: RevDEParameters = RevDEParameters(),
) -> RevDEState:
    """Run one learner to the end; ``objective`` maps a (k, n) batch to k rewards."""
    state = init(x0, params=params)
    while not state.done:
        state, candidates = ask(state, rng)
        state = tell(state, objective(candidates))
    return state
