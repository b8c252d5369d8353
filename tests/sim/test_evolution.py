"""The evolution loop on a micro preset, checked in the database it writes (SPEC 8)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shared_cpg import robot_from_dict
from sim.evolution import PRESETS, ConfigError, Run, child_streams, config_from_dict, config_to_dict, storage
from sim.evolution.environments import change_generations, terrain_schedule
from sim.genome import brain_genotype as bg
from sim.genome.body_genotype import develop, genotype_from_dict

ENV = "flat_2"  # micro: 4 generations -> flat, flat, rugged, rugged
CONFIG = PRESETS["micro"]


def evolve(path, *, system: str, seed: int, runs: int = 1):
    connection = storage.connect(path, create=True)
    for run_id in range(runs):
        Run(connection, system=system, env=ENV, run_id=run_id, seed=seed, config=CONFIG).run()
    return connection


def content(connection) -> dict[str, list]:
    """Everything but wall-clock times."""
    tables = {}
    for table in ("robots", "population", "reevaluations", "learning_curves"):
        tables[table] = [tuple(r) for r in connection.execute(f"SELECT * FROM {table} ORDER BY 1, 2, 3")]
    tables["runs"] = [
        tuple(r)
        for r in connection.execute(
            "SELECT run_id, system, env, seed, config, schedule, last_generation, finished FROM runs"
        )
    ]
    return tables


@pytest.fixture(scope="module")
def databases(tmp_path_factory):
    folder = tmp_path_factory.mktemp("evolution")
    return {
        system: evolve(folder / f"{system}.sqlite", system=system, seed=11) for system in ("lamarckian", "darwinian")
    }


def heritable(connection, system: str, robot_id: int, generation: int) -> np.ndarray:
    if system == "lamarckian":
        return storage.learned_brain(connection, 0, robot_id, before_generation=generation)
    return storage.robot(connection, 0, robot_id)["brain_inherited"]


@pytest.mark.parametrize("system", ["lamarckian", "darwinian"])
def test_a_child_inherits_the_fitter_parent_s_brain_plus_the_mutation(databases, system):
    db = databases[system]
    children = [r for r in storage.robots(db, 0) if r["generation"] > 0]
    assert len(children) == CONFIG.offspring_size * (CONFIG.generations - 1)
    for child in children:
        g = child["generation"]
        parents = {p["robot_id"]: p["fitness_after"] for p in storage.population(db, 0, g - 1)}
        p1, p2 = child["parent1_id"], child["parent2_id"]
        assert p1 in parents and p2 in parents
        fitter = p1 if parents[p1] >= parents[p2] else p2
        assert child["fitter_parent_id"] == fitter
        slot = child["robot_id"] - min(c["robot_id"] for c in children if c["generation"] == g)
        rng = child_streams(11, ENV, 0, g, slot)["brain"]
        expected = bg.mutate(heritable(db, system, fitter, g), rng, probability=0.8, sigma=0.5)
        np.testing.assert_array_equal(storage.robot(db, 0, child["robot_id"])["brain_inherited"], expected)


def test_lamarckian_and_darwinian_pass_on_different_genotypes(databases):
    lam = storage.robot(databases["lamarckian"], 0, 0)
    dar = storage.robot(databases["darwinian"], 0, 0)
    # Same seed: identical generation 0 in both systems.
    np.testing.assert_array_equal(lam["brain_inherited"], dar["brain_inherited"])
    assert lam["fitness_after"] == dar["fitness_after"]
    body = develop(genotype_from_dict(lam["body_genotype"]))
    slots = bg.gene_slots(body)
    learned = lam["brain_learned"]
    # The learned genotype differs from the inherited one exactly where the body reads genes.
    changed = np.argwhere(learned != lam["brain_inherited"])
    assert {tuple(c) for c in changed} <= set(slots.genes)
    # ... and holds the learned controller, the one stored as the phenotype.
    robot = robot_from_dict(lam["robot_json"])
    assert bg.forward(learned, body) == robot.brain


def test_each_generation_follows_the_terrain_schedule(databases):
    schedule = terrain_schedule(ENV, CONFIG.generations)
    for db in databases.values():
        for g in range(CONFIG.generations):
            rows = storage.population(db, 0, g)
            assert len(rows) == CONFIG.population_size
            assert {r["terrain"] for r in rows} == {schedule[g]}
            assert sum(r["role"] == "offspring" for r in rows) == (
                CONFIG.population_size if g == 0 else CONFIG.offspring_size
            )
        for r in storage.robots(db, 0):
            assert r["terrain"] == schedule[r["generation"]]


def test_survivors_carry_two_fitnesses_at_each_change(databases):
    changes = change_generations(ENV, CONFIG.generations)
    assert changes == (2,)
    for db in databases.values():
        rows = storage.reevaluations(db, 0)
        assert {r["generation"] for r in rows} == set(changes)
        for g in changes:
            at_change = [r for r in rows if r["generation"] == g]
            assert len(at_change) == CONFIG.survivors
            before = {p["robot_id"]: p["fitness_after"] for p in storage.population(db, 0, g - 1)}
            best_before = sorted(before.values(), reverse=True)[: CONFIG.survivors]
            assert sorted((r["fitness_old"] for r in at_change), reverse=True) == best_before
            now = {p["robot_id"]: p for p in storage.population(db, 0, g)}
            for r in at_change:
                assert (r["terrain_old"], r["terrain_new"]) == ("flat", "rugged")
                assert r["fitness_old"] == before[r["robot_id"]]
                assert now[r["robot_id"]]["role"] == "survivor"
                assert now[r["robot_id"]]["fitness_after"] == r["fitness_after"]
                curve = storage.learning_curve(db, 0, r["robot_id"], g)
                assert curve.size == CONFIG.learning.budget and curve.max() == r["fitness_after"]


def test_learning_curves_and_fitnesses_agree(databases):
    for db in databases.values():
        for r in storage.robots(db, 0):
            curve = storage.learning_curve(db, 0, r["robot_id"])
            assert curve.size == CONFIG.learning.budget
            assert curve[0] == r["fitness_before"] and curve.max() == r["fitness_after"]
            assert r["evaluations"] == (1 if r["n_hinges"] == 0 else CONFIG.learning.budget)
            robot = storage.robot(db, 0, r["robot_id"])
            assert robot["trajectory"].shape[1] == 3
            assert set(storage.DESCRIPTOR_COLUMNS) <= set(r)


def test_same_seed_same_database_different_seed_different(databases, tmp_path):
    again = evolve(tmp_path / "again.sqlite", system="lamarckian", seed=11)
    assert content(again) == content(databases["lamarckian"])
    other = evolve(tmp_path / "other.sqlite", system="lamarckian", seed=12)
    assert content(other)["robots"] != content(databases["lamarckian"])["robots"]


def test_config_overrides_and_errors():
    config = config_from_dict({"generations": 7, "learning": {"iterations": 3}}, base=CONFIG)
    assert (
        config.generations == 7 and config.learning.iterations == 3 and config.population_size == CONFIG.population_size
    )
    assert config_from_dict(json.loads(json.dumps(config_to_dict(config))), base=PRESETS["paper"]) == config
    with pytest.raises(ConfigError, match="mu_size: unknown field"):
        config_from_dict({"mu_size": 3})
    with pytest.raises(ConfigError, match="learning.F: unknown field"):
        config_from_dict({"learning": {"F": 0.4}})
    with pytest.raises(ConfigError, match="generations: expected int"):
        config_from_dict({"generations": "many"})
    with pytest.raises(ConfigError, match="offspring_size"):
        config_from_dict({"population_size": 4, "offspring_size": 5})


def test_the_paper_preset_has_the_spec_numbers():
    paper = PRESETS["paper"]
    assert (paper.population_size, paper.offspring_size, paper.generations) == (50, 25, 30)
    assert paper.learning.budget == 280 and paper.learning.scaling_factor == 0.5
    assert paper.learning.crossover_probability == 0.9 and paper.learning.initial_sigma == 0.5
    assert paper.evaluation_duration_s == 60.0 and paper.targets == ((1.0, -1.0), (0.0, -2.0))
    assert (paper.body_crossover_probability, paper.body_mutation_probability) == (0.8, 0.8)


def test_a_body_without_hinges_is_evaluated_once_for_its_whole_budget():
    from sim.evolution import LearningJob, learn_all
    from sim.genome.body_genotype import random_body_genotype
    from sim.physics.terrain import Terrain
    from tests.sim.test_body_genotype import BIAS, BRICK_OUT, hand_made

    bricks_only = hand_made({(BIAS, BRICK_OUT): 1.0})
    assert not develop(bricks_only).hinges
    rng = np.random.default_rng(4)
    body = next(g for g in (random_body_genotype(rng) for _ in range(50)) if develop(g).hinges)
    brain = bg.random_brain_genotype(rng)
    jobs = [
        LearningJob(("birth", 0), bricks_only, brain, np.random.default_rng(1)),
        LearningJob(("birth", 1), body, brain, np.random.default_rng(2)),
    ]
    calls = []
    static, learner = learn_all(jobs, terrain=Terrain("flat"), config=CONFIG, on_evaluations=calls.append)
    budget = CONFIG.learning.budget
    assert static.evaluations == 1 and len(static.rewards) == budget and len(set(static.rewards)) == 1
    assert static.fitness_before == static.fitness_after and static.best_vector.size == 0
    assert learner.evaluations == budget and len(learner.rewards) == budget
    assert learner.fitness_after == max(learner.rewards) and learner.fitness_before == learner.rewards[0]
    assert sum(calls) == 2 * budget
