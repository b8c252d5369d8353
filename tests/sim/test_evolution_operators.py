"""The operators of SPEC 8 on hand-made populations, each with its exact outcome.

Selection is checked with a scripted generator (it hands out the contestant indices a test
chooses), so a tournament that keeps the worse contestant, draws without replacement, reads the
fitness before learning or breaks ties the other way fails here. The loop tests run
:class:`sim.evolution.Run` over real bodies and real MuJoCo models with the scorer replaced by
a known landscape (:func:`landscape`), so every fitness, write-back and re-evaluation has an
exact expected value. Tie rules pinned here are the decisions in docs/testing.md.
"""

from __future__ import annotations

import dataclasses
import json
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime, timedelta

import numpy as np
import pytest

from shared_cpg import robot_from_dict, robot_to_dict
from sim.evolution import (
    PRESETS,
    Individual,
    LearningJob,
    Run,
    child_streams,
    learn_all,
    make_child_genotypes,
    select_parents,
    select_survivors,
    storage,
    stream,
)
from sim.evolution.environments import change_generations, terrain_schedule
from sim.evolution.streams import INIT, PHYSICS, RELEARN, RELEARN_PHYSICS, SELECT
from sim.genome import brain_genotype as bg
from sim.genome.body_genotype import NeatParameters, crossover, develop, genotype_from_dict, random_body_genotype
from sim.genome.body_genotype import mutate as mutate_body
from sim.genome.morphology import descriptors
from sim.learning import learners
from sim.learning.revde import RevDEParameters
from sim.physics.evaluator import BodyEvaluator, EvaluationResult
from sim.physics.model import PhysicsSettings
from sim.physics.robot_physics import Randomization, parameters_of, settings_with
from sim.physics.terrain import Terrain
from tests.sim.test_body_genotype import BIAS, BRICK_OUT, HINGE_OUT, hand_made
from tests.sim.test_body_genotype import X as X_IN


class ScriptedRng:
    """Stands in for a ``numpy.random.Generator`` in selection: ``integers`` returns the scripted
    contestant indices, in order, and records how it was asked."""

    def __init__(self, indices):
        self.indices = list(indices)
        self.calls: list[tuple[int, int]] = []

    def integers(self, high, size):
        self.calls.append((int(high), int(size)))
        out, self.indices = self.indices[:size], self.indices[size:]
        assert len(out) == size, "the test scripted too few draws"
        assert all(0 <= k < high for k in out)
        return np.array(out)


def member(robot_id: int, after: float, before: float = 0.0, **changes) -> Individual:
    genotype = np.full(bg.SHAPE, float(robot_id))
    fields = dict(
        robot_id=robot_id,
        generation=0,
        body_genotype=None,
        brain_inherited=genotype,
        heritable=genotype,
        fitness_before=before,
        fitness_after=after,
    )
    fields.update(changes)
    return Individual(**fields)


# Fitness after learning 1, 5, 3, 2; before learning the order is reversed, so reading the
# wrong fitness picks other robots.
POPULATION = [member(0, 1.0, 9.0), member(1, 5.0, 1.0), member(2, 3.0, 4.0), member(3, 2.0, 8.0)]


# --- tournaments and parents -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("draw", "winner"),
    [((0, 1), 1), ((1, 0), 1), ((2, 3), 2), ((3, 2), 2), ((0, 3), 3), ((3, 0), 3)],
)
def test_a_binary_tournament_keeps_the_fitter_contestant_after_learning(draw, winner):
    rng = ScriptedRng(draw * 2)
    (first, second) = select_parents(POPULATION, rng, count=1)[0]
    assert first.robot_id == second.robot_id == winner
    assert rng.calls == [(4, 2), (4, 2)]  # two contestants out of all four, per tournament


def test_a_tournament_draws_with_replacement():
    # The same robot drawn twice meets itself: the weakest can win. Without replacement it never would.
    rng = ScriptedRng([0, 0, 0, 0])
    assert [m.robot_id for m in select_parents(POPULATION, rng, count=1)[0]] == [0, 0]
    # And over many draws from a real generator the weakest of two wins a quarter of its tournaments.
    pair = [member(0, 0.0), member(1, 1.0)]
    pairs = select_parents(pair, np.random.default_rng(0), count=2000)
    weakest = np.mean([m.robot_id == 0 for p in pairs for m in p])
    assert 0.22 < weakest < 0.28


def test_tournament_size_is_the_number_of_contestants():
    rng = ScriptedRng([0, 3, 2, 0, 3, 0])
    first, second = select_parents(POPULATION, rng, count=1, tournament_size=3)[0]
    assert rng.calls == [(4, 3), (4, 3)]
    assert (first.robot_id, second.robot_id) == (2, 3)
    rng = ScriptedRng([3, 0])
    assert [m.robot_id for m in select_parents(POPULATION, rng, count=1, tournament_size=1)[0]] == [3, 0]


def test_a_tied_tournament_goes_to_the_first_contestant_drawn():
    tied = [member(0, 2.0), member(1, 2.0), member(2, 2.0)]
    rng = ScriptedRng([2, 0, 1, 2])
    assert [m.robot_id for m in select_parents(tied, rng, count=1)[0]] == [2, 1]
    rng = ScriptedRng([1, 2, 0, 2, 1, 0])
    assert [m.robot_id for m in select_parents(tied, rng, count=1, tournament_size=3)[0]] == [1, 2]


def test_parent_pairs_come_from_consecutive_tournaments():
    rng = ScriptedRng([0, 0, 1, 1, 2, 2, 3, 3, 0, 1, 2, 3])
    pairs = select_parents(POPULATION, rng, count=3)
    assert [(a.robot_id, b.robot_id) for a, b in pairs] == [(0, 1), (2, 3), (1, 2)]
    assert len(rng.calls) == 6


def test_parents_are_drawn_from_the_whole_population():
    pairs = select_parents(POPULATION, np.random.default_rng(4), count=400)
    drawn = {m.robot_id for p in pairs for m in p}
    # Robot 0 is the weakest: it wins only when it meets itself (1/16 of the tournaments).
    assert drawn == {0, 1, 2, 3}


# --- survivors -------------------------------------------------------------------------------


def test_survivors_are_the_best_by_fitness_after_learning():
    survivors = select_survivors(POPULATION, 2)
    assert [m.robot_id for m in survivors] == [1, 2]
    assert [m.robot_id for m in select_survivors(POPULATION, 3)] == [1, 2, 3]
    assert [m.robot_id for m in select_survivors(POPULATION, 4)] == [1, 2, 3, 0]


def test_survivor_ties_go_to_the_older_robot():
    population = [member(7, 1.0), member(3, 2.0), member(5, 2.0), member(4, 2.0), member(1, 0.5)]
    assert [m.robot_id for m in select_survivors(population, 2)] == [3, 4]
    assert [m.robot_id for m in select_survivors(list(reversed(population)), 3)] == [3, 4, 5]


# --- a child's genotypes ------------------------------------------------------------------------


def _parents(after_a: float, after_b: float) -> tuple[Individual, Individual]:
    a = member(10, after_a, body_genotype=random_body_genotype(np.random.default_rng(1)))
    b = member(11, after_b, body_genotype=random_body_genotype(np.random.default_rng(2)))
    # The heritable brain differs from the one inherited (a Lamarckian robot after learning).
    a = dataclasses.replace(a, heritable=np.full(bg.SHAPE, 0.25))
    b = dataclasses.replace(b, heritable=np.full(bg.SHAPE, -0.25))
    return a, b


def _streams(seed: int) -> dict[str, np.random.Generator]:
    return child_streams(seed, "flat_2", 0, 1, 0)


@pytest.mark.parametrize(("after", "fitter_id"), [((1.0, 2.0), 11), ((2.0, 1.0), 10), ((1.5, 1.5), 10)])
def test_the_child_s_brain_is_the_fitter_parent_s_heritable_brain_mutated(after, fitter_id):
    a, b = _parents(*after)
    fitter_in = a if fitter_id == 10 else b
    config = PRESETS["paper"]
    body, brain, fitter = make_child_genotypes((a, b), _streams(3), config)
    assert fitter.robot_id == fitter_id  # ties: the first parent (docs/testing.md)
    expected = bg.mutate(fitter_in.heritable, _streams(3)["brain"], probability=0.8, sigma=0.5)
    np.testing.assert_array_equal(brain, expected)
    assert not np.array_equal(brain, fitter_in.brain_inherited + (expected - fitter_in.heritable))


def test_brain_mutation_settings_reach_the_child():
    a, b = _parents(2.0, 1.0)
    config = dataclasses.replace(PRESETS["paper"], brain_mutation_probability=0.3, brain_mutation_sigma=2.0)
    _, brain, _ = make_child_genotypes((a, b), _streams(5), config)
    changed = brain != a.heritable
    assert 0.28 < changed.mean() < 0.32
    assert np.std((brain - a.heritable)[changed]) == pytest.approx(2.0, rel=0.05)
    config = dataclasses.replace(PRESETS["paper"], brain_mutation_probability=0.0)
    np.testing.assert_array_equal(make_child_genotypes((a, b), _streams(5), config)[1], a.heritable)


def test_body_is_crossover_then_mutation_when_both_happen():
    a, b = _parents(1.0, 2.0)  # b is fitter: it goes first in the crossover
    always = dataclasses.replace(PRESETS["paper"], body_crossover_probability=1.0, body_mutation_probability=1.0)
    body, _, _ = make_child_genotypes((a, b), _streams(6), always)
    rng = _streams(6)["body"]
    rng.random()
    expected = crossover(b.body_genotype, a.body_genotype, rng)
    rng.random()
    assert body == mutate_body(expected, rng, neat=always.neat)
    never = dataclasses.replace(always, body_crossover_probability=0.0, body_mutation_probability=0.0)
    assert make_child_genotypes((a, b), _streams(6), never)[0] == b.body_genotype


def _body_changed(crossover_p: float, mutation_p: float, n: int = 400) -> float:
    """How often the child's body differs from the fitter parent's."""
    a, b = _parents(2.0, 1.0)
    # Same structure, other weights: a crossover mixes weights, so it (almost) always shows.
    b = dataclasses.replace(
        b,
        body_genotype=dataclasses.replace(
            a.body_genotype,
            connections=tuple(dataclasses.replace(c, weight=c.weight + 1.0) for c in a.body_genotype.connections),
        ),
    )
    config = dataclasses.replace(
        PRESETS["paper"], body_crossover_probability=crossover_p, body_mutation_probability=mutation_p
    )
    changed = [make_child_genotypes((a, b), _streams(seed), config)[0] != a.body_genotype for seed in range(n)]
    return float(np.mean(changed))


def test_body_crossover_and_mutation_happen_at_their_rates():
    assert PRESETS["paper"].body_crossover_probability == PRESETS["paper"].body_mutation_probability == 0.8
    assert 0.74 < _body_changed(0.8, 0.0) < 0.86
    assert 0.74 < _body_changed(0.0, 0.8) < 0.86
    assert 0.24 < _body_changed(0.3, 0.0) < 0.36
    assert _body_changed(0.0, 0.0, n=50) == 0.0


# --- the loop on a known landscape --------------------------------------------------------------

TARGET = {"flat": 0.5, "rugged": -0.5}


def landscape(brain, kind: str) -> float:
    """A known fitness: one point per CPG weight, less its squared distance to the terrain's target."""
    c = TARGET[kind]
    weights = [*brain.hinge_weights, *(x.weight for x in brain.connections)]
    return float(sum(1.0 - (w - c) ** 2 for w in weights))


@pytest.fixture
def known_landscape(monkeypatch):
    """Every evaluation scores :func:`landscape` on the evaluator's terrain (the body is compiled
    in MuJoCo as usual; only the closed-loop run is replaced)."""

    def evaluate(self, brain, *, control_hz=20.0, on_tick=None):
        return EvaluationResult(landscape(brain, self.terrain.kind), 0, 0.0, ((0.0, 0.0, 0.0),))

    monkeypatch.setattr(BodyEvaluator, "evaluate", evaluate)


LOOP = dataclasses.replace(
    PRESETS["micro"],
    population_size=6,
    offspring_size=3,
    generations=3,
    learning=RevDEParameters(population_size=4, iterations=3),
)


SEED = 4  # a seed where ranking by fitness before learning picks other survivors (checked below)


def _evolve(tmp_path, system: str, env: str, seed: int = SEED):
    connection = storage.connect(tmp_path / f"{system}-{env}.sqlite", create=True)
    final = Run(connection, system=system, env=env, run_id=0, seed=seed, config=LOOP).run()
    return connection, {m.robot_id: m for m in final}


def _score(genotype: np.ndarray, body_document: dict, kind: str) -> float:
    body = develop(genotype_from_dict(body_document))
    return landscape(bg.forward(genotype, body), kind)


@pytest.mark.loop
@pytest.mark.parametrize("system", ["lamarckian", "darwinian"])
def test_births_score_the_inherited_and_the_learned_brain(tmp_path, known_landscape, system):
    db, _ = _evolve(tmp_path, system, "flat_2")
    schedule = terrain_schedule("flat_2", LOOP.generations)
    assert schedule == ("flat", "rugged", "flat")
    for row in storage.robots(db, 0):
        r = storage.robot(db, 0, row["robot_id"])
        kind = schedule[r["generation"]]
        assert r["terrain"] == kind
        assert r["fitness_before"] == _score(r["brain_inherited"], r["body_genotype"], kind)
        assert r["fitness_after"] == _score(r["brain_learned"], r["body_genotype"], kind)
        curve = storage.learning_curve(db, 0, r["robot_id"])
        assert len(curve) == LOOP.learning.budget
        assert curve[0] == r["fitness_before"] and curve.max() == r["fitness_after"]
        # Learning writes only the genes the body reads.
        slots = bg.gene_slots(develop(genotype_from_dict(r["body_genotype"])))
        outside = np.ones(bg.SHAPE, dtype=bool)
        outside[slots.rows_cols()] = False
        np.testing.assert_array_equal(r["brain_learned"][outside], r["brain_inherited"][outside])


def _heritable_before(db, system: str, robot_id: int, generation: int) -> np.ndarray:
    """What a robot passes on in ``generation`` by SPEC 8: Lamarckian its latest learned brain,
    Darwinian the brain it was born with."""
    if system == "darwinian":
        return storage.robot(db, 0, robot_id)["brain_inherited"]
    reevaluated = [
        e
        for e in storage.reevaluations(db, 0, arrays=True)
        if e["robot_id"] == robot_id and e["generation"] < generation
    ]
    if reevaluated:
        return reevaluated[-1]["brain_learned"]
    return storage.robot(db, 0, robot_id)["brain_learned"]


@pytest.mark.loop
@pytest.mark.parametrize("system", ["lamarckian", "darwinian"])
def test_children_start_from_the_fitter_parent_s_written_back_or_inherited_brain(tmp_path, known_landscape, system):
    db, _ = _evolve(tmp_path, system, "flat_2")
    children = [r for r in storage.robots(db, 0) if r["generation"] > 0]
    assert len(children) == LOOP.offspring_size * (LOOP.generations - 1)
    for row in children:
        g = row["generation"]
        fitness = {p["robot_id"]: p["fitness_after"] for p in storage.population(db, 0, g - 1)}
        parents = (row["parent1_id"], row["parent2_id"])
        assert set(parents) <= set(fitness)
        fitter = parents[0] if fitness[parents[0]] >= fitness[parents[1]] else parents[1]
        assert row["fitter_parent_id"] == fitter
        slot = row["robot_id"] - min(r["robot_id"] for r in children if r["generation"] == g)
        start = bg.mutate(
            _heritable_before(db, system, fitter, g),
            child_streams(SEED, "flat_2", 0, g, slot)["brain"],
            probability=0.8,
        )
        np.testing.assert_array_equal(storage.robot(db, 0, row["robot_id"])["brain_inherited"], start)


@pytest.mark.loop
@pytest.mark.parametrize("system", ["lamarckian", "darwinian"])
def test_survivors_are_the_best_by_fitness_after_and_relearn_at_every_change(tmp_path, known_landscape, system):
    env = "flat_2"
    db, final = _evolve(tmp_path, system, env)
    schedule = terrain_schedule(env, LOOP.generations)
    changes = change_generations(env, LOOP.generations)
    assert changes == (1, 2)
    reevaluations = storage.reevaluations(db, 0, arrays=True)
    ranking_by_before_differs = False
    for g in range(1, LOOP.generations):
        previous = storage.population(db, 0, g - 1)
        survivors = [p for p in storage.population(db, 0, g) if p["role"] == "survivor"]
        by_after = sorted(previous, key=lambda p: (-p["fitness_after"], p["robot_id"]))[: LOOP.survivors]
        by_before = sorted(previous, key=lambda p: (-p["fitness_before"], p["robot_id"]))[: LOOP.survivors]
        assert [p["robot_id"] for p in survivors] == sorted(p["robot_id"] for p in by_after)
        ranking_by_before_differs |= {p["robot_id"] for p in by_before} != {p["robot_id"] for p in by_after}
        # Every survivor learns again in the new terrain, from what it passes on.
        here = [e for e in reevaluations if e["generation"] == g]
        assert [e["robot_id"] for e in here] == [p["robot_id"] for p in survivors]
        old = {p["robot_id"]: p["fitness_after"] for p in previous}
        for e, p in zip(here, survivors, strict=True):
            body = storage.robot(db, 0, e["robot_id"])["body_genotype"]
            assert (e["terrain_old"], e["terrain_new"]) == (schedule[g - 1], schedule[g])
            assert e["fitness_old"] == old[e["robot_id"]]
            np.testing.assert_array_equal(e["brain_start"], _heritable_before(db, system, e["robot_id"], g))
            assert e["fitness_before"] == _score(e["brain_start"], body, schedule[g])
            assert e["fitness_after"] == _score(e["brain_learned"], body, schedule[g])
            assert e["fitness_after"] >= e["fitness_before"]
            # The population carries the fitness in the new terrain.
            assert (p["fitness_before"], p["fitness_after"]) == (e["fitness_before"], e["fitness_after"])
    assert ranking_by_before_differs, "the landscape must tell the two rankings apart"
    # What the final population passes on: Lamarckian the last learned brain, Darwinian the inherited.
    for robot_id, m in final.items():
        np.testing.assert_array_equal(m.heritable, _heritable_before(db, system, robot_id, LOOP.generations))
        if system == "lamarckian" and m.generation < LOOP.generations - 1:
            assert not np.array_equal(m.heritable, m.brain_inherited)


@pytest.mark.loop
def test_no_reevaluation_without_a_terrain_change(tmp_path, known_landscape):
    db, _ = _evolve(tmp_path, "lamarckian", "flat_0")
    assert storage.reevaluations(db, 0) == []
    survivors = [p for p in storage.population(db, 0) if p["role"] == "survivor"]
    assert len(survivors) == LOOP.survivors * (LOOP.generations - 1)
    for p in survivors:  # a survivor keeps the fitnesses of its birth
        r = storage.robot(db, 0, p["robot_id"])
        assert (p["fitness_before"], p["fitness_after"]) == (r["fitness_before"], r["fitness_after"])


@pytest.mark.loop
def test_every_learner_learns_from_its_own_stream(tmp_path, known_landscape):
    """A birth in slot k of generation g learns from the (g, k) child stream, generation 0
    included; a survivor re-learning at a change in generation g from (g, robot id, RELEARN).
    Replaying each learner alone from that stream gives its stored learning curve."""
    db, _ = _evolve(tmp_path, "lamarckian", "flat_2")
    schedule = terrain_schedule("flat_2", LOOP.generations)
    robots = [storage.robot(db, 0, r["robot_id"]) for r in storage.robots(db, 0)]
    first = {g: min(r["robot_id"] for r in robots if r["generation"] == g) for g in range(LOOP.generations)}
    learners_ = []
    for r in robots:
        g, body = r["generation"], genotype_from_dict(r["body_genotype"])
        rng = child_streams(SEED, "flat_2", 0, g, r["robot_id"] - first[g])["learn"]
        learners_.append(
            (r["robot_id"], None, g, LearningJob(("birth", r["robot_id"]), body, r["brain_inherited"], rng))
        )
    for e in storage.reevaluations(db, 0, arrays=True):
        body = genotype_from_dict(storage.robot(db, 0, e["robot_id"])["body_genotype"])
        rng = stream(SEED, "flat_2", 0, e["generation"], e["robot_id"], RELEARN)
        job = LearningJob(("reevaluation", e["robot_id"]), body, e["brain_start"], rng)
        learners_.append((e["robot_id"], e["generation"], e["generation"], job))
    assert sorted({g for _, again, g, _ in learners_ if again is None}) == [0, 1, 2]
    assert sorted({again for _, again, _, _ in learners_ if again is not None}) == [1, 2]
    for robot_id, again, g, job in learners_:
        (outcome,) = learn_all([job], terrain=Terrain(schedule[g]), config=LOOP)
        np.testing.assert_array_equal(np.asarray(outcome.rewards), storage.learning_curve(db, 0, robot_id, again))
    # and each curve is stored under its kind
    kinds = {
        (robot_id, g): kind
        for robot_id, g, kind in db.execute("SELECT robot_id, generation, kind FROM learning_curves")
    }
    assert kinds == {(robot_id, g): "birth" if again is None else "reevaluation" for robot_id, again, g, _ in learners_}


@pytest.mark.loop
def test_both_systems_differ_only_in_what_is_passed_on(tmp_path, known_landscape):
    lamarckian, _ = _evolve(tmp_path, "lamarckian", "flat_2")
    darwinian, _ = _evolve(tmp_path, "darwinian", "flat_2")
    first = [storage.robot(lamarckian, 0, r["robot_id"]) for r in storage.robots(lamarckian, 0)]
    second = [storage.robot(darwinian, 0, r["robot_id"]) for r in storage.robots(darwinian, 0)]
    generation_0 = [(a, b) for a, b in zip(first, second, strict=True) if a["generation"] == 0]
    assert len(generation_0) == LOOP.population_size
    for a, b in generation_0:
        np.testing.assert_array_equal(a["brain_learned"], b["brain_learned"])
        assert json.dumps(a["body_genotype"]) == json.dumps(b["body_genotype"])
    later = [(a, b) for a, b in zip(first, second, strict=True) if a["generation"] == 1]
    assert any(not np.array_equal(a["brain_inherited"], b["brain_inherited"]) for a, b in later)


def _tables(connection) -> dict[str, list[tuple]]:
    tables = {}
    for table in ("robots", "population", "reevaluations", "learning_curves"):
        tables[table] = [tuple(r) for r in connection.execute(f"SELECT * FROM {table} ORDER BY 1, 2, 3")]
    tables["runs"] = [tuple(r) for r in connection.execute("SELECT run_id, last_generation, finished FROM runs")]
    return tables


@pytest.mark.loop
@pytest.mark.parametrize(
    ("system", "env"), [("lamarckian", "flat_2"), ("darwinian", "flat_2"), ("lamarckian", "flat_0")]
)
def test_a_run_stopped_after_any_generation_resumes_to_the_same_database(
    tmp_path, known_landscape, monkeypatch, system, env
):
    # flat_2 changes terrain at every generation here, flat_0 never: survivors carry their
    # stored fitness on without a re-evaluation.
    whole, final = _evolve(tmp_path, system, env)
    generation = Run._generation
    for stop in range(LOOP.generations):  # 0: stopped before generation 0 was committed
        calls = []

        def crash(self, g, *args, _stop=stop, _calls=calls):
            if g == _stop:
                raise KeyboardInterrupt
            _calls.append(g)
            return generation(self, g, *args)

        path = tmp_path / f"stopped-{system}-{env}-{stop}.sqlite"
        connection = storage.connect(path, create=True)
        monkeypatch.setattr(Run, "_generation", crash)
        with pytest.raises(KeyboardInterrupt):
            Run(connection, system=system, env=env, run_id=0, seed=SEED, config=LOOP).run()
        monkeypatch.setattr(Run, "_generation", generation)
        assert calls == list(range(stop))
        row = storage.run_row(connection, 0)
        assert (row["last_generation"], row["finished"], row["finished_utc"]) == (stop - 1, 0, None)
        resumed = Run(connection, system=system, env=env, run_id=0, seed=SEED, config=LOOP).run()
        assert _tables(connection) == _tables(whole)
        assert [m.robot_id for m in resumed] == sorted(final)
        for m in resumed:  # every field of every member, as the uninterrupted run left it
            whole_m = final[m.robot_id]
            np.testing.assert_array_equal(m.heritable, whole_m.heritable)
            np.testing.assert_array_equal(m.brain_inherited, whole_m.brain_inherited)
            assert (m.generation, m.body_genotype, m.fitness_before, m.fitness_after) == (
                whole_m.generation, whole_m.body_genotype, whole_m.fitness_before, whole_m.fitness_after
            )  # fmt: skip


class ZeroDraws:
    """A body generator whose every uniform draw is 0.0, the smallest value ``random()`` returns."""

    def random(self):
        return 0.0


def test_a_probability_of_zero_never_varies_the_body_and_the_neat_settings_reach_the_mutation():
    a, b = _parents(2.0, 1.0)
    never = dataclasses.replace(PRESETS["paper"], body_crossover_probability=0.0, body_mutation_probability=0.0)
    streams = {**_streams(7), "body": ZeroDraws()}
    assert make_child_genotypes((a, b), streams, never)[0] == a.body_genotype
    add_node = NeatParameters(add_node=1.0, add_connection=0.0, remove_connection=0.0, weight_mutation=0.0,
                              activation_change=0.0)  # fmt: skip
    grow = dataclasses.replace(never, body_mutation_probability=1.0, neat=add_node)
    body = make_child_genotypes((a, b), _streams(8), grow)[0]  # default NEAT settings: a weight change here
    assert len(body.nodes) == len(a.body_genotype.nodes) + 1
    assert len(body.connections) == len(a.body_genotype.connections) + 2


# --- lifetime learning of a batch (SPEC 7), learner by learner ----------------------------------


@pytest.fixture
def recorded(monkeypatch):
    """Every evaluation scores :func:`landscape` and is recorded with the terrain, protocol and
    physics its evaluator was built with (the body is compiled in MuJoCo as usual)."""
    calls = []

    def evaluate(self, brain, *, control_hz=20.0, on_tick=None):
        calls.append((self.terrain.kind, self.protocol, self.physics, brain, control_hz))
        return EvaluationResult(landscape(brain, self.terrain.kind), 0, 0.0, ((0.0, 0.0, 0.0),))

    monkeypatch.setattr(BodyEvaluator, "evaluate", evaluate)
    return calls


def _replay_learner(config, genotype, start, seed, kind):
    """The learner of one job run by hand: its history, first best vector and assessments."""
    slots = bg.gene_slots(develop(genotype))
    learner = learners.make_learner(
        config.learner, bg.brain_vector(start, slots), params=config.learning, rng=np.random.default_rng(seed),
        scale=config.initial_brain_scale,
    )  # fmt: skip
    best, best_vector, count = None, None, 0
    while not learner.done:
        candidates = learner.ask()
        rewards = np.array([landscape(bg.brain_parameters(slots, v), kind) for v in candidates])
        learner.tell(rewards)
        count += len(rewards)
        for v, r in zip(candidates, rewards, strict=True):
            if best is None or r > best:
                best, best_vector = r, v.copy()
    return learner.history, best_vector, best, count


#: Physics other than the default in a setting domain randomization does not draw.
SOLVER_ITERATIONS_7 = dataclasses.replace(PhysicsSettings(), iterations=7)
HINGES = hand_made({(BIAS, HINGE_OUT): 1.0})  # the core and hinges only
SNAKE = hand_made({(BIAS, HINGE_OUT): 1.0, (BIAS, BRICK_OUT): 0.5, (X_IN, BRICK_OUT): 1.0})
BRICKS = hand_made({(BIAS, BRICK_OUT): 1.0})  # no hinge: nothing to learn


@pytest.mark.parametrize("learner", ["revde", "random"])
def test_learn_all_runs_every_learner_in_lock_step_and_keeps_its_first_best(recorded, learner):
    config = dataclasses.replace(
        LOOP, learner=learner, initial_brain_scale=0.25, physics=SOLVER_ITERATIONS_7, control_hz=10.0
    )
    assert develop(HINGES).hinges and develop(SNAKE).hinges and not develop(BRICKS).hinges
    starts = [bg.random_brain_genotype(np.random.default_rng(k)) for k in range(3)]
    jobs = [
        LearningJob(("birth", 0), HINGES, starts[0], np.random.default_rng(10)),
        LearningJob(("birth", 1), BRICKS, starts[1], np.random.default_rng(11)),
        LearningJob(("reevaluation", 2), SNAKE, starts[2], np.random.default_rng(12)),
    ]
    rounds = []
    outcomes = learn_all(jobs, terrain=Terrain("rugged"), config=config, on_evaluations=rounds.append)
    budget = config.learning.budget
    assert [o.job for o in outcomes] == jobs
    for outcome, genotype, start, seed in ((outcomes[0], HINGES, starts[0], 10), (outcomes[2], SNAKE, starts[2], 12)):
        history, best_vector, best, count = _replay_learner(config, genotype, start, seed, "rugged")
        assert outcome.rewards == history and len(history) == budget
        np.testing.assert_array_equal(outcome.best_vector, best_vector)
        assert outcome.fitness_after == best == max(history) and outcome.fitness_before == history[0]
        assert outcome.evaluations == count == budget
        assert outcome.best.fitness == landscape(
            bg.brain_parameters(bg.gene_slots(develop(genotype)), best_vector), "rugged"
        )
    static = outcomes[1]
    assert static.evaluations == 1 and static.rewards == (static.fitness_after,) * budget
    assert static.best_vector.size == 0 and static.fitness_before == static.fitness_after == 0.0
    # Each round reports what it assessed; the body without hinges counts its whole budget once.
    per_round = config.learning.population_size
    assert sum(rounds) == 3 * budget and rounds[0] == budget + 2 * per_round
    assert len(recorded) == 2 * budget + 1
    assert {(kind, protocol, physics, hz) for kind, protocol, physics, _, hz in recorded} == {
        ("rugged", config.protocol, config.physics.for_terrain("rugged"), 10.0)
    }


def test_domain_randomization_draws_each_assessment_s_physics_from_the_job_s_stream(recorded):
    randomization = Randomization(spread=0.3)
    config = dataclasses.replace(
        LOOP, learning=RevDEParameters(population_size=4, iterations=1), physics=SOLVER_ITERATIONS_7, control_hz=10.0
    )
    job = LearningJob(("birth", 0), HINGES, bg.random_brain_genotype(np.random.default_rng(0)),
                      np.random.default_rng(10), physics_rng=np.random.default_rng(99))  # fmt: skip
    with CountingExecutor() as executor:
        (outcome,) = learn_all(
            [job], terrain=Terrain("flat"), config=config, randomization=randomization, executor=executor
        )
    assert executor.submitted == config.learning.budget  # randomized assessments run on the executor too
    assert {hz for *_, hz in recorded} == {10.0} and {protocol for _, protocol, *_ in recorded} == {config.protocol}
    replay = np.random.default_rng(99)
    around = parameters_of(config.physics)
    expected = [settings_with(randomization.draw(around, replay), config.physics).for_terrain("flat") for _ in recorded]
    # (threads of the executor record in any order)
    assert sorted(map(repr, (physics for _, _, physics, _, _ in recorded))) == sorted(map(repr, expected))
    assert len(recorded) == config.learning.budget == outcome.evaluations
    assert len({physics for _, _, physics, _, _ in recorded}) == len(recorded)  # a fresh draw each time
    unseeded = dataclasses.replace(job, physics_rng=None)
    with pytest.raises(ValueError, match="physics_rng"):
        learn_all([unseeded], terrain=Terrain("flat"), config=config, randomization=randomization)


def test_on_a_plateau_the_learned_brain_is_the_first_candidate_assessed(monkeypatch):
    def evaluate(self, brain, *, control_hz=20.0, on_tick=None):
        return EvaluationResult(1.0, 0, 0.0, ((0.0, 0.0, 0.0),))

    monkeypatch.setattr(BodyEvaluator, "evaluate", evaluate)
    start = bg.random_brain_genotype(np.random.default_rng(0))
    (outcome,) = learn_all([LearningJob(("birth", 0), HINGES, start, np.random.default_rng(10))],
                           terrain=Terrain("flat"), config=LOOP)  # fmt: skip
    slots = bg.gene_slots(develop(HINGES))
    first = learners.make_learner("revde", bg.brain_vector(start, slots), params=LOOP.learning,
                                  rng=np.random.default_rng(10)).ask()[0]  # fmt: skip
    np.testing.assert_array_equal(outcome.best_vector, first)
    assert outcome.rewards == (1.0,) * LOOP.learning.budget


# --- what a run stores and reports, column by column ------------------------------------------


@pytest.fixture
def traced_landscape(monkeypatch):
    """:func:`landscape` with the other outcome fields derived from the brain too, so a stored
    column taken from the wrong evaluation (or none) shows."""

    def evaluate(self, brain, *, control_hz=20.0, on_tick=None):
        f = landscape(brain, self.terrain.kind)
        hinges = len(brain.hinge_weights)
        terrains.add(self.terrain)
        return EvaluationResult(f, 1 + hinges % 2, 2.0 * f + 1.0, ((0.0, f, 1.0), (1.0, f, -1.0)))

    terrains = set()
    monkeypatch.setattr(BodyEvaluator, "evaluate", evaluate)
    return terrains


def _outcome_of(brain_genotype, body_document, kind):
    body = develop(genotype_from_dict(body_document))
    brain = bg.forward(brain_genotype, body)
    f = landscape(brain, kind)
    return body, brain, f, 1 + len(body.hinges) % 2, 2.0 * f + 1.0, [[0.0, f, 1.0], [1.0, f, -1.0]]


@pytest.mark.loop
def test_every_stored_column_is_the_outcome_it_came_from(tmp_path, traced_landscape):
    reports, counted = [], []
    config = dataclasses.replace(LOOP, initial_brain_scale=0.5, terrain_seed=7, control_hz=10.0, tournament_size=3,
                                 neat=NeatParameters(initial_mutations=3, add_connection=0.5))  # fmt: skip
    connection = storage.connect(tmp_path / "run.sqlite", create=True)
    run = Run(connection, system="lamarckian", env="flat_2", run_id=3, seed=SEED, config=config,
              progress=reports.append, on_evaluations=counted.append)  # fmt: skip
    started = time.monotonic()
    final = run.run()
    wall = time.monotonic() - started
    assert traced_landscape == {Terrain("flat", seed=7), Terrain("rugged", seed=7)}
    # Generation 0: each slot's body and brain come from its own INIT stream, in that order.
    for slot in range(config.population_size):
        rng = stream(SEED, "flat_2", 3, 0, slot, INIT)
        body = random_body_genotype(rng, neat=config.neat)
        brain = bg.random_brain_genotype(rng, scale=config.initial_brain_scale)
        born = storage.robot(connection, 3, slot)
        assert born["generation"] == 0 and genotype_from_dict(born["body_genotype"]) == body
        np.testing.assert_array_equal(born["brain_inherited"], brain)
    # Later generations: the parents are the tournaments of the generation's SELECT stream, with
    # the config's tournament size, over the population before it (ordered by robot id).
    for g in range(1, config.generations):
        before = [
            member(p["robot_id"], p["fitness_after"])
            for p in sorted(storage.population(connection, 3, g - 1), key=lambda p: p["robot_id"])
        ]
        pairs = select_parents(before, stream(SEED, "flat_2", 3, g, 0, SELECT), count=config.offspring_size,
                               tournament_size=3)  # fmt: skip
        born = sorted((r for r in storage.robots(connection, 3) if r["generation"] == g), key=lambda r: r["robot_id"])
        assert [(r["parent1_id"], r["parent2_id"]) for r in born] == [(a.robot_id, b.robot_id) for a, b in pairs]
    schedule = terrain_schedule("flat_2", config.generations)
    (row,) = storage.runs(connection)
    assert (row["run_id"], row["system"], row["env"], row["seed"]) == (3, "lamarckian", "flat_2", SEED)
    assert list(row["schedule"]) == list(schedule)
    assert (row["last_generation"], row["finished"]) == (config.generations - 1, 1) and row["finished_utc"]
    for stamp in (row["started_utc"], row["finished_utc"]):  # ISO 8601 in UTC, with its offset
        assert datetime.fromisoformat(stamp).utcoffset() == timedelta(0)
    budget = config.learning.budget
    for r in storage.robots(connection, 3):
        robot = storage.robot(connection, 3, r["robot_id"])
        kind = schedule[robot["generation"]]
        body, brain, f, reached, length, trajectory = _outcome_of(robot["brain_learned"], robot["body_genotype"], kind)
        assert (robot["n_modules"], robot["n_hinges"]) == (len(body.modules), len(body.hinges))
        assert robot["brain_size"] == bg.gene_slots(body).size
        assert robot["evaluations"] == (budget if body.hinges else 1)
        assert (robot["fitness_after"], robot["targets_reached"], robot["path_length"]) == (f, reached, length)
        assert storage.trajectory(connection, 3, r["robot_id"]).tolist() == trajectory
        traits = descriptors(body)
        assert all(robot[name] == float(traits[name]) for name in storage.DESCRIPTOR_COLUMNS)
        document = robot["robot_json"] if isinstance(robot["robot_json"], dict) else json.loads(robot["robot_json"])
        phenotype = robot_from_dict(document)
        assert list(document) == list(robot_to_dict(phenotype))  # the canonical key order of robot.json
        assert phenotype.id == f"flat_2-lamarckian-run3-robot{r['robot_id']}"
        assert phenotype.control_hz == config.control_hz and phenotype.brain == brain
        assert phenotype.body.specs() == body.specs()
        assert document["meta"]["provenance"] == {
            "env": "flat_2", "system": "lamarckian", "run": 3, "robot_id": r["robot_id"],
            "generation": robot["generation"], "seed": SEED,
        }  # fmt: skip
    reevaluations = storage.reevaluations(connection, 3, arrays=True)
    assert reevaluations
    for e in reevaluations:
        body_document = storage.robot(connection, 3, e["robot_id"])["body_genotype"]
        kind = schedule[e["generation"]]
        body, brain, f, reached, length, _ = _outcome_of(e["brain_learned"], body_document, kind)
        assert (e["fitness_after"], e["targets_reached"], e["path_length"]) == (f, reached, length)
        assert e["evaluations"] == (budget if body.hinges else 1)
        document = e["robot_json"] if isinstance(e["robot_json"], dict) else json.loads(e["robot_json"])
        assert robot_from_dict(document).brain == brain
        assert robot_from_dict(document).id == f"flat_2-lamarckian-run3-robot{e['robot_id']}"
        assert document["meta"]["provenance"] == {
            "env": "flat_2", "system": "lamarckian", "run": 3, "robot_id": e["robot_id"],
            "generation": e["generation"], "seed": SEED,
        }  # fmt: skip
    # One report per generation: what it spent so far, on which terrain, the population's fitness.
    population = {g: storage.population(connection, 3, g) for g in range(config.generations)}
    spent = 0
    for g, report in enumerate(reports):
        born = [storage.robot(connection, 3, p["robot_id"]) for p in population[g] if p["role"] == "offspring"]
        again = [e for e in reevaluations if e["generation"] == g]
        spent += sum(r["evaluations"] for r in born) + sum(e["evaluations"] for e in again)
        fitness = [p["fitness_after"] for p in population[g]]
        assert (report.system, report.env, report.run_id, report.generation) == ("lamarckian", "flat_2", 3, g)
        assert (report.generations, report.terrain, report.evaluations) == (config.generations, schedule[g], spent)
        assert report.best_fitness == max(fitness) and report.mean_fitness == pytest.approx(np.mean(fitness))
        assert 0.0 <= report.elapsed_s <= wall and report.elapsed_s >= (reports[g - 1].elapsed_s if g else 0.0)
    assert len(reports) == config.generations
    # The progress count: every learner its whole budget (a body without hinges too).
    assert sum(counted) == budget * (len(storage.robots(connection, 3)) + len(reevaluations))
    assert [m.robot_id for m in final] == sorted(p["robot_id"] for p in population[config.generations - 1])


@pytest.mark.loop
def test_a_database_of_another_run_is_not_resumed(tmp_path, known_landscape):
    connection = storage.connect(tmp_path / "run.sqlite", create=True)
    short = dataclasses.replace(LOOP, generations=1)
    Run(connection, system="darwinian", env="flat_2", run_id=0, seed=SEED, config=short).run()
    for changes in (dict(system="lamarckian"), dict(env="rugged_2"), dict(seed=SEED + 1),
                    dict(config=dataclasses.replace(short, offspring_size=2))):  # fmt: skip
        arguments = dict(system="darwinian", env="flat_2", run_id=0, seed=SEED, config=short) | changes
        with pytest.raises(storage.StorageError, match="another system, environment, seed or config"):
            Run(connection, **arguments).run()
    # The same run again is finished already: nothing new is stored.
    before = _tables(connection)
    Run(connection, system="darwinian", env="flat_2", run_id=0, seed=SEED, config=short).run()
    assert _tables(connection) == before


class CountingExecutor(ThreadPoolExecutor):
    """A thread pool that counts the evaluations handed to it."""

    def __init__(self):
        super().__init__(max_workers=2)
        self.submitted = 0

    def submit(self, fn, /, *args, **kwargs):
        self.submitted += 1
        return super().submit(fn, *args, **kwargs)


def test_with_an_executor_every_assessment_runs_there_and_the_outcomes_are_the_same(recorded):
    jobs = lambda: [  # noqa: E731
        LearningJob(("birth", 0), HINGES, bg.random_brain_genotype(np.random.default_rng(0)), np.random.default_rng(10)),
        LearningJob(("birth", 1), BRICKS, bg.random_brain_genotype(np.random.default_rng(1)), np.random.default_rng(11)),
    ]  # fmt: skip
    serial = learn_all(jobs(), terrain=Terrain("flat"), config=LOOP)
    with CountingExecutor() as executor:
        pooled = learn_all(jobs(), terrain=Terrain("flat"), config=LOOP, executor=executor)
    assert executor.submitted == LOOP.learning.budget + 1
    for a, b in zip(serial, pooled, strict=True):
        assert (a.rewards, a.evaluations, a.best) == (b.rewards, b.evaluations, b.best)
        np.testing.assert_array_equal(a.best_vector, b.best_vector)


def test_a_body_with_a_single_gene_learns_for_its_whole_budget(recorded):
    one_gene = random_body_genotype(np.random.default_rng(6))
    assert bg.gene_slots(develop(one_gene)).size == 1
    start = bg.random_brain_genotype(np.random.default_rng(0))
    (outcome,) = learn_all([LearningJob(("birth", 0), one_gene, start, np.random.default_rng(10))],
                           terrain=Terrain("flat"), config=LOOP)  # fmt: skip
    history, best_vector, best, count = _replay_learner(LOOP, one_gene, start, 10, "flat")
    assert outcome.rewards == history and outcome.evaluations == count == LOOP.learning.budget
    np.testing.assert_array_equal(outcome.best_vector, best_vector)


@pytest.mark.loop
def test_a_run_with_an_executor_evaluates_there_and_stores_the_same(tmp_path, known_landscape):
    serial, _ = _evolve(tmp_path, "lamarckian", "flat_2")
    connection = storage.connect(tmp_path / "pooled.sqlite", create=True)
    with CountingExecutor() as executor:
        Run(connection, system="lamarckian", env="flat_2", run_id=0, seed=SEED, config=LOOP, executor=executor).run()
    assert executor.submitted > 0
    strip = lambda tables: {k: v for k, v in tables.items() if k != "runs"}  # noqa: E731 (runs: timestamps)
    assert strip(_tables(connection)) == strip(_tables(serial))


@pytest.mark.loop
def test_a_randomized_run_draws_every_learner_s_physics_from_its_own_stream(tmp_path, recorded):
    config = dataclasses.replace(LOOP, population_size=3, offspring_size=2, generations=2,
                                 learning=RevDEParameters(population_size=3, iterations=1))  # fmt: skip
    randomization = Randomization(spread=0.3)
    connection = storage.connect(tmp_path / "randomized.sqlite", create=True)
    Run(connection, system="lamarckian", env="flat_2", run_id=0, seed=SEED, config=config,
        randomization=randomization).run()  # fmt: skip
    around = parameters_of(config.physics)
    budget = config.learning.budget

    def draws(generation, slot, purpose, kind):
        rng = stream(SEED, "flat_2", 0, generation, slot, purpose)
        return [settings_with(randomization.draw(around, rng), config.physics).for_terrain(kind) for _ in range(budget)]

    # births: slot k of generation g draws from (g, k, PHYSICS); survivors re-learning at the
    # change to rugged from (1, robot id, RELEARN_PHYSICS)
    expected = [p for slot in range(3) for p in draws(0, slot, PHYSICS, "flat")]
    expected += [p for slot in range(2) for p in draws(1, slot, PHYSICS, "rugged")]
    survivors = [p["robot_id"] for p in storage.population(connection, 0, 1) if p["role"] == "survivor"]
    expected += [p for robot_id in survivors for p in draws(1, robot_id, RELEARN_PHYSICS, "rugged")]
    bodies = [storage.robot(connection, 0, r["robot_id"])["n_hinges"] for r in storage.robots(connection, 0)]
    assert all(bodies)  # every learner assesses its whole budget (no body without hinges here)
    assert sorted(map(repr, (physics for _, _, physics, _, _ in recorded))) == sorted(map(repr, expected))
