"""The payoff protocol's pieces: which cells give the best robots, each robot's build, the losses
and the declared verdicts. (The whole protocol, in small: ``python -m tracking.twin.payoff
--try-small``, a few minutes; not in the suite.)"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from shared_cpg import load_robot
from tracking.twin import payoff
from tracking.twin.reality_runs import OUTSIDE_MASS_SCALE, robot_file


def _cell(root, name, bests):
    folder = root / name
    folder.mkdir(parents=True)
    lines = ["generation,terrain,mean_fitness,best_fitness"]
    lines += [f"{g},flat,0.1,{b}" for g, b in enumerate(bests)]
    (folder / "generations.csv").write_text("\n".join(lines) + "\n")


def test_the_best_cell_per_system_and_start_terrain_is_chosen_by_its_final_best(tmp_path):
    _cell(tmp_path, "flat_0-lamarckian-00", [0.1, 0.5, 0.4])  # final 0.4 (not its peak 0.5)
    _cell(tmp_path, "flat_5-lamarckian-03", [0.1, 0.2, 0.45])
    _cell(tmp_path, "rugged_2-lamarckian-01", [0.3, 0.3, 0.3])
    _cell(tmp_path, "flat_2-darwinian-02", [0.2, 0.2, 0.25])
    best = payoff.best_cells(tmp_path)
    assert best == {
        ("lamarckian", "flat"): ("flat_5", 3, 0.45),
        ("lamarckian", "rugged"): ("rugged_2", 1, 0.3),
        ("darwinian", "flat"): ("flat_2", 2, 0.25),
    }


def test_a_robot_keeps_its_build_and_another_robot_gets_another():
    spider, gecko = (load_robot(robot_file(n)) for n in ("spider", "gecko"))
    assert payoff.build_of(spider) == payoff.build_of(load_robot(robot_file("spider")))
    assert payoff.build_of(spider) != payoff.build_of(gecko)
    for robot in (spider, gecko):
        b = payoff.build_of(robot)
        assert OUTSIDE_MASS_SCALE[0] <= b.mass_scale <= OUTSIDE_MASS_SCALE[1]
        assert len(b.servo_strength) == len(robot.body.hinges)


def test_losses_and_verdicts_as_declared():
    rows = [
        {"system": "lamarckian", "sim_fitness": 0.5, "real_mean": 0.3},
        {"system": "lamarckian", "sim_fitness": 0.3, "real_mean": 0.22},
        {"system": "darwinian", "sim_fitness": 0.4, "real_mean": 0.2},
    ]
    assert payoff.losses(rows) == pytest.approx({"lamarckian": 0.35, "darwinian": 0.5})
    b = [{"env": "flat_0", "arm": arm, "real_mean": v, "gap": 0.0}
         for arm, values in (("default", [0.1, 0.12, 0.11]), ("calibrated", [0.3, 0.31, 0.29]),
                             ("randomized", [0.0, 0.25, 0.1]))
         for v in values]  # fmt: skip
    verdicts = {c["arm"]: c for c in payoff.compare_arms(b, "real_mean")}
    assert verdicts["calibrated"]["verdict"] == "pays off" and verdicts["calibrated"]["interval"][0] > 0
    assert verdicts["calibrated"]["difference"] == pytest.approx(0.19)
    assert verdicts["randomized"]["verdict"] == "inconclusive"
    assert payoff._verdict("abs_gap", -0.2, -0.1) == "pays off" and payoff._verdict("real_mean", -0.2, -0.1) == "harms"
    assert math.isfinite(verdicts["calibrated"]["hedges_g"]) and verdicts["calibrated"]["hedges_g"] > 5
    # the scale the variance asks for: 16 runs an arm see g = 1 with 80 % power (2 x 2.80^2 / 1)
    assert payoff.runs_for_power(1.0) == 16 and payoff.runs_for_power(-0.5) == 63
    assert payoff.runs_for_power(0.0) is None and payoff.runs_for_power(math.nan) is None
    assert verdicts["calibrated"]["runs_for_power"] == 1
    assert [payoff._runs_text(n) for n in (None, 17, 10_000, 1_193_395)] == ["-", "17", "10000", ">1e4"]


def test_part_a_keeps_the_cell_it_chose_while_the_study_grows(tmp_path):
    """The study's cells keep coming: a resumed part A keeps its first choice (cell.json), and a
    folder made before cell.json was kept names its cell in its evolve/done.json."""
    cells = tmp_path / "cells"
    _cell(cells, "flat_0-lamarckian-00", [0.1, 0.4])
    folder = tmp_path / "A" / "lamarckian-best-flat"
    first = payoff._chosen_cell(folder, payoff.best_cells(cells)[("lamarckian", "flat")], cells, "lamarckian")
    assert first == ("flat_0", 0, 0.4)
    _cell(cells, "flat_5-lamarckian-01", [0.1, 0.9])  # a better cell arrives later
    again = payoff._chosen_cell(folder, payoff.best_cells(cells)[("lamarckian", "flat")], cells, "lamarckian")
    assert again == first
    older = tmp_path / "A" / "darwinian-best-flat"
    (older / "evolve").mkdir(parents=True)
    _cell(cells, "flat_2-darwinian-03", [0.2, 0.3])
    command = ["-m", "sim.evolve", "--env", "flat_2", "--system", "darwinian", "--first-run", "3"]
    (older / "evolve" / "done.json").write_text(json.dumps({"command": command}))
    _cell(cells, "flat_0-darwinian-04", [0.5, 0.6])
    assert payoff._chosen_cell(older, ("flat_0", 4, 0.6), cells, "darwinian") == ("flat_2", 3, 0.3)


def test_part_a_on_the_robots_own_task_films_and_scores_that_task(tmp_path):
    """Part A's robots run again in the reality on the targets they were evolved for, and the
    simulated side is scored on the same task: both sides carry the preset's targets, and each
    run's untracked share is counted from its trajectory's gap column."""
    folder = tmp_path / "A" / "lamarckian-best-flat"
    (folder / "evolve" / "best").mkdir(parents=True)
    (folder / "cell.json").write_text(json.dumps({"env": "flat_2", "run": 1, "cell_best": 0.9}))
    spider = robot_file("spider")
    (folder / "evolve" / "best" / "flat_2-lamarckian-run1.robot.json").write_bytes(spider.read_bytes())
    sizes = payoff.Sizes(runs_a=1, preset="micro", duration_s=2.0)
    rows = payoff.part_a_task(tmp_path, None, sizes)
    assert [(r["robot"], r["terrain"], r["system"]) for r in rows] == [
        ("lamarckian-best-flat", "flat", "lamarckian"),
        ("lamarckian-best-flat", "rugged", "lamarckian"),
    ]
    duration_s, targets = payoff.evolved_task(sizes)
    assert targets != payoff.PHYSICAL_TARGETS and duration_s == 2.0
    for terrain in ("flat", "rugged"):
        run = tmp_path / "A-task" / "lamarckian-best-flat" / "real" / "spider" / terrain / "run01"
        doc = json.loads((run / "fitness.json").read_text())
        assert [tuple(t) for t in doc["targets"]] == list(targets) and doc["duration_s"] == duration_s
    assert all(len(r["real"]) == 1 and math.isfinite(r["sim_fitness"]) for r in rows)
    assert all(0 <= share <= 1 for r in rows for share in r["untracked_share"])
    lines = payoff.report([], [], rows)
    assert any(line.startswith("loss of the lamarckian system on its task") for line in lines)


def test_untracked_share_counts_the_gap_samples(tmp_path):
    lines = ["t_s,x_m,y_m,heading_rad,floor_x_m,floor_y_m,floor_heading_rad,gap"]
    lines += [f"{0.2 * k:.1f},0,0,0,0,0,0,{1 if k in (3, 4) else 0}" for k in range(10)]
    (tmp_path / "trajectory.csv").write_text("\n".join(lines) + "\n")
    assert payoff.untracked_share(tmp_path) == pytest.approx(0.2)


def test_part_b_on_the_robots_own_task_carries_every_arms_robots_on_that_task(tmp_path):
    """Part B's carried robots run again on the task they were evolved for, beside (not over)
    the physical protocol's runs; every arm's robot is simulated in the physics it evolved in."""
    root = tmp_path / "B"
    root.mkdir()
    committed = Path(__file__).resolve().parents[2] / "data" / "calibration" / "outside-video-seed3"
    (root / "calibrated.physics.json").write_bytes((committed / "physics-runs.json").read_bytes())
    spider = robot_file("spider").read_bytes()
    for env in payoff.ENVIRONMENTS_B:
        for arm in payoff.ARMS:
            best = root / f"{arm}-{env}" / "evolve" / "best"
            best.mkdir(parents=True)
            (best / f"{env}-{payoff.SYSTEM_B}-run0.robot.json").write_bytes(spider)
    sizes = payoff.Sizes(evolution_runs=1, carried_runs=1, preset="micro", duration_s=2.0)
    rows = payoff.part_b(tmp_path, None, 1, sizes, own_task=True)
    assert [(r["env"], r["arm"]) for r in rows] == [(e, a) for e in payoff.ENVIRONMENTS_B for a in payoff.ARMS]
    _, targets = payoff.evolved_task(sizes)
    run = root / "default-rugged_0" / "real-task-run0" / "spider" / "rugged" / "run01"
    assert [tuple(t) for t in json.loads((run / "fitness.json").read_text())["targets"]] == list(targets)
    assert not (root / "default-rugged_0" / "real-run0").exists()
    # the same robot and runs: only the simulated side differs between the default and calibrated arms.
    # Each arm films and tracks its own copy of the runs, and that is not always bit-identical (seen
    # once on a loaded machine: 0.0705859 against 0.0705856; most likely the AprilTag detector's two
    # threads), so the real side is equal to 1e-5, far below what another robot or physics moves it
    flat = {r["arm"]: r for r in rows if r["env"] == "flat_0"}
    assert flat["default"]["real_mean"] == pytest.approx(flat["calibrated"]["real_mean"], rel=1e-5)
    assert flat["default"]["sim_fitness"] != pytest.approx(flat["calibrated"]["sim_fitness"], rel=1e-3)
    lines = payoff.report([], [], (), rows)
    assert "B on the robots' own task: each arm" in "\n".join(lines) and not any(x.startswith("B: ") for x in lines)
