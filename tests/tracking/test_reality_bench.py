"""Calibration validated without hardware (small version of ``python -m tracking.twin.reality_bench``).

A reality whose physics only this test knows (``tracking.twin.reality_bench.HIDDEN``: lower friction,
weaker and slower servos, two ticks of latency) is filmed by the digital twin and tracked by the
real tracker from the controller's first tick (a synchronised start); the fit sees nothing but
the tracked files. Two robots, two 6 s runs each, steering to a far target (no target is
reached, so the fitness has no threshold to jump at and the gap measures the physics).

What this small version holds (the criterion in docs/physics.md, "Validation without hardware"):
friction, torque, speed and latency recovered within ``TOLERANCES``, each verdict reported with its
reason and every parameter reported identified with a 95 % interval that covers the hidden value, the
objective (displacements in 1 s windows, ``sim.reality.calibrate.WINDOW_S``) cut to under 30 % and the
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
        # searched); a parameter the runs bound has a 95 % interval that covers the truth. Two
        # runs a robot are too few for the tool to call anything identified (MIN_RUNS_IDENTIFIED)
        assert not c.identified[name] and c.notes[name].startswith("not identified: "), table
        assert v.covered[name] is (True if c.bounded[name] else None), table
    assert c.error_after_m < 0.3 * c.error_before_m, table
    # at least 70 %, or, where the runs' own variation leaves more of the gap than that even with
    # the true physics (the gecko's 6 s runs: docs/physics.md), as much as the true physics removes
    assert v.gap_cut is not None and v.hidden_gap_cut is not None, table
    assert v.gap_cut >= min(MIN_GAP_CUT, v.hidden_gap_cut), table


def test_runs_without_video_are_the_hidden_physics_exactly(tmp_path):
    from sim.reality.calibrate import Objective, run_groups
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


def test_another_seed_is_another_reality_and_a_resume_keeps_its_seed(tmp_path, capsys):
    import argparse

    from tracking.twin import reality_bench
    from tracking.twin.reality_bench import simulate_runs

    robot = load_robot(robot_file("spider"))
    first = simulate_runs([robot], tmp_path / "seed0", runs=2, duration_s=1.0, seed=0)
    again = simulate_runs([robot], tmp_path / "again", runs=2, duration_s=1.0, seed=0)
    other = simulate_runs([robot], tmp_path / "seed7", runs=2, duration_s=1.0, seed=7)
    assert first == again and all(a != b for a, b in zip(first, other, strict=True))
    # a benchmark recorded with seed 0 is not resumed with another one (exit 2, one line)
    bench = tmp_path / "bench"
    bench.mkdir()
    settings = dict(robots=["spider"], runs=1, duration=1.0, fps=15.0, size="1280x720", no_video=True, align="none",
                    reality="model")  # fmt: skip
    manifest = reality_bench._manifest(argparse.Namespace(**settings, seed=0))
    (bench / reality_bench.MANIFEST).write_text(json.dumps(manifest))
    argv = ["--no-video", "--robots", "spider", "--runs", "1", "--duration", "1", "--out", str(bench), "--resume"]
    assert reality_bench.main([*argv, "--seed", "7"]) == 2
    err = capsys.readouterr().err
    assert "other settings" in err and "seed" in err and len(err.strip().splitlines()) == 1


@pytest.mark.replay
def test_the_criterion_on_the_committed_camera_benchmark(tmp_path):
    """The seed-0 camera benchmark (data/calibration/reality-video30), replayed from its stored
    evaluations: kd is outside 25 %, reported identified, with an interval that covers the hidden
    value and is wider than 25 %, so the amended criterion is met; each way it could fail makes it
    fail. The benchmark predates the refinement (--refine-budget 0 replays it as it was made)."""
    import gzip
    import shutil

    from tracking.twin.reality_bench import criterion

    bench = tmp_path / "bench"
    shutil.copytree(Path(__file__).resolve().parents[2] / "data" / "calibration" / "reality-video30", bench)
    store = bench / "evaluations-synchronized-window1.jsonl"
    store.write_bytes(gzip.decompress(store.with_suffix(".jsonl.gz").read_bytes()))  # committed compressed
    robots = [load_robot(robot_file(name)) for name in ("spider", "gecko", "snake")]
    v = validate(robots, bench / "synchronized", budget=360, bootstrap=6, bootstrap_budget=40, align="none",
                 refine_budget=0, quiet=True, store=bench / "evaluations-synchronized-window1.jsonl")  # fmt: skip
    assert v.calibration.evaluations == 0  # everything replayed: the committed result, not a new fit
    assert v.within["servo_kd"] is False and v.covered["servo_kd"] and not v.resolved["servo_kd"]
    assert criterion(v) == (True, [])
    assert report(v)[-1].endswith(": met")

    def fails(**changes) -> list[str]:
        met, failures = criterion(replace(v, **changes))
        assert not met
        return failures

    assert fails(resolved={**v.resolved, "servo_kd": True}) == ["servo_kd outside its tolerance"]
    assert fails(covered={**v.covered, "servo_kd": False}) == ["servo_kd's interval misses the hidden value"]
    assert fails(covered={**v.covered, "sliding_friction": False}) == [
        "sliding_friction's interval misses the hidden value"
    ]
    # friction is held to its tolerance however wide its interval
    assert fails(
        within={**v.within, "sliding_friction": False}, resolved={**v.resolved, "sliding_friction": False}
    ) == ["sliding_friction outside its tolerance"]
    assert fails(gap_cut=0.69) == ["gap cut 69 % < 70 %"]
    c = v.calibration
    unknown = {**v.within, "servo_kd": None, "servo_effort_nm": None}
    calibration = replace(c, bounded={**c.bounded, "servo_kd": False, "servo_effort_nm": False})
    assert fails(calibration=calibration, within=unknown) == ["servo_effort_nm not identified"]
    assert "NOT met: servo_effort_nm not identified" in report(replace(v, calibration=calibration, within=unknown))[-1]


def test_the_slice_finds_the_hidden_value_on_runs_that_do_not_vary(tmp_path):
    from tracking.twin.reality_bench import simulate_runs, slice_objective

    robot = load_robot(robot_file("spider"))
    simulate_runs([robot], tmp_path / "runs", runs=2, duration_s=3.0, variation=0.0)
    out = tmp_path / "slice-kd"
    lines = slice_objective([robot], tmp_path / "runs", "servo_kd", (0.03, 0.05, 0.08), out=out)
    rows = [line.split() for line in lines[2:]]
    assert [float(r[0]) for r in rows] == [0.03, 0.05, 0.08]
    errors = [float(r[1]) for r in rows]
    assert errors[1] < 1e-6 < min(errors[0], errors[2]) and rows[1][-1] == "lowest"
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.with_suffix(".txt").read_text() == "\n".join(lines) + "\n"
    stored = out.with_suffix(".jsonl").read_text()
    assert len(stored.splitlines()) == 4  # the objective's header and the three parameter sets
    assert slice_objective([robot], tmp_path / "runs", "servo_kd", (0.03, 0.05, 0.08), out=out) == lines
    assert out.with_suffix(".jsonl").read_text() == stored  # replayed, nothing simulated again


@pytest.mark.parametrize(
    "value, message",
    [
        ("friction=0.5", "NAME one of sliding_friction"),
        ("servo_kd", "expected NAME=V1,V2,..."),
        ("servo_kd=0.05,x", "comma-separated numbers"),
        ("servo_kd=0.05,2", "servo_kd: expected values in [0, 1], got 2"),
        ("control_latency_ticks=1.5", "expected whole values"),
    ],
)
def test_a_bad_slice_is_one_line_exit_2(tmp_path, capsys, value, message):
    from tracking.twin import reality_bench

    with pytest.raises(SystemExit) as stop:
        reality_bench.main(["--no-video", "--slice", value, "--out", str(tmp_path / "bench")])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "--slice" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "bench").exists()


def test_a_reality_outside_the_model_is_drawn_as_declared_and_checked_on_held_out_robots(tmp_path, capsys):
    """--reality outside: every robot a build of its own (mass and each servo's torque, from the
    declared uniforms, its own stream: the runs' draws are those of the model's reality), the
    manifest records the builds, and the report has the held-out check with its gap cut."""
    from tracking.twin import reality_bench
    from tracking.twin.reality_runs import OUTSIDE_MASS_SCALE, OUTSIDE_SERVO_STRENGTH, draw_builds, simulate_runs

    robots = [load_robot(robot_file(n)) for n in ("spider", "gecko", "snake")]
    builds = draw_builds(robots, 3)
    assert builds == draw_builds(robots, 3) and builds != draw_builds(robots, 4)
    for robot in robots:
        b = builds[robot.id]
        assert OUTSIDE_MASS_SCALE[0] <= b.mass_scale <= OUTSIDE_MASS_SCALE[1]
        assert len(b.servo_strength) == len(robot.body.hinges)
        assert all(OUTSIDE_SERVO_STRENGTH[0] <= v <= OUTSIDE_SERVO_STRENGTH[1] for v in b.servo_strength)
    model = simulate_runs(robots[:1], tmp_path / "model", runs=2, duration_s=1.0, seed=3)
    outside = simulate_runs(robots[:1], tmp_path / "outside", runs=2, duration_s=1.0, seed=3, builds=builds)
    assert model == outside  # the same runs' physics; only the build differs
    first = (tmp_path / "model" / robots[0].id / "flat" / "run01" / "trajectory.csv").read_text()
    assert first != (tmp_path / "outside" / robots[0].id / "flat" / "run01" / "trajectory.csv").read_text()
    out = tmp_path / "bench"
    argv = ["--no-video", "--reality", "outside", "--robots", "spider", "gecko", "--runs", "2", "--duration", "4",
            "--budget", "8", "--bootstrap", "0", "--refine-budget", "0", "--workers", "1", "--out", str(out)]  # fmt: skip
    assert reality_bench.main(argv) == 0
    printed = capsys.readouterr().out
    manifest = json.loads((out / reality_bench.MANIFEST).read_text())
    assert manifest["reality"] == "outside" and set(manifest["builds"]) == {"spider", "gecko"}
    assert "held-out check (each robot under the physics fitted on the other robots):" in printed
    assert "fitness gap removed on held-out robots" in printed
    assert ("no held-out robot made worse" in printed) != ("warning: the physics fitted without them" in printed)
    assert list(out.glob("evaluations-*-without-spider.jsonl"))  # each fold's evaluations kept: resumable
