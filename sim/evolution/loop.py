"""One run of the evolution loop, committed to its database one generation at a time (resumable)."""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from sim.evolution import records, step, storage
from sim.evolution.config import SYSTEMS, EvolutionConfig, config_to_dict, normalised_config
from sim.evolution.environments import environment, terrain_schedule
from sim.evolution.inheritance import inheritance
from sim.evolution.learning import learn_all
from sim.evolution.variation import Individual
from sim.genome import brain_genotype as bg
from sim.genome.body_genotype import (
    genotype_from_dict,
)
from sim.physics.robot_physics import Randomization
from sim.physics.terrain import Terrain


@dataclass(frozen=True)
class GenerationReport:
    """What a finished generation reports to a progress display."""

    system: str
    env: str
    run_id: int
    generation: int
    generations: int
    terrain: str
    evaluations: int
    elapsed_s: float
    best_fitness: float
    mean_fitness: float


def check_resumable(
    connection: sqlite3.Connection, run_id: int, *, system: str, env: str, seed: int, config: EvolutionConfig
) -> None:
    """Raise :class:`storage.StorageError` (one line) when the database holds ``run_id`` made with
    another system, environment, seed or config; nothing when it matches or is not there yet
    (``sim.evolve`` asks before it announces any work)."""
    row = storage.run_row(connection, run_id)
    if row is None:
        return
    stored = normalised_config(json.loads(row["config"]))
    config_json = json.dumps(config_to_dict(config), sort_keys=True)
    if (row["system"], row["env"], row["seed"], stored) != (system, env, seed, config_json):
        raise storage.StorageError(
            f"run {run_id}: the database holds a run with another system, environment, seed or config; "
            "expected the same ones to resume (or use another --out)"
        )


class Run:
    """One repetition of one experiment, stored in ``connection`` as ``run_id``."""

    def __init__(
        self,
        connection: sqlite3.Connection,
        *,
        system: str,
        env: str,
        run_id: int,
        seed: int,
        config: EvolutionConfig,
        executor: Executor | None = None,
        progress: Callable[[GenerationReport], None] | None = None,
        on_evaluations: Callable[[int], None] | None = None,
        randomization: Randomization | None = None,
    ):
        if system not in SYSTEMS:
            raise ValueError(f"system: expected one of {', '.join(SYSTEMS)}, got {system!r}")
        environment(env)
        self.db = connection
        self.system, self.env, self.run_id, self.seed, self.config = system, env, run_id, seed, config
        self.executor = executor
        self.progress = progress
        self.on_evaluations = on_evaluations
        self.randomization = randomization
        self.schedule = terrain_schedule(env, config.generations)
        self.terrains = {kind: Terrain(kind, seed=config.terrain_seed) for kind in set(self.schedule)}
        self.context = step.RunContext(
            seed, env, run_id, config, tuple(self.schedule), inheritance(system), randomization is not None
        )

    # -- state ------------------------------------------------------------------------------

    def _start_or_resume(self) -> tuple[int, list[Individual], int]:
        """(next generation, population, next robot id) from the database."""
        row = storage.run_row(self.db, self.run_id)
        config_json = json.dumps(config_to_dict(self.config), sort_keys=True)
        if row is None:
            with storage.transaction(self.db):
                storage.insert_rows(
                    self.db,
                    "runs",
                    [
                        {
                            "run_id": self.run_id,
                            "system": self.system,
                            "env": self.env,
                            "seed": self.seed,
                            "config": config_json,
                            "schedule": json.dumps(list(self.schedule)),
                            "last_generation": -1,
                            "finished": 0,
                            "started_utc": _now(),
                            "finished_utc": None,
                        }
                    ],
                )
            return 0, [], 0
        check_resumable(self.db, self.run_id, system=self.system, env=self.env, seed=self.seed, config=self.config)
        last = int(row["last_generation"])
        if last < 0:
            return 0, [], 0
        return last + 1, self._load_population(last), self._next_robot_id()

    def _next_robot_id(self) -> int:
        return storage.next_robot_id(self.db, self.run_id)

    def _load_population(self, generation: int) -> list[Individual]:
        members = []
        for p in storage.population(self.db, self.run_id, generation):
            r = storage.robot_genotypes(self.db, self.run_id, p["robot_id"])
            inherited = storage.decode_array(r["brain_inherited"], bg.SHAPE)
            learned = storage.learned_brain(self.db, self.run_id, p["robot_id"], before_generation=generation + 1)
            heritable = self.context.inheritance.heritable(inherited, learned)
            members.append(
                Individual(
                    robot_id=p["robot_id"],
                    generation=r["generation"],
                    body_genotype=genotype_from_dict(json.loads(r["body_genotype"])),
                    brain_inherited=inherited,
                    heritable=heritable,
                    fitness_before=p["fitness_before"],
                    fitness_after=p["fitness_after"],
                )
            )
        return sorted(members, key=lambda m: m.robot_id)

    # -- the loop ---------------------------------------------------------------------------

    def run(self) -> list[Individual]:
        """Evolve to the last generation (resuming after the last committed one)."""
        generation, population, next_id = self._start_or_resume()
        evaluations = 0
        started = time.monotonic()
        while generation < self.config.generations:
            population, next_id, spent = self._generation(generation, population, next_id)
            evaluations += spent
            if self.progress:
                fitness = [m.fitness_after for m in population]
                self.progress(
                    GenerationReport(
                        self.system, self.env, self.run_id, generation, self.config.generations, self.schedule[generation],
                        evaluations, time.monotonic() - started, max(fitness), float(np.mean(fitness)),
                    )
                )  # fmt: skip
            generation += 1
        with storage.transaction(self.db):
            storage.mark_run_finished(self.db, self.run_id, finished_utc=_now())
        return population

    def _generation(self, g: int, population: list[Individual], next_id: int) -> tuple[list[Individual], int, int]:
        """Ask, learn, tell, store: one generation, committed whole."""
        plan = step.ask(step.GenerationState(g, tuple(population), next_id), self.context)
        outcomes = learn_all(
            plan.jobs, terrain=self.terrains[self.schedule[g]], config=self.config, executor=self.executor,
            on_evaluations=self.on_evaluations, randomization=self.randomization,
        )  # fmt: skip
        state, record = step.tell(plan, outcomes, self.context)
        records.write_generation(self.db, record, self.context)
        return list(state.population), state.next_id, record.evaluations


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
