"""Export of each run's best robot as robot.json with provenance and re-evaluated fitness."""

from __future__ import annotations

import pytest

from shared_cpg import load_robot
from sim.evolution import PRESETS, Run, storage
from sim.export import best_of_run, export_best, main
from sim.physics.evaluator import PHYSICAL_PROTOCOL, SIM_PROTOCOL, evaluate
from sim.physics.terrain import Terrain


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "flat_2-lamarckian.sqlite"
    connection = storage.connect(path, create=True)
    storage.write_metadata(connection, {"config": {"terrain_seed": 0}})
    for run_id in range(2):
        Run(connection, system="lamarckian", env="flat_2", run_id=run_id, seed=3, config=PRESETS["micro"]).run()
    connection.close()
    return path


def test_best_is_the_fittest_of_the_final_population(database):
    connection = storage.connect(database)
    last = PRESETS["micro"].generations - 1
    for run_id in range(2):
        best = best_of_run(connection, run_id)
        final = storage.population(connection, run_id, last)
        assert best["fitness_after"] == max(m["fitness_after"] for m in final)
        assert best["robot_id"] in {m["robot_id"] for m in final}


def test_exported_files_carry_provenance_and_fitness_on_both_terrains(database, tmp_path):
    paths = export_best(database, tmp_path)
    assert [p.name for p in paths] == ["flat_2-lamarckian-run0.robot.json", "flat_2-lamarckian-run1.robot.json"]
    connection = storage.connect(database)
    for run_id, path in enumerate(paths):
        robot = load_robot(path)  # the firmware's reader accepts it
        provenance = robot.meta["provenance"]
        best = best_of_run(connection, run_id)
        assert (provenance["env"], provenance["system"], provenance["run"]) == ("flat_2", "lamarckian", run_id)
        assert provenance["robot_id"] == best["robot_id"] and provenance["seed"] == 3
        assert provenance["git_version"]
        fitness = robot.meta["fitness"]
        assert set(fitness) == {"flat", "rugged"} and all(set(v) == {"sim", "physical"} for v in fitness.values())
        if run_id == 0:  # the stored numbers are what the evaluator says about the exported robot
            flat = evaluate(robot, terrain=Terrain("flat"), protocol=SIM_PROTOCOL)
            assert fitness["flat"]["sim"]["fitness"] == flat.fitness
            rugged = evaluate(robot, terrain=Terrain("rugged"), protocol=PHYSICAL_PROTOCOL)
            assert fitness["rugged"]["physical"]["fitness"] == rugged.fitness
        assert robot.meta["evolution"]["fitness_after"] == best["fitness_after"]
    assert not list(tmp_path.glob("*.tmp"))


def test_cli_errors_are_one_line(tmp_path, capsys):
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(b"\x00" * 2048)
    assert main([str(garbage), "--out", str(tmp_path / "best")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "garbage.sqlite" in err[0]
    assert main([str(tmp_path / "absent.sqlite")]) == 2
    assert "no such database file" in capsys.readouterr().err
