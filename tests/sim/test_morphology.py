"""Morphological descriptors and tree edit distance on hand-made bodies with known answers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings

from shared_cpg import FACES, MAX_MODULES, BodyError, ModuleSpec, build_body, load_robot
from sim.genome.morphology import (
    DESCRIPTOR_NAMES,
    descriptor_distance,
    descriptor_vector,
    descriptors,
    limbs_limit,
    max_normalised_similarity,
    module_tree,
    tree_edit_distance,
)
from tests.strategies import bodies

S = ModuleSpec


def snake():
    """core -> hinge -> brick -> hinge -> brick, straight ahead along +x."""
    types = ["hinge", "brick", "hinge", "brick"]
    return build_body([S(0, "core")] + [S(i + 1, t, i, "front") for i, t in enumerate(types)])


def plus():
    """A "+": on each core face a hinge carrying a brick (9 modules)."""
    specs = [S(0, "core")]
    for k, face in enumerate(("front", "back", "left", "right")):
        specs += [S(2 * k + 1, "hinge", 0, face), S(2 * k + 2, "brick", 2 * k + 1, "front")]
    return build_body(specs)


def test_names_are_the_contract():
    assert DESCRIPTOR_NAMES == ("size", "proportion", "limbs", "symmetry", "branching", "coverage", "bricks", "hinges")


def test_snake_descriptors():
    d = descriptors(snake())
    assert list(d) == list(DESCRIPTOR_NAMES)
    expected = {
        "size": 5 / 10,
        "proportion": 1 / 5,  # 5 x 1 cells
        "limbs": 1 / 4,  # one extremity, at most m - 1 = 4 for m = 5
        "symmetry": 0.0,  # everything lies on the x axis: nothing is mirrored
        "branching": 0.0,
        "coverage": 1.0,  # 5 modules fill the 5 x 1 box
        "bricks": 2 / 9,
        "hinges": 2 / 9,
    }
    assert d == pytest.approx(expected)


def test_plus_descriptors():
    d = descriptors(plus())
    expected = {
        "size": 9 / 10,
        "proportion": 1.0,  # 5 x 5 cells
        "limbs": 4 / 6,  # 4 extremities, limit 2 floor(3/3) + 0 + 4 = 6
        "symmetry": 1.0,
        "branching": 1 / 2,  # the full core, limit floor(7 / 3) = 2
        "coverage": 9 / 25,
        "bricks": 4 / 9,
        "hinges": 4 / 9,
    }
    assert d == pytest.approx(expected)


def test_core_alone():
    d = descriptors(build_body([S(0, "core")]))
    assert d == pytest.approx(
        dict(size=0.1, proportion=1.0, limbs=0.0, symmetry=0.0, branching=0.0, coverage=1.0, bricks=0.0, hinges=0.0)
    )


def test_symmetry_counts_module_types_and_takes_the_better_plane():
    # left and right bricks mirror each other; a brick on the left brick's front has no mirror.
    body = build_body([S(0, "core"), S(1, "brick", 0, "left"), S(2, "brick", 0, "right"), S(3, "brick", 1, "front")])
    assert body.module(3).position == (0, 2, 0)
    assert descriptors(body)["symmetry"] == pytest.approx(2 / 3)
    # A brick mirrored by a hinge is not symmetric.
    mixed = build_body([S(0, "core"), S(1, "brick", 0, "left"), S(2, "hinge", 0, "right")])
    assert descriptors(mixed)["symmetry"] == 0.0
    # front/back symmetry is found through the other plane (x -> -x).
    fore_aft = build_body([S(0, "core"), S(1, "hinge", 0, "front"), S(2, "hinge", 0, "back"), S(3, "brick", 0, "left")])
    assert descriptors(fore_aft)["symmetry"] == pytest.approx(1.0)


def test_branching_and_limbs_of_a_full_brick():
    # core - brick with three bricks on it: the brick is fully branching.
    body = build_body(
        [S(0, "core"), S(1, "brick", 0, "front")] + [S(i + 2, "brick", 1, f) for i, f in enumerate(FACES["brick"])]
    )
    d = descriptors(body)
    assert d["branching"] == pytest.approx(1 / 1)  # m = 5: limit floor(3 / 3) = 1
    assert d["limbs"] == pytest.approx(3 / 4)


def test_coverage_counts_a_stacked_module_once():
    # A brick rolled 90 degrees has its left face pointing up: its child sits above it.
    body = build_body(
        [S(0, "core"), S(1, "hinge", 0, "front"), S(2, "brick", 1, "front", 90), S(3, "brick", 2, "left")]
    )
    assert body.module(3).position == (2, 0, 1)
    d = descriptors(body)
    assert d["coverage"] == 1.0
    assert d["proportion"] == pytest.approx(1 / 3)


def test_limbs_limit_closed_form_matches_the_best_tree():
    assert [limbs_limit(m) for m in range(1, 11)] == [0, 1, 2, 3, 4, 4, 5, 6, 6, 7]


def _random_body(rng: np.random.Generator):
    specs = [S(0, "core")]
    open_faces = [(0, f) for f in FACES["core"]]
    types = {0: "core"}
    while open_faces and len(specs) < MAX_MODULES:
        parent, face = open_faces.pop(rng.integers(len(open_faces)))
        if rng.random() < 0.3:
            continue
        kind = "brick" if rng.random() < 0.5 else "hinge"
        new = S(len(specs), kind, parent, face, int(rng.choice([0, 90])))
        try:
            build_body(specs + [new])
        except BodyError:
            continue
        specs.append(new)
        types[new.id] = kind
        open_faces += [(new.id, f) for f in FACES[kind]]
    return build_body(specs)


def test_traits_stay_in_unit_interval_on_random_bodies():
    rng = np.random.default_rng(7)
    for _ in range(200):
        body = _random_body(rng)
        v = descriptor_vector(body)
        assert v.shape == (8,)
        assert np.all((v >= 0) & (v <= 1)), (body, v)
        assert tree_edit_distance(body, body) == 0.0


def test_descriptor_distance_is_euclidean():
    a, b = snake(), plus()
    manual = math.sqrt(sum((descriptors(a)[k] - descriptors(b)[k]) ** 2 for k in DESCRIPTOR_NAMES))
    assert descriptor_distance(a, b) == pytest.approx(manual)
    assert descriptor_distance(descriptor_vector(a), b) == pytest.approx(manual)
    assert descriptor_distance(a, a) == 0.0


def test_tree_edit_distance_known_answers():
    left = build_body([S(0, "core"), S(1, "hinge", 0, "left")])
    right = build_body([S(0, "core"), S(1, "hinge", 0, "right")])
    rolled = build_body([S(0, "core"), S(1, "hinge", 0, "left", 90)])
    core = build_body([S(0, "core")])
    assert tree_edit_distance(left, right) == 1.0  # one relabel
    assert tree_edit_distance(left, rolled) == 1.0
    assert tree_edit_distance(core, left) == 1.0  # one insertion
    # snake (5 nodes, depth 4) to plus (9 nodes, depth 2): keep the first two, drop 2, insert 6.
    assert tree_edit_distance(snake(), plus()) == 8.0
    assert tree_edit_distance(plus(), snake()) == 8.0
    assert tree_edit_distance(plus(), plus()) == 0.0


def test_tree_edit_distance_ignores_module_ids():
    a = build_body([S(0, "core"), S(5, "brick", 0, "front"), S(9, "hinge", 5, "left")])
    b = build_body([S(3, "core"), S(1, "brick", 3, "front"), S(2, "hinge", 1, "left")])
    assert tree_edit_distance(a, b) == 0.0
    assert descriptors(a) == descriptors(b)


def test_max_normalised_similarity():
    np.testing.assert_allclose(max_normalised_similarity([0.0, 1.0, 2.0, 4.0]), [1.0, 0.75, 0.5, 0.0])
    np.testing.assert_allclose(max_normalised_similarity([0.0, 0.0]), [1.0, 1.0])
    s = max_normalised_similarity([math.nan, 2.0, 1.0])
    assert math.isnan(s[0]) and s[1:].tolist() == [0.0, 0.5]


@pytest.mark.parametrize("name", ["snake", "plus", "spider", "stacked"])
def test_shared_vectors_have_valid_traits(name):
    path = Path(__file__).resolve().parents[1] / "vectors" / f"{name}.robot.json"
    body = load_robot(path).body
    v = descriptor_vector(body)
    assert np.all((v >= 0) & (v <= 1))
    assert v[0] == pytest.approx(len(body.modules) / MAX_MODULES)


@settings(max_examples=60, deadline=None)
@given(bodies(), bodies(), bodies())
def test_tree_edit_distance_is_a_metric_bounded_by_the_sizes(a, b, c):
    ab = tree_edit_distance(a, b)
    assert ab == tree_edit_distance(b, a)
    assert (ab == 0) == (_labels(a) == _labels(b))
    assert ab <= tree_edit_distance(a, c) + tree_edit_distance(c, b)
    # never more than deleting a's non-core modules and inserting b's
    assert abs(len(a.modules) - len(b.modules)) <= ab <= len(a.modules) + len(b.modules) - 2


def _labels(body):
    def walk(node):
        return (node.label, tuple(walk(c) for c in node.children))

    return walk(module_tree(body))


@settings(max_examples=100, deadline=None)
@given(bodies())
def test_traits_of_any_body_lie_in_the_unit_interval(body):
    d = descriptors(body)
    assert all(0.0 <= d[k] <= 1.0 for k in DESCRIPTOR_NAMES), d
    assert d["bricks"] + d["hinges"] == pytest.approx((len(body.modules) - 1) / (MAX_MODULES - 1))
