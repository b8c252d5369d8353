"""``sim.evolve --learner``: recorded in the database, used by --resume, refused when it differs;
``--env`` lists and the run-major order of a multi-experiment command."""

from __future__ import annotations

import json
import sqlite3

from sim.evolution import storage
from sim.evolve import main

MICRO = ["--preset", "micro", "--seed", "3", "--no-export", "--no-plot", "--workers", "1"]


def _runs(path):
    connection = sqlite3.connect(path)
    rows = connection.execute("SELECT run_id, config FROM runs ORDER BY run_id").fetchall()
    connection.close()
    return {r: json.loads(c) for r, c in rows}


def _fitness(path):
    connection = sqlite3.connect(path)
    rows = connection.execute(
        "SELECT generation, robot_id, fitness_before, fitness_after FROM robots WHERE run_id = 0 ORDER BY robot_id"
    ).fetchall()
    connection.close()
    return rows


def test_the_learner_is_recorded_and_resume_uses_the_recorded_one(tmp_path, capsys):
    out = tmp_path / "random"
    assert main([*MICRO, "--env", "flat_0", "--system", "lamarckian", "--learner", "random", "--out", str(out)]) == 0
    db = out / "flat_0-lamarckian.sqlite"
    connection = storage.connect(db)
    assert storage.metadata(connection)["config"]["learner"] == "random"
    connection.close()
    # --resume without --learner continues with the recorded learner (a second run is added)
    assert (
        main([*MICRO, "--env", "flat_0", "--system", "lamarckian", "--runs", "2", "--resume", "--out", str(out)]) == 0
    )
    assert {r: c["learner"] for r, c in _runs(db).items()} == {0: "random", 1: "random"}
    # another learner on resume: one line, exit 2
    capsys.readouterr()
    code = main(
        [*MICRO, "--env", "flat_0", "--system", "lamarckian", "--resume", "--learner", "cma", "--out", str(out)]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "learner random" in err[0] and "flat_0-lamarckian.sqlite" in err[0]
    # the same generation 0 (same seeds and start vectors), another learning outcome
    other = tmp_path / "revde"
    assert main([*MICRO, "--env", "flat_0", "--system", "lamarckian", "--out", str(other)]) == 0
    a, b = _fitness(db), _fitness(other / "flat_0-lamarckian.sqlite")
    first = [r for r in a if r[0] == 0]
    assert [r[2] for r in first] == [r[2] for r in b if r[0] == 0]
    assert [r[3] for r in a[: len(first)]] != [r[3] for r in b[: len(first)]]


def test_a_database_from_before_the_learner_option_resumes_with_revde(tmp_path):
    out = tmp_path / "old"
    assert main([*MICRO, "--env", "flat_0", "--system", "darwinian", "--out", str(out)]) == 0
    db = out / "flat_0-darwinian.sqlite"
    connection = sqlite3.connect(db)
    for table, key in (("runs", "config"),):
        for run_id, text in connection.execute(f"SELECT run_id, {key} FROM {table}").fetchall():
            config = json.loads(text)
            del config["learner"]
            connection.execute(f"UPDATE {table} SET {key} = ? WHERE run_id = ?", (json.dumps(config), run_id))
    meta = json.loads(connection.execute("SELECT value FROM metadata WHERE key = 'config'").fetchone()[0])
    del meta["learner"]
    connection.execute("UPDATE metadata SET value = ? WHERE key = 'config'", (json.dumps(meta),))
    connection.commit()
    connection.close()
    assert main([*MICRO, "--env", "flat_0", "--system", "darwinian", "--runs", "2", "--resume", "--out", str(out)]) == 0
    assert _runs(db)[1]["learner"] == "revde"


def test_env_lists_run_every_experiments_run_k_before_run_k_plus_1(tmp_path, capsys):
    code = main([*MICRO, "--config", str(_short(tmp_path)), "--env", "rugged_0,flat_0", "--runs", "2",
                 "--out", str(tmp_path / "o")])  # fmt: skip
    assert code == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if "generation 1/" in line]
    order = [(line.split()[0], line.split()[1], line.split()[3].rstrip(":")) for line in lines]
    assert order == [
        ("rugged_0", "lamarckian", "0"), ("rugged_0", "darwinian", "0"), ("flat_0", "lamarckian", "0"),
        ("flat_0", "darwinian", "0"), ("rugged_0", "lamarckian", "1"), ("rugged_0", "darwinian", "1"),
        ("flat_0", "lamarckian", "1"), ("flat_0", "darwinian", "1"),
    ]  # fmt: skip


def test_an_unknown_environment_in_a_list_is_one_line(tmp_path, capsys):
    try:
        main([*MICRO, "--env", "flat_0,nowhere", "--out", str(tmp_path / "x")])
    except SystemExit as stop:
        assert stop.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'nowhere'" in err[0] and "rugged_5" in err[0]
    assert not (tmp_path / "x").exists()


def _short(tmp_path):
    path = tmp_path / "short.json"
    path.write_text(json.dumps({"generations": 1, "evaluation_duration_s": 0.2}))
    return path
