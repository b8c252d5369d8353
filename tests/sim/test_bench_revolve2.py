"""The Revolve2 comparison builds the bodies it says it builds and hands Revolve2 our terrain.

Revolve2 itself is not installed in CI (it pins its own MuJoCo); its side is checked here for
what it may import, and run for real by ``python -m sim.studies.bench_revolve2 --setup``.
"""

from __future__ import annotations

import ast

import numpy as np
import pytest

from sim.physics.terrain import Terrain, heights
from sim.studies import bench_revolve2 as br


def test_plus_has_a_hinge_and_a_brick_foot_on_every_core_face():
    body = br.plus_body()
    assert len(body.modules) == 9 and len(body.hinges) == 4
    core_children = [m for m in body.modules if m.parent == 0]
    assert sorted(m.face for m in core_children) == ["back", "front", "left", "right"]
    assert all(m.type == "hinge" for m in core_children)
    feet = [m for m in body.modules if m.type == "brick"]
    assert sorted(m.parent for m in feet) == sorted(m.id for m in core_children)


def test_snake_is_ten_modules_in_a_line_with_two_hinges_turned():
    body = br.snake_body()
    assert len(body.modules) == 10 and len(body.hinges) == 5
    assert [m.parent for m in body.modules[1:]] == list(range(9))
    assert all(m.face == "front" for m in body.modules[1:])
    turned = [m.id for m in body.modules if m.type == "hinge" and m.rotation == 90]
    assert turned == [3, 7]


def test_random_brains_are_seeded_and_fit_the_body():
    body = br.plus_body()
    a, b = br.random_brain(body, 3), br.random_brain(body, 3)
    assert a == b and a != br.random_brain(body, 4)
    assert len(a.hinge_weights) == 4 and all(-1 <= w <= 1 for w in a.hinge_weights)


def test_the_rugged_job_carries_our_height_field_exactly():
    job = br.revolve2_job("plus", "rugged", [0, 1])
    assert np.array_equal(np.asarray(job["heights"]), heights(Terrain("rugged")))
    assert job["size_m"] == 8.0 and job["max_height_m"] == pytest.approx(np.max(job["heights"]))
    assert "heights" not in br.revolve2_job("plus", "flat", [0])


def test_the_revolve2_side_imports_nothing_of_this_toolkit():
    tree = ast.parse(br.REVOLVE2_SIDE.read_text(encoding="utf-8"))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0
            roots.add((node.module or "").split(".")[0])
    assert roots <= {"__future__", "json", "resource", "sys", "time", "numpy", "pyrr", "revolve2"}


def test_a_missing_interpreter_is_one_line_and_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        br.main(["--revolve2-python", str(tmp_path / "python")])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--revolve2-python" in err and "--setup" in err


def test_a_revolve2_side_that_fails_is_one_line_and_exit_1(tmp_path, capsys):
    broken = tmp_path / "python"  # an interpreter whose Revolve2 side dies, as a broken venv's would
    broken.write_text("#!/bin/sh\necho 'ModuleNotFoundError: No module named revolve2' >&2\nexit 1\n")
    broken.chmod(0o755)
    with pytest.raises(SystemExit) as stop:
        br.main(["--revolve2-python", str(broken), "--brains", "1", "--body", "plus", "--terrain", "flat"])
    assert stop.value.code == 1
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "No module named revolve2" in captured.err
