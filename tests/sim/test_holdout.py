"""The held-out check (``sim.calibrate --holdout``) and the conservative "identified"."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from shared_cpg import load_robot
from sim.physics.evaluator import Protocol, evaluate
from sim.physics.robot_physics import DEFAULT, load_physics, settings_with
from sim.reality import calibrate, calibrate_cli
from sim.reality.holdout import leave_one_robot_out, worse_warning
from sim.reality.intervals import MAX_INTERVAL_SHARE, Probe, interval, judge
from tests.sim.test_calibrate import DURATION_S, TARGETS
from tests.sim.test_calibrate import _write_run as write_run

ROOT = Path(__file__).resolve().parents[2]
SPIDER = ROOT / "examples" / "spider.robot.json"
GECKO = ROOT / "examples" / "gecko.robot.json"


def _write_run(folder: Path, robot_path: Path, trajectory, shift_s: float) -> None:
    """A tracking.track run folder of the robot in ``robot_path`` (the calibration tests' writer)."""
    write_run(folder, trajectory, shift_s=shift_s, robot_path=robot_path)


@pytest.fixture(scope="module")
def mismatched(tmp_path_factory) -> Path:
    """A reality the one friction of the model cannot express: the spider's floor is half as
    slippery as the simulator's default, the gecko's 40 % more grippy (its feet are another
    material). Two runs each."""
    root = tmp_path_factory.mktemp("mismatched")
    for path, friction in ((SPIDER, 0.5), (GECKO, 1.4)):
        robot = load_robot(path)
        physics = settings_with(replace(DEFAULT, sliding_friction=friction))
        sim = evaluate(robot, protocol=Protocol(DURATION_S + 1.2, TARGETS), physics=physics)
        for k, shift in enumerate((0.2, 0.35)):
            _write_run(root / robot.id / "flat" / f"run{k + 1:02d}", path, sim.trajectory, shift)
    return root


SMALL = dict(names=("sliding_friction",), budget=12, bootstrap=0, refine_budget=0, quiet=True)


def test_a_robot_the_fit_on_the_others_makes_worse_is_named(mismatched):
    """Fitted on the spider alone the friction goes to about 0.5, which takes the gecko further
    from its runs than the default 1.0; fitted on the gecko it goes up, which does the same to
    the spider. Both are found worse, and the warning names both with their errors."""
    groups = calibrate.run_groups([load_robot(SPIDER), load_robot(GECKO)], [mismatched], None)

    def fit(rest, robot):
        return calibrate.calibrate(rest, **SMALL).fitted

    checks = leave_one_robot_out(
        groups, fit, start=DEFAULT, objective=lambda held: calibrate.Objective(held, shifts_s=calibrate.SHIFTS_S)
    )
    by_robot = {c.robot_id: c for c in checks}
    spider, gecko = load_robot(SPIDER).id, load_robot(GECKO).id
    assert by_robot[gecko].fitted_on == (spider,) and by_robot[spider].fitted_on == (gecko,)
    assert by_robot[gecko].parameters.sliding_friction == pytest.approx(0.5, rel=0.2)
    assert by_robot[spider].parameters.sliding_friction > 1.1
    assert all(c.worse and c.change > 0 for c in checks), checks
    warning = worse_warning(checks)
    assert warning.startswith("the physics fitted without them makes 2 held-out robot(s) worse: ")
    assert f"{spider} (trajectory error {1000 * by_robot[spider].error_start_m:.1f} -> " in warning
    assert f"|fitness gap| {by_robot[spider].gap_start:.3f} -> {by_robot[spider].gap_fitted:.3f}" in warning


def test_a_robot_whose_path_improves_but_whose_score_moves_away_is_worse():
    """The spider of the first reality outside the model: its held-out trajectory error fell by
    39 % while its fitness gap grew from 0.015 to 0.067 in size; that is a robot made worse."""
    from sim.reality.holdout import HeldOut

    spider = HeldOut("spider", ("gecko", "snake"), DEFAULT, 0.0115, 0.0070, 0.015, 0.067)
    assert spider.worse and spider.change < 0
    assert not HeldOut("gecko", ("spider",), DEFAULT, 0.0142, 0.0059, 0.191, 0.044).worse


def test_cli_holdout_reports_warns_and_can_keep_the_start(mismatched, tmp_path, capsys):
    out = tmp_path / "physics.json"
    args = ["--robot", str(SPIDER), "--robot", str(GECKO), "--real", str(mismatched),
            "--fit", "sliding_friction", "--budget", "12", "--bootstrap", "0", "--refine-budget", "0",
            "--holdout", "--quiet"]  # fmt: skip
    assert calibrate_cli.main([*args, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "held-out check: 0 of 2 robots closer to their runs" in captured.out and "WORSE" in captured.out
    assert "sim.calibrate: warning: the physics fitted without them makes 2 held-out robot(s) worse" in captured.err
    fitted = load_physics(out)
    assert fitted.fit["kept_start"] is False and [h["worse"] for h in fitted.fit["holdout"]] == [True, True]
    assert fitted.parameters.sliding_friction != DEFAULT.sliding_friction
    kept = tmp_path / "kept.json"
    assert calibrate_cli.main([*args, "--out", str(kept), "--if-worse", "keep-start"]) == 0
    err = capsys.readouterr().err
    assert "--if-worse keep-start: wrote the starting physics, not the fit" in err
    start = load_physics(kept)
    assert start.parameters == DEFAULT and start.identified == {"sliding_friction": False}
    assert start.fit["kept_start"] is True and start.fit["holdout"][0]["trajectory_error_fitted_m"] > 0


def test_holdout_with_one_robot_is_refused_before_any_fit(mismatched, tmp_path, capsys):
    args = ["--robot", str(SPIDER), "--real", str(mismatched), "--out", str(tmp_path / "p.json"), "--holdout"]
    assert calibrate_cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "sim.calibrate: --holdout: expected runs of two robots or more (one is held out while the others "
        "are fitted), got 1"
    )
    assert not (tmp_path / "p.json").exists()


def _probe(sigma: float) -> Probe:
    """A probe whose interval is set by the curvature alone (many degrees of freedom)."""
    return Probe(rise=0.1, rise_sigmas=math.nan, curvature_sigma=sigma, curvature_dof=1000.0)


def test_an_interval_over_most_of_the_range_is_not_an_identification():
    """The example of 3 runs a robot: friction 0.28-1.99 inside a range of 0.2-2 was called
    identified. It spans 85 % of the range (log scale) and now is not; a narrow one still is."""
    wide = _probe(0.644)
    lo, hi = interval("sliding_friction", 0.75, wide, math.nan)
    assert 0.2 < lo < 0.29 and 1.9 < hi < 2.0  # inside the range searched, as in the example
    ok, note = judge("sliding_friction", 0.75, wide, math.nan)
    assert not ok and "spans 8" in note and f"at most {100 * MAX_INTERVAL_SHARE:.0f} %" in note
    narrow = _probe(0.1)
    assert judge("sliding_friction", 0.75, narrow, math.nan) == (True, "")
