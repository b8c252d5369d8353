"""The committed test vectors equal a fresh regeneration, so shared_cpg cannot drift silently.

If this fails after an intended change to the CPG or the steering, run
``python tests/vectors/generate.py`` and commit the new files (tests/vectors/README.md).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from shared_cpg import Controller, load_robot
from tests.vectors import generate

VECTORS = Path(__file__).resolve().parents[1] / "vectors"
FRESH = generate.rendered_files()


def _close(a, b, *, tol: float = 1e-12, where: str = "") -> None:
    if isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, tol=tol, where=f"{where}[{i}]")
    elif isinstance(a, float):
        assert abs(a - b) <= tol, f"{where}: {a} != {b}"
    else:
        assert a == b, where


@pytest.mark.parametrize("name", generate.NAMES)
def test_robot_files_are_exactly_the_regenerated_ones(name):
    assert (VECTORS / f"{name}.robot.json").read_text(encoding="utf-8") == FRESH[f"{name}.robot.json"]


@pytest.mark.parametrize("name", generate.NAMES)
def test_target_files_match_a_fresh_regeneration(name):
    committed = json.loads((VECTORS / f"{name}.targets.json").read_text(encoding="utf-8"))
    fresh = json.loads(FRESH[f"{name}.targets.json"])
    assert list(committed) == ["robot", "control_hz", "ticks", "hinge_ids", "theta", "unsteered", "steered"]
    assert committed.keys() == fresh.keys()
    for key in committed:
        _close(committed[key], fresh[key], where=key)


@pytest.mark.parametrize("name", generate.NAMES)
def test_target_files_follow_the_contract(name):
    doc = json.loads((VECTORS / f"{name}.targets.json").read_text(encoding="utf-8"))
    robot = load_robot(VECTORS / doc["robot"])
    n = len(robot.body.hinges)
    assert doc["control_hz"] == robot.control_hz == 20.0
    assert doc["ticks"] == 200 == len(doc["theta"]) == len(doc["unsteered"]) == len(doc["steered"])
    assert doc["hinge_ids"] == [h.id for h in robot.body.hinges]
    assert all(len(row) == n for row in doc["unsteered"] + doc["steered"])
    # Replaying a fresh controller tick by tick gives the rows (what B's and C's tests do).
    free, steered = Controller(robot), Controller(robot)
    for k in range(doc["ticks"]):
        _close(free.tick(None), doc["unsteered"][k], where=f"unsteered[{k}]")
        _close(steered.tick(doc["theta"][k]), doc["steered"][k], where=f"steered[{k}]")
    # Row 0 is the initial state tanh(sqrt(2)/2) * 1.047 on every joint.
    assert doc["unsteered"][0] == [math.tanh(math.sqrt(2) / 2) * 1.047] * n


def test_theta_sweeps_both_signs_zero_and_pi():
    theta = generate.theta_sequence()
    assert all(-math.pi < t <= math.pi for t in theta)
    assert 0.0 in theta and math.pi in theta
    assert min(theta) < -3.1 and max(theta) == math.pi
    sign_changes = sum((a < 0) != (b < 0) for a, b in zip(theta, theta[1:], strict=False))
    assert sign_changes > 50


def test_the_four_bodies_are_what_the_contract_names():
    snake, plus, spider, stacked = (generate.vector_robot(n).body for n in generate.NAMES)
    assert all(m.type in ("core", "hinge") for m in snake.modules)
    assert sorted({h.rotation for h in snake.hinges}) == [0, 90]
    assert {m.face for m in plus.modules if m.parent == plus.core.id} == {"front", "back", "left", "right"}
    assert all(m.type == "hinge" for m in plus.modules if m.parent == plus.core.id)
    assert len(spider.modules) == 9 and len(spider.hinges) == 8
    cells = [h.position[:2] for h in stacked.hinges]
    shared = [c for c in cells if cells.count(c) == 2]
    assert shared and len({h.position[2] for h in stacked.hinges if h.position[:2] == shared[0]}) == 2
    # every vector robot has both left and right joints, so steering shows in the "steered" rows
    for body in (snake, plus, spider, stacked):
        ys = {(h.position[1] > 0) - (h.position[1] < 0) for h in body.hinges}
        assert {-1, 1} <= ys


def test_generate_check_mode(tmp_path):
    script = VECTORS / "generate.py"
    assert subprocess.run([sys.executable, str(script), "--check"], capture_output=True).returncode == 0
    result = subprocess.run([sys.executable, str(script), "--out", str(tmp_path)], capture_output=True, text=True)
    assert result.returncode == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(FRESH)
    (tmp_path / "snake.targets.json").write_text("{}", encoding="utf-8")
    stale = subprocess.run(
        [sys.executable, str(script), "--check", "--out", str(tmp_path)], capture_output=True, text=True
    )
    assert stale.returncode == 1
    assert "snake.targets.json" in stale.stderr
