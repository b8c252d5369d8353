"""``python -m sim.evolve``: end to end, kill -9 + --resume, the Dask path, and bad input."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared_cpg import load_robot
from sim.evolution import PRESETS, ConfigError, storage
from sim.evolve import load_config, main
from sim.physics.model import LEGACY_PHYSICS

ROOT = Path(__file__).resolve().parents[2]
MICRO = ["--preset", "micro", "--env", "flat_2", "--seed", "5"]


def content(path: Path) -> dict[str, list]:
    """Robots, fitnesses, curves, re-evaluations and run state: everything but wall-clock times."""
    connection = sqlite3.connect(path)
    tables = {}
    for table in ("robots", "population", "reevaluations", "learning_curves"):
        tables[table] = [tuple(r) for r in connection.execute(f"SELECT * FROM {table} ORDER BY 1, 2, 3")]
    tables["runs"] = [
        tuple(r)
        for r in connection.execute(
            "SELECT run_id, system, env, seed, config, schedule, last_generation, finished FROM runs"
        )
    ]
    connection.close()
    return tables


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sim.evolve", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def test_help_explains_every_option():
    result = cli("--help")
    assert result.returncode == 0
    for option in ("--system", "--env", "--runs", "--seed", "--preset", "--workers", "--executor", "--scheduler",
                   "--out", "--resume", "--config", "lamarckian", "rugged_5", "paper", "quick"):  # fmt: skip
        assert option in result.stdout


def test_micro_run_end_to_end_with_a_process_pool(tmp_path):
    result = cli(*MICRO, "--workers", "2", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    # Progress: a line per generation with eval/s, ETA, best and mean.
    lines = [line for line in result.stderr.splitlines() if "generation" in line and "eval/s" in line]
    assert len(lines) == 2 * 4 and "ETA" in lines[0] and "best" in lines[0] and "mean" in lines[0]
    for system in ("lamarckian", "darwinian"):
        db = storage.connect(tmp_path / f"flat_2-{system}.sqlite")
        meta = storage.metadata(db)
        assert meta["seed"] == 5 and meta["config"]["preset"] == "micro" and meta["versions"]["mujoco"]
        assert storage.runs(db)[0]["finished"] == 1
        robot = load_robot(tmp_path / "best" / f"flat_2-{system}-run0.robot.json")
        assert robot.meta["provenance"]["system"] == system and robot.meta["provenance"]["seed"] == 5
        for terrain in ("flat", "rugged"):
            for protocol in ("sim", "physical"):
                assert isinstance(robot.meta["fitness"][terrain][protocol]["fitness"], float)
    assert str(tmp_path / "best" / "flat_2-darwinian-run0.robot.json") in result.stdout
    # A picture of the progress, redrawn every generation.
    assert (tmp_path / "progress.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Drawn without warnings, also while the second system's database has no generation yet.
    assert "Warning" not in result.stderr


def test_kill_9_then_resume_gives_the_uninterrupted_database(tmp_path):
    config = tmp_path / "eight.json"
    config.write_text(json.dumps({"generations": 8}))
    args = [*MICRO, "--system", "lamarckian", "--config", str(config), "--workers", "1", "--no-export"]
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0

    killed = tmp_path / "killed"
    process = subprocess.Popen(
        [sys.executable, "-m", "sim.evolve", *args, "--out", str(killed)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    db_path = killed / "flat_2-lamarckian.sqlite"
    deadline = time.monotonic() + 120
    last = -1
    while time.monotonic() < deadline and process.poll() is None:
        if db_path.exists():
            try:
                connection = sqlite3.connect(db_path, timeout=1)
                row = connection.execute("SELECT last_generation FROM runs").fetchone()
                connection.close()
                last = -1 if row is None else row[0]
            except sqlite3.OperationalError:
                pass
        if last >= 1:
            break
        time.sleep(0.01)
    time.sleep(0.15)  # somewhere inside a later generation
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert process.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    partial = content(db_path)
    last = partial["runs"][0][6]
    assert 1 <= last < 7
    # Whole generations only: mu population rows per committed generation.
    assert len(partial["population"]) == 4 * (last + 1)

    assert main([*args, "--out", str(killed), "--resume"]) == 0
    assert content(db_path) == content(tmp_path / "whole" / "flat_2-lamarckian.sqlite")
    # Resuming with another seed would mix two experiments in one file: refused.
    assert main([*args, "--seed", "6", "--out", str(killed), "--resume"]) == 2


def test_dask_local_cluster_gives_the_same_database(tmp_path):
    pytest.importorskip("distributed")
    args = [*MICRO, "--system", "darwinian", "--no-export"]
    assert main([*args, "--workers", "1", "--out", str(tmp_path / "local")]) == 0
    assert main([*args, "--executor", "dask", "--workers", "2", "--out", str(tmp_path / "dask")]) == 0
    name = "flat_2-darwinian.sqlite"
    assert content(tmp_path / "dask" / name) == content(tmp_path / "local" / name)


def _one_line_error(result: subprocess.CompletedProcess, *needles: str) -> None:
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for needle in needles:
        assert needle in lines[0]


def test_bad_input_gives_one_line_and_exit_code_2(tmp_path, capsys):
    _one_line_error(cli("--preset", "huge"), "--preset", "huge")
    _one_line_error(cli("--frobnicate"), "--frobnicate")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    _one_line_error(cli("--config", str(bad)), str(bad), "line 1")
    unknown = tmp_path / "unknown.json"
    unknown.write_text('{"mu": 3}')
    _one_line_error(cli("--config", str(unknown)), str(unknown), "mu", "unknown field")
    _one_line_error(cli("--config", str(tmp_path / "absent.json")), "absent.json")
    _one_line_error(cli("--scheduler", "tcp://localhost:1"), "--scheduler")
    (tmp_path / "a-file").write_text("")
    _one_line_error(cli("--out", str(tmp_path / "a-file" / "out")), "--out", "a-file")

    existing = tmp_path / "out"
    existing.mkdir()
    (existing / "flat_2-lamarckian.sqlite").write_bytes(b"")
    _one_line_error(cli(*MICRO, "--out", str(existing)), "flat_2-lamarckian.sqlite", "--resume")
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "flat_2-lamarckian.sqlite").write_bytes(os.urandom(4096))
    _one_line_error(
        cli(*MICRO, "--system", "lamarckian", "--out", str(corrupt), "--resume"), "not an experiment database"
    )


def test_a_toml_config_overrides_preset_fields(tmp_path):
    path = tmp_path / "override.toml"
    path.write_text("generations = 5\nevaluation_duration_s = 2.0\n[learning]\niterations = 3\n")
    config = load_config("micro", path)
    assert (config.generations, config.evaluation_duration_s, config.learning.iterations) == (5, 2.0, 3)
    assert config.population_size == PRESETS["micro"].population_size
    path.write_text("generations = [")
    with pytest.raises(ValueError, match="expected valid TOML"):
        load_config("micro", path)


def test_a_database_without_recorded_physics_resumes_with_the_settings_it_was_made_with(tmp_path, monkeypatch):
    """Databases made before the config recorded its physics were made with LEGACY_PHYSICS;
    a resume must continue with those, not with today's default."""
    import sim.evolve

    legacy = tmp_path / "legacy.json"
    legacy.write_text(json.dumps({"physics": dataclasses.asdict(LEGACY_PHYSICS)}))
    args = [*MICRO, "--system", "lamarckian", "--workers", "1", "--no-export"]
    assert main([*args, "--config", str(legacy), "--no-plot", "--out", str(tmp_path / "whole")]) == 0

    plots = []

    def interrupt_after_generation_1(databases, path):
        plots.append(path)
        if len(plots) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(sim.evolve, "plot_progress", interrupt_after_generation_1)
    old = tmp_path / "old"
    assert main([*args, "--config", str(legacy), "--out", str(old)]) == 130
    monkeypatch.undo()
    # Written as the code before the physics field wrote it: configs without "physics".
    path = old / "flat_2-lamarckian.sqlite"
    connection = sqlite3.connect(path)
    (config_json,) = connection.execute("SELECT config FROM runs").fetchone()
    stripped = json.loads(config_json)
    del stripped["physics"]
    connection.execute("UPDATE runs SET config = ?", (json.dumps(stripped, sort_keys=True),))
    meta = json.loads(connection.execute("SELECT value FROM metadata WHERE key = 'config'").fetchone()[0])
    del meta["physics"]
    connection.execute("UPDATE metadata SET value = ? WHERE key = 'config'", (json.dumps(meta),))
    connection.commit()
    connection.close()
    assert content(path)["runs"][0][6] == 1  # interrupted after generation 1 of 4

    # Today's default differs from the legacy settings (made explicit, whatever the default is).
    changed = dataclasses.replace(PRESETS["micro"], physics=dataclasses.replace(LEGACY_PHYSICS, timestep_s=0.0025))
    monkeypatch.setitem(sim.evolve.PRESETS, "micro", changed)
    assert main([*args, "--no-plot", "--out", str(old), "--resume"]) == 0
    resumed, whole = content(path), content(tmp_path / "whole" / "flat_2-lamarckian.sqlite")
    strip_config = lambda tables: {**tables, "runs": [r[:4] + r[5:] for r in tables["runs"]]}  # noqa: E731
    assert strip_config(resumed) == strip_config(whole)
    # A --config naming other physics than the database's is refused, in one line.
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"physics": {"timestep_s": 0.005}}))
    assert main([*args, "--config", str(other), "--no-plot", "--out", str(old), "--resume"]) == 2


def test_physics_in_a_config_file(tmp_path):
    path = tmp_path / "physics.toml"
    path.write_text('[physics]\ntimestep_s = 0.0025\nfriction = [0.8, 0.005, 0.0001]\nsolver = "cg"\n')
    config = load_config("micro", path)
    assert config.physics == dataclasses.replace(
        PRESETS["micro"].physics, timestep_s=0.0025, friction=(0.8, 0.005, 0.0001), solver="cg"
    )
    path.write_text('[physics]\nsolver = "gauss"\n')
    with pytest.raises(ConfigError, match="physics.solver"):
        load_config("micro", path)


def test_recorded_physics_fills_what_a_stored_config_lacks_with_the_legacy_settings():
    from sim.evolution import recorded_physics

    assert recorded_physics({"preset": "paper"}) == LEGACY_PHYSICS
    # Physics written before a field existed: that field has its legacy value, not today's default.
    stored = {"physics": {"timestep_s": 0.002, "integrator": "implicitfast"}}
    assert recorded_physics(stored) == dataclasses.replace(LEGACY_PHYSICS, timestep_s=0.002)
    assert recorded_physics({"physics": dataclasses.asdict(PRESETS["paper"].physics)}) == PRESETS["paper"].physics


def test_the_flat_timestep_takes_a_number_or_null(tmp_path):
    path = tmp_path / "physics.json"
    path.write_text(json.dumps({"physics": {"flat_timestep_s": None}}))
    assert load_config("micro", path).physics.flat_timestep_s is None
    path.write_text(json.dumps({"physics": {"flat_timestep_s": 0.002}}))
    assert load_config("micro", path).physics.flat_timestep_s == 0.002
    path.write_text(json.dumps({"physics": {"flat_timestep_s": "fast"}}))
    with pytest.raises(ConfigError, match="flat_timestep_s: expected a number or null"):
        load_config("micro", path)


def test_the_run_ends_by_saying_where_its_results_are_and_how_to_see_them(tmp_path, capsys):
    from sim.evolve import main as evolve_main

    out = tmp_path / "r"
    args = ["--preset", "micro", "--env", "flat_0", "--system", "lamarckian", "--no-plot", "--workers", "1"]
    assert evolve_main([*args, "--out", str(out)]) == 0
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"results in {out}/" in last and f"python -m sim.report {out}" in last and "best/*.robot.json" in last
