"""What a resumed run continues with: the physics, learner and domain randomization its database
recorded, so a changed default never changes a resumed run; an explicit option that differs is
refused in one line (:class:`~sim.evolution.config.ConfigError`).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any

from sim.evolution.config import ConfigError, EvolutionConfig, recorded_physics
from sim.learning.learners import DEFAULT_LEARNER
from sim.physics.robot_physics import Randomization


def resumed_randomization(
    given: Randomization | None, meta: dict[str, Any], *, explicit: bool, path: Path
) -> Randomization | None:
    """The domain randomization to continue a database with: the one it recorded. A --randomize
    other than the recorded one is refused."""
    record = meta.get("randomization")
    recorded = Randomization(**record) if record else None
    if explicit and given != recorded:
        raise ConfigError(
            f"{path}: randomization: the database was made with {recorded}; expected the same --randomize to "
            "resume (or drop --randomize: a resume uses the recorded one)"
        )
    return recorded


def resumed_config(
    config: EvolutionConfig, recorded: dict[str, Any], *, explicit_physics: bool, path: Path
) -> EvolutionConfig:
    """The config to continue a database with: its recorded physics (a database without any was
    made with ``LEGACY_PHYSICS``), so a changed default never changes a resumed run. A --config
    that sets other physics than the database's is refused."""
    physics = recorded_physics(recorded)
    if physics == config.physics:
        return config
    if explicit_physics:
        raise ConfigError(
            f"{path}: physics: the database was made with {physics}; expected the same physics to resume "
            "(or use another --out)"
        )
    print(f"sim.evolve: {path.name}: resuming with the physics it recorded: {physics}", file=sys.stderr)
    return dataclasses.replace(config, physics=physics)


def resumed_learner(
    config: EvolutionConfig, recorded: dict[str, Any], *, explicit: bool, path: Path
) -> EvolutionConfig:
    """The learner to continue a database with: the recorded one (RevDE for a database made
    before the learner was a choice); an explicit --learner that differs is refused."""
    learner = str(recorded.get("learner", DEFAULT_LEARNER))
    if learner == config.learner:
        return config
    if explicit:
        raise ConfigError(
            f"{path}: learner: the database was made with learner {learner}; expected --learner {learner} "
            "to resume (or use another --out)"
        )
    return dataclasses.replace(config, learner=learner)
