"""sim.calibrate: trajectory errors, the fit on runs whose physics is known, and the CLI."""

from __future__ import annotations

import io
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from shared_cpg import load_robot, point_navigation_fitness, robot_sha256
from sim.physics.evaluator import Protocol, evaluate
from sim.physics.robot_physics import DEFAULT, load_physics, settings_with
from sim.reality import calibrate, calibrate_cli
from sim.reality.trajectory_error import (
    aligned_position_error,
    dtw_distance,
    final_position_error,
    mean_position_error,
    windowed_position_error,
)

ROOT = Path(__file__).resolve().parents[2]
SPIDER = ROOT / "examples" / "spider.robot.json"
TARGETS = ((0.4, 0.0), (0.0, -0.4))
DURATION_S = 4.0


def test_trajectory_errors():
    t = np.arange(0, 5.01, 0.2)
    a = np.stack([t, 0.1 * t, np.sin(t)], axis=1)
    assert mean_position_error(a, a) == 0 and dtw_distance(a, a) == 0
    moved = a + [0, 0.03, 0.04]
    assert mean_position_error(moved, a) == pytest.approx(0.05)
    assert final_position_error(moved, a) == pytest.approx(0.05)
    # the tracked run starts 0.4 s after the simulated one: the alignment finds the offset
    late = np.stack([t, np.interp(t + 0.4, t, a[:, 1]), np.interp(t + 0.4, t, a[:, 2])], axis=1)[:-3]
    error, shift = aligned_position_error(a, late, np.arange(-0.2, 1.01, 0.05))
    assert shift == pytest.approx(0.4) and error < 1e-9
    # DTW forgives a slower robot on the same path, the sample-by-sample error does not
    slow = np.stack([t, np.interp(0.8 * t, t, a[:, 1]), np.interp(0.8 * t, t, a[:, 2])], axis=1)[:-5]
    assert dtw_distance(slow, a[:-5]) < 0.5 * mean_position_error(slow, a[:-5])


def test_windowed_error_forgives_an_event_but_not_a_wrong_speed():
    t = np.arange(0, 6.01, 0.2)
    real = np.stack([t, 0.1 * t, 0 * t], axis=1)
    # one window longer than the run: the whole-run error (over the samples after the start)
    faster = np.stack([t, 0.12 * t, 0 * t], axis=1)
    assert windowed_position_error(faster, real, (0.0,), 100.0)[0] == pytest.approx(
        aligned_position_error(faster[1:], real[1:], (0.0,))[0]
    )
    # a robot 20 % too fast is 2 cm/s off within every 1 s window: 0.4 to 2 cm, 1.2 cm on average,
    # where the whole-run error grows to 12 cm by the end
    assert windowed_position_error(faster, real, (0.0,), 1.0)[0] == pytest.approx(0.012)
    assert windowed_position_error(faster, real, (0.0,), 1.0, robust=False)[0] == pytest.approx(0.012)
    assert aligned_position_error(faster, real, (0.0,))[0] == pytest.approx(0.06)
    # a 5 cm jump at t = 3.2 s (a slip): the whole-run error keeps it for the rest of the run, the
    # windows' mean only in the window where it happened (t = 3-4 s), their median not at all
    slip = real.copy()
    slip[16:, 2] += 0.05
    assert aligned_position_error(slip, real, (0.0,))[0] == pytest.approx(0.05 * 15 / 31)
    assert windowed_position_error(slip, real, (0.0,), 1.0, robust=False)[0] == pytest.approx(0.05 / 6)  # 6 windows
    assert windowed_position_error(slip, real, (0.0,), 1.0)[0] == 0
    # the start offset is found as before
    gait = np.stack([t, 0.1 * t, 0.05 * np.sin(3 * t)], axis=1)
    late = np.stack([t, np.interp(t + 0.4, t, gait[:, 1]), np.interp(t + 0.4, t, gait[:, 2])], axis=1)[:-3]
    error, shift = windowed_position_error(gait, late, np.arange(-0.2, 1.01, 0.05), 1.0)
    assert shift == pytest.approx(0.4) and error < 1e-9
    with pytest.raises(ValueError, match="window_s"):
        windowed_position_error(faster, real, (0.0,), 0.0)


def _write_run(folder: Path, trajectory, *, shift_s: float = 0.0, robot_path: Path = SPIDER) -> None:
    """A tracking.track run folder from a simulated path of the robot in ``robot_path``, started
    ``shift_s`` late."""
    traj = np.asarray(trajectory)
    times = np.arange(0, DURATION_S + 1e-9, 0.2)
    x = np.interp(times + shift_s, traj[:, 0], traj[:, 1])
    y = np.interp(times + shift_s, traj[:, 0], traj[:, 2])
    folder.mkdir(parents=True)
    lines = ["t_s,x_m,y_m,heading_rad,floor_x_m,floor_y_m,floor_heading_rad,gap"]
    lines += [f"{t:.1f},{a},{b},0,{a},{b},0,0" for t, a, b in zip(times, x, y, strict=True)]
    (folder / "trajectory.csv").write_text("\n".join(lines) + "\n")
    score = point_navigation_fitness(list(zip(x, y, strict=True)), TARGETS)
    doc = {"format": "tracked-run", "version": 1, "fitness": score.fitness, "targets_reached": score.targets_reached,
           "targets": [list(t) for t in TARGETS], "duration_s": DURATION_S, "robot_id": folder.parent.parent.name,
           "terrain": folder.parent.name, "robot_sha256": robot_sha256(load_robot(robot_path))}  # fmt: skip
    (folder / "fitness.json").write_text(json.dumps(doc))


HIDDEN = replace(DEFAULT, sliding_friction=0.5)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    """Two 'real' runs of the spider whose floor is half as slippery as the simulator's, each
    started a little late by the tracker."""
    root = tmp_path_factory.mktemp("runs")
    robot = load_robot(SPIDER)
    sim = evaluate(robot, protocol=Protocol(DURATION_S + 1.2, TARGETS), physics=settings_with(HIDDEN))
    for k, shift in enumerate((0.2, 0.35)):
        _write_run(root / robot.id / "flat" / f"run{k + 1:02d}", sim.trajectory, shift_s=shift)
    return root


def test_fit_recovers_a_hidden_friction_and_cuts_the_error(runs):
    groups = calibrate.run_groups([load_robot(SPIDER)], [runs], None)
    result = calibrate.calibrate(
        groups, names=("sliding_friction",), budget=24, bootstrap=2, bootstrap_budget=8, quiet=True
    )
    assert result.fitted.sliding_friction == pytest.approx(0.5, rel=0.15)  # the stated friction tolerance
    assert result.error_after_m < 0.5 * result.error_before_m
    assert result.bounded["sliding_friction"] and result.runs_per_robot == 2
    # two runs are fewer than the identifiability study's minimum: bounded, yet not identified
    assert not result.identified["sliding_friction"] and "fewer than the 11" in result.notes["sliding_friction"]
    assert result.fitted.servo_kp == DEFAULT.servo_kp  # not fitted: kept


def test_a_parameter_the_runs_do_not_constrain_is_reported(runs):
    groups = calibrate.run_groups([load_robot(SPIDER)], [runs], None)
    flat = calibrate.sensitivity(calibrate.Objective(groups), HIDDEN, ["servo_kd"], max_latency=2)
    steep = calibrate.sensitivity(calibrate.Objective(groups), HIDDEN, ["sliding_friction"], max_latency=2)
    assert steep["sliding_friction"] > calibrate.MIN_SENSITIVITY
    # the spider's servos are mostly torque-saturated: the damping barely matters
    assert flat["servo_kd"] < steep["sliding_friction"]


@pytest.fixture(scope="module")
def varied(tmp_path_factory) -> Path:
    """Five 'real' runs of the spider that differ as real runs do: each run's friction, torque
    and speed are the hidden ones times 1 + U(-3 %, 3 %) (as tracking.twin.reality_bench does)."""
    root = tmp_path_factory.mktemp("varied")
    robot = load_robot(SPIDER)
    rng = np.random.default_rng(0)
    for k in range(5):
        f, e, s = 1 + 0.03 * rng.uniform(-1, 1, 3)
        p = replace(HIDDEN, sliding_friction=0.5 * f, servo_effort_nm=HIDDEN.servo_effort_nm * e,
                    servo_speed_rad_s=HIDDEN.servo_speed_rad_s * s)  # fmt: skip
        sim = evaluate(robot, protocol=Protocol(DURATION_S + 1.2, TARGETS), physics=settings_with(p))
        _write_run(root / robot.id / "flat" / f"run{k + 1:02d}", sim.trajectory, shift_s=0.2 + 0.05 * k)
    return root


def test_uncertainty_and_identifiability_on_runs_that_differ(varied):
    """The friction, which the five runs pin down, is identified with an uncertainty that is
    neither zero nor wide. Fitted jointly with the servo damping, which trades off against it on
    these runs, both are identified, and their intervals cover the hidden values. Without the
    refinement the joint fit stops short, at a low damping where a 25 % change of the friction is
    within the runs' noise: there the friction is not bounded, and the damping at most within a
    factor of 20 (with the other parameter refitted at each move, the profile, neither is)."""
    groups = calibrate.run_groups([load_robot(SPIDER)], [varied], None)
    alone = calibrate.calibrate(
        groups, names=("sliding_friction",), budget=16, bootstrap=3, bootstrap_budget=7, quiet=True
    )
    value = alone.fitted.sliding_friction
    assert value == pytest.approx(0.5, rel=0.15) and alone.bounded["sliding_friction"], alone.notes
    # the bootstrap refits resolve a few per cent: they move (no +-0), and the curvature agrees
    assert 0 < alone.bootstrap_std["sliding_friction"] < 0.15 * value
    assert 0 < alone.curvature["sliding_friction"] < 0.15
    # its 95 % interval covers the hidden friction and lies inside the range searched
    lo, hi = alone.interval["sliding_friction"]
    assert calibrate.SEARCH["sliding_friction"][0] < lo <= 0.5 <= hi < calibrate.SEARCH["sliding_friction"][1]
    assert alone.uncertainty["sliding_friction"] >= calibrate.BOOTSTRAP_STEP * value
    line = next(x for x in calibrate.report_lines(alone) if x.startswith("sliding_friction"))
    assert line.split()[3] != "0" and line.endswith("the runs bound it otherwise")
    joint = calibrate.calibrate(
        groups, names=("sliding_friction", "servo_kd"), budget=40, bootstrap=2, bootstrap_budget=9, quiet=True
    )
    assert joint.bounded == {"sliding_friction": True, "servo_kd": True}, joint.notes
    for name in joint.names:
        lo, hi = joint.interval[name]
        assert lo <= getattr(HIDDEN, name) <= hi and hi < 5 * lo
    short = calibrate.calibrate(
        groups,
        names=("sliding_friction", "servo_kd"),
        budget=40,
        refine_budget=0,
        bootstrap=2,
        bootstrap_budget=9,
        quiet=True,
    )
    assert short.error_after_m > 1.1 * joint.error_after_m and short.fitted.servo_kd < 0.5 * joint.fitted.servo_kd
    assert short.fitted.sliding_friction == pytest.approx(0.5, rel=0.15)
    assert not short.bounded["sliding_friction"] and "do not bound it" in short.notes["sliding_friction"]
    lo, hi = short.interval["servo_kd"]
    assert lo <= DEFAULT.servo_kd <= hi and hi > 10 * lo  # the runs' damping, within a factor of 20 at best
    # the sandwich's ridge, measured, curves up: its deviations are finite (the paired test widens)
    assert math.isfinite(short.curvature["servo_kd"]) and math.isfinite(short.curvature["sliding_friction"])


Probe = calibrate.Probe


def _probe(rise, z, curvature, dof=27.0):
    return Probe(rise, z, curvature, rise_dof=dof, curvature_dof=dof)


@pytest.mark.parametrize(
    ("name", "value", "probe", "bootstrap_std", "identified", "reason"),
    [
        ("servo_kd", 0.05, _probe(0.30, 3.0, 0.05), 0.002, True, ""),
        ("servo_kd", 0.05, _probe(0.01, 3.0, 0.05), 0.002, False, "< 2 %"),  # flat
        # the 24 s benchmark's friction (docs/physics.md): 13-17 % is a precision, not a failure to
        # identify; the former bound (12.5 %, tied to the 25 % probe step) flagged it
        ("sliding_friction", 0.61, _probe(0.56, 4.0, 0.17), 0.01, True, ""),
        ("sliding_friction", 0.61, _probe(0.56, 4.0, 1.00), 0.01, False, "reaches past"),  # marginal (Wald)
        ("sliding_friction", 0.61, _probe(0.56, 0.3, 0.05), 0.01, False, "reaches past"),  # the runs cannot tell 25 %
        # the same deviation from two runs a robot (one degree of freedom) bounds nothing
        ("sliding_friction", 0.61, _probe(0.56, 4.0, 0.30, dof=30), 0.01, True, ""),
        ("sliding_friction", 0.61, _probe(0.56, 4.0, 0.30, dof=1), 0.01, False, "reaches past"),
        ("sliding_friction", 0.61, _probe(0.56, 4.0, 0.05), 0.50, False, "reaches past"),  # bootstrap
        ("sliding_friction", 0.21, _probe(0.56, 9.0, 0.02), 0.0, False, "(0.2-2)"),  # at the bound
        ("servo_kd", 0.05, _probe(0.30, 3.0, math.inf), 0.002, False, "does not curve up"),
        ("servo_kd", 0.05, _probe(0.30, -0.5, 0.05), 0.002, False, "not at a minimum"),
        # held alone it is bounded, but with the others refitted the runs let it move (a trade-off)
        (
            "servo_kd",
            0.05,
            replace(_probe(0.30, 3.0, 0.05), profile_sigmas=-0.2, profile_dof=27.0),
            0.002,
            False,
            "refitted",
        ),  # fmt: skip
        (
            "servo_kd",
            0.05,
            replace(_probe(0.30, 3.0, 0.05), profile_sigmas=0.1, profile_dof=27.0),
            0.002,
            False,
            "reaches past",
        ),  # fmt: skip
        ("servo_kd", 0.05, replace(_probe(0.30, 3.0, 0.05), profile_sigmas=2.5, profile_dof=27.0), 0.002, True, ""),
        ("servo_kd", 0.05, Probe(0.30, math.nan, math.nan), math.nan, False, "single run"),  # no noise estimate
        ("control_latency_ticks", 2, _probe(0.30, 3.0, math.nan), 0.4, True, ""),
        ("control_latency_ticks", 2, _probe(0.30, 3.0, math.nan), 0.7, False, "ticks"),
        ("control_latency_ticks", 2, _probe(0.30, 1.5, math.nan), 0.0, False, "next tick"),
        ("control_latency_ticks", 2, _probe(0.30, 3.0, math.nan, dof=2), 0.0, False, "next tick"),  # t = 4.3
        ("control_latency_ticks", 2, Probe(0.30, math.nan, math.nan), 0.0, False, "single run"),
    ],
)
def test_the_identifiability_criterion(name, value, probe, bootstrap_std, identified, reason):
    """Identified: the 95 % interval (Student t of the runs' degrees of freedom) inside the range
    searched and a 2 % rise for a 25 % move; the latency: both neighbouring ticks rejected."""
    ok, note = calibrate.judge(name, value, probe, bootstrap_std)
    assert ok is identified, note
    assert reason in note and note.startswith("not identified" if reason else "")


def test_the_interval_is_the_uncertainty_in_log_scale_times_student_t():
    p = Probe(0.5, 40.0, math.expm1(0.1), rise_dof=10, curvature_dof=10)
    lo, hi = calibrate.interval("sliding_friction", 0.6, p, 0.0)
    t = 2.228  # t(0.975, 10)
    assert lo == pytest.approx(0.6 * math.exp(-0.1 * t), rel=1e-3) and hi == pytest.approx(
        0.6 * math.exp(0.1 * t), rel=1e-3
    )
    # the larger of curvature and bootstrap, never narrower than the refits' resolution
    assert calibrate.interval("sliding_friction", 0.6, p, 0.12)[1] == pytest.approx(0.6 * math.exp(0.2 * t), rel=1e-3)
    tiny = Probe(0.5, math.nan, 1e-6, curvature_dof=10)
    assert calibrate.interval("sliding_friction", 0.6, tiny, 0.0)[1] == pytest.approx(
        0.6 * math.exp(math.log1p(calibrate.BOOTSTRAP_STEP) * t), rel=1e-3
    )
    assert calibrate.interval("sliding_friction", 0.6, replace(p, curvature_sigma=math.inf), 0.0) == (0.0, math.inf)
    assert all(math.isnan(v) for v in calibrate.interval("sliding_friction", 0.6, Probe(0.5, math.nan, math.nan), 0.0))
    # the paired test: a 25 % move the runs see at z standard errors bounds the move at 25 % x t / z
    weak = Probe(0.5, 1.0, math.expm1(0.01), rise_dof=10, curvature_dof=10)
    assert calibrate.interval("sliding_friction", 0.6, weak, 0.0)[1] == pytest.approx(0.6 * 1.25**t, rel=1e-3)


class _QuadraticRuns:
    """An objective whose per-run error is (z - z_run)' A (z - z_run), z the log of friction and
    damping: the optimum of the mean is the runs' mean, whose spread is known exactly."""

    def __init__(self, runs_log: list[np.ndarray], a: np.ndarray):
        self.runs_log, self.a = runs_log, a

    def run_errors(self, candidates):
        out = []
        for p in candidates:
            z = np.log([p.sliding_friction, p.servo_kd])
            out.append([np.array([(z - r) @ self.a @ (z - r) for r in g]) for g in self.runs_log])
        return out

    def __call__(self, candidates, weights=None):
        return [float(np.mean([e.mean() for e in errors])) for errors in self.run_errors(candidates)]


def test_the_interval_covers_the_truth_at_its_confidence():
    """Two robots, three runs each, run-to-run noise four times larger on one of them, two
    parameters that trade off (A has off-diagonal terms): the 95 % interval of the sandwich with
    Student t (Welch-Satterthwaite degrees of freedom) covers the truth about 95 % of the time,
    where the normal quantile (1.96) would cover it about 85 % of the time; the paired test
    beside it only widens the interval (it ignores the fit's own noise: conservative)."""
    rng = np.random.default_rng(1)
    truth = np.log([0.6, 0.05])
    a = np.array([[1.0, 0.6], [0.6, 0.8]])
    covered = covered_wald = covered_normal = 0
    trials = 600
    for _ in range(trials):
        runs = [truth + s * rng.standard_normal((3, 2)) for s in (0.05, 0.2)]
        optimum = np.mean([g.mean(axis=0) for g in runs], axis=0)  # of the mean over robots
        best = replace(DEFAULT, sliding_friction=float(np.exp(optimum[0])), servo_kd=float(np.exp(optimum[1])))
        probes = calibrate.probe(_QuadraticRuns(runs, a), best, ("sliding_friction", "servo_kd"), max_latency=0)
        p = probes["sliding_friction"]
        s = max(math.log1p(p.curvature_sigma), math.log1p(calibrate.BOOTSTRAP_STEP))
        covered_wald += abs(optimum[0] - truth[0]) <= calibrate.t_quantile(p.curvature_dof) * s
        covered_normal += abs(optimum[0] - truth[0]) <= 1.96 * s
        lo, hi = calibrate.interval("sliding_friction", best.sliding_friction, p, math.nan)
        covered += lo <= 0.6 <= hi
    assert 0.92 <= covered_wald / trials <= 0.99
    assert covered_normal / trials < 0.88
    assert covered >= covered_wald


def test_a_spread_below_the_refits_resolution_is_printed_as_a_bound():
    assert calibrate.uncertainty_text("sliding_friction", 0.5, 0.0) == "<0.015"
    assert calibrate.uncertainty_text("sliding_friction", 0.5, 0.04) == "0.04"
    assert calibrate.uncertainty_text("control_latency_ticks", 2, 0.0) == "0"  # a whole number: truly pinned
    assert calibrate.curvature_text(0.5, math.inf) == "inf" and calibrate.curvature_text(2, math.nan) == "n/a"


def test_identified_needs_the_minimum_runs_a_robot(tmp_path):
    """With 11 runs of the robot (the identifiability study's minimum) a bounded friction is
    identified; with one run fewer, from the same runs, it is not, and the fit warns once."""
    robot = load_robot(SPIDER)
    rng = np.random.default_rng(1)
    for k in range(calibrate.MIN_RUNS_IDENTIFIED):
        p = replace(HIDDEN, sliding_friction=0.5 * (1 + 0.03 * rng.uniform(-1, 1)))
        sim = evaluate(robot, protocol=Protocol(DURATION_S + 1.2, TARGETS), physics=settings_with(p))
        _write_run(tmp_path / robot.id / "flat" / f"run{k + 1:02d}", sim.trajectory, shift_s=0.2 + 0.01 * k)
    groups = calibrate.run_groups([robot], [tmp_path], None)
    fit = dict(names=("sliding_friction",), budget=16, bootstrap=2, bootstrap_budget=6)
    enough = calibrate.calibrate(groups, quiet=True, **fit)
    assert enough.runs_per_robot == 11 and enough.identified == enough.bounded == {"sliding_friction": True}
    assert "sliding_friction" not in enough.notes
    fewer = [replace(g, runs=g.runs[:-1]) for g in groups]
    stream = io.StringIO()
    short = calibrate.calibrate(fewer, stream=stream, **fit)
    assert short.bounded == {"sliding_friction": True} and short.identified == {"sliding_friction": False}
    assert stream.getvalue().count("warning: a robot has 10 run(s), fewer than the 11") == 1
    assert short.fitted.sliding_friction == pytest.approx(0.5, rel=0.15)  # still fitted and written


def test_cli_writes_a_strict_physics_file_with_progress(runs, tmp_path, capsys):
    out = tmp_path / "physics.json"
    args = ["--robot", str(SPIDER), "--real", str(runs), "--out", str(out), "--fit", "sliding_friction",
            "--budget", "12", "--bootstrap", "2", "--bootstrap-budget", "6"]  # fmt: skip
    assert calibrate_cli.main(args) == 0
    captured = capsys.readouterr()
    assert "parameter sets" in captured.err and "ETA" in captured.err and "best error" in captured.err
    assert "trajectory error" in captured.out and "before" in captured.out
    physics = load_physics(out)
    assert physics.parameters.sliding_friction == pytest.approx(0.5, rel=0.15)
    assert set(physics.uncertainty) == {"sliding_friction"} and physics.identified == {"sliding_friction": False}
    # the runs bound it, but two runs a robot are too few to call it identified, and the fit says so
    assert physics.fit["bounded"] == {"sliding_friction": True} and physics.fit["runs_per_robot"] == 2
    assert "warning: a robot has 2 run(s), fewer than the 11" in captured.err
    assert physics.fit["trajectory_error_after_m"] < physics.fit["trajectory_error_before_m"]
    # never overwrites what it did not create
    assert calibrate_cli.main(args) == 2
    assert "exists" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--fit", "gravity"], "--fit"),
        (["--start", "missing.json"], "missing.json: file"),
        (["--robot", "nope.robot.json"], "nope.robot.json"),
        (["--window", "-1"], "--window"),
    ],
)
def test_bad_input_is_one_line_exit_2(runs, tmp_path, capsys, extra, message):
    args = ["--robot", str(SPIDER), "--real", str(runs), "--out", str(tmp_path / "p.json"), *extra]
    try:
        code = calibrate_cli.main(args)
    except SystemExit as stop:  # refused by the option parser
        code = stop.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "p.json").exists()


def test_a_stalled_cma_run_restarts_with_twice_the_population():
    """IPOP: on an objective that stops improving, the run stalls after STALL_GENERATIONS and
    CMA-ES starts again with a doubled population while the budget allows."""
    batches = []

    def flat(candidates, weights=None):  # creeping: better by 0.002 % per evaluation, never 1 %
        batches.append(len(candidates))
        done = sum(batches)
        return [0.5 - 1e-5 * (done + k) for k in range(len(candidates))]

    space = calibrate.Space(("sliding_friction", "servo_effort_nm"), DEFAULT, 4)
    budget = 600
    calibrate.cma_fit(flat, space, start=DEFAULT, budget=budget, sigma=2.5, seed=0)
    sizes = sorted(set(batches[1:-1]))  # the start point and the final latency check aside
    assert sizes[:3] == [6, 12, 24]  # 4 + 3 ln 2 = 6, then doubled at each restart
    assert budget <= sum(batches[1:-1]) < budget + 24  # the budget, spent (to the last generation)
    without = []
    calibrate.cma_fit(
        lambda c, w=None: without.append(len(c)) or [0.5] * len(c),
        space, start=DEFAULT, budget=budget, sigma=2.5, seed=0, restarts=False,
    )  # fmt: skip
    assert set(without[1:-1]) == {6}


def test_a_fit_started_again_replays_its_stored_evaluations(runs, tmp_path):
    """The objective's store: every simulated parameter set's run errors, a line each; the same
    fit with the same store simulates nothing and ends where the first did. A line cut short by
    a crash is dropped; the store of another objective is refused."""
    groups = calibrate.run_groups([load_robot(SPIDER)], [runs], None)
    store = tmp_path / "evaluations.jsonl"
    kw = {"names": ("sliding_friction",), "budget": 8, "bootstrap": 1, "bootstrap_budget": 3, "quiet": True}
    first = calibrate.calibrate(groups, store=store, **kw)
    lines = store.read_text().splitlines()
    assert json.loads(lines[0])["format"] == calibrate.STORE_FORMAT and len(lines) == first.evaluations + 1
    again = calibrate.calibrate(groups, store=store, **kw)
    assert again.evaluations == 0 and again.fitted == first.fitted and again.identified == first.identified
    with open(store, "a") as f:
        f.write('{"parameters": {"sliding_')  # a crash in the middle of a line
    objective = calibrate.Objective(groups, store=store, window_s=calibrate.WINDOW_S)
    assert len(objective._cache) == first.evaluations and store.read_text().endswith("}\n")
    with pytest.raises(calibrate.CalibrationError, match="evaluations of this objective"):
        calibrate.Objective(groups, store=store, window_s=None)


def test_a_profile_that_rises_less_widens_the_interval():
    held = _probe(0.5, 8.0, 0.01)
    lo, hi = calibrate.interval("servo_kd", 0.05, held, 0.001)
    followed = replace(held, profile_sigmas=2.0, profile_dof=27.0)
    wide_lo, wide_hi = calibrate.interval("servo_kd", 0.05, followed, 0.001)
    assert wide_lo < lo and wide_hi > hi
    t = calibrate.t_quantile(27.0)
    assert math.log(wide_hi / 0.05) == pytest.approx(math.log(calibrate.PROBE_FACTOR) * t / 2.0)
    assert calibrate.interval("servo_kd", 0.05, replace(held, profile_sigmas=8.5, profile_dof=27.0), 0.001) == (lo, hi)


def _exact_runs(root: Path, hidden):
    """Two runs of the spider that are its simulation under ``hidden``, and their windowed
    objective with a synchronised start."""
    robot = load_robot(SPIDER)
    sim = evaluate(robot, protocol=Protocol(DURATION_S + 1.2, TARGETS), physics=settings_with(hidden))
    for k in range(2):
        _write_run(root / robot.id / "flat" / f"run{k + 1:02d}", sim.trajectory)
    groups = calibrate.run_groups([robot], [root], ("flat",))
    return groups, calibrate.Objective(groups, shifts_s=(0.0,), window_s=1.0)


def test_the_latency_profile_leaves_a_basin_the_joint_fit_settled_in(tmp_path):
    """The seed-7 failure of the reality benchmark, small: the runs have two ticks of latency and
    the simulator's damping, the joint fit ended at one tick with a damping nine times too high.
    The sweep over ticks at that optimum keeps the damping that suits one tick; the profile fits
    the damping again at every other tick and finds two ticks and the true damping."""
    hidden = replace(DEFAULT, sliding_friction=0.5, control_latency_ticks=2)
    groups, objective = _exact_runs(tmp_path, hidden)
    names = ("servo_kd", "control_latency_ticks")
    stuck = replace(hidden, servo_kd=0.45, control_latency_ticks=1)
    error = objective([stuck])[0]
    # what the fit did before the profile: the sweep at the optimum does not leave one tick
    swept, _ = calibrate._best_latency(objective, calibrate.Space(names, stuck, 3), stuck, None)
    assert swept.control_latency_ticks != 2
    start = replace(hidden, servo_kd=0.2, control_latency_ticks=0)  # the parameters not fitted as in the runs
    best, best_error, per_tick = calibrate.latency_profile(
        objective, names, start, stuck, error, budget=24, max_latency=3, seed=0
    )
    assert best.control_latency_ticks == 2 and best.servo_kd == pytest.approx(0.05, rel=0.1)
    assert best_error < 0.2 * error and best_error == min(per_tick.values()) == per_tick[2]
    assert sorted(per_tick) == [0, 1, 2, 3] and per_tick[1] == error
    # nothing to profile: the latency not fitted, fitted alone, or no budget
    for what, budget in (((("servo_kd",)), 24), ((("control_latency_ticks",)), 24), (names, 0)):
        assert calibrate.latency_profile(
            objective, what, start, stuck, error, budget=budget, max_latency=3, seed=0
        ) == (stuck, error, {1: error})
    # the fit runs it, reports it and writes it into the physics file
    c = calibrate.calibrate(groups, names=names, start=start, budget=16, bootstrap=0, align="none", quiet=True)
    assert c.fitted.control_latency_ticks == 2 and sorted(c.latency_errors) == [0, 1, 2, 3, 4]
    line = calibrate.report_lines(c)[-1]
    assert line.startswith("latency profile") and "2: " in line and "(kept)" in line
    doc = calibrate.physics_file(c, groups, settings={})
    assert doc.fit["latency_profile_m"] == {str(k): e for k, e in c.latency_errors.items()}


def test_the_refinement_goes_on_down_a_valley_the_fit_stopped_in(tmp_path):
    """Friction against torque is a valley of the objective: a point up it (both too high) has
    its error cut tenfold by the rounds of CMA-ES from it; no round makes the fit worse, and the
    rounds stop once one gains nothing (from the hidden physics: one round, the same point)."""
    hidden = replace(DEFAULT, sliding_friction=0.5, servo_effort_nm=0.6)
    groups, objective = _exact_runs(tmp_path, hidden)
    names = ("sliding_friction", "servo_effort_nm")
    stuck = replace(hidden, sliding_friction=1.0, servo_effort_nm=1.2)
    error = objective([stuck])[0]
    best, best_error, rounds = calibrate.refine(
        objective, names, stuck, error, budget=90, round_budget=30, max_latency=3, seed=0
    )
    assert best_error < 0.1 * error and best_error == objective([best])[0] == rounds[-1]
    # from +100 % to within 15 %: where in the valley's floor the rounds stop varies with the seed
    # and with last-digit changes of the objective (seeds 0-2, sets rounded to 6-17 digits: +0 to +11 %)
    assert best.servo_effort_nm == pytest.approx(0.6, rel=0.15)
    assert len(rounds) == 3 and list(rounds) == sorted(rounds, reverse=True)
    exact = objective([hidden])[0]
    assert calibrate.refine(objective, names, hidden, exact, budget=90, round_budget=30, max_latency=3, seed=0) == (
        hidden,
        exact,
        (exact,),
    )
    # nothing to refine: one continuous parameter (fitted on a grid over its range), or no budget
    for what, budget in ((("servo_kd", "control_latency_ticks"), 90), (names, 0)):
        assert calibrate.refine(objective, what, stuck, error, budget=budget, max_latency=3, seed=0) == (
            stuck,
            error,
            (),
        )
    # the fit runs it after the first fit, reports it and writes it into the physics file
    c = calibrate.calibrate(
        groups, names=names, start=stuck, budget=12, refine_budget=40, bootstrap=0, align="none", quiet=True
    )
    assert c.refine_errors is not None and len(c.refine_errors) >= 2
    assert list(c.refine_errors) == sorted(c.refine_errors, reverse=True) and c.error_after_m <= c.refine_errors[-1]
    line = calibrate.report_lines(c)[-1]
    assert line.startswith("refinement") and f"{1000 * c.refine_errors[0]:.2f} -> " in line
    assert calibrate.physics_file(c, groups, settings={}).fit["refine_m"] == list(c.refine_errors)
    assert calibrate.calibrate(groups, names=names, start=stuck, budget=12, refine_budget=0, bootstrap=0,
                               align="none", quiet=True).refine_errors is None  # fmt: skip


FIT_SCRIPT = """
import sys
from pathlib import Path
from shared_cpg import load_robot
from sim.reality import calibrate, calibrate_cli
groups = calibrate.run_groups([load_robot(sys.argv[1])], [Path(sys.argv[2])], None)
names = ("sliding_friction", "servo_kp", "servo_effort_nm", "control_latency_ticks")
c = calibrate.calibrate(groups, names=names, budget=60, latency_budget=12, refine_budget=24, bootstrap=2,
                        bootstrap_budget=12, max_latency=2, quiet=True, store=Path(sys.argv[3]))
print(c.evaluations, c.fitted)
"""


@pytest.mark.replay
def test_a_fit_simulates_the_same_sets_whatever_the_blas_and_numpy_kernels(runs, tmp_path):
    """CMA-ES's proposals go through BLAS and LAPACK, whose kernels differ by CPU in the last
    bits; the fit rounds every set before simulating it (calibrate.snapped), so the same fit
    under other kernels (OpenBLAS's generic ones, NumPy's dispatch at its baseline: what
    ``python3 dev.py replay`` sets) writes the same store byte for byte, and ends at the same
    point. Without the rounding the stores differ from the first sets on."""
    import os
    import subprocess
    import sys

    from tests.numerics import other_numerics

    def fit(env, store):
        done = subprocess.run(
            [sys.executable, "-c", FIT_SCRIPT, str(SPIDER), str(runs), str(store)],
            capture_output=True, text=True, env={**env, "PYTHONPATH": str(ROOT)}, timeout=600, check=True,
        )  # fmt: skip
        return done.stdout

    here, there = (
        fit(os.environ, tmp_path / "here.jsonl"),
        fit(other_numerics(Path(sys.executable)), tmp_path / "there.jsonl"),
    )
    assert (tmp_path / "here.jsonl").read_bytes() == (tmp_path / "there.jsonl").read_bytes()
    assert here == there and int(here.split()[0]) > 100
    stored = [json.loads(line)["parameters"] for line in (tmp_path / "here.jsonl").read_text().splitlines()[1:]]
    assert all(
        calibrate.snapped(calibrate.PhysicalParameters(**p)) == calibrate.PhysicalParameters(**p) for p in stored
    )


def test_every_progress_line_gives_the_whole_fits_eta(runs):
    import io

    groups = calibrate.run_groups([load_robot(SPIDER)], [runs], None)
    stream = io.StringIO()
    c = calibrate.calibrate(
        groups, names=("sliding_friction", "servo_effort_nm"), budget=12, refine_budget=6, bootstrap=1,
        bootstrap_budget=4, stream=stream,
    )  # fmt: skip
    lines = [line for line in stream.getvalue().splitlines() if "parameter sets" in line]
    import re

    whole = [re.search(r"; whole fit (\d+)/~(\d+) sets, ETA \d+m\d\ds$", line) for line in lines]
    assert lines and all(whole), lines
    assert [int(m.group(1)) for m in whole] == sorted(int(m.group(1)) for m in whole)  # sets simulated so far
    assert c.evaluations > 0
