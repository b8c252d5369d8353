"""The confirmatory study's cells: what export_cell writes from a finished run, and the driver."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from sim.evolve import main as evolve
from sim.studies import confirm


@pytest.fixture(scope="module")
def micro(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("micro")
    config = out / "four.json"
    config.write_text(json.dumps({"generations": 4}))
    args = ["--preset", "micro", "--env", "flat_5", "--system", "both", "--no-export", "--no-plot", "--workers", "1"]
    assert evolve([*args, "--config", str(config), "--out", str(out / "r")]) == 0
    return out


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_cell_holds_its_curves_children_and_switches(micro):
    from sim.evolution import storage

    folder = confirm.export_cell(micro / "r" / "flat_5-lamarckian.sqlite", 0, micro / "cells")
    assert folder.name == "flat_5-lamarckian-00" and sorted(p.name for p in folder.iterdir()) == [
        "children.csv", "generations.csv", "switches.csv",
    ]  # fmt: skip
    generations = _rows(folder / "generations.csv")
    connection = storage.connect(micro / "r" / "flat_5-lamarckian.sqlite")
    try:
        population = storage.population(connection, 0)
    finally:
        connection.close()
    assert [int(r["generation"]) for r in generations] == [0, 1, 2, 3]
    last = [p["fitness_after"] for p in population if p["generation"] == 3]
    assert float(generations[3]["best_fitness"]) == max(last)  # exact: written with repr
    children = _rows(folder / "children.csv")
    assert len(children) == 3 * 2 and all(-1.0 <= float(c["controller_similarity"]) <= 1.0 for c in children)
    switches = _rows(folder / "switches.csv")
    # flat_5 over 4 generations: flat rugged flat rugged; the 2 survivors re-learn at each change
    changes = {("1", "flat", "rugged"), ("2", "rugged", "flat"), ("3", "flat", "rugged")}
    assert {(s["generation"], s["terrain_old"], s["terrain_new"]) for s in switches} == changes
    assert len(switches) == 3 * 2
    assert all(float(s["fitness_transferred"]) != float(s["fitness_old"]) for s in switches)


def test_the_unchanged_controller_in_the_old_terrain_scores_its_recorded_fitness(micro):
    # the check that fitness_transferred evaluates the controller the survivor had: in the terrain
    # it was scored in, the same evaluation gives the fitness the database carries, bit for bit
    from shared_cpg import robot_from_dict
    from sim.evolution import config_from_dict, recorded_physics, storage
    from sim.physics.parallel import evaluate_robots
    from sim.physics.terrain import Terrain

    database = micro / "r" / "flat_5-darwinian.sqlite"
    connection = storage.connect(database)
    try:
        run = storage.runs(connection)[0]
        survivor = storage.reevaluations(connection, 0)[0]
        robot = robot_from_dict(confirm._phenotype_before(connection, survivor))
    finally:
        connection.close()
    config = config_from_dict(run["config"])
    (result,) = evaluate_robots(
        [robot], terrain=Terrain(survivor["terrain_old"], seed=config.terrain_seed), protocol=config.protocol,
        physics=recorded_physics(run["config"]),
    )  # fmt: skip
    assert result.fitness == survivor["fitness_old"]


def test_an_unfinished_run_is_not_a_cell(micro, tmp_path):
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"generations": 2}))
    from sim.evolution import storage

    args = ["--preset", "micro", "--env", "flat_0", "--system", "lamarckian", "--no-export", "--no-plot"]
    assert evolve([*args, "--workers", "1", "--config", str(config), "--out", str(tmp_path / "r")]) == 0
    connection = storage.connect(tmp_path / "r" / "flat_0-lamarckian.sqlite")
    with storage.transaction(connection):
        connection.execute("UPDATE runs SET finished = 0")
    connection.close()
    with pytest.raises(ValueError, match="not finished"):
        confirm.export_cell(tmp_path / "r" / "flat_0-lamarckian.sqlite", 0, tmp_path / "cells")
    assert not (tmp_path / "cells").exists() or not any((tmp_path / "cells").iterdir())


def test_the_plan_is_run_by_run_over_every_environment():
    plan = confirm.planned_cells(2)
    assert len(plan) == 2 * 6 * 2 and plan[0] == (0, "flat_0", "lamarckian") and plan[12][0] == 1


def test_the_power_analysis_reads_the_pilot():
    pilot = confirm.pilot_endpoint()
    assert sorted(pilot) == ["flat_0", "flat_2", "rugged_5"]
    assert all(len(v) == 5 for systems in pilot.values() for v in systems.values())
    assert confirm.mann_whitney_power(0.0, 20, 0.05) == pytest.approx(0.05, abs=0.02)
    assert confirm.mann_whitney_power(2.0, 20, 0.05) > 0.99


def test_the_driver_runs_every_cell_once_and_resumes(tmp_path, capsys):
    out = tmp_path / "study"
    assert confirm.run_study(out, runs=1, workers=1, preset="micro") == 0
    names = sorted(p.name for p in (out / "cells").iterdir())
    assert len(names) == 12 and names[0] == "flat_0-darwinian-00"
    assert not any((tmp_path / ".study-scratch").iterdir())
    cost = (out / "cost.csv").read_text().splitlines()
    assert cost[0] == "env,run,cpu_s,wall_s,resumed" and len(cost) == 7  # one row a pair
    rows = [line.split(",") for line in cost[1:]]
    assert [r[0] for r in rows][:2] == ["flat_0", "rugged_0"] and all(r[1] == "0" and r[4] == "0" for r in rows)
    # the pool workers' CPU time is counted: a pair of micro runs spends seconds, not the driver's milliseconds
    assert all(float(r[2]) > 0.5 and float(r[3]) > 0.5 for r in rows)
    status = confirm.study_status(out, runs=2)
    assert status[0].endswith("12 of 24 cells in " + str(out / "cells") + "; runs 0-0 complete in every environment "
                              "and system; next: flat_0 run 1")  # fmt: skip
    flat_0 = next(line for line in status if line.startswith("| flat_0 |")).split(" | ")
    cpu_minutes = float(rows[0][2]) / 60
    assert flat_0[1:3] == ["1/2", "1/2"] and flat_0[3] == f"{cpu_minutes:.1f} (1)"
    assert status[-1].startswith("left: about ")
    # priced at the measured cost: a pair of 900 CPU-s and 600 s left in each of the six environments
    priced = ["env,run,cpu_s,wall_s,resumed", *(f"{r[0]},0,900.0,600.0,0" for r in rows), "flat_0,1,5.0,,1"]
    (out / "cost.csv").write_text("\n".join(priced) + "\n")
    status = confirm.study_status(out, runs=3)  # two pairs left a environment
    assert next(line for line in status if line.startswith("| rugged_5 |")).endswith("| 15.0 (1) | 0.5 | 0.3 |")
    assert status[-1] == "left: about 3.0 CPU-hours, 2.0 hours at the measured wall time a pair"
    before = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*.csv")}
    capsys.readouterr()
    assert confirm.run_study(out, runs=1, workers=1, preset="micro") == 0  # nothing left to do
    assert "12 of 12 cells done, 0 to go" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*.csv")} == before


def test_bad_input_is_one_line_exit_2(tmp_path, capsys):
    for command in ("analyze", "status"):
        assert confirm.main([command, "--out", str(tmp_path)]) == 2
        assert "expected a study folder with cells/" in capsys.readouterr().err
    (tmp_path / "cells").mkdir()
    assert confirm.main(["analyze", "--out", str(tmp_path)]) == 2
    assert "expected at least 2 runs complete" in capsys.readouterr().err
    (tmp_path / "x.sqlite").write_bytes(b"not a database")
    assert confirm.main(["export", str(tmp_path / "x.sqlite"), "--run", "0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "x.sqlite" in err and "Traceback" not in err


def test_a_run_the_database_does_not_hold_is_one_line(micro, tmp_path, capsys):
    args = ["export", str(micro / "r" / "flat_5-lamarckian.sqlite"), "--run", "7", "--out", str(tmp_path)]
    assert confirm.main(args) == 2
    assert "expected run 7, the database has none" in capsys.readouterr().err
