"""One run of the evolution loop, committed to its database one generation at a time (resumable)."""

from __future__ import annotations

import dataclasses
import json
import sqlite3
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np

from shared_cpg import BrainParameters, Robot, robot_to_dict
from sim.evolution import storage
from sim.evolution.config import SYSTEMS, EvolutionConfig, config_to_dict, normalised_config
from sim.evolution.environments import environment, terrain_schedule
from sim.evolution.learning import LearningJob, LearningOutcome, learn_all
from sim.evolution.streams import INIT, PHYSICS, RELEARN, RELEARN_PHYSICS, SELECT, child_streams, stream
from sim.evolution.variation import Individual, make_child_genotypes, select_parents, select_survivors
from sim.genome import brain_genotype as bg
from sim.genome.body_genotype import (
    develop,
    genotype_from_dict,
    genotype_to_dict,
    random_body_genotype,
)
from sim.genome.morphology import descriptors
from sim.physics.evaluator import EvaluationResult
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


def _robot_json(outcome: LearningOutcome, *, name: str, control_hz: float, meta: dict[str, Any]) -> str:
    body = develop(outcome.job.body_genotype)
    slots = bg.gene_slots(body)
    brain = bg.brain_parameters(slots, outcome.best_vector) if slots.size else BrainParameters((), ())
    robot = Robot(id=name, body=body, brain=brain, control_hz=control_hz, meta=meta)
    return json.dumps(robot_to_dict(robot), sort_keys=False)


def _learned_genotype(outcome: LearningOutcome) -> np.ndarray:
    slots = bg.gene_slots(develop(outcome.job.body_genotype))
    return bg.inverse(outcome.job.start_genotype, slots, outcome.best_vector)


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
            if self.system == "lamarckian":
                heritable = storage.learned_brain(self.db, self.run_id, p["robot_id"], before_generation=generation + 1)
            else:
                heritable = inherited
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
        c = self.config
        kind = self.schedule[g]
        terrain = self.terrains[kind]
        births: list[tuple[int, LearningJob, tuple[Individual, Individual] | None, Individual | None]] = []
        if g == 0:
            for slot in range(c.population_size):
                rng = stream(self.seed, self.env, self.run_id, 0, slot, INIT)
                body = random_body_genotype(rng, neat=c.neat)
                brain = bg.random_brain_genotype(rng, scale=c.initial_brain_scale)
                learn_rng = child_streams(self.seed, self.env, self.run_id, 0, slot)["learn"]
                births.append(
                    (
                        next_id + slot,
                        LearningJob(
                            ("birth", next_id + slot), body, brain, learn_rng, self._physics_rng(0, slot, PHYSICS)
                        ),
                        None,
                        None,
                    )
                )
            survivors: list[Individual] = []
        else:
            pairs = select_parents(
                population, stream(self.seed, self.env, self.run_id, g, 0, SELECT),
                count=c.offspring_size, tournament_size=c.tournament_size,
            )  # fmt: skip
            for slot, pair in enumerate(pairs):
                streams = child_streams(self.seed, self.env, self.run_id, g, slot)
                body, brain, fitter = make_child_genotypes(pair, streams, c)
                births.append(
                    (
                        next_id + slot,
                        LearningJob(
                            ("birth", next_id + slot),
                            body,
                            brain,
                            streams["learn"],
                            self._physics_rng(g, slot, PHYSICS),
                        ),
                        pair,
                        fitter,
                    )
                )
            survivors = select_survivors(population, c.survivors)
        changed = g > 0 and self.schedule[g] != self.schedule[g - 1]
        relearn = []
        if changed:
            for m in survivors:
                rng = stream(self.seed, self.env, self.run_id, g, m.robot_id, RELEARN)
                physics_rng = self._physics_rng(g, m.robot_id, RELEARN_PHYSICS)
                relearn.append(
                    LearningJob(("reevaluation", m.robot_id), m.body_genotype, m.heritable, rng, physics_rng)
                )
        jobs = [job for _, job, _, _ in births] + relearn
        outcomes = learn_all(
            jobs, terrain=terrain, config=c, executor=self.executor, on_evaluations=self.on_evaluations,
            randomization=self.randomization,
        )  # fmt: skip
        by_key = {o.job.key: o for o in outcomes}

        robots_rows, curves, reevaluation_rows, population_rows = [], [], [], []
        new_population: list[Individual] = []
        for m in survivors:
            if changed:
                o = by_key[("reevaluation", m.robot_id)]
                learned = _learned_genotype(o)
                reevaluation_rows.append(
                    {
                        "run_id": self.run_id, "generation": g, "robot_id": m.robot_id,
                        "terrain_old": self.schedule[g - 1], "terrain_new": kind, "fitness_old": m.fitness_after,
                        "fitness_before": o.fitness_before, "fitness_after": o.fitness_after,
                        "brain_start": storage.encode_array(m.heritable), "brain_learned": storage.encode_array(learned),
                        "robot_json": _robot_json(o, name=self._name(m.robot_id), control_hz=c.control_hz,
                                                  meta=self._meta(m.robot_id, g)),
                        "evaluations": o.evaluations, "targets_reached": o.best.targets_reached,
                        "path_length": o.best.path_length, "trajectory": _encode_trajectory(o.best),
                    }
                )  # fmt: skip
                curves.append(self._curve_row(m.robot_id, g, "reevaluation", o))
                heritable = learned if self.system == "lamarckian" else m.heritable
                m = dataclasses.replace(
                    m, heritable=heritable, fitness_before=o.fitness_before, fitness_after=o.fitness_after
                )
            new_population.append(m)
            population_rows.append(self._population_row(g, m, "survivor", kind))
        spent = sum(o.evaluations for o in outcomes)
        for robot_id, job, pair, fitter in births:
            o = by_key[job.key]
            body = develop(job.body_genotype)
            learned = _learned_genotype(o)
            traits = descriptors(body)
            robots_rows.append(
                {
                    "run_id": self.run_id, "robot_id": robot_id, "generation": g,
                    "parent1_id": pair[0].robot_id if pair else None, "parent2_id": pair[1].robot_id if pair else None,
                    "fitter_parent_id": fitter.robot_id if fitter else None, "terrain": kind,
                    "body_genotype": json.dumps(genotype_to_dict(job.body_genotype)),
                    "brain_inherited": storage.encode_array(job.start_genotype), "brain_learned": storage.encode_array(learned),
                    "robot_json": _robot_json(o, name=self._name(robot_id), control_hz=c.control_hz, meta=self._meta(robot_id, g)),
                    "n_modules": len(body.modules), "n_hinges": len(body.hinges), "brain_size": int(o.best_vector.size),
                    "evaluations": o.evaluations, "fitness_before": o.fitness_before, "fitness_after": o.fitness_after,
                    "targets_reached": o.best.targets_reached, "path_length": o.best.path_length,
                    "trajectory": _encode_trajectory(o.best),
                    **{name: float(traits[name]) for name in storage.DESCRIPTOR_COLUMNS},
                }
            )  # fmt: skip
            curves.append(self._curve_row(robot_id, g, "birth", o))
            heritable = learned if self.system == "lamarckian" else job.start_genotype
            child = Individual(
                robot_id, g, job.body_genotype, job.start_genotype, heritable, o.fitness_before, o.fitness_after
            )
            new_population.append(child)
            population_rows.append(self._population_row(g, child, "offspring", kind))
        new_population.sort(key=lambda m: m.robot_id)  # canonical order: tournaments index into it
        with storage.transaction(self.db):
            storage.insert_rows(self.db, "robots", robots_rows)
            storage.insert_rows(self.db, "learning_curves", curves)
            storage.insert_rows(self.db, "reevaluations", reevaluation_rows)
            storage.insert_rows(self.db, "population", population_rows)
            storage.set_last_generation(self.db, self.run_id, g)
        return new_population, next_id + len(births), spent

    def _physics_rng(self, g: int, slot: int, purpose: int) -> np.random.Generator | None:
        """A learner's own stream of physics draws (domain randomization only)."""
        return stream(self.seed, self.env, self.run_id, g, slot, purpose) if self.randomization else None

    def _name(self, robot_id: int) -> str:
        return f"{self.env}-{self.system}-run{self.run_id}-robot{robot_id}"

    def _meta(self, robot_id: int, generation: int) -> dict[str, Any]:
        return {"provenance": {"env": self.env, "system": self.system, "run": self.run_id, "robot_id": robot_id,
                               "generation": generation, "seed": self.seed}}  # fmt: skip

    def _curve_row(self, robot_id: int, g: int, kind: str, o: LearningOutcome) -> dict[str, Any]:
        return {"run_id": self.run_id, "robot_id": robot_id, "generation": g, "kind": kind,
                "rewards": storage.encode_array(np.asarray(o.rewards))}  # fmt: skip

    def _population_row(self, g: int, m: Individual, role: str, kind: str) -> dict[str, Any]:
        return {"run_id": self.run_id, "generation": g, "robot_id": m.robot_id, "role": role, "terrain": kind,
                "fitness_before": m.fitness_before, "fitness_after": m.fitness_after}  # fmt: skip


def _encode_trajectory(result: EvaluationResult) -> bytes:
    return storage.encode_array(np.asarray(result.trajectory, dtype=float).reshape(-1, 3))


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
