"""Hostile files for every format a command reads: one line naming the file and field, or it runs.

A valid document of each format (robot, hardware, camera calibration, floor layout, evolution
config) is damaged by Hypothesis at one random place: a value replaced by NaN, an infinity, a
number beyond a double, a tiny or huge float, a wrong type, a 10 kB string, a deep nest; or the
text itself cut short or nested 100,000 levels deep. The reader must either accept the file or
raise its own error (a :class:`shared_cpg.strict_json.DataFileError` subclass) whose message is
one line starting with the file's name; no other exception. A robot file the strict reader
accepts must also run: its controller's joint targets stay finite (what ``shared_cpg check``
accepts, every tool runs).

``RELIABILITY_LONG=1`` runs many more examples (by hand).
"""

from __future__ import annotations

import copy
import json
import math
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared_cpg import Controller, RobotFileError, loads_robot
from shared_cpg.robot_json import CONTROL_HZ_MAX, CONTROL_HZ_MIN, WEIGHT_MAX
from shared_cpg.strict_json import DataFileError
from tests.firmware_pi.helpers import hardware_dict
from tests.reliability.faults import ROOT

LONG = os.environ.get("RELIABILITY_LONG") == "1"
EXAMPLES = 400 if LONG else 25
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), derandomize=not LONG)

ROBOT = json.loads((ROOT / "examples" / "spider.robot.json").read_text())

HOSTILE = st.sampled_from(
    [
        math.nan,
        math.inf,
        -math.inf,
        10**400,
        -(10**30),
        1e308,
        -1e308,
        1e-300,
        0,
        -1,
        2**63,
        0.5,
        True,
        None,
        "",
        "x" * 10_000,
        "\n",
        "\ud800",
        "a\x07b",
        [],
        {},
        [[[[[]]]]],
        {"a": {"b": {}}},
    ]  # fmt: skip
)


def _paths(value, prefix=()):
    """Every place in a JSON document (key paths), the root excluded."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield (*prefix, key)
            yield from _paths(item, (*prefix, key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield (*prefix, index)
            yield from _paths(item, (*prefix, index))


@st.composite
def damaged(draw, document: dict) -> str:
    """The document's text with one hostile change."""
    doc = copy.deepcopy(document)
    kind = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add", "truncate", "nest"]))
    if kind in ("replace", "delete", "add"):
        path = draw(st.sampled_from(list(_paths(doc))))
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        if kind == "replace":
            parent[path[-1]] = draw(HOSTILE)
        elif kind == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.sampled_from(["extra", "id", "weight", "ｗeight"]))] = draw(HOSTILE)
        else:
            parent.append(draw(HOSTILE))
    text = json.dumps(doc)
    if kind == "truncate":
        text = text[: draw(st.integers(0, len(text) - 1))]
    elif kind == "nest":
        depth = draw(st.sampled_from([1_000, 100_000]))
        text = text[:-1] + ', "meta": ' + "[" * depth + "]" * depth + "}"
    return text


def _refused_in_one_line(error: BaseException, source: str) -> None:
    message = str(error)
    assert isinstance(error, DataFileError), repr(error)
    assert "\n" not in message and message.startswith(source), message
    assert len(message) < 400, message


@SETTINGS
@given(text=damaged(ROBOT))
def test_a_damaged_robot_file_is_refused_in_one_line_or_runs(text):
    try:
        robot = loads_robot(text, source="bad.robot.json")
    except RobotFileError as error:
        _refused_in_one_line(error, "bad.robot.json")
        return
    controller = Controller(robot)
    for _ in range(50):
        assert all(math.isfinite(v) for v in controller.tick(0.3))


@SETTINGS
@given(
    weights=st.lists(st.floats(-WEIGHT_MAX, WEIGHT_MAX), min_size=1, max_size=40),
    control_hz=st.floats(CONTROL_HZ_MIN, CONTROL_HZ_MAX),
)
def test_every_robot_in_the_documented_ranges_runs(weights, control_hz):
    doc = copy.deepcopy(ROBOT)
    doc["control_hz"] = control_hz
    for k, entry in enumerate(doc["brain"]["hinges"] + doc["brain"]["connections"]):
        entry["weight"] = weights[k % len(weights)]
    controller = Controller(loads_robot(json.dumps(doc)))
    for theta in (None, 0.5, -3.0, math.pi):
        targets = controller.tick(theta)
        assert all(math.isfinite(v) and abs(v) <= 1.048 for v in targets)


@SETTINGS
@given(text=damaged(hardware_dict([h["module"] for h in ROBOT["brain"]["hinges"]])))
def test_a_damaged_hardware_file_is_refused_in_one_line_or_loads(text):
    from firmware_pi.hardware import HardwareFileError, loads_hardware

    try:
        loads_hardware(text, source="bad.hardware.json")
    except HardwareFileError as error:
        _refused_in_one_line(error, "bad.hardware.json")


def _calibration_documents() -> dict[str, tuple[dict, object]]:
    from tracking.calibration_files import camera_to_dict, layout_to_dict, load_camera, load_layout
    from tracking.twin import default_arena

    arena = default_arena()
    return {
        "camera": (camera_to_dict(arena.camera), load_camera),
        "layout": (layout_to_dict(arena.layout), load_layout),
    }


@pytest.mark.parametrize("kind", ["camera", "layout"])
def test_a_damaged_calibration_file_is_refused_in_one_line_or_loads(kind, tmp_path):
    from tracking.calibration_files import CalibrationFileError

    document, load = _calibration_documents()[kind]
    path = tmp_path / f"{kind}.json"

    @SETTINGS
    @given(text=damaged(document))
    def check(text):
        path.write_text(text)
        try:
            load(path)
        except CalibrationFileError as error:
            _refused_in_one_line(error, str(path))

    check()


def test_a_damaged_evolution_config_is_refused_in_one_line_or_valid(tmp_path):
    from sim.evolution import ConfigError
    from sim.evolve import load_config

    path = tmp_path / "config.json"

    @SETTINGS
    @given(text=damaged({"generations": 3, "learning": {"iterations": 2, "population_size": 3}, "targets": [[1, -1]]}))
    def check(text):
        path.write_text(text)
        try:
            load_config("micro", path)
        except ConfigError as error:
            assert "\n" not in str(error) and str(error).startswith(f"{path}: ") and len(str(error)) < 400, error

    check()


def test_a_database_damaged_anywhere_is_refused_in_one_line(tmp_path):
    """Bytes flipped in a real experiment database: the report says which file, in one line."""
    import random

    from sim import evolve, report

    out = tmp_path / "results"
    assert evolve.main(["--preset", "micro", "--env", "flat_0", "--system", "darwinian", "--workers", "1",
                        "--no-export", "--no-plot", "--out", str(out)]) == 0  # fmt: skip
    good = (out / "flat_0-darwinian.sqlite").read_bytes()
    rng = random.Random(0)
    for trial in range(40 if LONG else 6):
        damaged_bytes = bytearray(good)
        start = rng.randrange(0, len(good) - 512)
        for k in range(start, start + rng.choice([1, 16, 512])):
            damaged_bytes[k] = rng.randrange(256)
        folder = tmp_path / f"t{trial}"
        folder.mkdir()
        (folder / "flat_0-darwinian.sqlite").write_bytes(bytes(damaged_bytes))
        try:
            report.load_experiment(folder / "flat_0-darwinian.sqlite")
        except (report.ReportInputError, ValueError) as error:
            assert "\n" not in str(error) and "flat_0-darwinian.sqlite" in str(error), repr(error)


def test_deeply_nested_files_are_one_line(tmp_path):
    from tracking.calibration_files import CalibrationFileError, load_camera

    deep = "[" * 200_000 + "]" * 200_000
    with pytest.raises(RobotFileError) as error:
        loads_robot(deep, source="deep.json")
    _refused_in_one_line(error.value, "deep.json")
    path = tmp_path / "camera.json"
    path.write_text(deep)
    with pytest.raises(CalibrationFileError) as error:
        load_camera(path)
    _refused_in_one_line(error.value, str(path))
