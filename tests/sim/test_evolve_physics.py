"""sim.evolve --physics and --randomize: the database records its physics, a resume uses it,
and domain randomization is deterministic from the seed."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np

from sim.evolution import recorded_physics, storage
from sim.evolve import main
from sim.physics.robot_physics import PhysicalParameters, save_physics, settings_with

from .test_evolve_cli import content

MICRO = ["--preset", "micro", "--env", "flat_2", "--seed", "5", "--system", "darwinian", "--workers", "1"]
WEAK = PhysicalParameters(0.6, 3.0, 0.1, 0.6, 4.0, 1)


def _metadata(path: Path) -> dict:
    connection = storage.connect(path)
    try:
        return storage.metadata(connection)
    finally:
        connection.close()


def test_database_records_the_physics_and_a_resume_keeps_it(tmp_path, capsys):
    physics = tmp_path / "physics.json"
    save_physics(WEAK, physics)
    out = tmp_path / "weak"
    assert main([*MICRO, "--physics", str(physics), "--out", str(out), "--no-plot"]) == 0
    db = out / "flat_2-darwinian.sqlite"
    meta = _metadata(db)
    recorded = meta["config"]["physics"]
    assert recorded["servo"]["effort_nm"] == 0.6 and recorded["latency_ticks"] == 1
    assert recorded["friction"][0] == 0.6 and meta["physics_file"] == str(physics)
    assert meta["randomization"] is None
    assert recorded_physics(meta["config"]) == settings_with(WEAK)

    # --resume without --physics uses the recorded physics (nothing left to do: same database)
    before = content(db)
    assert main([*MICRO, "--out", str(out), "--resume", "--no-plot", "--no-export"]) == 0
    assert content(db) == before
    # another physics file on resume is refused in one line
    other = tmp_path / "other.json"
    save_physics(PhysicalParameters(), other)
    capsys.readouterr()
    assert main([*MICRO, "--physics", str(other), "--out", str(out), "--resume", "--no-plot"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]  # the refusal is the last line
    assert err.startswith("python -m sim.evolve: error:") and "physics: the database was made with" in err


def test_domain_randomization_is_deterministic_resumable_and_changes_the_assessments(tmp_path):
    physics = tmp_path / "physics.json"
    save_physics(WEAK, physics)
    args = [*MICRO, "--no-plot", "--no-export", "--physics", str(physics)]
    assert main([*args, "--randomize", "0.3", "--out", str(tmp_path / "whole")]) == 0
    whole = content(tmp_path / "whole" / "flat_2-darwinian.sqlite")
    record = _metadata(tmp_path / "whole" / "flat_2-darwinian.sqlite")["randomization"]
    assert record == {"spread": 0.3, "latency_spread": 1}

    # the same command, cut back to two generations, resumed without the options: the same database
    part = tmp_path / "part"
    assert main([*args, "--randomize", "0.3", "--out", str(part)]) == 0
    db = part / "flat_2-darwinian.sqlite"
    assert content(db) == whole
    connection = sqlite3.connect(db)
    with connection:
        for table in ("robots", "population", "learning_curves", "reevaluations"):
            connection.execute(f"DELETE FROM {table} WHERE generation > 1")
        connection.execute("UPDATE runs SET last_generation = 1, finished = 0")
    connection.close()
    assert main([*MICRO, "--no-plot", "--no-export", "--out", str(part), "--resume"]) == 0
    assert content(db) == whole

    assert main([*args, "--out", str(tmp_path / "plain")]) == 0
    plain = content(tmp_path / "plain" / "flat_2-darwinian.sqlite")
    # the same genotypes are born in generation 0 (randomization draws from its own streams) ...
    assert [r[8] for r in whole["robots"] if r[2] == 0] == [r[8] for r in plain["robots"] if r[2] == 0]
    # ... but their assessments ran in other physics
    assert not np.array_equal([r[-1] for r in whole["population"]], [r[-1] for r in plain["population"]])
