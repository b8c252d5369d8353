"""Calibration validated without hardware (small version of ``python -m tracking.twin.reality_bench``).

A reality whose physics only this test knows (``tracking.twin.reality_bench.HIDDEN``: lower friction,
weaker and slower servos, two ticks of latency) is filmed by the digital twin and tracked by the
real tracker from the controller's first tick (a synchronised start); the fit sees nothing but
the tracked files. Two robots, two 6 s runs each, steering to a far target (no target is
reached, so the fitness has no threshold to jump at and the gap measures the physics).

What this small version holds (the criterion in docs/physics.md, "Validation without hardware"):
friction, torque, speed and latency recovered within ``TOLERANCES``, each verdict reported with its
reason and every parameter reported identified with a 95 % interval that covers the hidden value, the
objective (displacements in 1 s windows, ``sim.calibrate.WINDOW_S``) cut to under 30 % and the
fitness gap by at least 70 %, or by as much as the hidden physics itself does where that is less
(on these runs it is: the gecko's real runs, each a little different, score 0.080 where its run
with the hidden physics scores 0.098, so the true physics removes only about 60 % of the gap). Fitted on the whole runs instead (``window_s=None``), the same
budget stops at a friction of 1.40 and cuts the gap by 36 % (docs/physics.md measures why).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from shared_cpg import load_robot
from tracking.twin.reality_bench import HIDDEN, MIN_GAP_CUT, TOLERANCES, record_runs, report, robot_file, validate

pytestmark = pytest.mark.slow

FITTED = ("sliding_friction", "servo_effort_nm", "servo_speed_rad_s", "control_latency_ticks")
ROBOTS = ("spider", "gecko")
FAR = ((2.0, 0.0),)
#: Parameter sets the fit may simulate: CMA-ES on four coordinates needs about 20 generations.
BUDGET = 160


@pytest.fixture(scope="module")
def reality(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reality")
    robots = [load_robot(robot_file(name)) for name in ROBOTS]
    record_runs(
        robots, out / "motion", runs=2, duration_s=6.0, fps=10.0, targets=FAR, synchronized=out / "synchronized"
    )
    return out


def test_tracked_runs_come_from_the_real_tracker(reality):
    for name in ROBOTS:
        robot = load_robot(robot_file(name))
        for kind in ("motion", "synchronized"):
            runs = sorted((reality / kind / robot.id / "flat").glob("run*/fitness.json"))
            assert len(runs) == 2
            doc = json.loads(runs[0].read_text())
            assert doc["format"] == "tracked-run" and doc["frames_detected"] == doc["frames"]
            assert doc["start"]["mode"] == ("motion" if kind == "motion" else "now")


def test_fit_recovers_the_hidden_physics_and_closes_the_gap(reality):
    robots = [load_robot(robot_file(name)) for name in ROBOTS]
    v = validate(robots, reality / "synchronized", names=FITTED, budget=BUDGET, bootstrap=2, bootstrap_budget=24,
                 align="none", quiet=True)  # fmt: skip
    c = v.calibration
    table = "\n".join(report(v))
    for name in FITTED:
        true, got = getattr(HIDDEN, name), getattr(c.fitted, name)
        assert abs(got - true) <= TOLERANCES[name] * (1 if name == "control_latency_ticks" else true), table
        # the identifiability verdict is reported with its reason (docs/decisions.md: two runs a
        # robot give the noise one or two degrees of freedom, so an interval can reach the range
        # searched); a parameter reported identified has a 95 % interval that covers the truth
        assert c.identified[name] or c.notes[name].startswith("not identified: "), table
        assert v.covered[name] is (True if c.identified[name] else None), table
    assert c.error_after_m < 0.3 * c.error_before_m, table
    # at least 70 %, or, where the runs' own variation leaves more of the gap than that even with
    # the true physics (the gecko's 6 s runs: docs/physics.md), as much as the true physics removes
    assert v.gap_cut is not None and v.hidden_gap_cut is not None, table
    assert v.gap_cut >= min(MIN_GAP_CUT, v.hidden_gap_cut), table


def test_runs_without_video_are_the_hidden_physics_exactly(tmp_path):
    from sim.calibrate import Objective, run_groups
    from tracking.twin.reality_bench import simulate_runs

    robot = load_robot(robot_file("spider"))
    physics = simulate_runs([robot], tmp_path, runs=2, duration_s=2.0, variation=0.0)
    assert physics == [HIDDEN, HIDDEN]
    groups = run_groups([robot], [tmp_path], ("flat",))
    assert [len(g.runs) for g in groups] == [2]
    objective = Objective(groups, shifts_s=(0.0,), window_s=1.0)
    assert objective([HIDDEN])[0] < 1e-9 < objective([replace(HIDDEN, control_latency_ticks=0)])[0]


def test_runs_without_video_resume_and_the_cli_refuses_a_foreign_folder(tmp_path, capsys):
    from tracking.twin import reality_bench
    from tracking.twin.reality_bench import simulate_runs

    robot = load_robot(robot_file("spider"))
    simulate_runs([robot], tmp_path / "sim", runs=2, duration_s=1.0)
    second = tmp_path / "sim" / robot.id / "flat" / "run02"
    before = (second / "trajectory.csv").read_text()
    (second / "fitness.json").unlink()  # run 2 was interrupted before it finished
    kept = (tmp_path / "sim" / robot.id / "flat" / "run01" / "fitness.json").stat().st_mtime_ns
    simulate_runs([robot], tmp_path / "sim", runs=2, duration_s=1.0)
    assert (second / "fitness.json").exists() and (second / "trajectory.csv").read_text() == before
    assert (tmp_path / "sim" / robot.id / "flat" / "run01" / "fitness.json").stat().st_mtime_ns == kept
    # a folder that is not a benchmark, or one recorded with other settings, is refused (exit 2)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    assert reality_bench.main(["--no-video", "--out", str(tmp_path / "other")]) == 2
    bench = tmp_path / "bench"
    bench.mkdir()
    (bench / reality_bench.MANIFEST).write_text(json.dumps({"format": "reality-bench", "runs": 3}))
    assert reality_bench.main(["--no-video", "--out", str(bench)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert reality_bench.main(["--no-video", "--out", str(bench), "--resume"]) == 2
    assert "other settings" in capsys.readouterr().err
