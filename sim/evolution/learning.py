"""Lifetime learning in lock-step: every learner (RevDE by default, :mod:`sim.learning.learners`) asks, all candidates are evaluated at once, each is told."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from shared_cpg import Body, Robot
from shared_cpg.protocol import Protocol
from sim.evolution.config import EvolutionConfig
from sim.genome import brain_genotype as bg
from sim.genome.body_genotype import (
    BodyGenotype,
    develop,
)
from sim.learning import learners
from sim.physics.evaluator import EvaluationResult
from sim.physics.parallel import Job, evaluate_brains, evaluate_jobs
from sim.physics.robot_physics import Randomization, parameters_of, settings_with
from sim.physics.terrain import Terrain


@dataclass(frozen=True)
class LearningJob:
    """One learner: a body and the brain genotype its RevDE starts from."""

    key: tuple[str, int]  # ("birth" | "reevaluation", robot_id)
    body_genotype: BodyGenotype
    start_genotype: np.ndarray
    rng: np.random.Generator = field(repr=False)
    #: Draws each assessment's physics under domain randomization (None: not randomized).
    physics_rng: np.random.Generator | None = field(default=None, repr=False)


@dataclass(frozen=True)
class LearningOutcome:
    """What learning produced: rewards in order, the best vector and its evaluation."""

    job: LearningJob
    rewards: tuple[float, ...]
    best_vector: np.ndarray
    best: EvaluationResult
    evaluations: int

    @property
    def fitness_before(self) -> float:
        return self.rewards[0]

    @property
    def fitness_after(self) -> float:
        return self.best.fitness


def learn_all(
    jobs: Sequence[LearningJob],
    *,
    terrain: Terrain,
    config: EvolutionConfig,
    executor: Executor | None = None,
    on_evaluations: Callable[[int], None] | None = None,
    randomization: Randomization | None = None,
) -> list[LearningOutcome]:
    """Run every learner's RevDE in lock-step; all candidates of a round are evaluated at once.

    ``on_evaluations(k)`` is called after each round with the number of assessments it counted
    (for progress displays). Every assessment runs in ``config.physics``; with
    ``randomization`` (domain randomization) each instead draws its own friction, servo and
    latency parameters around those of ``config.physics`` from its learner's ``physics_rng``.
    """
    protocol = config.protocol
    bodies = [develop(job.body_genotype) for job in jobs]
    slots = [bg.gene_slots(body) for body in bodies]
    states = [
        learners.make_learner(
            config.learner,
            bg.brain_vector(job.start_genotype, s),
            params=config.learning,
            rng=job.rng,
            scale=config.initial_brain_scale,
        )
        for job, s in zip(jobs, slots, strict=True)
    ]
    best: list[tuple[float, np.ndarray, EvaluationResult] | None] = [None] * len(jobs)
    evaluations = [0] * len(jobs)
    histories: list[tuple[float, ...]] = [()] * len(jobs)
    budget = config.learning.budget

    run_batch = _batch_evaluator(
        jobs, bodies, slots, terrain=terrain, protocol=protocol, config=config, executor=executor,
        randomization=randomization,
    )  # fmt: skip

    # A body without hinges has nothing to learn: one evaluation (in the first round) stands
    # for its whole budget.
    static = [i for i, s in enumerate(slots) if s.size == 0]
    active = [i for i, s in enumerate(slots) if s.size > 0]

    def settle(i: int, vectors: np.ndarray, results: list[EvaluationResult]) -> None:
        if slots[i].size == 0:
            best[i] = (results[0].fitness, np.zeros(0), results[0])
            histories[i] = (results[0].fitness,) * budget
            evaluations[i] = 1
            return
        states[i].tell(np.array([r.fitness for r in results]))
        evaluations[i] += len(results)
        for v, r in zip(vectors, results, strict=True):
            if best[i] is None or r.fitness > best[i][0]:
                best[i] = (r.fitness, v.copy(), r)

    first_round = True
    while active or first_round:
        batches = [(i, np.zeros((1, 0))) for i in static] if first_round else []
        for i in active:
            candidates = states[i].ask()
            batches.append((i, candidates))
        _dispatch(batches, run_batch, executor, settle)
        if on_evaluations:
            on_evaluations(sum(budget if slots[i].size == 0 else len(c) for i, c in batches))
        active = [i for i in active if not states[i].done]
        first_round = False
    outcomes = []
    for i, job in enumerate(jobs):
        history = histories[i] if slots[i].size == 0 else states[i].history
        _, vector, result = best[i]
        outcomes.append(LearningOutcome(job, tuple(history), vector, result, evaluations[i]))
    return outcomes


def _batch_evaluator(
    jobs: Sequence[LearningJob],
    bodies: list[Body],
    slots: list[bg.GeneSlots],
    *,
    terrain: Terrain,
    protocol: Protocol,
    config: EvolutionConfig,
    executor: Executor | None,
    randomization: Randomization | None,
) -> Callable[[int, np.ndarray], list[EvaluationResult]]:
    """``run_batch(i, vectors)``: the results of learner ``i``'s candidate brain vectors, in order
    (under randomization, each in physics drawn from the learner's ``physics_rng``)."""
    around = parameters_of(config.physics)

    def run_batch(i: int, vectors: np.ndarray) -> list[EvaluationResult]:
        brains = [bg.brain_parameters(slots[i], v) for v in vectors]
        if randomization is None:
            return evaluate_brains(
                bodies[i], brains, terrain=terrain, protocol=protocol, control_hz=config.control_hz,
                physics=config.physics, executor=executor,
            )  # fmt: skip
        rng = jobs[i].physics_rng
        if rng is None:
            raise ValueError("domain randomization: every learning job needs a physics_rng")
        drawn = [settings_with(randomization.draw(around, rng), config.physics) for _ in brains]
        robots = [
            Robot(id=f"candidate-{k}", body=bodies[i], brain=b, control_hz=config.control_hz)
            for k, b in enumerate(brains)
        ]
        return evaluate_jobs(
            [Job(r, terrain, protocol, p) for r, p in zip(robots, drawn, strict=True)], executor=executor
        )

    return run_batch


def _dispatch(batches, run_batch, executor, settle) -> None:
    """Evaluate batches; with an executor, concurrently (each waits on its own futures)."""
    if not batches:
        return
    if executor is None:
        for i, vectors in batches:
            settle(i, vectors, run_batch(i, vectors))
        return
    threads = ThreadPoolExecutor(max_workers=min(len(batches), 64))
    try:
        futures = [(i, vectors, threads.submit(run_batch, i, vectors)) for i, vectors in batches]
        for i, vectors, future in futures:
            settle(i, vectors, future.result())
    except BaseException:
        # Interrupted (Ctrl-C, SIGTERM) or failed: do not wait for the rest of the round.
        threads.shutdown(wait=False, cancel_futures=True)
        raise
    threads.shutdown()
