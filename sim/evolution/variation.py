"""Selection and variation (SPEC 8): tournaments, survivors, and a child's body and brain genotypes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim.evolution.config import EvolutionConfig
from sim.genome import brain_genotype as bg
from sim.genome.body_genotype import (
    BodyGenotype,
    crossover,
)
from sim.genome.body_genotype import mutate as mutate_body


@dataclass(frozen=True)
class Individual:
    """A population member. ``heritable`` is what its children's brains are copies of."""

    robot_id: int
    generation: int
    body_genotype: BodyGenotype
    brain_inherited: np.ndarray
    heritable: np.ndarray
    fitness_before: float
    fitness_after: float


def _tournament(population: Sequence[Individual], rng: np.random.Generator, size: int) -> Individual:
    contestants = [population[int(k)] for k in rng.integers(len(population), size=size)]
    winner = contestants[0]
    for c in contestants[1:]:
        if c.fitness_after > winner.fitness_after:
            winner = c
    return winner


def select_parents(
    population: Sequence[Individual], rng: np.random.Generator, *, count: int, tournament_size: int = 2
) -> list[tuple[Individual, Individual]]:
    """``count`` parent pairs, each from two tournaments with replacement."""
    return [
        (_tournament(population, rng, tournament_size), _tournament(population, rng, tournament_size))
        for _ in range(count)
    ]


def select_survivors(population: Sequence[Individual], count: int) -> list[Individual]:
    """The best ``count`` by fitness after learning (ties: the older robot)."""
    return sorted(population, key=lambda m: (-m.fitness_after, m.robot_id))[:count]


def make_child_genotypes(
    parents: tuple[Individual, Individual], streams: dict[str, np.random.Generator], config: EvolutionConfig
) -> tuple[BodyGenotype, np.ndarray, Individual]:
    """Body and brain genotype of one child, and its fitter parent (SPEC 8)."""
    first, second = parents
    fitter, other = (first, second) if first.fitness_after >= second.fitness_after else (second, first)
    rng = streams["body"]
    body = fitter.body_genotype
    if rng.random() < config.body_crossover_probability:
        body = crossover(fitter.body_genotype, other.body_genotype, rng)
    if rng.random() < config.body_mutation_probability:
        body = mutate_body(body, rng, neat=config.neat)
    brain = bg.mutate(
        fitter.heritable,
        streams["brain"],
        probability=config.brain_mutation_probability,
        sigma=config.brain_mutation_sigma,
    )
    return body, brain, fitter
