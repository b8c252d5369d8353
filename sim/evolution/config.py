"""What decides a run besides its seed (SPEC 7 and 8): :class:`EvolutionConfig`, the presets, validation."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared_cpg import SIM_TARGETS
from shared_cpg.cli import SEED_MAX, Range, check_number, integer, number
from shared_cpg.protocol import DEFAULT_CONTROL_HZ, PHYSICAL_PROTOCOL
from shared_cpg.robot_json import CONTROL_HZ_MAX, CONTROL_HZ_MIN
from sim.evolution.environments import terrain_schedule
from sim.genome.body_genotype import (
    NeatParameters,
)
from sim.learning import learners, revde
from sim.physics.evaluator import Protocol
from sim.physics.model import ARENA_SIZE_M, LEGACY_PHYSICS, PhysicsSettings, ServoModel

SYSTEMS = ("lamarckian", "darwinian")
ARENA_HALF_M = ARENA_SIZE_M / 2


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
        learning: RevDE settings; ``learning.budget`` assessments per learner, in the same
            rounds whatever the learner (:mod:`sim.learning.learners`).
        learner: ``revde`` (SPEC 7), ``random`` (the control) or ``cma`` (CMA-ES).
        evaluation_duration_s: simulated seconds per assessment.
        sample_hz: trajectory sampling rate for the fitness.
        targets: the navigation targets P1..PN.
        control_hz: CPG/controller rate.
        terrain_seed: seed of the rugged height field.
        neat: body genotype mutation settings.
        physics: the MuJoCo settings of every assessment (recorded with the run; a database
            whose config has none was made with :data:`sim.physics.model.LEGACY_PHYSICS`).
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
    learner: str = learners.DEFAULT_LEARNER
    evaluation_duration_s: float = 60.0
    sample_hz: float = 5.0
    targets: tuple[tuple[float, float], ...] = SIM_TARGETS
    control_hz: float = DEFAULT_CONTROL_HZ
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
    # The reproduction study (docs/reproduction.md): 3 environments x 2 systems x 5 runs in at most
    # 6 CPU-hours on 2 cores (sized from the measured cost per assessment: 28 per learner).
    # Selection, inheritance, re-evaluation at changes and the shape of the terrain schedules are
    # the paper's; the scale shrinks. 24 s assessments (the physical protocol's length) with
    # SPEC 5's targets scaled by 24 / 60 (the same speed is needed).
    "study": EvolutionConfig(
        preset="study",
        population_size=10,
        offspring_size=5,
        generations=12,
        learning=revde.RevDEParameters(population_size=4, iterations=3),
        evaluation_duration_s=PHYSICAL_PROTOCOL.duration_s,
        targets=tuple((x * 0.4, y * 0.4) for x, y in SIM_TARGETS),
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
    """A configuration document or override that does not fit :class:`EvolutionConfig`; one line,
    cut short when it would quote a huge value from the file."""

    def __init__(self, message: str):
        message = " ".join(str(message).split())
        super().__init__(message if len(message) <= 300 else message[:297] + "...")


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
                if k == "servo" and isinstance(v, dict):  # PhysicsSettings.servo, a ServoModel
                    try:
                        v = ServoModel(**{n: float(x) for n, x in v.items()})
                    except (TypeError, ValueError):
                        raise ConfigError(f"{source}: {key}.servo: expected kp, kd, effort_nm, speed_rad_s") from None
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
    evaluated with: its ``physics`` object, or :data:`~sim.physics.model.LEGACY_PHYSICS` for a database
    made before the config recorded physics."""
    if "physics" not in config:
        return LEGACY_PHYSICS
    # A field the stored physics lacks did not exist when it was written: its legacy value.
    base = dataclasses.replace(EvolutionConfig(), physics=LEGACY_PHYSICS)
    return config_from_dict({"physics": config["physics"]}, base=base, source="stored config").physics


def normalised_config(config: dict[str, Any]) -> str:
    """A stored config as JSON, with the physics it implies written out (see recorded_physics)
    and the learner of a database made before the learner was a choice (RevDE)."""
    full = dict(config)
    full["physics"] = json.loads(json.dumps(dataclasses.asdict(recorded_physics(config))))
    full.setdefault("learner", learners.DEFAULT_LEARNER)
    return json.dumps(full, sort_keys=True)


#: Fields that take a number or null (None).
_OPTIONAL_NUMBERS = {"flat_timestep_s"}


def _check_type(where: str, current: Any, value: Any) -> None:
    if where.rsplit(".", 1)[-1] in _OPTIONAL_NUMBERS:
        if not (value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))):
            raise ConfigError(f"{where}: expected a number or null, got {value!r}")
        return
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


_PROBABILITY = number(0.0, 1.0)
_SCALE = number(0.0, 1e3, low_open=True)

#: The range of every number in a configuration (checked before any work or any file).
CONFIG_RANGES: dict[str, Range] = {
    "population_size": integer(2, 10_000),
    "generations": integer(1, 10_000),
    "tournament_size": integer(1, 1_000),
    "body_crossover_probability": _PROBABILITY,
    "body_mutation_probability": _PROBABILITY,
    "brain_mutation_probability": _PROBABILITY,
    "brain_mutation_sigma": _SCALE,
    "initial_brain_scale": _SCALE,
    "evaluation_duration_s": number(0.0, 3600.0, low_open=True),
    "sample_hz": number(0.0, 1000.0, low_open=True),
    "control_hz": number(CONTROL_HZ_MIN, CONTROL_HZ_MAX),
    "terrain_seed": integer(0, SEED_MAX),
    "learning.population_size": integer(3, 1_000),
    "learning.iterations": integer(1, 10_000),
    "learning.scaling_factor": number(0.0, 2.0, low_open=True),
    "learning.crossover_probability": _PROBABILITY,
    "learning.initial_sigma": _SCALE,
    "neat.add_node": _PROBABILITY,
    "neat.add_connection": _PROBABILITY,
    "neat.remove_connection": _PROBABILITY,
    "neat.weight_mutation": _PROBABILITY,
    "neat.activation_change": _PROBABILITY,
    "neat.weight_mutation_power": _SCALE,
    "neat.weight_replacement_probability": _PROBABILITY,
    "neat.weight_replacement_power": _SCALE,
    "neat.max_weight": _SCALE,
    "neat.initial_mutations": integer(0, 1_000),
    "physics.timestep_s": number(1e-5, 0.01),
    "physics.iterations": integer(1, 10_000),
    "physics.ls_iterations": integer(1, 10_000),
    "physics.tolerance": number(0.0, 1.0),
}
_TARGET = number(-ARENA_HALF_M, ARENA_HALF_M)
MAX_TARGETS = 100


def validate_config(config: EvolutionConfig, *, source: str = "config") -> None:
    """Check every number of ``config`` against :data:`CONFIG_RANGES`; raise :class:`ConfigError`."""
    for name, bounds in CONFIG_RANGES.items():
        value = config
        for part in name.split("."):
            value = getattr(value, part)
        problem = check_number(f"{source}: {name}", value, bounds)
        if problem:
            raise ConfigError(problem)
    if not 0 < config.offspring_size <= config.population_size:
        raise ConfigError(f"{source}: offspring_size: expected 1..population_size, got {config.offspring_size}")
    if (
        not sum(
            getattr(config.neat, k)
            for k in ("add_node", "add_connection", "remove_connection", "weight_mutation", "activation_change")
        )
        > 0
    ):
        raise ConfigError(f"{source}: neat: expected at least one mutation operator with a weight above 0")
    if len(config.targets) > MAX_TARGETS:
        raise ConfigError(f"{source}: targets: expected at most {MAX_TARGETS} targets, got {len(config.targets)}")
    for k, target in enumerate(config.targets):
        for axis, value in zip("xy", target, strict=True):
            problem = check_number(f"{source}: targets[{k}].{axis}", value, _TARGET)
            if problem:
                raise ConfigError(problem + " (metres inside the arena)")
    if config.learner not in learners.LEARNERS:
        raise ConfigError(f"{source}: learner: expected one of {', '.join(learners.LEARNERS)}, got {config.learner!r}")


def planned_evaluations(config: EvolutionConfig, env: str) -> int:
    """Assessments one run spends (zero-hinge bodies count their full budget)."""
    schedule = terrain_schedule(env, config.generations)
    changes = sum(1 for g in range(1, len(schedule)) if schedule[g] != schedule[g - 1])
    learners = config.population_size + (config.generations - 1) * config.offspring_size + changes * config.survivors
    return learners * config.learning.budget


def database_path(out_dir: str | Path, env: str, system: str) -> Path:
    """Where an experiment's database lives: ``OUT/<env>-<system>.sqlite``."""
    return Path(out_dir) / f"{env}-{system}.sqlite"
