"""The evolution loop of SPEC 8: (mu + lambda) evolution of bodies and brains with RevDE learning.

One *run* evolves ``population_size`` (mu) robots for ``generations`` generations in one
environment (:mod:`sim.environments`) under one *system*:

* generation 0: mu random robots (a random CPPN with 10 NEAT mutations, a uniform random brain
  genotype) are born;
* every later generation: 2 x lambda binary tournaments with replacement on the fitness after
  learning pick lambda parent pairs; the child's body is the NEAT crossover of the pair (fitter
  parent first) with probability 0.8, else a copy of the fitter parent's, then mutated with
  probability 0.8; its brain genotype is the fitter parent's heritable brain genotype with every
  gene, with probability 0.8, getting N(0, 0.5) added (asexual, SPEC 3);
* every newborn learns: RevDE (:mod:`sim.revde`) searches its brain parameter vector starting
  from the inherited one; fitness before learning = the inherited vector's score, fitness after
  = the best found;
* Lamarckian: the learned vector is written back into the genotype (inverse map), which is
  what the robot passes on; Darwinian: the robot passes on the genotype it inherited. Nothing
  else differs, and both systems start from the same generation 0 for the same seed;
* the best mu - lambda of the previous generation survive beside the lambda children; when the
  terrain of a generation differs from the previous one, every survivor learns again in the new
  terrain from its heritable genotype (Lamarckian survivors then pass on the re-learned
  genotype), and both fitnesses are stored.

Determinism and resume: every random choice comes from a generator derived from
``(seed, environment, run, generation, slot, purpose)`` with ``numpy.random.SeedSequence``, and
MuJoCo evaluations are deterministic, so results never depend on how evaluations are scheduled
over workers, and a run resumed from its last committed generation re-derives exactly the
generators an uninterrupted run would have used. The systems share the derivation (no system in
the key), so Lamarckian and Darwinian runs with the same seed start from identical populations.

Learning runs in lock-step: all learners of a generation (the children and, at a terrain
change, the survivors) ask RevDE for their candidates, every candidate of every learner is
evaluated concurrently through :func:`sim.parallel.evaluate_brains`, and each learner is told
its rewards. A body without hinges has nothing to learn: it is evaluated once and that fitness
stands for every assessment of its budget.
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from shared_cpg import SIM_TARGETS, BrainParameters, Robot, robot_to_dict
from sim import brain_genotype as bg
from sim import revde, storage
from sim.body_genotype import (
    BodyGenotype,
    NeatParameters,
    crossover,
    develop,
    genotype_from_dict,
    genotype_to_dict,
    random_body_genotype,
)
from sim.body_genotype import mutate as mutate_body
from sim.environments import environment, stream_key, terrain_schedule
from sim.evaluator import EvaluationResult, Protocol
from sim.model import LEGACY_PHYSICS, PhysicsSettings
from sim.morphology import descriptors
from sim.parallel import evaluate_brains
from sim.terrain import Terrain

SYSTEMS = ("lamarckian", "darwinian")


@dataclass(frozen=True)
class EvolutionConfig:
    """Everything that decides a run besides its seed (SPEC 7 and 8 numbers by default).

    Attributes:
        preset: the preset this config started from (informational).
        population_size: mu.
        offspring_size: lambda; mu - lambda survive each generation.
        generations: including the initial one.
        tournament_size: contestants per tournament (binary = 2), drawn with replacement.
        body_crossover_probability: chance a child's body is a crossover (else a copy).
        body_mutation_probability: chance the child's body is then mutated.
        brain_mutation_probability: per-gene chance of N(0, brain_mutation_sigma) noise.
        brain_mutation_sigma: standard deviation of that noise.
        initial_brain_scale: generation 0 brain genes are U(-scale, scale).
        learning: RevDE settings; ``learning.budget`` assessments per learner.
        evaluation_duration_s: simulated seconds per assessment.
        sample_hz: trajectory sampling rate for the fitness.
        targets: the navigation targets P1..PN.
        control_hz: CPG/controller rate.
        terrain_seed: seed of the rugged height field.
        neat: body genotype mutation settings.
        physics: the MuJoCo settings of every assessment (recorded with the run; a database
            whose config has none was made with :data:`sim.model.LEGACY_PHYSICS`).
    """

    preset: str = "paper"
    population_size: int = 50
    offspring_size: int = 25
    generations: int = 30
    tournament_size: int = 2
    body_crossover_probability: float = 0.8
    body_mutation_probability: float = 0.8
    brain_mutation_probability: float = 0.8
    brain_mutation_sigma: float = 0.5
    initial_brain_scale: float = 1.0
    learning: revde.RevDEParameters = field(default_factory=revde.RevDEParameters)
    evaluation_duration_s: float = 60.0
    sample_hz: float = 5.0
    targets: tuple[tuple[float, float], ...] = SIM_TARGETS
    control_hz: float = 20.0
    terrain_seed: int = 0
    neat: NeatParameters = field(default_factory=NeatParameters)
    physics: PhysicsSettings = field(default_factory=PhysicsSettings)

    @property
    def protocol(self) -> Protocol:
        return Protocol(duration_s=self.evaluation_duration_s, targets=self.targets, sample_hz=self.sample_hz)

    @property
    def survivors(self) -> int:
        return self.population_size - self.offspring_size


PRESETS: dict[str, EvolutionConfig] = {
    # SPEC 7-8: 50 + 25, 30 generations, 280 assessments of 60 s per learner.
    "paper": EvolutionConfig(),
    # Smoke scale: both systems on one dynamic environment in minutes on 2 cores. Not science.
    "quick": EvolutionConfig(
        preset="quick",
        population_size=8,
        offspring_size=4,
        generations=6,
        learning=revde.RevDEParameters(population_size=5, iterations=3),
        evaluation_duration_s=8.0,
    ),
    # Tests: seconds.
    "micro": EvolutionConfig(
        preset="micro",
        population_size=4,
        offspring_size=2,
        generations=4,
        learning=revde.RevDEParameters(population_size=3, iterations=2),
        evaluation_duration_s=0.6,
    ),
}


class ConfigError(ValueError):
    """A configuration document or override that does not fit :class:`EvolutionConfig`."""


def config_to_dict(config: EvolutionConfig) -> dict[str, Any]:
    data = dataclasses.asdict(config)
    data["targets"] = [list(t) for t in config.targets]
    return data


def config_from_dict(
    data: dict[str, Any], *, base: EvolutionConfig | None = None, source: str = "config"
) -> EvolutionConfig:
    """Build a config from ``base`` (default: the preset named in ``data`` or paper) with the
    fields of ``data`` replaced; nested ``learning`` and ``neat`` may be partial.

    Raises:
        ConfigError: naming the unknown field or the value of the wrong type.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a JSON object")
    if base is None:
        base = PRESETS.get(data.get("preset", "paper"), PRESETS["paper"])
    fields = {f.name: f for f in dataclasses.fields(EvolutionConfig)}
    changes: dict[str, Any] = {}
    for key, value in data.items():
        if key not in fields:
            raise ConfigError(f"{source}: {key}: unknown field; expected one of {', '.join(fields)}")
        current = getattr(base, key)
        if key in ("learning", "neat", "physics"):
            if not isinstance(value, dict):
                raise ConfigError(f"{source}: {key}: expected an object")
            sub = {f.name for f in dataclasses.fields(current)}
            values = {}
            for k, v in value.items():
                if k not in sub:
                    raise ConfigError(f"{source}: {key}.{k}: unknown field; expected one of {', '.join(sorted(sub))}")
                if isinstance(getattr(current, k), tuple) and isinstance(v, list):
                    v = tuple(v)  # JSON and TOML arrays
                _check_type(f"{source}: {key}.{k}", getattr(current, k), v)
                values[k] = v
            try:
                changes[key] = dataclasses.replace(current, **values)
            except ValueError as error:  # PhysicsSettings checks its own values
                raise ConfigError(f"{source}: {key}.{error}") from None
        elif key == "targets":
            try:
                changes[key] = tuple((float(x), float(y)) for x, y in value)
            except (TypeError, ValueError):
                raise ConfigError(f"{source}: targets: expected a list of [x, y] pairs") from None
        else:
            _check_type(f"{source}: {key}", current, value)
            changes[key] = type(current)(value)
    config = dataclasses.replace(base, **changes)
    validate_config(config, source=source)
    return config


def recorded_physics(config: dict[str, Any]) -> PhysicsSettings:
    """The physics a stored run's config (``runs.config`` or the metadata's ``config``) was
    evaluated with: its ``physics`` object, or :data:`~sim.model.LEGACY_PHYSICS` for a database
    made before the config recorded physics."""
    if "physics" not in config:
        return LEGACY_PHYSICS
    return config_from_dict({"physics": config["physics"]}, base=EvolutionConfig(), source="stored config").physics


def _normalised_config(config: dict[str, Any]) -> str:
    """A stored config as JSON, with the physics it implies written out (see recorded_physics)."""
    full = dict(config)
    full["physics"] = json.loads(json.dumps(dataclasses.asdict(recorded_physics(config))))
    return json.dumps(full, sort_keys=True)


def _check_type(where: str, current: Any, value: Any) -> None:
    if isinstance(current, bool) or isinstance(value, bool):
        ok = isinstance(value, type(current))
    elif isinstance(current, int):
        ok = isinstance(value, int)
    elif isinstance(current, float):
        ok = isinstance(value, (int, float))
    else:
        ok = isinstance(value, type(current))
    if not ok:
        raise ConfigError(f"{where}: expected {type(current).__name__}, got {value!r}")


def validate_config(config: EvolutionConfig, *, source: str = "config") -> None:
    if not 0 < config.offspring_size <= config.population_size:
        raise ConfigError(f"{source}: offspring_size: expected 1..population_size, got {config.offspring_size}")
    if config.generations < 1:
        raise ConfigError(f"{source}: generations: expected at least 1, got {config.generations}")
    if config.learning.population_size < 3 or config.learning.iterations < 1:
        raise ConfigError(f"{source}: learning: expected population_size >= 3 and iterations >= 1")
    if config.evaluation_duration_s <= 0:
        raise ConfigError(f"{source}: evaluation_duration_s: expected a positive duration")
    if config.tournament_size < 1:
        raise ConfigError(f"{source}: tournament_size: expected at least 1")


# --- random streams --------------------------------------------------------------------------

_INIT, _SELECT, _BODY, _BRAIN, _LEARN, _RELEARN = range(6)


def stream(seed: int, env: str, run_id: int, generation: int, slot: int, purpose: int) -> np.random.Generator:
    """The generator of one random choice, derived from where it happens (see module doc)."""
    key = (stream_key(env), run_id, generation, slot, purpose)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key)))


def child_streams(seed: int, env: str, run_id: int, generation: int, slot: int) -> dict[str, np.random.Generator]:
    """The generators of the ``slot``-th child of ``generation``: body, brain and learning."""
    return {
        "body": stream(seed, env, run_id, generation, slot, _BODY),
        "brain": stream(seed, env, run_id, generation, slot, _BRAIN),
        "learn": stream(seed, env, run_id, generation, slot, _LEARN),
    }


# --- individuals and learning ----------------------------------------------------------------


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


@dataclass(frozen=True)
class LearningJob:
    """One learner: a body and the brain genotype its RevDE starts from."""

    key: tuple[str, int]  # ("birth" | "reevaluation", robot_id)
    body_genotype: BodyGenotype
    start_genotype: np.ndarray
    rng: np.random.Generator = field(repr=False)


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
) -> list[LearningOutcome]:
    """Run every learner's RevDE in lock-step; all candidates of a round are evaluated at once.

    ``on_evaluations(k)`` is called after each round with the number of assessments it counted
    (for progress displays).
    """
    protocol = config.protocol
    bodies = [develop(job.body_genotype) for job in jobs]
    slots = [bg.gene_slots(body) for body in bodies]
    states = [
        revde.init(bg.brain_vector(job.start_genotype, s), params=config.learning)
        for job, s in zip(jobs, slots, strict=True)
    ]
    best: list[tuple[float, np.ndarray, EvaluationResult] | None] = [None] * len(jobs)
    evaluations = [0] * len(jobs)
    histories: list[tuple[float, ...]] = [()] * len(jobs)
    budget = config.learning.budget

    def run_batch(i: int, vectors: np.ndarray) -> list[EvaluationResult]:
        brains = [bg.brain_parameters(slots[i], v) for v in vectors]
        return evaluate_brains(
            bodies[i], brains, terrain=terrain, protocol=protocol, control_hz=config.control_hz,
            physics=config.physics, executor=executor,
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
        states[i] = revde.tell(states[i], np.array([r.fitness for r in results]))
        evaluations[i] += len(results)
        for v, r in zip(vectors, results, strict=True):
            if best[i] is None or r.fitness > best[i][0]:
                best[i] = (r.fitness, v.copy(), r)

    first_round = True
    while active or first_round:
        batches = [(i, np.zeros((1, 0))) for i in static] if first_round else []
        for i in active:
            states[i], candidates = revde.ask(states[i], jobs[i].rng)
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


# --- one run ---------------------------------------------------------------------------------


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


def _robot_json(outcome: LearningOutcome, *, name: str, control_hz: float, meta: dict[str, Any]) -> str:
    body = develop(outcome.job.body_genotype)
    slots = bg.gene_slots(body)
    brain = bg.brain_parameters(slots, outcome.best_vector) if slots.size else BrainParameters((), ())
    robot = Robot(id=name, body=body, brain=brain, control_hz=control_hz, meta=meta)
    return json.dumps(robot_to_dict(robot), sort_keys=False)


def _learned_genotype(outcome: LearningOutcome) -> np.ndarray:
    slots = bg.gene_slots(develop(outcome.job.body_genotype))
    return bg.inverse(outcome.job.start_genotype, slots, outcome.best_vector)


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
    ):
        if system not in SYSTEMS:
            raise ValueError(f"system: expected one of {', '.join(SYSTEMS)}, got {system!r}")
        environment(env)
        self.db = connection
        self.system, self.env, self.run_id, self.seed, self.config = system, env, run_id, seed, config
        self.executor = executor
        self.progress = progress
        self.on_evaluations = on_evaluations
        self.schedule = terrain_schedule(env, config.generations)
        self.terrains = {kind: Terrain(kind, seed=config.terrain_seed) for kind in set(self.schedule)}

    # -- state ------------------------------------------------------------------------------

    def _start_or_resume(self) -> tuple[int, list[Individual], int]:
        """(next generation, population, next robot id) from the database."""
        row = self.db.execute("SELECT * FROM runs WHERE run_id = ?", (self.run_id,)).fetchone()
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
        stored = _normalised_config(json.loads(row["config"]))
        if (row["system"], row["env"], row["seed"], stored) != (self.system, self.env, self.seed, config_json):
            raise storage.StorageError(
                f"run {self.run_id}: the database holds a run with another system, environment, seed or config; "
                "expected the same ones to resume (or use another --out)"
            )
        last = int(row["last_generation"])
        if last < 0:
            return 0, [], 0
        return last + 1, self._load_population(last), self._next_robot_id()

    def _next_robot_id(self) -> int:
        r = self.db.execute("SELECT MAX(robot_id) FROM robots WHERE run_id = ?", (self.run_id,)).fetchone()
        return 0 if r[0] is None else int(r[0]) + 1

    def _load_population(self, generation: int) -> list[Individual]:
        members = []
        for p in storage.population(self.db, self.run_id, generation):
            r = self.db.execute(
                "SELECT generation, body_genotype, brain_inherited FROM robots WHERE run_id = ? AND robot_id = ?",
                (self.run_id, p["robot_id"]),
            ).fetchone()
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
            self.db.execute(
                "UPDATE runs SET finished = 1, finished_utc = COALESCE(finished_utc, ?) WHERE run_id = ?",
                (_now(), self.run_id),
            )
        return population

    def _generation(self, g: int, population: list[Individual], next_id: int) -> tuple[list[Individual], int, int]:
        c = self.config
        kind = self.schedule[g]
        terrain = self.terrains[kind]
        births: list[tuple[int, LearningJob, tuple[Individual, Individual] | None, Individual | None]] = []
        if g == 0:
            for slot in range(c.population_size):
                rng = stream(self.seed, self.env, self.run_id, 0, slot, _INIT)
                body = random_body_genotype(rng, neat=c.neat)
                brain = bg.random_brain_genotype(rng, scale=c.initial_brain_scale)
                learn_rng = child_streams(self.seed, self.env, self.run_id, 0, slot)["learn"]
                births.append(
                    (next_id + slot, LearningJob(("birth", next_id + slot), body, brain, learn_rng), None, None)
                )
            survivors: list[Individual] = []
        else:
            pairs = select_parents(
                population, stream(self.seed, self.env, self.run_id, g, 0, _SELECT),
                count=c.offspring_size, tournament_size=c.tournament_size,
            )  # fmt: skip
            for slot, pair in enumerate(pairs):
                streams = child_streams(self.seed, self.env, self.run_id, g, slot)
                body, brain, fitter = make_child_genotypes(pair, streams, c)
                births.append(
                    (
                        next_id + slot,
                        LearningJob(("birth", next_id + slot), body, brain, streams["learn"]),
                        pair,
                        fitter,
                    )
                )
            survivors = select_survivors(population, c.survivors)
        changed = g > 0 and self.schedule[g] != self.schedule[g - 1]
        relearn = []
        if changed:
            for m in survivors:
                rng = stream(self.seed, self.env, self.run_id, g, m.robot_id, _RELEARN)
                relearn.append(LearningJob(("reevaluation", m.robot_id), m.body_genotype, m.heritable, rng))
        jobs = [job for _, job, _, _ in births] + relearn
        outcomes = learn_all(
            jobs, terrain=terrain, config=c, executor=self.executor, on_evaluations=self.on_evaluations
        )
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
            self.db.execute("UPDATE runs SET last_generation = ? WHERE run_id = ?", (g, self.run_id))
        return new_population, next_id + len(births), spent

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


def planned_evaluations(config: EvolutionConfig, env: str) -> int:
    """Assessments one run spends (zero-hinge bodies count their full budget)."""
    schedule = terrain_schedule(env, config.generations)
    changes = sum(1 for g in range(1, len(schedule)) if schedule[g] != schedule[g - 1])
    learners = config.population_size + (config.generations - 1) * config.offspring_size + changes * config.survivors
    return learners * config.learning.budget


def database_path(out_dir: str | Path, env: str, system: str) -> Path:
    """Where an experiment's database lives: ``OUT/<env>-<system>.sqlite``."""
    return Path(out_dir) / f"{env}-{system}.sqlite"


__all__ = [
    "PRESETS",
    "SYSTEMS",
    "ConfigError",
    "EvolutionConfig",
    "GenerationReport",
    "Individual",
    "LearningJob",
    "LearningOutcome",
    "Run",
    "child_streams",
    "config_from_dict",
    "config_to_dict",
    "recorded_physics",
    "database_path",
    "learn_all",
    "make_child_genotypes",
    "planned_evaluations",
    "select_parents",
    "select_survivors",
    "stream",
]
