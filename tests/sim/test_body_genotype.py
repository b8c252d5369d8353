"""The CPPN body genotype: development (SPEC 2), NEAT variation and JSON."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_cpg import BRICK, FACES, HINGE, MAX_MODULES, PlacedModule, build_body
from shared_cpg.body import child_frame, core_module
from sim.genome import body_genotype
from sim.genome.body_genotype import (
    ACTIVATIONS,
    DEFAULT_NEAT,
    INPUT_IDS,
    OUTPUT_IDS,
    BodyGenotype,
    BodyGenotypeError,
    ConnectionGene,
    Cppn,
    NeatParameters,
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
    split_node_id,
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
    # empty when d >= 3: children and grandchildren of the core, up to the module limit.
    body = develop(hand_made({(BIAS, BRICK_OUT): 2.5, (D, EMPTY_OUT): 1.0}))
    assert len(body.modules) == MAX_MODULES and {m.depth for m in body.modules[1:]} == {1, 2}


def _grow(genotype: BodyGenotype, max_modules: int) -> list[tuple[int, str, str, int]]:
    """SPEC 2.2 restated as a reference: breadth first from the core, faces in FACE_ORDER, a
    taken cell skipped and every other face of the same module still tried, the type the argmax
    of (brick, hinge, empty) and the rotation of (0, 90), ties to the first; (parent, face, type,
    rotation) of each module after the core."""
    cppn = Cppn(genotype)
    core = core_module(0)
    out, taken, queue = [], {core.position}, [core]
    while queue and len(out) + 1 < max_modules:
        parent = queue.pop(0)
        for face in ("front", "back", "left", "right"):
            if face not in FACES[parent.type] or len(out) + 1 >= max_modules:
                continue
            cell, _ = child_frame(parent, face, 0)
            if cell in taken:
                continue
            o = cppn(*(float(c) for c in cell), float(parent.depth + 1))
            kind = (BRICK, HINGE, None)[max(range(3), key=lambda k: (o[k], -k))]
            if kind is None:
                continue
            rotation = 90 if o[4] > o[3] else 0
            position, orientation = child_frame(parent, face, rotation)
            out.append((parent.id, face, kind, rotation))
            taken.add(position)
            queue.append(
                PlacedModule(len(out), kind, parent.id, face, rotation, position, orientation, parent.depth + 1)
            )
    return out


def test_development_follows_the_reference_on_random_genotypes():
    differs_from_all_faces = 0
    for seed in range(60):
        genotype = random_body_genotype(np.random.default_rng(seed))
        specs = develop_specs(genotype)
        assert [(s.parent, s.face, s.type, s.rotation) for s in specs[1:]] == _grow(genotype, MAX_MODULES), seed
        assert [s.id for s in specs] == list(range(len(specs)))
        differs_from_all_faces += len(specs) < MAX_MODULES
    assert differs_from_all_faces > 5  # bodies that stop before the limit (no free face left)


def _all_bricks(max_modules: int) -> list[tuple[int, str, tuple[int, int, int]]]:
    """(parent, face, cell) of each brick of the all-bricks CPPN (:func:`_grow`)."""
    grown = _grow(hand_made({(BIAS, BRICK_OUT): 1.0}), max_modules)
    placed = {0: core_module(0)}
    out = []
    for k, (parent, face, kind, rotation) in enumerate(grown, start=1):
        position, orientation = child_frame(placed[parent], face, rotation)
        placed[k] = PlacedModule(k, kind, parent, face, rotation, position, orientation, placed[parent].depth + 1)
        out.append((parent, face, position))
    return out


@pytest.mark.parametrize("max_modules", [10, 16])
def test_development_skips_taken_cells_and_tries_every_other_face(max_modules):
    specs = develop_specs(hand_made({(BIAS, BRICK_OUT): 1.0}), max_modules=max_modules)
    body = build_body(specs) if max_modules <= MAX_MODULES else None
    expected = _all_bricks(max_modules)
    assert [(s.parent, s.face) for s in specs[1:]] == [(p, f) for p, f, _ in expected]
    assert len(specs) == max_modules
    if body is not None:
        assert [m.position for m in body.modules[1:]] == [c for _, _, c in expected]
    # the left and right faces of bricks are used (a brick has no back face)
    assert {"left", "right"} <= {f for p, f, _ in expected if p != 0}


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


# --- each operator exactly, replayed from the generator (issue 12) ------------------------------
#
# Each test below draws from a seeded generator and replays the same draws by hand with the
# SPEC 2 settings, so a changed rate, bound, power, order of draws or tie rule fails exactly.

ONLY = {
    "add_node": NeatParameters(add_node=1.0, add_connection=0, remove_connection=0, weight_mutation=0, activation_change=0),
    "add_connection": NeatParameters(add_node=0, add_connection=1, remove_connection=0, weight_mutation=0, activation_change=0),
    "remove_connection": NeatParameters(add_node=0, add_connection=0, remove_connection=1, weight_mutation=0, activation_change=0),
    "weights": NeatParameters(add_node=0, add_connection=0, remove_connection=0, weight_mutation=1, activation_change=0),
    "activation": NeatParameters(add_node=0, add_connection=0, remove_connection=0, weight_mutation=0, activation_change=1),
}  # fmt: skip


def _replay_operator(rng: np.random.Generator, neat: NeatParameters) -> int:
    weights = np.array(
        [neat.add_node, neat.add_connection, neat.remove_connection, neat.weight_mutation, neat.activation_change]
    )
    return int(rng.choice(5, p=weights / weights.sum()))


def test_the_activation_functions_of_spec_2_exactly():
    assert activate("tanh", 0.5) == math.tanh(0.5)
    assert activate("signed_step", 0.0) == -1.0  # a step up only for x > 0
    assert activate("signed_step", 1e-300) == 1.0
    assert activate("signed_gauss", 0.5) == 2.0 * math.exp(-2.5 * 0.25) - 1.0
    assert activate("signed_sine", 0.25) == math.sin(math.pi / 4)
    assert activate("linear", -2.25) == -2.25


def test_the_cppn_sums_enabled_links_through_hidden_nodes_in_order():
    h = 1000
    nodes = (
        tuple(NodeGene(i, "input") for i in INPUT_IDS)
        + tuple(NodeGene(o, "output", "linear") for o in OUTPUT_IDS)
        + (NodeGene(h, "hidden", "tanh"),)
    )
    links = [
        ConnectionGene(1, X, h, 2.0),
        ConnectionGene(2, Y, h, -1.0),
        ConnectionGene(3, h, BRICK_OUT, 3.0),
        ConnectionGene(4, BIAS, BRICK_OUT, 0.5),
        ConnectionGene(5, Z, BRICK_OUT, 100.0, enabled=False),  # disabled: not summed
        ConnectionGene(6, D, HINGE_OUT, -4.0),
    ]
    cppn = Cppn(BodyGenotype(nodes, tuple(links)))
    out = cppn(0.5, 0.25, 7.0, 2.0)
    assert out == (3.0 * math.tanh(2.0 * 0.5 - 0.25) + 0.5, -8.0, 0.0, 0.0, 0.0)


def test_output_ties_go_to_the_first_output_and_the_module_limit_is_honoured():
    # brick = hinge: bricks; rotation 0 = rotation 90: rotation 0 (SPEC 2.1 ties).
    specs = develop_specs(hand_made({(BIAS, BRICK_OUT): 1.0, (BIAS, HINGE_OUT): 1.0, (BIAS, ROT90_OUT): 0.0}))
    assert all(s.type == BRICK and s.rotation == 0 for s in specs[1:])
    # hinge = empty > brick: a hinge (the earlier of the tied outputs), never empty.
    specs = develop_specs(hand_made({(BIAS, HINGE_OUT): 1.0, (BIAS, EMPTY_OUT): 1.0}))
    assert len(specs) > 1 and all(s.type == HINGE for s in specs[1:])
    # rotation 90 strictly larger: rotated.
    specs = develop_specs(hand_made({(BIAS, BRICK_OUT): 1.0, (BIAS, ROT90_OUT): 1.0}), max_modules=3)
    assert [(s.id, s.parent, s.face, s.rotation) for s in specs] == [
        (0, None, None, 0), (1, 0, "front", 90), (2, 0, "back", 90)
    ]  # fmt: skip
    assert [m.id for m in develop(hand_made({(BIAS, BRICK_OUT): 1.0}), max_modules=4).modules] == [0, 1, 2, 3]


def test_a_fresh_cppn_links_every_input_to_every_output_before_its_mutations():
    rng = np.random.default_rng(11)
    genotype = random_body_genotype(rng, neat=NeatParameters(initial_mutations=0))
    replay = np.random.default_rng(11)
    activations = [ACTIVATIONS[int(replay.integers(len(ACTIVATIONS)))] for _ in OUTPUT_IDS]
    weights = {(i, o): replay.uniform(-1.0, 1.0) for i in INPUT_IDS for o in OUTPUT_IDS}
    assert genotype.nodes == tuple(NodeGene(i, "input") for i in INPUT_IDS) + tuple(
        NodeGene(o, "output", a) for o, a in zip(OUTPUT_IDS, activations, strict=True)
    )
    assert {(c.source, c.target): c.weight for c in genotype.connections} == weights
    assert all(c.enabled and c.innovation == innovation_number(c.source, c.target) for c in genotype.connections)
    assert [c.innovation for c in genotype.connections] == sorted(c.innovation for c in genotype.connections)
    # The default: ten mutations after that, the same generator going on.
    mutated = random_body_genotype(np.random.default_rng(11))
    again = np.random.default_rng(11)
    expected = random_body_genotype(again, neat=NeatParameters(initial_mutations=0))
    for _ in range(10):
        expected = mutate(expected, again)
    assert mutated == expected


@pytest.mark.parametrize(
    "neat",
    [DEFAULT_NEAT, NeatParameters(weight_mutation_power=0.5, weight_replacement_probability=0.4,
                                  weight_replacement_power=3.0, max_weight=1.0)],
)  # fmt: skip
def test_weight_mutation_perturbs_or_replaces_every_weight_and_clips(neat):
    base = hand_made({(BIAS, BRICK_OUT): 0.3, (X, HINGE_OUT): 7.9, (Y, EMPTY_OUT): -7.95, (Z, ROT0_OUT): 0.9})
    only = dataclasses.replace(ONLY["weights"], **{f: getattr(neat, f) for f in (
        "weight_mutation_power", "weight_replacement_probability", "weight_replacement_power", "max_weight")})  # fmt: skip
    replaced = 0
    for seed in range(40):
        child = mutate(base, np.random.default_rng(seed), neat=only)
        replay = np.random.default_rng(seed)
        assert _replay_operator(replay, only) == 3
        expected = []
        for c in base.connections:
            if replay.random() < neat.weight_replacement_probability:
                w = replay.uniform(-neat.weight_replacement_power, neat.weight_replacement_power)
                replaced += 1
            else:
                w = c.weight + replay.uniform(-neat.weight_mutation_power, neat.weight_mutation_power)
            expected.append(min(max(w, -neat.max_weight), neat.max_weight))
        assert [c.weight for c in child.connections] == expected
        assert child.nodes == base.nodes
        assert [(c.innovation, c.source, c.target, c.enabled) for c in child.connections] == [
            (c.innovation, c.source, c.target, c.enabled) for c in base.connections
        ]
    assert 0 < replaced < 160
    clipped = [c.weight for seed in range(40) for c in mutate(base, np.random.default_rng(seed), neat=only).connections]
    assert max(clipped) == neat.max_weight and min(clipped) == -neat.max_weight


def test_add_connection_picks_any_new_feed_forward_link_and_only_those():
    # 4 -> h -> 5 after a split; h2 hangs on h: 4 -> h -> h2 -> 6.
    h, h2 = 1000, 1001
    nodes = (
        tuple(NodeGene(i, "input") for i in INPUT_IDS)
        + tuple(NodeGene(o, "output", "linear") for o in OUTPUT_IDS)
        + (NodeGene(h, "hidden", "tanh"), NodeGene(h2, "hidden", "tanh"))
    )
    links = [(BIAS, BRICK_OUT, False), (BIAS, h, True), (h, BRICK_OUT, True), (h, h2, True), (h2, HINGE_OUT, True)]
    base = BodyGenotype(nodes, tuple(sorted(
        (ConnectionGene(innovation_number(s, t), s, t, 0.5, e) for s, t, e in links), key=lambda c: c.innovation)))  # fmt: skip
    existing = {(s, t) for s, t, _ in links}
    sources = [*INPUT_IDS, h, h2]
    targets = [*OUTPUT_IDS, h, h2]
    # (h2, h) would close the loop h -> h2 -> h; a node never links to itself.
    allowed = {(s, t) for s in sources for t in targets if s != t and (s, t) not in existing} - {(h2, h)}
    seen, added = set(), []
    for seed in range(400):
        child = mutate(base, np.random.default_rng(seed), neat=ONLY["add_connection"])
        new = [c for c in child.connections if (c.source, c.target) not in existing]
        assert len(new) == 1 and len(child.connections) == len(base.connections) + 1
        (c,) = new
        assert c.innovation == innovation_number(c.source, c.target) and c.enabled and -1.0 <= c.weight <= 1.0
        added.append(c.weight)
        assert [x.innovation for x in child.connections] == sorted(x.innovation for x in child.connections)
        seen.add((c.source, c.target))
    assert seen == allowed
    assert min(added) < -0.9 and max(added) > 0.9 and abs(np.mean(added)) < 0.1  # U(-1, 1)
    # A CPPN in which every feed-forward link exists is left as it is.
    full = hand_made({(i, o): 0.1 for i in INPUT_IDS for o in OUTPUT_IDS})
    assert mutate(full, np.random.default_rng(0), neat=ONLY["add_connection"]) == full


def test_remove_connection_drops_one_link_and_the_hidden_nodes_it_orphans():
    split = _add_node(hand_made({(BIAS, BRICK_OUT): 0.3, (X, HINGE_OUT): 1.0}), np.random.default_rng(1))
    hidden = next(n for n in split.nodes if n.kind == "hidden")
    # The hidden node keeps one link of the two (4 -> h is gone): removing that one orphans it.
    a = BodyGenotype(split.nodes, tuple(c for c in split.connections if c.target != hidden.id))
    orphaned = 0
    for seed in range(30):
        child = mutate(a, np.random.default_rng(seed), neat=ONLY["remove_connection"])
        replay = np.random.default_rng(seed)
        _replay_operator(replay, ONLY["remove_connection"])
        drop = int(replay.integers(len(a.connections)))
        kept = a.connections[:drop] + a.connections[drop + 1 :]
        assert child.connections == kept
        still_linked = any(hidden.id in (c.source, c.target) for c in kept)
        assert (hidden in child.nodes) == still_linked
        orphaned += not still_linked
        assert [n for n in child.nodes if n.kind != "hidden"] == [n for n in a.nodes if n.kind != "hidden"]
    assert 0 < orphaned < 30
    two = hand_made({(BIAS, BRICK_OUT): 0.3, (X, HINGE_OUT): 1.0})
    assert len(mutate(two, np.random.default_rng(0), neat=ONLY["remove_connection"]).connections) == 1
    # The last link is never removed.
    single = hand_made({(BIAS, BRICK_OUT): 0.3})
    assert mutate(single, np.random.default_rng(0), neat=ONLY["remove_connection"]) == single


def test_add_node_splits_a_random_enabled_link():
    base = hand_made({(BIAS, BRICK_OUT): 0.3, (X, HINGE_OUT): 1.5, (Y, EMPTY_OUT): -0.5})
    base = BodyGenotype(base.nodes, tuple(c if c.source != Y else dataclasses.replace(c, enabled=False)
                                          for c in base.connections))  # fmt: skip
    split_ends = set()
    for seed in range(40):
        child = mutate(base, np.random.default_rng(seed), neat=ONLY["add_node"])
        replay = np.random.default_rng(seed)
        _replay_operator(replay, ONLY["add_node"])
        enabled = [c for c in base.connections if c.enabled]
        split = enabled[int(replay.integers(len(enabled)))]
        activation = ACTIVATIONS[int(replay.integers(len(ACTIVATIONS)))]
        (node,) = [n for n in child.nodes if n.kind == "hidden"]
        assert node == NodeGene(split_node_id(split, 0), "hidden", activation)
        by_ends = {(c.source, c.target): c for c in child.connections}
        assert by_ends[(split.source, split.target)].enabled is False
        assert (
            by_ends[(split.source, node.id)].weight == 1.0 and by_ends[(node.id, split.target)].weight == split.weight
        )
        assert len(child.connections) == len(base.connections) + 2
        assert [n.id for n in child.nodes] == sorted(n.id for n in child.nodes)
        split_ends.add((split.source, split.target))
    assert split_ends == {(BIAS, BRICK_OUT), (X, HINGE_OUT)}  # never the disabled link
    nothing = BodyGenotype(base.nodes, tuple(dataclasses.replace(c, enabled=False) for c in base.connections))
    assert mutate(nothing, np.random.default_rng(0), neat=ONLY["add_node"]) == nothing


def test_activation_change_redraws_one_non_input_node():
    base = _add_node(hand_made({(BIAS, BRICK_OUT): 0.3}), np.random.default_rng(1))
    mutable = [i for i, n in enumerate(base.nodes) if n.kind != "input"]
    touched = set()
    for seed in range(60):
        child = mutate(base, np.random.default_rng(seed), neat=ONLY["activation"])
        replay = np.random.default_rng(seed)
        _replay_operator(replay, ONLY["activation"])
        i = mutable[int(replay.integers(len(mutable)))]
        activation = ACTIVATIONS[int(replay.integers(len(ACTIVATIONS)))]
        expected = list(base.nodes)
        expected[i] = dataclasses.replace(expected[i], activation=activation)
        assert child == BodyGenotype(tuple(expected), base.connections)
        touched.add(i)
    assert touched == set(mutable)  # outputs and hidden nodes alike, never an input


def test_the_neat_settings_are_the_published_ones():
    assert dataclasses.asdict(DEFAULT_NEAT) == {
        "add_node": 0.01, "add_connection": 0.08, "remove_connection": 0.02, "weight_mutation": 0.9,
        "activation_change": 0.03, "weight_mutation_power": 0.2, "weight_replacement_probability": 0.1,
        "weight_replacement_power": 1.0, "max_weight": 8.0, "initial_mutations": 10,
    }  # fmt: skip
    assert dataclasses.asdict(NeatParameters()) == dataclasses.asdict(DEFAULT_NEAT)


def test_one_mutation_applies_the_one_operator_the_roulette_picks():
    base = _add_node(hand_made({(BIAS, BRICK_OUT): 0.3, (X, HINGE_OUT): 0.5}), np.random.default_rng(1))
    rates = np.array([0.01, 0.08, 0.02, 0.9, 0.03])  # SPEC 2.3
    picked = [0] * 5
    for seed in range(600):
        replay = np.random.default_rng(seed)
        operator = int(replay.choice(5, p=rates / rates.sum()))
        picked[operator] += 1
        assert mutate(base, np.random.default_rng(seed)) == OPERATORS[operator](base, replay)
    assert all(picked), picked


OPERATORS = (
    body_genotype._add_node,
    body_genotype._add_connection,
    body_genotype._remove_connection,
    lambda genotype, rng: body_genotype._mutate_weights(genotype, rng, DEFAULT_NEAT),
    body_genotype._change_activation,
)


def test_crossover_takes_each_shared_gene_from_either_parent_and_keeps_a_disabled_one_off_at_three_in_four():
    fitter = _add_node(hand_made({(BIAS, BRICK_OUT): 0.3, (X, HINGE_OUT): 0.5, (Y, EMPTY_OUT): 0.7}),
                       np.random.default_rng(1))  # fmt: skip
    other = hand_made({(BIAS, BRICK_OUT): -2.0, (X, HINGE_OUT): -1.0, (Z, ROT0_OUT): 4.0, (Y, EMPTY_OUT): -0.7},
                      activation="tanh")  # fmt: skip
    other = BodyGenotype(other.nodes, tuple(c if c.source != X else dataclasses.replace(c, enabled=False)
                                            for c in other.connections))  # fmt: skip
    theirs = {c.innovation: c for c in other.connections}
    their_nodes = {n.id: n for n in other.nodes}
    # a gene both parents carry enabled, one disabled in either, and one only the fitter carries
    assert any(c.enabled and theirs[c.innovation].enabled for c in fitter.connections if c.innovation in theirs)
    assert any(c.innovation not in theirs for c in fitter.connections)
    kept_off = 0
    for seed in range(200):
        child = crossover(fitter, other, np.random.default_rng(seed))
        replay = np.random.default_rng(seed)
        expected_links = []
        for c in fitter.connections:
            match = theirs.get(c.innovation)
            if match is None:
                expected_links.append(c)  # disjoint and excess genes: the fitter parent's
                continue
            weight = c.weight if replay.random() < 0.5 else match.weight
            enabled = True
            if not (c.enabled and match.enabled):
                enabled = replay.random() >= 0.75
                kept_off += not enabled
            expected_links.append(dataclasses.replace(c, weight=weight, enabled=enabled))
        expected_nodes = []
        for n in fitter.nodes:
            if n.kind != "input" and n.id in their_nodes and replay.random() < 0.5:
                n = dataclasses.replace(n, activation=their_nodes[n.id].activation)
            expected_nodes.append(n)
        assert child == BodyGenotype(tuple(expected_nodes), tuple(expected_links))
    # Two shared genes are disabled in a parent (the split BIAS -> brick, and X -> hinge).
    assert 0.65 < kept_off / 400 < 0.85


def test_innovation_numbers_and_split_ids_are_fixed_52_bit_hashes():
    # Stored in every database and read back on resume: they must never change.
    assert innovation_number(4, 5) == int.from_bytes(
        hashlib.blake2b(b"connection:4->5", digest_size=8).digest(), "little") >> 12  # fmt: skip
    link = ConnectionGene(innovation_number(4, 5), 4, 5, 1.0)
    assert split_node_id(link, 2) == int.from_bytes(
        hashlib.blake2b(f"node:{link.innovation}:2".encode(), digest_size=8).digest(), "little") >> 12  # fmt: skip
    assert all(0 <= innovation_number(s, t) < 2**52 for s in range(10) for t in range(10))
    assert split_node_id(link, 0) != split_node_id(link, 1)


def _document(**changes):
    data = genotype_to_dict(hand_made({(BIAS, BRICK_OUT): 1.0, (X, HINGE_OUT): 0.5}))
    data.update(changes)
    return data


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda d: d.update(format="neat"), "expected format 'cppn', version 1"),
        (lambda d: d.update(version="1"), "expected format 'cppn', version 1"),
        (lambda d: d["nodes"][0].pop("kind"), "expected nodes and connections (KeyError"),
        (lambda d: d.update(connections=[{"innovation": 1}]), "expected nodes and connections (KeyError"),
        (lambda d: d["nodes"][0].update(id="x"), "expected nodes and connections (ValueError"),
        (lambda d: d.update(nodes=None), "expected nodes and connections (TypeError"),
        (lambda d: d["connections"][0].update(weight=[1]), "expected nodes and connections (TypeError"),
        (lambda d: d["nodes"][5].update(kind="bias"), "node 5.kind: expected input, output or hidden, got 'bias'"),
        (lambda d: d["nodes"][6].update(activation="relu"), "node 6.activation: expected one of tanh,"),
        (lambda d: d["nodes"][6].update(activation=None), "node 6.activation: expected one of"),
        (lambda d: d["nodes"].append({"id": 99, "kind": "hidden", "activation": "relu"}), "node 99.activation"),
        (lambda d: d["nodes"].pop(9), "nodes: expected the 5 input and 5 output nodes"),
        (lambda d: d["nodes"].pop(0), "nodes: expected the 5 input and 5 output nodes"),
        (lambda d: d["connections"][0].update(source=77), "expected existing source and target nodes"),
        (lambda d: d["connections"][0].update(target=77), "expected existing source and target nodes"),
    ],
)
def test_every_malformed_document_is_one_line_naming_what_is_wrong(change, words):
    data = _document()
    change(data)
    with pytest.raises(BodyGenotypeError) as error:
        genotype_from_dict(data)
    message = str(error.value)
    assert message.startswith("body genotype: ") and words in message and "\n" not in message


def test_a_document_reads_back_sorted_with_inputs_without_activation():
    genotype = _add_node(hand_made({(BIAS, BRICK_OUT): 0.3, (X, HINGE_OUT): -1.5}), np.random.default_rng(2))
    data = genotype_to_dict(genotype)
    assert data["format"] == "cppn" and data["version"] == 1
    assert data["nodes"][0] == {"id": 0, "kind": "input", "activation": None}
    data["nodes"].reverse()
    data["connections"].reverse()
    back = genotype_from_dict(data)
    assert back == genotype  # sorted again: nodes by id, connections by innovation
    disabled = [c for c in back.connections if not c.enabled]
    assert len(disabled) == 1 and isinstance(back.connections[0].weight, float)


def test_splitting_one_link_again_numbers_the_new_nodes_by_split_count():
    genotype = hand_made({(BIAS, BRICK_OUT): 0.3})
    link = genotype.connections[0]
    for nth in range(3):
        genotype = _add_node(genotype, np.random.default_rng(nth))
        hidden = [n.id for n in genotype.nodes if n.kind == "hidden"]
        assert sorted(hidden) == sorted(split_node_id(link, k) for k in range(nth + 1))
        # only that link enabled again, so the next split takes it once more
        genotype = BodyGenotype(
            genotype.nodes,
            tuple(dataclasses.replace(c, enabled=c.innovation == link.innovation) for c in genotype.connections),
        )


def test_the_cycle_check_goes_on_past_a_node_it_has_seen():
    # t -> b -> c, t -> a, a -> s listed before a -> c: the search meets c again before s.
    t, a, b, c, s = 1001, 1002, 1003, 1004, 1005
    nodes = tuple(NodeGene(i, "hidden", "linear") for i in (t, a, b, c, s))
    links = [(t, a), (t, b), (b, c), (a, s), (a, c)]
    genotype = BodyGenotype(nodes, tuple(ConnectionGene(k, u, v, 1.0) for k, (u, v) in enumerate(links)))
    assert body_genotype._creates_cycle(genotype, s, t)  # s -> t would close t -> a -> s
    assert not body_genotype._creates_cycle(genotype, t, s)


class Halves:
    """A generator whose every uniform draw is the given value."""

    def __init__(self, value):
        self.value = value

    def random(self):
        return self.value


def test_a_crossover_draw_equal_to_the_odds_takes_the_other_parent():
    fitter = hand_made({(BIAS, BRICK_OUT): 0.3, (X, HINGE_OUT): 0.5})
    other = hand_made({(BIAS, BRICK_OUT): -2.0, (X, HINGE_OUT): -1.0}, activation="tanh")
    other = BodyGenotype(other.nodes, tuple(c if c.source != X else dataclasses.replace(c, enabled=False)
                                            for c in other.connections))  # fmt: skip
    # u = 0.5 is not below 1/2: the other parent's weight, the fitter parent's activation (a
    # weight is the fitter's below 1/2, an activation the other's: either with equal chance)
    child = crossover(fitter, other, Halves(0.5))
    assert [c.weight for c in child.connections] == [c.weight for c in other.connections]
    assert {n.activation for n in child.nodes if n.kind == "output"} == {"linear"}
    assert {n.activation for n in crossover(fitter, other, Halves(0.49)).nodes if n.kind == "output"} == {"tanh"}
    # u = 0.75 is not below 3/4: a gene disabled in a parent is enabled again
    assert all(c.enabled for c in crossover(fitter, other, Halves(0.75)).connections)
    assert [c.enabled for c in crossover(fitter, other, Halves(0.74)).connections] == [
        c.source != X for c in fitter.connections
    ]


class Lowest:
    """A generator whose uniform draws in [0, 1) are 0.0 and whose U(low, high) draws are high."""

    def random(self):
        return 0.0

    def uniform(self, low, high):
        return high


def test_a_replacement_probability_of_zero_only_perturbs():
    base = hand_made({(BIAS, BRICK_OUT): 0.3, (X, HINGE_OUT): -0.5})
    never = NeatParameters(weight_replacement_probability=0.0)
    child = body_genotype._mutate_weights(base, Lowest(), never)
    assert [c.weight for c in child.connections] == [c.weight + 0.2 for c in base.connections]
    always = NeatParameters(weight_replacement_probability=1e-9)
    assert [c.weight for c in body_genotype._mutate_weights(base, Lowest(), always).connections] == [1.0, 1.0]
