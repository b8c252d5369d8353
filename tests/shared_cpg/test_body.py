"""The body tree on its grid (SPEC 1): placement, orientation, hinge order, tree distances."""

from __future__ import annotations

from collections import deque

import pytest
from hypothesis import given, settings

from shared_cpg import MAX_MODULES, Body, BodyError, ModuleSpec, build_body
from shared_cpg.body import FACE_ORDER, FACES
from tests.strategies import bodies, module_specs, random_robot

PROPERTY = settings(max_examples=80, deadline=None)


def _m(i, t, parent=None, face=None, rotation=0):
    return ModuleSpec(i, t, parent, face, rotation)


@pytest.mark.parametrize(
    "face, cell, axis_x",
    [
        ("front", (1, 0, 0), (1, 0, 0)),
        ("back", (-1, 0, 0), (-1, 0, 0)),
        ("left", (0, 1, 0), (0, 1, 0)),
        ("right", (0, -1, 0), (0, -1, 0)),
    ],
)
def test_core_faces_follow_the_body_frame(face, cell, axis_x):
    body = build_body([_m(0, "core"), _m(1, "brick", 0, face)])
    brick = body.module(1)
    assert brick.position == cell
    assert brick.axis_x == axis_x  # a child's x axis points away from its parent
    assert brick.axis_z == (0, 0, 1)
    assert brick.depth == 1


def test_brick_faces_turn_with_the_brick():
    # core.left -> brick A at (0,1,0) facing +y; A's left points to -x, its right to +x.
    body = build_body(
        [
            _m(0, "core"),
            _m(1, "brick", 0, "left"),
            _m(2, "hinge", 1, "left"),
            _m(3, "hinge", 1, "right"),
            _m(4, "brick", 1, "front"),
        ]
    )
    assert body.module(2).position == (-1, 1, 0)
    assert body.module(3).position == (1, 1, 0)
    assert body.module(4).position == (0, 2, 0)


def test_rotation_90_turns_the_hinge_axis_and_the_faces():
    # Rotation 90 about the parent-child axis: the module's y axis (a hinge's joint axis) points
    # up, so it bends sideways; a brick rolled so has its left face pointing up.
    body = build_body(
        [_m(0, "core"), _m(1, "hinge", 0, "front", 0), _m(2, "brick", 0, "back", 90), _m(3, "hinge", 2, "left")]
    )
    flat_hinge, rolled_brick = body.module(1), body.module(2)
    assert flat_hinge.axis_y == (0, 1, 0)
    assert rolled_brick.axis_x == (-1, 0, 0)
    assert rolled_brick.axis_y == (0, 0, 1)
    assert body.module(3).position == (-1, 0, 1)
    assert body.module(3).axis_x == (0, 0, 1)


def test_two_rotations_of_90_add_up():
    body = build_body(
        [_m(0, "core"), _m(1, "hinge", 0, "front", 90), _m(2, "brick", 1, "front", 90), _m(3, "brick", 2, "left")]
    )
    assert body.module(2).axis_y == (0, -1, 0)  # 180 degrees in all: left is the body's right
    assert body.module(3).position == (2, -1, 0)


def test_hinge_order_is_breadth_first_with_faces_in_order():
    specs = [
        _m(9, "hinge", 3, "front"),
        _m(3, "hinge", 0, "right"),
        _m(7, "hinge", 0, "left"),
        _m(0, "core"),
        _m(5, "brick", 0, "back"),
        _m(4, "hinge", 5, "right"),
        _m(2, "hinge", 5, "left"),
        _m(8, "hinge", 0, "front"),
    ]
    body = build_body(specs)
    assert [m.id for m in body.modules] == [0, 8, 5, 7, 3, 2, 4, 9]
    assert [h.id for h in body.hinges] == [8, 7, 3, 2, 4, 9]
    assert body.core.id == 0


def test_specs_round_trip():
    specs = [_m(0, "core"), _m(1, "hinge", 0, "front", 90), _m(2, "brick", 1, "front")]
    assert list(build_body(specs).specs()) == specs


def test_a_lone_core_is_a_body():
    body = build_body([_m(0, "core")])
    assert body.hinges == ()
    assert body.core.position == (0, 0, 0)


@pytest.mark.parametrize(
    "specs, field, words",
    [
        ([_m(0, "core"), _m(1, "wheel", 0, "front")], "body.modules[1].type", "expected one of"),
        (
            [_m(0, "core"), _m(1, "brick", 0, "back"), _m(2, "brick", 1, "back")],
            "body.modules[2].face",
            "faces of a brick",
        ),
        ([_m(0, "core"), _m(1, "brick", 0, "front", 180)], "body.modules[1].rotation", "0 or 90"),
        (
            [_m(0, "core"), _m(1, "brick", 0, "front"), _m(2, "hinge", 0, "front")],
            "body.modules[2].face",
            "already occupied",
        ),
        ([_m(0, "core"), _m(1, "brick", 3, "front")], "body.modules[1].parent", "id of another module"),
        ([_m(0, "core"), _m(1, "brick", 2, "front"), _m(2, "brick", 1, "front")], "body.modules[1].parent", "cycle"),
        ([_m(0, "brick", None, None)], "body.modules", "exactly one core"),
        ([_m(0, "core"), _m(0, "brick", 0, "front")], "body.modules[1].id", "unique"),
        ([_m(0, "core", 1, "front"), _m(1, "brick", 0, "front")], "body.modules[0].parent", "no parent"),
        (
            [_m(0, "core")] + [_m(i, "brick", i - 1, "front") for i in range(1, MAX_MODULES + 1)],
            "body.modules",
            "at most 10",
        ),
    ],
    ids=[
        "type",
        "face",
        "rotation",
        "occupied face",
        "parent",
        "cycle",
        "no core",
        "repeated id",
        "core parent",
        "too many",
    ],
)
def test_bad_bodies_name_the_module(specs, field, words):
    with pytest.raises(BodyError) as caught:
        build_body(specs)
    assert caught.value.field == field
    assert words in caught.value.message
    assert str(caught.value) == f"{field}: {caught.value.message}"  # the one line a CLI prints


def test_a_module_on_an_occupied_cell_is_refused():
    # A ring of bricks that turns left three times lands back on the core's front module.
    specs = [
        _m(0, "core"),
        _m(1, "hinge", 0, "front"),
        _m(2, "brick", 1, "front"),
        _m(3, "brick", 2, "left"),
        _m(4, "brick", 3, "left"),
        _m(5, "brick", 4, "left"),
    ]
    with pytest.raises(BodyError) as caught:
        build_body(specs)
    assert caught.value.field == "body.modules[5]"
    assert "(1, 0, 0) held by module 1" in caught.value.message


def _bfs_distances(body: Body, start: int) -> dict[int, int]:
    neighbours = {m.id: set() for m in body.modules}
    for m in body.modules:
        if m.parent is not None:
            neighbours[m.id].add(m.parent)
            neighbours[m.parent].add(m.id)
    distance = {start: 0}
    queue = deque([start])
    while queue:
        here = queue.popleft()
        for there in neighbours[here]:
            if there not in distance:
                distance[there] = distance[here] + 1
                queue.append(there)
    return distance


@PROPERTY
@given(bodies())
def test_random_bodies_have_one_module_per_cell(body: Body):
    cells = [m.position for m in body.modules]
    assert len(set(cells)) == len(cells)
    assert 1 <= len(body.modules) <= MAX_MODULES
    assert body.core.position == (0, 0, 0)


@PROPERTY
@given(bodies())
def test_every_child_sits_one_cell_out_of_its_parents_face(body: Body):
    for m in body.modules[1:]:
        parent = body.module(m.parent)
        assert m.face in FACES[parent.type]
        step = tuple(a - b for a, b in zip(m.position, parent.position, strict=True))
        assert step == m.axis_x
        assert sum(abs(s) for s in step) == 1
        assert m.depth == parent.depth + 1
        # Orientation is a proper rotation with integer entries.
        rows = m.orientation
        det = (
            rows[0][0] * (rows[1][1] * rows[2][2] - rows[1][2] * rows[2][1])
            - rows[0][1] * (rows[1][0] * rows[2][2] - rows[1][2] * rows[2][0])
            + rows[0][2] * (rows[1][0] * rows[2][1] - rows[1][1] * rows[2][0])
        )
        assert det == 1


@PROPERTY
@given(bodies())
def test_modules_are_in_breadth_first_order(body: Body):
    depths = [m.depth for m in body.modules]
    assert depths == sorted(depths)
    position = {m.id: k for k, m in enumerate(body.modules)}
    for m in body.modules[1:]:
        siblings = [s for s in body.modules if s.parent == m.parent]
        order = [position[s.id] for s in sorted(siblings, key=lambda s: FACE_ORDER.index(s.face))]
        assert order == sorted(order)


@PROPERTY
@given(bodies())
def test_tree_distance_matches_breadth_first_search(body: Body):
    for a in body.modules:
        distances = _bfs_distances(body, a.id)
        for b in body.modules:
            assert body.tree_distance(a.id, b.id) == distances[b.id]


@PROPERTY
@given(module_specs())
def test_list_order_does_not_change_the_body(specs):
    assert build_body(specs) == build_body(list(reversed(specs)))


def test_random_robot_is_deterministic_and_varied():
    assert random_robot(3) == random_robot(3)
    shapes = {tuple(m.position for m in random_robot(seed).body.modules) for seed in range(20)}
    assert len(shapes) > 10
