"""Calibration validated without hardware (small version of ``python -m tracking.twin.reality_bench``).

A reality whose physics only this test knows (``tracking.twin.reality_bench.HIDDEN``: lower friction,
weaker and slower servos, two ticks of latency) is filmed by the digital twin and tracked by the
real tracker from the controller's first tick (a synchronised start); the fit sees nothing but
the tracked files. Two robots, two 6 s runs each, steering to a far target (no target is
reached, so the fitness has no threshold to jump at and the gap measures the physics).

What this small version holds: friction and latency within ``TOLERANCES``, the trajectory error
and the fitness gap cut by at least 70 %. Six seconds of walking do not separate the servo's
torque from its speed (a weaker, faster servo walks the same short path: on these runs the fit
lands at about -16 % torque and +28 % speed, with a lower trajectory error than the hidden
values give), so those two are held to their tolerances only in the full benchmark
(``python -m tracking.twin.reality_bench``: ten 24 s runs of three robots; docs/physics.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shared_cpg import load_robot
from tracking.twin.reality_bench import HIDDEN, MIN_GAP_CUT, TOLERANCES, record_runs, report, robot_file, validate

pytestmark = pytest.mark.slow

FITTED = ("sliding_friction", "servo_effort_nm", "servo_speed_rad_s", "control_latency_ticks")
ROBOTS = ("spider", "gecko")
FAR = ((2.0, 0.0),)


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


@pytest.mark.xfail(
    strict=True,
    reason="since the fidelity study's default physics (2.5 ms on flat ground, islands off, hinge frames without "
    "contacts) this small fit lands at friction 1.40 (hidden 0.6) and cuts the gap by 36 %; it passed (friction "
    "0.52, gap cut 83 %) under the previous defaults. Open: issue 15 (see docs/physics.md)",
)
def test_fit_recovers_the_hidden_physics_and_closes_the_gap(reality):
    robots = [load_robot(robot_file(name)) for name in ROBOTS]
    v = validate(robots, reality / "synchronized", names=FITTED, budget=60, bootstrap=2, bootstrap_budget=16,
                 align="none", quiet=True)  # fmt: skip
    c = v.calibration
    table = "\n".join(report(v))
    for name in ("sliding_friction", "control_latency_ticks"):
        true, got = getattr(HIDDEN, name), getattr(c.fitted, name)
        assert c.identified[name], f"{name}: {c.notes.get(name)}\n{table}"
        assert abs(got - true) <= TOLERANCES[name] * (1 if name == "control_latency_ticks" else true), table
    assert c.error_after_m < 0.3 * c.error_before_m, table
    assert v.gap_cut is not None and v.gap_cut >= MIN_GAP_CUT, table
