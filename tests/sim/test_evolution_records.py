"""What a generation's record stores of a learned robot (:mod:`sim.evolution.records`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from shared_cpg import robot_from_dict
from sim.evolution import PRESETS, LearningJob, learn_all
from sim.evolution.records import robot_json
from sim.genome import brain_genotype as bg
from sim.genome.body_genotype import develop, genotype_from_dict
from sim.physics.terrain import Terrain


def test_a_learned_robot_whose_hinge_reads_no_gene_is_recorded_with_the_brain_it_was_assessed_with():
    """A body whose only hinge sits in the core's grid cell reads no brain gene (its weight is 0):
    found by the confirmatory study (rugged_0, Darwinian, run 16), where recording it crashed."""
    config = PRESETS["micro"]
    data = json.loads((Path(__file__).with_name("hinge-without-gene.body.json")).read_text())
    genotype = genotype_from_dict(data)
    body = develop(genotype)
    assert len(body.hinges) == 1 and bg.gene_slots(body).size == 0
    start = bg.random_brain_genotype(np.random.default_rng(0))
    (outcome,) = learn_all(
        [LearningJob(("birth", 0), genotype, start, np.random.default_rng(1))], terrain=Terrain("flat"), config=config
    )
    robot = robot_from_dict(json.loads(robot_json(outcome, name="r", control_hz=config.control_hz, meta={})))
    assert robot.brain == bg.forward(start, body)
    assert robot.brain.hinge_weights == (0.0,)
