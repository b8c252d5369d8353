"""A generation's record as database rows: what :mod:`sim.evolution.storage` stores of it.

:func:`write_generation` turns a :class:`~sim.evolution.step.GenerationRecord` into the rows of
the ``robots``, ``learning_curves``, ``reevaluations`` and ``population`` tables and commits them
with the run's last generation in one transaction (a generation is stored whole or not at all).
"""

from __future__ import annotations

import json
import sqlite3
from typing import Any

import numpy as np

from shared_cpg import Robot, robot_to_dict
from sim.evolution import storage
from sim.evolution.learning import LearningOutcome
from sim.evolution.step import GenerationRecord, RunContext
from sim.evolution.variation import Individual
from sim.genome import brain_genotype as bg
from sim.genome.body_genotype import develop, genotype_to_dict
from sim.genome.morphology import descriptors
from sim.physics.evaluator import EvaluationResult


def robot_json(outcome: LearningOutcome, *, name: str, control_hz: float, meta: dict[str, Any]) -> str:
    """The phenotype with its learned brain, as the canonical ``robot.json`` text."""
    body = develop(outcome.job.body_genotype)
    slots = bg.gene_slots(body)
    # A hinge that reads no gene (in the core's grid cell) has weight 0, as the learner assessed it.
    brain = bg.brain_parameters(slots, outcome.best_vector)
    robot = Robot(id=name, body=body, brain=brain, control_hz=control_hz, meta=meta)
    return json.dumps(robot_to_dict(robot), sort_keys=False)


def _trajectory(result: EvaluationResult) -> bytes:
    return storage.encode_array(np.asarray(result.trajectory, dtype=float).reshape(-1, 3))


def _name(ctx: RunContext, robot_id: int) -> str:
    return f"{ctx.env}-{ctx.inheritance.name}-run{ctx.run_id}-robot{robot_id}"


def _meta(ctx: RunContext, robot_id: int, generation: int) -> dict[str, Any]:
    return {"provenance": {"env": ctx.env, "system": ctx.inheritance.name, "run": ctx.run_id, "robot_id": robot_id,
                           "generation": generation, "seed": ctx.seed}}  # fmt: skip


def _curve(ctx: RunContext, robot_id: int, g: int, kind: str, o: LearningOutcome) -> dict[str, Any]:
    return {"run_id": ctx.run_id, "robot_id": robot_id, "generation": g, "kind": kind,
            "rewards": storage.encode_array(np.asarray(o.rewards))}  # fmt: skip


def _member(ctx: RunContext, g: int, m: Individual, role: str, kind: str) -> dict[str, Any]:
    return {"run_id": ctx.run_id, "generation": g, "robot_id": m.robot_id, "role": role, "terrain": kind,
            "fitness_before": m.fitness_before, "fitness_after": m.fitness_after}  # fmt: skip


def generation_rows(record: GenerationRecord, ctx: RunContext) -> dict[str, list[dict[str, Any]]]:
    """The rows of each table for one generation, in the order they are inserted."""
    g, kind, hz = record.generation, record.terrain, ctx.config.control_hz
    curves, reevaluations = [], []
    for r in record.relearned:
        o, m = r.outcome, r.before
        reevaluations.append(
            {
                "run_id": ctx.run_id, "generation": g, "robot_id": m.robot_id,
                "terrain_old": record.previous_terrain, "terrain_new": kind, "fitness_old": m.fitness_after,
                "fitness_before": o.fitness_before, "fitness_after": o.fitness_after,
                "brain_start": storage.encode_array(m.heritable), "brain_learned": storage.encode_array(r.learned),
                "robot_json": robot_json(o, name=_name(ctx, m.robot_id), control_hz=hz, meta=_meta(ctx, m.robot_id, g)),
                "evaluations": o.evaluations, "targets_reached": o.best.targets_reached,
                "path_length": o.best.path_length, "trajectory": _trajectory(o.best),
            }
        )  # fmt: skip
        curves.append(_curve(ctx, m.robot_id, g, "reevaluation", o))
    population = [_member(ctx, g, m, "survivor", kind) for m in record.survivors]
    robots = []
    for b in record.born:
        o, birth = b.outcome, b.birth
        body = develop(birth.job.body_genotype)
        traits = descriptors(body)
        pair, fitter, robot_id = birth.parents, birth.fitter, birth.robot_id
        robots.append(
            {
                "run_id": ctx.run_id, "robot_id": robot_id, "generation": g,
                "parent1_id": pair[0].robot_id if pair else None, "parent2_id": pair[1].robot_id if pair else None,
                "fitter_parent_id": fitter.robot_id if fitter else None, "terrain": kind,
                "body_genotype": json.dumps(genotype_to_dict(birth.job.body_genotype)),
                "brain_inherited": storage.encode_array(birth.job.start_genotype),
                "brain_learned": storage.encode_array(b.learned),
                "robot_json": robot_json(o, name=_name(ctx, robot_id), control_hz=hz, meta=_meta(ctx, robot_id, g)),
                "n_modules": len(body.modules), "n_hinges": len(body.hinges), "brain_size": int(o.best_vector.size),
                "evaluations": o.evaluations, "fitness_before": o.fitness_before, "fitness_after": o.fitness_after,
                "targets_reached": o.best.targets_reached, "path_length": o.best.path_length,
                "trajectory": _trajectory(o.best),
                **{name: float(traits[name]) for name in storage.DESCRIPTOR_COLUMNS},
            }
        )  # fmt: skip
        curves.append(_curve(ctx, robot_id, g, "birth", o))
        population.append(_member(ctx, g, b.child, "offspring", kind))
    return {"robots": robots, "learning_curves": curves, "reevaluations": reevaluations, "population": population}


def write_generation(connection: sqlite3.Connection, record: GenerationRecord, ctx: RunContext) -> None:
    """Store one generation whole, with the run's last generation, in one transaction."""
    rows = generation_rows(record, ctx)
    with storage.transaction(connection):
        for table in ("robots", "learning_curves", "reevaluations", "population"):
            storage.insert_rows(connection, table, rows[table])
        storage.set_last_generation(connection, ctx.run_id, record.generation)
