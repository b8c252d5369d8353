"""The CPPN body genotype: development (SPEC 2), NEAT variation and JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_cpg import BRICK, HINGE, MAX_MODULES, build_body
from sim.body_genotype import (
    INPUT_IDS,
    OUTPUT_IDS,
    BodyGenotype,
    BodyGenotypeError,
    ConnectionGene,
    Cppn,
    NodeGene,
    _add_node,
    activate,
    crossover,
    develop,
    develop_specs,
    genotype_from_dict,
    genotype_to_dict,
    innovation_number,
    mutate,
    random_body_genotype,
)

X, Y, Z, D, BIAS = INPUT_IDS
BRICK_OUT, HINGE_OUT, EMPTY_OUT, ROT0_OUT, ROT90_OUT = OUTPUT_IDS


def hand_made(links: dict[tuple[int, int], float], activation: str = "linear") -> BodyGenotype:
    """A CPPN with only the given input -> output links (linear outputs)."""
    nodes = tuple(NodeGene(i, "input") for i in INPUT_IDS) + tuple(
        NodeGene(o, "output", activation) for o in OUTPUT_IDS
    )
    connections = tuple(
        sorted(
            (ConnectionGene(innovation_number(s, t), s, t, w) for (s, t), w in links.items()),
            key=lambda c: c.innovation,
        )
    )
    return BodyGenotype(nodes, connections)


def test_all_empty_gives_the_core_alone():
    body = develop(hand_made({(BIAS, EMPTY_OUT): 1.0}))
    assert [m.type for m in body.modules] == ["core"]


def test_all_bricks_grow_breadth_first_to_ten_modules():
    specs = develop_specs(hand_made({(BIAS, BRICK_OUT): 1.0}))
    assert len(specs) == MAX_MODULES
    # The core's four faces are filled first, in FACE_ORDER, then the front brick's faces.
    assert [(s.parent, s.face) for s in specs[1:6]] == [
        (0, "front"),
        (0, "back"),
        (0, "left"),
        (0, "right"),
        (1, "front"),
    ]
    assert all(s.type == BRICK and s.rotation == 0 for s in specs[1:])
    body = build_body(specs)
    assert len({m.position for m in body.modules}) == MAX_MODULES


def test_type_and_rotation_are_the_argmax_of_the_outputs():
    # hinge output = x coordinate: modules in front (x > 0) are hinges, rotated 90 where y < 0.
    genotype = hand_made({(X, HINGE_OUT): 2.0, (BIAS, BRICK_OUT): 1.0, (Y, ROT90_OUT): -1.0})
    body = develop(genotype)
    for m in body.modules[1:]:
        x, y, _ = m.position
        assert m.type == (HINGE if 2.0 * x > 1.0 else BRICK)
        assert m.rotation == (90 if -y > 0 else 0)
    assert any(m.type == HINGE for m in body.modules) and any(m.type == BRICK for m in body.modules)


def test_distance_input_is_the_tree_depth():
    # empty when d >= 2: only the core's direct children exist.
    body = develop(hand_made({(BIAS, BRICK_OUT): 1.5, (D, EMPTY_OUT): 1.0}))
    assert len(body.modules) == 5 and {m.depth for m in body.modules[1:]} == {1}


def test_occupied_cells_are_skipped():
    # A ring of bricks around the core would revisit cells; development never fails on that.
    for seed in range(60):
        genotype = random_body_genotype(np.random.default_rng(seed))
        specs = develop_specs(genotype)
        body = build_body(specs)  # raises on a repeated cell
        assert 1 <= len(body.modules) <= MAX_MODULES


def test_activations():
    assert activate("signed_step", 0.3) == 1.0 and activate("signed_step", -0.3) == -1.0
    assert activate("signed_gauss", 0.0) == 1.0 and activate("signed_gauss", 10.0) == pytest.approx(-1.0)
    assert activate("signed_sine", 0.5) == pytest.approx(1.0)
    assert activate("linear", 3.5) == 3.5 and activate("tanh", 100.0) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        activate("relu", 1.0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), steps=st.integers(0, 40))
def test_mutation_keeps_a_valid_feed_forward_cppn(seed, steps):
    rng = np.random.default_rng(seed)
    genotype = random_body_genotype(rng)
    for _ in range(steps):
        genotype = mutate(genotype, rng)
    Cppn(genotype)  # topological order exists (raises on a cycle)
    assert genotype_from_dict(json.loads(json.dumps(genotype_to_dict(genotype)))) == genotype
    assert all(abs(c.weight) <= 8.0 for c in genotype.connections)
    ids = {n.id for n in genotype.nodes}
    assert all(c.source in ids and c.target in ids for c in genotype.connections)
    assert all(n.kind == "input" for n in genotype.nodes if n.id in INPUT_IDS)
    body = develop(genotype)
    assert len(body.modules) <= MAX_MODULES


def test_structural_mutations_happen_with_the_published_rates():
    rng = np.random.default_rng(3)
    base = hand_made({(BIAS, BRICK_OUT): 1.0, (X, HINGE_OUT): 0.5})
    counts = {"node": 0, "link": 0, "weights": 0}
    for _ in range(2000):
        child = mutate(base, rng)
        if len(child.nodes) > len(base.nodes):
            counts["node"] += 1
        elif len(child.connections) > len(base.connections):
            counts["link"] += 1
        elif [c.weight for c in child.connections] != [c.weight for c in base.connections]:
            counts["weights"] += 1
    # Roulette weights 0.01 / 0.08 / 0.9 (of 1.04): about 19, 154 and 1731 of 2000.
    assert 5 <= counts["node"] <= 40
    assert 100 <= counts["link"] <= 210
    assert 1600 <= counts["weights"] <= 1850


def test_same_structural_change_gets_the_same_innovation_number_everywhere():
    assert innovation_number(1, 7) == innovation_number(1, 7) != innovation_number(7, 1)
    # Two unrelated genomes split the same link: same node id, same innovation numbers.
    a = _add_node(hand_made({(BIAS, BRICK_OUT): 0.3}), np.random.default_rng(1))
    b = _add_node(hand_made({(BIAS, BRICK_OUT): -2.0}), np.random.default_rng(2))
    assert [n.id for n in a.nodes] == [n.id for n in b.nodes] and len(a.nodes) == 11
    assert [c.innovation for c in a.connections] == [c.innovation for c in b.connections]
    assert [c.enabled for c in a.connections].count(False) == 1
    # The new path carries weight 1 in, the old weight out (NEAT).
    hidden = next(n.id for n in a.nodes if n.kind == "hidden")
    weights = {(c.source, c.target): c.weight for c in a.connections}
    assert weights[(BIAS, hidden)] == 1.0 and weights[(hidden, BRICK_OUT)] == 0.3
    # Splitting the same link again in the same lineage makes a different node.
    again = _add_node(
        BodyGenotype(
            a.nodes,
            tuple(
                c if c.source != BIAS else c.__class__(c.innovation, c.source, c.target, c.weight, True)
                for c in a.connections
            ),
        ),
        np.random.default_rng(0),
    )
    assert len({n.id for n in again.nodes}) == len(again.nodes)


def test_crossover_keeps_the_fitter_structure_and_mixes_matching_weights():
    rng = np.random.default_rng(5)
    fitter = random_body_genotype(rng)
    other = random_body_genotype(rng)
    children = [crossover(fitter, other, np.random.default_rng(k)) for k in range(30)]
    other_weights = {c.innovation: c.weight for c in other.connections}
    for child in children:
        assert [c.innovation for c in child.connections] == [c.innovation for c in fitter.connections]
        assert [n.id for n in child.nodes] == [n.id for n in fitter.nodes]
        for mine, theirs in zip(child.connections, fitter.connections, strict=True):
            assert mine.weight in (theirs.weight, other_weights.get(mine.innovation, theirs.weight))
        Cppn(child)
    matching = [c.innovation for c in fitter.connections if c.innovation in other_weights]
    assert matching
    taken_from_other = sum(
        child.connections[k].weight == other_weights[c.innovation] != c.weight
        for child in children
        for k, c in enumerate(fitter.connections)
        if c.innovation in other_weights
    )
    assert 0 < taken_from_other < 30 * len(matching)


def test_same_seed_same_genotype():
    assert random_body_genotype(np.random.default_rng(9)) == random_body_genotype(np.random.default_rng(9))
    assert random_body_genotype(np.random.default_rng(9)) != random_body_genotype(np.random.default_rng(10))


@pytest.mark.parametrize(
    "document, field",
    [
        ({"format": "cppn", "version": 2, "nodes": [], "connections": []}, "version"),
        ({"format": "cppn", "version": 1, "nodes": [{"id": 0}], "connections": []}, "nodes"),
        ({"format": "cppn", "version": 1, "nodes": [], "connections": []}, "5 input"),
        ("not an object", "format"),
    ],
)
def test_malformed_documents_give_one_line(document, field):
    with pytest.raises(BodyGenotypeError) as error:
        genotype_from_dict(document)
    assert field in str(error.value) and "\n" not in str(error.value)


def test_a_cycle_is_rejected():
    genotype = random_body_genotype(np.random.default_rng(0))
    data = genotype_to_dict(genotype)
    data["nodes"].append({"id": 99, "kind": "hidden", "activation": "tanh"})
    data["connections"] += [
        {"innovation": 1, "source": 99, "target": 5, "weight": 1.0, "enabled": True},
        {"innovation": 2, "source": 5, "target": 99, "weight": 1.0, "enabled": True},
    ]
    with pytest.raises(BodyGenotypeError, match="cycle"):
        genotype_from_dict(data)
