"""sim.gap: real runs (tracking.track's files) against the same robot simulated."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shared_cpg import PHYSICAL_TARGETS, load_robot, point_navigation_fitness, robot_sha256
from sim.physics.evaluator import PHYSICAL_PROTOCOL, evaluate
from sim.physics.terrain import Terrain
from sim.reality import gap

ROOT = Path(__file__).resolve().parents[2]
SNAKE = ROOT / "examples" / "snake.robot.json"


def _write_run(
    folder: Path,
    path: list[tuple[float, float, float]],
    *,
    targets=PHYSICAL_TARGETS,
    duration_s=24.0,
    robot_id: str | None = None,
    terrain: str | None = None,
    sha256: str | None = None,
) -> float:
    """A run folder in tracking.track's format (robot and terrain from its place unless given); returns its fitness."""
    folder.mkdir(parents=True)
    score = point_navigation_fitness([(x, y) for _, x, y in path], targets)
    lines = ["t_s,x_m,y_m,heading_rad,floor_x_m,floor_y_m,floor_heading_rad,gap"]
    lines += [f"{t},{x},{y},0,{x},{y},0,0" for t, x, y in path]
    (folder / "trajectory.csv").write_text("\n".join(lines) + "\n")
    doc = {"format": "tracked-run", "version": 1, "fitness": score.fitness, "targets_reached": score.targets_reached,
           "targets": [list(t) for t in targets], "duration_s": duration_s,
           "robot_id": robot_id or folder.parent.parent.name, "terrain": terrain or folder.parent.name,
           "robot_sha256": sha256 or robot_sha256(load_robot(SNAKE))}  # fmt: skip
    (folder / "fitness.json").write_text(json.dumps(doc))
    return score.fitness


def _real_runs(root: Path, robot_id: str, terrain: str, n: int, *, scale: float) -> list[float]:
    # "real" paths: the simulated one shrunk (real robots go less far, as the paper reports)
    sim = evaluate(load_robot(SNAKE), terrain=Terrain(terrain), protocol=PHYSICAL_PROTOCOL)
    fitnesses = []
    for k in range(n):
        f = scale * (1 - 0.05 * k)
        fitnesses.append(
            _write_run(root / robot_id / terrain / f"run{k:02d}", [(t, f * x, f * y) for t, x, y in sim.trajectory])
        )
    return fitnesses


def test_gap_report_compares_real_runs_with_the_simulated_robot(tmp_path, capsys):
    robot = load_robot(SNAKE)
    real = {t: _real_runs(tmp_path / "runs", robot.id, t, 4, scale=0.5) for t in ("flat", "rugged")}
    out = tmp_path / "report"
    assert gap.main(["--robot", str(SNAKE), "--real", str(tmp_path / "runs"), "--out", str(out)]) == 0
    assert "gap" in capsys.readouterr().out
    doc = json.loads((out / "gap.json").read_text())
    assert [(e["robot_id"], e["terrain"]) for e in doc["entries"]] == [(robot.id, "flat"), (robot.id, "rugged")]
    for entry in doc["entries"]:
        sim = evaluate(robot, terrain=Terrain(entry["terrain"]), protocol=PHYSICAL_PROTOCOL)
        assert entry["sim_fitness"] == sim.fitness
        assert entry["real_fitness"] == pytest.approx(real[entry["terrain"]])
        mean = sum(real[entry["terrain"]]) / 4
        assert entry["gap"] == pytest.approx(sim.fitness - mean)
        assert entry["relative_loss"] == pytest.approx((sim.fitness - mean) / abs(sim.fitness))
    for name in ("fitness_boxplot.png", "trajectories.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    page = (out / "report.html").read_text()
    assert "fitness_boxplot.png" in page and "trajectories.png" in page and robot.id in page


def test_terrain_option_selects_and_requires_runs(tmp_path, capsys):
    robot = load_robot(SNAKE)
    _real_runs(tmp_path / "runs", robot.id, "flat", 2, scale=0.8)
    out = tmp_path / "report"
    assert (
        gap.main(["--robot", str(SNAKE), "--real", str(tmp_path / "runs"), "--terrain", "rugged", "--out", str(out)])
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "rugged" in err and "found none" in err
    assert not out.exists()
    assert (
        gap.main(["--robot", str(SNAKE), "--real", str(tmp_path / "runs"), "--terrain", "flat", "--out", str(out)]) == 0
    )
    assert [e["terrain"] for e in json.loads((out / "gap.json").read_text())["entries"]] == ["flat"]


def test_malformed_run_and_missing_robot_folder_are_one_line_exit_2(tmp_path, capsys):
    robot = load_robot(SNAKE)
    runs = tmp_path / "runs"
    _real_runs(runs, robot.id, "flat", 1, scale=0.8)
    (runs / robot.id / "flat" / "run00" / "fitness.json").write_text('{"format": "camera-calibration"}')
    out = tmp_path / "report"
    assert gap.main(["--robot", str(SNAKE), "--real", str(runs), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "fitness.json: format" in err and "tracked-run" in err
    assert gap.main(["--robot", str(SNAKE), "--real", str(tmp_path / "elsewhere"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "elsewhere: --real: expected a folder of tracked runs" in err
    (tmp_path / "empty").mkdir()
    assert gap.main(["--robot", str(SNAKE), "--real", str(tmp_path / "empty"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"expected tracked runs of {robot.id}" in err and "found none" in err
    assert not out.exists()


def test_runs_are_tied_to_robots_by_what_they_record_and_a_mismatch_is_one_line(tmp_path, capsys):
    robot = load_robot(SNAKE)
    path = [(k / 5, 0.01 * k, 0.0) for k in range(121)]
    runs = tmp_path / "runs"
    out = tmp_path / "report"
    # filed anywhere: the record ties it (one run of the snake on rugged, one of another robot)
    _write_run(runs / "monday" / "a", path, robot_id=robot.id, terrain="rugged")
    _write_run(runs / "monday" / "b", path, robot_id="gecko", terrain="flat", sha256="0" * 64)
    assert gap.main(["--robot", str(SNAKE), "--real", str(runs), "--out", str(out)]) == 0
    assert [
        (e["robot_id"], e["terrain"], e["runs"]) for e in json.loads((out / "gap.json").read_text())["entries"]
    ] == [(robot.id, "rugged", 1)]
    capsys.readouterr()
    cases = [
        (  # the same id, another robot file (another brain): refused, naming both hashes
            lambda root: _write_run(root / "snake" / "flat" / "r", path, sha256="ab" * 32),
            f"robot_sha256: expected a run of {SNAKE} (sha256 {robot_sha256(robot)[:12]}...), got one tracked with "
            "another robot file of id snake (sha256 abababababab...)",
        ),
        (
            lambda root: _write_run(root / "snake" / "flat" / "r", path, terrain="rugged"),
            "terrain: expected a run on flat (it lies in a flat/ folder), got one tracked on rugged",
        ),
        (
            lambda root: _write_run(root / "snake" / "flat" / "r", path, robot_id="gecko"),
            "robot_id: expected a run of snake in",
        ),
    ]
    for k, (make, words) in enumerate(cases):
        root = tmp_path / f"case{k}"
        make(root)
        assert gap.main(["--robot", str(SNAKE), "--real", str(root), "--out", str(out / str(k))]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err, err
        assert not (out / str(k)).exists()
    old = tmp_path / "old"
    _write_run(old / "snake" / "flat" / "r", path)
    doc = json.loads((old / "snake" / "flat" / "r" / "fitness.json").read_text())
    del doc["robot_sha256"]
    (old / "snake" / "flat" / "r" / "fitness.json").write_text(json.dumps(doc))
    assert gap.main(["--robot", str(SNAKE), "--real", str(old), "--out", str(out / "old")]) == 2
    err = capsys.readouterr().err.strip()
    assert "fitness.json: robot_sha256: expected the run's robot id, robot file hash and terrain" in err


def test_physics_option_shows_the_gap_before_and_after_side_by_side(tmp_path, capsys):
    from sim.physics.robot_physics import PhysicalParameters, save_physics, settings_with

    robot = load_robot(SNAKE)
    weak = PhysicalParameters(0.6, 5.0, 0.05, 0.6, 4.0, 2)
    real = evaluate(robot, protocol=PHYSICAL_PROTOCOL, physics=settings_with(weak))
    for k in range(2):  # the "real" robot is the simulation with weaker servos, tracked exactly
        _write_run(tmp_path / "runs" / robot.id / "flat" / f"run{k:02d}", list(real.trajectory))
    physics = tmp_path / "physics.json"
    save_physics(weak, physics)
    out = tmp_path / "report"
    args = ["--robot", str(SNAKE), "--real", str(tmp_path / "runs"), "--out", str(out), "--physics", str(physics)]
    assert gap.main(args) == 0
    printed = capsys.readouterr().out
    assert "calibrated" in printed and "calibration removes 100 %" in printed
    doc = json.loads((out / "gap.json").read_text())
    before, after = doc["entries"][0], doc["calibrated"]["entries"][0]
    default = evaluate(robot, protocol=PHYSICAL_PROTOCOL)
    assert before["sim_fitness"] == default.fitness and after["sim_fitness"] == real.fitness
    assert after["gap"] == pytest.approx(0.0, abs=1e-9) and abs(before["gap"]) > 0.02
    assert after["trajectory_error"]["final_m"] == pytest.approx(0.0, abs=1e-6)
    assert after["trajectory_error"]["dtw_m"] == pytest.approx(0.0, abs=1e-6)
    assert before["trajectory_error"]["final_m"] > 0.05 and before["trajectory_error"]["dtw_m"] > 0.01
    assert doc["calibrated"]["gap_cut"] == pytest.approx(1.0)
    assert doc["calibrated"]["physics"]["parameters"]["servo_effort_nm"] == 0.6
    page = (out / "report.html").read_text()
    assert "default physics" in page and "calibrated" in page and "DTW" in page
    # a broken physics file: one line, exit 2, nothing written
    physics.write_text('{"format": "physics-parameters", "version": 1, "parameters": {}}')
    assert gap.main([*args[:-4], "--out", str(tmp_path / "other"), "--physics", str(physics)]) == 2
    assert "parameters.sliding_friction" in capsys.readouterr().err
    assert not (tmp_path / "other").exists()
