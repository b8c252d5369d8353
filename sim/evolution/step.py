"""One generation as ask and tell, on plain state (the loop's arithmetic; no database).

:func:`ask` takes the state after generation g - 1 and returns the plan of generation g: the
births (random robots in generation 0; children of tournament-selected parents later), the
survivors, and which survivors learn again because the terrain changed. The caller has the
plan's learning jobs evaluated (:func:`sim.evolution.learning.learn_all`) and hands the outcomes
to :func:`tell`, which applies the inheritance strategy and returns the next state and a
:class:`GenerationRecord` of everything that happened; :mod:`sim.evolution.records` turns the
record into database rows. Every random choice comes from the run's streams
(:mod:`sim.evolution.streams`), so ask and tell are functions of their arguments.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sim.evolution.config import EvolutionConfig
from sim.evolution.inheritance import Inheritance
from sim.evolution.learning import LearningJob, LearningOutcome
from sim.evolution.streams import INIT, PHYSICS, RELEARN, RELEARN_PHYSICS, SELECT, child_streams, stream
from sim.evolution.variation import Individual, make_child_genotypes, select_parents, select_survivors
from sim.genome import brain_genotype as bg
from sim.genome.body_genotype import develop, random_body_genotype


@dataclass(frozen=True)
class RunContext:
    """What stays fixed over a run: its identity, configuration, schedule and inheritance."""

    seed: int
    env: str
    run_id: int
    config: EvolutionConfig
    schedule: tuple[str, ...]
    inheritance: Inheritance
    randomized: bool = False

    def physics_rng(self, g: int, slot: int, purpose: int) -> np.random.Generator | None:
        """A learner's own stream of physics draws (domain randomization only)."""
        return stream(self.seed, self.env, self.run_id, g, slot, purpose) if self.randomized else None


@dataclass(frozen=True)
class GenerationState:
    """The population after a generation (empty before generation 0) and the next robot id."""

    generation: int
    population: tuple[Individual, ...]
    next_id: int


class Birth(NamedTuple):
    """A robot born in a generation: its id, its learning job, its parents (None in generation 0)
    and the fitter of them."""

    robot_id: int
    job: LearningJob
    parents: tuple[Individual, Individual] | None
    fitter: Individual | None


@dataclass(frozen=True)
class Plan:
    """What :func:`ask` decided for generation ``generation``."""

    generation: int
    births: tuple[Birth, ...]
    survivors: tuple[Individual, ...]
    relearn: tuple[LearningJob, ...]  # empty unless the terrain changed
    next_id: int

    @property
    def jobs(self) -> list[LearningJob]:
        return [b.job for b in self.births] + list(self.relearn)


class Relearned(NamedTuple):
    """A survivor that learned again after a change of terrain."""

    before: Individual  # as it was in the old terrain
    after: Individual  # with its new fitness and heritable brain
    outcome: LearningOutcome
    learned: np.ndarray  # the re-learned brain genotype


class Born(NamedTuple):
    birth: Birth
    child: Individual
    outcome: LearningOutcome
    learned: np.ndarray  # the learned brain genotype


@dataclass(frozen=True)
class GenerationRecord:
    """Everything generation ``generation`` did, in the order it is stored."""

    generation: int
    terrain: str
    previous_terrain: str | None
    survivors: tuple[Individual, ...]  # as they enter the new population
    relearned: tuple[Relearned, ...]
    born: tuple[Born, ...]
    evaluations: int


def learned_genotype(outcome: LearningOutcome) -> np.ndarray:
    """The learned brain vector written back into the job's start genotype (the inverse map)."""
    slots = bg.gene_slots(develop(outcome.job.body_genotype))
    return bg.inverse(outcome.job.start_genotype, slots, outcome.best_vector)


def ask(state: GenerationState, ctx: RunContext) -> Plan:
    """The plan of generation ``state.generation``: births, survivors and re-learning."""
    g, c, next_id = state.generation, ctx.config, state.next_id
    births: list[Birth] = []
    if g == 0:
        for slot in range(c.population_size):
            rng = stream(ctx.seed, ctx.env, ctx.run_id, 0, slot, INIT)
            body = random_body_genotype(rng, neat=c.neat)
            brain = bg.random_brain_genotype(rng, scale=c.initial_brain_scale)
            learn_rng = child_streams(ctx.seed, ctx.env, ctx.run_id, 0, slot)["learn"]
            key = ("birth", next_id + slot)
            job = LearningJob(key, body, brain, learn_rng, ctx.physics_rng(0, slot, PHYSICS))
            births.append(Birth(next_id + slot, job, None, None))
        survivors: list[Individual] = []
    else:
        population = list(state.population)
        pairs = select_parents(
            population, stream(ctx.seed, ctx.env, ctx.run_id, g, 0, SELECT),
            count=c.offspring_size, tournament_size=c.tournament_size,
        )  # fmt: skip
        for slot, pair in enumerate(pairs):
            streams = child_streams(ctx.seed, ctx.env, ctx.run_id, g, slot)
            body, brain, fitter = make_child_genotypes(pair, streams, c)
            job = LearningJob(
                ("birth", next_id + slot), body, brain, streams["learn"], ctx.physics_rng(g, slot, PHYSICS)
            )
            births.append(Birth(next_id + slot, job, pair, fitter))
        survivors = select_survivors(population, c.survivors)
    relearn = []
    if g > 0 and ctx.schedule[g] != ctx.schedule[g - 1]:
        for m in survivors:
            rng = stream(ctx.seed, ctx.env, ctx.run_id, g, m.robot_id, RELEARN)
            physics_rng = ctx.physics_rng(g, m.robot_id, RELEARN_PHYSICS)
            relearn.append(LearningJob(("reevaluation", m.robot_id), m.body_genotype, m.heritable, rng, physics_rng))
    return Plan(g, tuple(births), tuple(survivors), tuple(relearn), next_id + len(births))


def tell(plan: Plan, outcomes: Sequence[LearningOutcome], ctx: RunContext) -> tuple[GenerationState, GenerationRecord]:
    """The next state and the record of generation ``plan.generation``, from the plan and the
    outcomes of its jobs (in any order)."""
    g = plan.generation
    by_key = {o.job.key: o for o in outcomes}
    survivors: list[Individual] = []
    relearned: list[Relearned] = []
    for m in plan.survivors:
        if plan.relearn:
            o = by_key[("reevaluation", m.robot_id)]
            learned = learned_genotype(o)
            after = dataclasses.replace(
                m, heritable=ctx.inheritance.heritable(m.heritable, learned),
                fitness_before=o.fitness_before, fitness_after=o.fitness_after,
            )  # fmt: skip
            relearned.append(Relearned(m, after, o, learned))
            m = after
        survivors.append(m)
    born: list[Born] = []
    for birth in plan.births:
        o = by_key[birth.job.key]
        learned = learned_genotype(o)
        heritable = ctx.inheritance.heritable(birth.job.start_genotype, learned)
        child = Individual(birth.robot_id, g, birth.job.body_genotype, birth.job.start_genotype, heritable,
                           o.fitness_before, o.fitness_after)  # fmt: skip
        born.append(Born(birth, child, o, learned))
    population = sorted([*survivors, *(b.child for b in born)], key=lambda m: m.robot_id)  # tournaments index into it
    record = GenerationRecord(
        g, ctx.schedule[g], ctx.schedule[g - 1] if g > 0 else None, tuple(survivors), tuple(relearned),
        tuple(born), sum(o.evaluations for o in outcomes),
    )  # fmt: skip
    return GenerationState(g + 1, tuple(population), plan.next_id), record
