"""The lifetime learner as a choice behind one interface: RevDE (the paper's), random search, CMA-ES.

Every learner searches one robot's brain parameter vector starting from the inherited vector
``x0`` and spends exactly the same assessments in the same rounds, so the choice changes how
candidates are proposed and nothing else (budget accounting, seeds, lock-step parallelism and
storage are shared):

* round 0: ``population_size`` candidates, the first of them ``x0`` itself (its reward is the
  fitness before learning);
* every later round: ``3 x population_size`` candidates, for ``iterations - 1`` rounds;
* budget: ``population_size + (iterations - 1) x 3 x population_size`` (280 with SPEC 7's
  10 x 10), the ``budget`` of :class:`sim.learning.revde.RevDEParameters`;
* the learned vector is the best candidate assessed (ties: the first), whatever the learner.

The learners:

``revde`` (default, SPEC 7; Tomczak et al. 2020)
    :mod:`sim.learning.revde` unchanged: round 0 is ``x0`` and ``x0 + N(0, initial_sigma)`` copies, then
    reversible DE triplets with crossover and keep-the-best selection.
``random`` (the control)
    Round 0 is ``x0`` and uniform draws in ``[-scale, scale]`` (the range of a generation-0 brain
    gene), every later candidate another uniform draw: no use of the rewards at all. A learner
    that cannot beat this is not learning.
``cma`` (an alternative; Hansen's CMA-ES through the maintained ``cma`` package)
    Round 0 is the same as RevDE's (``x0`` and ``x0 + N(0, initial_sigma)`` copies); CMA-ES then
    starts from the best of round 0 with step size ``initial_sigma`` and population
    ``3 x population_size``, one CMA generation per round. Its normal draws come from the
    learner's own generator (the ``randn`` option), so it never touches NumPy's global state.

A learner is an object with :meth:`ask` (the next round's candidates), :meth:`tell` (their
rewards, same order), ``done``, ``history`` (every reward in assessment order), ``best_vector``
and ``best_reward``. Learners maximise. The generator given to :func:`make_learner` is the only
source of randomness, so a learner's result depends on its generator and rewards alone, never
on how its evaluations were scheduled.
"""

from __future__ import annotations

from typing import Protocol as TypingProtocol

import numpy as np

from sim.learning import revde

LEARNERS = ("revde", "random", "cma")
DEFAULT_LEARNER = "revde"


class Learner(TypingProtocol):
    """What :func:`sim.evolution.learn_all` needs from a learner."""

    @property
    def done(self) -> bool: ...

    @property
    def history(self) -> tuple[float, ...]: ...

    @property
    def best_vector(self) -> np.ndarray | None: ...

    @property
    def best_reward(self) -> float: ...

    def ask(self) -> np.ndarray: ...

    def tell(self, rewards: np.ndarray) -> None: ...


class _Rounds:
    """Budget, round sizes, best-so-far and history, shared by every learner."""

    def __init__(self, x0: np.ndarray, params: revde.RevDEParameters, rng: np.random.Generator):
        if params.population_size < 3 or params.iterations < 1:
            raise ValueError("learning: expected population_size >= 3 and iterations >= 1")
        self.x0 = np.asarray(x0, dtype=float).copy()
        self.params = params
        self.rng = rng
        self.iteration = 0
        self.history: tuple[float, ...] = ()
        self.best_vector: np.ndarray | None = None
        self.best_reward = -np.inf
        self._pending: np.ndarray | None = None

    @property
    def done(self) -> bool:
        return self.iteration >= self.params.iterations

    def round_size(self) -> int:
        return self.params.population_size if self.iteration == 0 else 3 * self.params.population_size

    def ask(self) -> np.ndarray:
        if self.done:
            raise ValueError("learner: the budget is spent; no more candidates")
        if self._pending is not None:
            raise ValueError("learner: tell the rewards of the last ask first")
        candidates = np.asarray(self._propose(), dtype=float)
        assert candidates.shape == (self.round_size(), self.x0.size)
        self._pending = candidates
        return candidates

    def tell(self, rewards: np.ndarray) -> None:
        if self._pending is None:
            raise ValueError("learner: tell without a pending ask")
        candidates, self._pending = self._pending, None
        rewards = np.asarray(rewards, dtype=float)
        if rewards.shape != (len(candidates),):
            raise ValueError(f"learner: expected {len(candidates)} rewards, got shape {rewards.shape}")
        top = int(np.argmax(rewards))
        if self.best_vector is None or rewards[top] > self.best_reward:
            self.best_vector, self.best_reward = candidates[top].copy(), float(rewards[top])
        self.history = self.history + tuple(float(r) for r in rewards)
        self._update(candidates, rewards)
        self.iteration += 1

    def _initial_gaussian(self) -> np.ndarray:
        """x0 and x0 + N(0, initial_sigma) copies (RevDE's initial population)."""
        p = self.params
        noise = self.rng.normal(0.0, p.initial_sigma, size=(p.population_size - 1, self.x0.size))
        return np.vstack([self.x0[None, :], self.x0[None, :] + noise])

    def _propose(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _update(self, candidates: np.ndarray, rewards: np.ndarray) -> None:
        pass


class RevDELearner(_Rounds):
    """SPEC 7's RevDE (:mod:`sim.learning.revde`), the same draws in the same order as before the interface."""

    def __init__(self, x0, params, rng):
        super().__init__(x0, params, rng)
        self.state = revde.init(self.x0, params=params)

    def _propose(self) -> np.ndarray:
        self.state, candidates = revde.ask(self.state, self.rng)
        return candidates

    def _update(self, candidates, rewards) -> None:
        self.state = revde.tell(self.state, rewards)


class RandomSearchLearner(_Rounds):
    """x0, then uniform draws in [-scale, scale]: the control that ignores every reward."""

    def __init__(self, x0, params, rng, *, scale: float = 1.0):
        super().__init__(x0, params, rng)
        self.scale = float(scale)

    def _propose(self) -> np.ndarray:
        n = self.x0.size
        if self.iteration == 0:
            draws = self.rng.uniform(-self.scale, self.scale, size=(self.params.population_size - 1, n))
            return np.vstack([self.x0[None, :], draws])
        return self.rng.uniform(-self.scale, self.scale, size=(self.round_size(), n))


class CMAESLearner(_Rounds):
    """Round 0 as RevDE's, then CMA-ES (package ``cma``) from the best of round 0, one
    generation of ``3 x population_size`` per round."""

    def __init__(self, x0, params, rng):
        super().__init__(x0, params, rng)
        self.es = None

    def _propose(self) -> np.ndarray:
        if self.iteration == 0:
            return self._initial_gaussian()
        return np.asarray(self.es.ask(), dtype=float)

    def _update(self, candidates, rewards) -> None:
        if self.iteration == 0:
            import cma

            rng = self.rng
            start = candidates[int(np.argmax(rewards))]
            options = {
                "popsize": 3 * self.params.population_size,
                "randn": lambda *shape: rng.standard_normal(shape),
                "verbose": -9,
                # The budget decides when learning stops, not CMA-ES's own termination tests.
                "tolfun": 0,
                "tolfunhist": 0,
                "tolflatfitness": 10**9,
                "tolx": 0,
                "tolstagnation": 10**9,
                "maxiter": 10**9,
            }
            self.es = cma.CMAEvolutionStrategy(start, self.params.initial_sigma, options)
            return
        finite = np.where(np.isfinite(rewards), rewards, np.nanmin(np.where(np.isfinite(rewards), rewards, 0)) - 1e6)
        self.es.tell(list(candidates), list(-finite))  # CMA-ES minimises


def make_learner(
    name: str,
    x0: np.ndarray,
    *,
    params: revde.RevDEParameters,
    rng: np.random.Generator,
    scale: float = 1.0,
) -> Learner:
    """A learner of kind ``name`` (one of :data:`LEARNERS`) starting from ``x0``.

    Args:
        name: ``revde``, ``random`` or ``cma``.
        x0: the inherited brain parameter vector.
        params: budget and round structure (and RevDE's F, CR, initial sigma).
        rng: the learner's only source of randomness.
        scale: random search draws genes uniformly in [-scale, scale].

    Raises:
        ValueError: for an unknown learner name.
    """
    if name == "revde":
        return RevDELearner(x0, params, rng)
    if name == "random":
        return RandomSearchLearner(x0, params, rng, scale=scale)
    if name == "cma":
        return CMAESLearner(x0, params, rng)
    raise ValueError(f"learner: expected one of {', '.join(LEARNERS)}, got {name!r}")


__all__ = [
    "DEFAULT_LEARNER",
    "LEARNERS",
    "CMAESLearner",
    "Learner",
    "RandomSearchLearner",
    "RevDELearner",
    "make_learner",
]
