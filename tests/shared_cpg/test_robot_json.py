"""robot.json: exact round trips, and one clear line naming the field for every malformed file.

Each malformed case is a small edit of a valid document; the test checks the reader's
RobotFileError names the right field, and that the CLI (run as a real subprocess) prints exactly
that one line on stderr, no traceback, and exits with code 2.
"""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_cpg import (
    Robot,
    RobotFileError,
    dumps_robot,
    load_robot,
    loads_robot,
    robot_from_dict,
    robot_to_dict,
    save_robot,
)
from tests.strategies import robot_documents, robots

ROOT = Path(__file__).resolve().parents[2]
CANONICAL_FILES = sorted((ROOT / "tests" / "vectors").glob("*.robot.json")) + sorted(
    (ROOT / "examples").glob("*.robot.json")
)

# A small valid robot: core, a hinge on the front (1,0,0) with a brick beyond, and a hinge on
# the left (0,1,0); the two hinges are at tree distance 2, so they have one connection.
VALID = {
    "format": "robot.json",
    "version": 1,
    "id": "tiny",
    "control_hz": 20.0,
    "body": {
        "modules": [
            {"id": 0, "type": "core"},
            {"id": 1, "type": "hinge", "parent": 0, "face": "front", "rotation": 0},
            {"id": 2, "type": "hinge", "parent": 0, "face": "left", "rotation": 90},
            {"id": 3, "type": "brick", "parent": 1, "face": "front", "rotation": 0},
        ]
    },
    "brain": {
        "type": "cpg",
        "hinges": [{"module": 1, "weight": 1.5}, {"module": 2, "weight": -0.5}],
        "connections": [{"from": 1, "to": 2, "weight": 0.25}],
    },
}


def _edit(change):
    def make():
        doc = copy.deepcopy(VALID)
        change(doc)
        return json.dumps(doc)

    return make


def _chain(n_modules: int) -> str:
    doc = copy.deepcopy(VALID)
    doc["body"]["modules"] = [{"id": 0, "type": "core"}] + [
        {"id": i, "type": "brick", "parent": i - 1, "face": "front", "rotation": 0} for i in range(1, n_modules)
    ]
    doc["brain"] = {"type": "cpg", "hinges": [], "connections": []}
    return json.dumps(doc)


def _set(path, value):
    def change(doc):
        target = doc
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return _edit(change)


def _delete(path):
    def change(doc):
        target = doc
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]

    return _edit(change)


_M = ("body", "modules")
_H = ("brain", "hinges")
_C = ("brain", "connections")

#: name -> (text of the malformed file, field the message must name, words it must contain)
MALFORMED = {
    # wrong types
    "version is a string": (_set(("version",), "1"), "version", "expected one of"),
    "id is a number": (_set(("id",), 7), "id", "expected a string"),
    "module id is a string": (_set((*_M, 1, "id"), "1"), "body.modules[1].id", "expected an integer"),
    "parent is a float": (_set((*_M, 1, "parent"), 0.0), "body.modules[1].parent", "expected an integer"),
    "modules is an object": (_set(_M, {"0": {}}), "body.modules", "expected an array"),
    "weight is a string": (_set((*_H, 0, "weight"), "1.5"), "brain.hinges[0].weight", "expected a number"),
    "document is an array": (lambda: "[1, 2]", "document", "expected an object"),
    # booleans where integers or numbers are expected
    "rotation is a boolean": (_set((*_M, 1, "rotation"), False), "body.modules[1].rotation", "expected an integer"),
    "version is a boolean": (_set(("version",), True), "version", "boolean true"),
    "module id is a boolean": (_set((*_M, 2, "id"), True), "body.modules[2].id", "expected an integer"),
    "weight is a boolean": (_set((*_C, 0, "weight"), True), "brain.connections[0].weight", "expected a number"),
    "control_hz is a boolean": (_set(("control_hz",), True), "control_hz", "expected a number"),
    # module types, faces, rotations
    "unknown module type": (
        _set((*_M, 3, "type"), "wheel"),
        "body.modules[3].type",
        "expected one of core, brick, hinge",
    ),
    "face a hinge lacks": (_set((*_M, 3, "face"), "left"), "body.modules[3].face", "faces of a hinge"),
    "rotation 45": (_set((*_M, 1, "rotation"), 45), "body.modules[1].rotation", "expected 0 or 90"),
    "core with a face": (_set((*_M, 0, "face"), "front"), "body.modules[0].face", "no face for the core"),
    "two cores": (_set((*_M, 3), {"id": 3, "type": "core"}), "body.modules", "exactly one core"),
    # tree structure
    "cycle": (
        _edit(
            lambda d: d["body"]["modules"].extend(
                [
                    {"id": 4, "type": "brick", "parent": 5, "face": "front", "rotation": 0},
                    {"id": 5, "type": "brick", "parent": 4, "face": "front", "rotation": 0},
                ]
            )
        ),
        "body.modules[4].parent",
        "cycle",
    ),
    "self parent": (
        _edit(lambda d: d["body"]["modules"].append({"id": 4, "type": "brick", "parent": 4, "face": "left"})),
        "body.modules[4].parent",
        "cycle",
    ),
    "missing parent": (_set((*_M, 3, "parent"), 9), "body.modules[3].parent", "expected the id of another module"),
    "child on an occupied face": (
        _edit(lambda d: d["body"]["modules"].append({"id": 4, "type": "brick", "parent": 0, "face": "front"})),
        "body.modules[4].face",
        "already occupied by module 1",
    ),
    "repeated module id": (_set((*_M, 3, "id"), 2), "body.modules[3].id", "unique id"),
    "two modules in one grid cell": (
        # bricks turning left at (2,0,0) -> (2,1,0) -> (1,1,0) -> back onto hinge 1's (1,0,0)
        _edit(
            lambda d: d["body"].__setitem__(
                "modules",
                [
                    {"id": 0, "type": "core"},
                    {"id": 1, "type": "hinge", "parent": 0, "face": "front", "rotation": 0},
                    {"id": 2, "type": "hinge", "parent": 0, "face": "left", "rotation": 90},
                    {"id": 3, "type": "brick", "parent": 1, "face": "front", "rotation": 0},
                    {"id": 4, "type": "brick", "parent": 3, "face": "left", "rotation": 0},
                    {"id": 5, "type": "brick", "parent": 4, "face": "left", "rotation": 0},
                    {"id": 6, "type": "brick", "parent": 5, "face": "left", "rotation": 0},
                ],
            )
        ),
        "body.modules[6]",
        "lands on (1, 0, 0) held by module 1",
    ),
    "more than 10 modules": (lambda: _chain(11), "body.modules", "at most 10 modules"),
    # brain
    "non-finite weight NaN": (
        lambda: json.dumps(VALID).replace('"weight": 1.5', '"weight": NaN'),
        "brain.hinges[0].weight",
        "finite",
    ),
    "non-finite weight Infinity": (
        lambda: json.dumps(VALID).replace('"weight": 0.25', '"weight": -Infinity'),
        "brain.connections[0].weight",
        "finite",
    ),
    "weight overflowing to infinity": (
        lambda: json.dumps(VALID).replace('"weight": -0.5', '"weight": 1e999'),
        "brain.hinges[1].weight",
        "finite",
    ),
    "non-finite meta": (
        lambda: json.dumps(VALID)[:-1] + ', "meta": {"fitness": [1.0, NaN]}}',
        "meta.fitness[1]",
        "finite",
    ),
    "weight on a brick": (_set((*_H, 1, "module"), 3), "brain.hinges[1].module", "id of a hinge"),
    "hinge without weight": (_edit(lambda d: d["brain"]["hinges"].pop()), "brain.hinges", "hinge 2 has none"),
    "hinge listed twice": (
        _edit(lambda d: d["brain"]["hinges"].append({"module": 1, "weight": 0.1})),
        "brain.hinges[2].module",
        "twice",
    ),
    "missing connection": (_set(_C, []), "brain.connections", "every neighbouring pair"),
    "connection between non-neighbours": (
        _edit(
            lambda d: (
                d["body"]["modules"].append({"id": 4, "type": "hinge", "parent": 3, "face": "front"}),
                d["brain"]["hinges"].append({"module": 4, "weight": 1.0}),
                d["brain"]["connections"].append({"from": 4, "to": 2, "weight": 1.0}),
                d["brain"]["connections"].append({"from": 1, "to": 4, "weight": 1.0}),
            )
        ),
        "brain.connections[1]",
        "not neighbours",
    ),
    "connection listed twice (reversed)": (
        _edit(lambda d: d["brain"]["connections"].append({"from": 2, "to": 1, "weight": -0.25})),
        "brain.connections[1]",
        "twice",
    ),
    "unknown brain type": (_set(("brain", "type"), "mlp"), "brain.type", "expected 'cpg'"),
    # versions, formats, fields
    "unknown version": (_set(("version",), 2), "version", "expected one of (1,)"),
    "newer version with new fields": (
        _edit(lambda d: d.update(version=2, sensors=[], body={"parts": []})),
        "version",
        "got number 2",
    ),
    "wrong format": (_set(("format",), "urdf"), "format", "expected 'robot.json'"),
    "unknown top-level field": (_set(("colour",), "red"), "colour", "unknown field"),
    "unknown module field": (_set((*_M, 1, "color"), "red"), "body.modules[1].color", "unknown field"),
    "unknown field with a newline in its name": (_set((*_M, 2, "x\ny"), 1), 'body.modules[2]."x\\ny"', "unknown field"),
    "unknown connection field": (_set((*_C, 0, "gain"), 1), "brain.connections[0].gain", "unknown field"),
    "missing brain": (_delete(("brain",)), "brain", "missing required field"),
    "missing face": (_delete((*_M, 3, "face")), "body.modules[3].face", "missing required field"),
    "control rate zero": (_set(("control_hz",), 0), "control_hz", "expected a number in [1.0, 1000.0]"),
    # Issue 10: values the old reader accepted and the brain could not run.
    "control rate tiny": (_set(("control_hz",), 1e-300), "control_hz", "expected a number in [1.0, 1000.0]"),
    "weight huge": (_set(("brain", "hinges", 0, "weight"), 1e308), "brain.hinges[0].weight", "expected a number in"),
    "coupling huge": (
        _set(("brain", "connections", 0, "weight"), -1e7),
        "brain.connections[0].weight",
        "in [-1000000.0",
    ),
    "integer beyond a double": (
        _set(("brain", "hinges", 0, "weight"), 10**400),
        "brain.hinges[0].weight",
        "about 401 digits",
    ),
    # JSON itself
    "duplicate key": (
        lambda: json.dumps(VALID).replace('"id": "tiny"', '"id": "tiny", "id": "other"'),
        "json",
        "'id' appears twice",
    ),
    "truncated JSON": (lambda: json.dumps(VALID)[:-7], "line 1 column", "expected valid JSON"),
    "empty file": (lambda: "", "line 1 column 1", "expected valid JSON"),
    "deep nesting": (lambda: "[" * 200_000, "json", "nesting too deep"),
}


def test_valid_document_is_valid():
    robot = robot_from_dict(copy.deepcopy(VALID), source="tiny.json")
    assert [h.id for h in robot.body.hinges] == [1, 2]
    assert robot.brain.hinge_weights == (1.5, -0.5)
    assert [(c.a, c.b, c.weight) for c in robot.brain.connections] == [(0, 1, 0.25)]


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_file_names_the_field(case):
    make, field, words = MALFORMED[case]
    with pytest.raises(RobotFileError) as caught:
        loads_robot(make(), source="bad.robot.json")
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith(f"bad.robot.json: {field}"), message
    assert words in message, message


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_cli_check_gives_one_line_and_exit_2(case, tmp_path):
    make, field, words = MALFORMED[case]
    path = tmp_path / "bad.robot.json"
    path.write_text(make(), encoding="utf-8")
    result = subprocess.run(
        [sys.executable, "-m", "shared_cpg", "check", str(path)], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"error: {path}: {field}"), lines[0]
    assert words in lines[0]
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize(
    "content, field",
    [(b"\xff\xfe{not utf-8", "file"), (None, "file")],
    ids=["not utf-8", "missing file"],
)
def test_unreadable_file_names_the_file(tmp_path, content, field):
    path = tmp_path / "robot.json"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(RobotFileError) as caught:
        load_robot(path)
    assert str(caught.value).startswith(f"{path}: {field}: expected a readable UTF-8 text file")


def test_a_body_built_before_from_the_same_document_is_taken_as_it_is():
    built = robot_from_dict(copy.deepcopy(VALID)).body
    robot = robot_from_dict(copy.deepcopy(VALID), body=built)
    assert robot.body is built and robot == robot_from_dict(copy.deepcopy(VALID))
    bad = copy.deepcopy(VALID)
    bad["brain"]["hinges"][0]["weight"] = float("inf")  # the brain is read as always
    with pytest.raises(RobotFileError, match="brain.hinges"):
        robot_from_dict(bad, body=built)


def test_the_valid_document_loses_nothing_in_a_round_trip():
    robot = robot_from_dict(copy.deepcopy(VALID))
    assert robot_to_dict(robot) == VALID


@pytest.mark.parametrize("path", CANONICAL_FILES, ids=lambda p: p.name)
def test_canonical_files_round_trip_to_the_same_bytes(path, tmp_path):
    text = path.read_text(encoding="utf-8")
    robot = loads_robot(text, source=str(path))
    assert dumps_robot(robot) == text
    copy_path = tmp_path / path.name
    save_robot(robot, copy_path)
    assert copy_path.read_bytes() == path.read_bytes()
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left behind


def test_examples_exist():  # examples/README.md lists them
    assert len([p for p in CANONICAL_FILES if p.parent.name == "examples"]) >= 3


@settings(max_examples=60, deadline=None)
@given(robots(control_hz=None))
def test_random_robots_round_trip_exactly(robot: Robot):
    text = dumps_robot(robot)
    again = loads_robot(text)
    assert again == robot
    assert dumps_robot(again) == text


def test_reversed_connection_flips_the_sign():
    doc = copy.deepcopy(VALID)
    doc["brain"]["connections"] = [{"from": 2, "to": 1, "weight": 0.25}]
    robot = robot_from_dict(doc)
    # x_2' += 0.25 x_1 is x_1' -= 0.25 x_2: stored as Connection(a=0, b=1, weight=-0.25)
    assert [(c.a, c.b, c.weight) for c in robot.brain.connections] == [(0, 1, -0.25)]
    assert robot_to_dict(robot)["brain"]["connections"] == [{"from": 1, "to": 2, "weight": -0.25}]


def test_defaults_for_optional_fields():
    doc = copy.deepcopy(VALID)
    del doc["control_hz"]
    del doc["body"]["modules"][1]["rotation"]
    robot = robot_from_dict(doc)
    assert robot.control_hz == 20.0
    assert robot.body.module(1).rotation == 0


def test_module_order_and_ids_in_the_file_do_not_matter():
    doc = copy.deepcopy(VALID)
    doc["body"]["modules"].reverse()
    robot = robot_from_dict(doc)
    assert robot == robot_from_dict(copy.deepcopy(VALID))
    assert robot_to_dict(robot)["body"] == VALID["body"]  # written back in breadth-first order


def test_the_example_in_the_format_documentation_is_valid():
    text = (ROOT / "docs" / "robot-json.md").read_text(encoding="utf-8")
    block = text.split("```json\n", 1)[1].split("```", 1)[0]
    robot = loads_robot(block, source="docs/robot-json.md")
    assert [(h.id, h.position) for h in robot.body.hinges] == [(1, (1, 0, 0)), (2, (0, 1, 0))]
    assert robot.body.module(3).position == (2, 0, 0)
    assert robot_to_dict(robot) == {**VALID, "meta": {"note": "free-form"}}


@pytest.mark.parametrize("path", [p for p in CANONICAL_FILES if p.parent.name == "examples"], ids=lambda p: p.name)
def test_examples_have_a_description_and_a_brain_that_swings(path):
    from shared_cpg import Controller

    robot = load_robot(path)
    assert robot.meta["description"]
    assert 1 <= len(robot.body.hinges) and len(robot.body.modules) <= 10
    controller = Controller(robot)
    rows = [controller.tick(None) for _ in range(int(10 * robot.control_hz))]
    for j in range(len(robot.body.hinges)):
        column = [row[j] for row in rows]
        assert max(column) - min(column) > 0.5  # every joint swings by more than 0.5 rad in 10 s


_JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-3, 12)
    | st.floats()
    | st.text(max_size=6)
    | st.sampled_from(["core", "brick", "hinge", "front", "left", 90]),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=6,
)


@settings(max_examples=300, deadline=None)
@given(robot_documents(), st.data())
def test_any_corruption_gives_a_robot_or_one_line(document, data):
    # Walk to a random node of a valid document and replace it, delete it, or add a sibling:
    # the reader must return a robot or raise RobotFileError with one line, never anything else.
    node = document
    while isinstance(node, (dict, list)) and node and data.draw(st.booleans()):
        key = data.draw(st.sampled_from(sorted(node) if isinstance(node, dict) else range(len(node))))
        if not isinstance(node[key], (dict, list)):
            break
        node = node[key]
    if isinstance(node, dict) and node:
        key = data.draw(st.sampled_from(sorted(node)))
        action = data.draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "replace":
            node[key] = data.draw(_JSON_VALUES)
        elif action == "delete":
            del node[key]
        else:
            node[data.draw(st.text(max_size=6))] = data.draw(_JSON_VALUES)
    elif isinstance(node, list) and node:
        node[data.draw(st.integers(0, len(node) - 1))] = data.draw(_JSON_VALUES)
    text = json.dumps(document)  # NaN / Infinity from st.floats() are written as JSON literals
    try:
        robot = loads_robot(text, source="fuzz.json")
    except RobotFileError as error:
        assert "\n" not in str(error) and str(error).startswith("fuzz.json: ")
    else:
        assert loads_robot(dumps_robot(robot)) == robot
