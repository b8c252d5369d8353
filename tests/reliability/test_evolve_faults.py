"""sim.evolve under real faults: a full disk, a read-only folder, two writers, kill -9.

The promises (docs/reliability.md): every committed generation survives any fault, the command
ends with one line (and the resume hint where resuming makes sense), a second writer is refused
up front, no worker outlives a killed driver, and resuming ends with exactly the database an
uninterrupted run writes.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from tests.reliability.faults import ROOT, alive, descendants, in_mount_namespace, one_line, python_command, wait_until
from tests.sim.test_evolve_cli import content

MICRO = ["--preset", "micro", "--env", "flat_2", "--seed", "5", "--system", "lamarckian", "--no-export", "--no-plot"]
DB = "flat_2-lamarckian.sqlite"


@pytest.fixture(scope="module")
def six(tmp_path_factory) -> tuple[list[str], Path]:
    """Options of a 6-generation micro run and the database of that run uninterrupted."""
    folder = tmp_path_factory.mktemp("six")
    config = folder / "six.json"
    config.write_text(json.dumps({"generations": 6}))
    args = [*MICRO, "--config", str(config), "--workers", "1"]
    result = evolve(*args, "--out", folder / "whole")
    assert result.returncode == 0, result.stderr
    return args, folder / "whole" / DB


def evolve(*args, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sim.evolve", *map(str, args)], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def _integrity(path: Path) -> str:
    connection = sqlite3.connect(path)
    try:
        return connection.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        connection.close()


def test_full_disk_stops_cleanly_and_resume_gives_the_uninterrupted_database(six, tmp_path):
    args, whole = six
    small, copy = tmp_path / "small", tmp_path / "copy"
    small.mkdir()
    # About three generations fit in 900 kB (a micro generation is about 280 kB).
    script = (
        f"mount -t tmpfs -o size=900k tmpfs {small} && "
        f"{python_command('-m', 'sim.evolve', *args, '--out', small / 'out')} 2> {tmp_path / 'err'}; "
        f"echo $? > {tmp_path / 'rc'}; cp -a {small / 'out'} {copy}"
    )
    done = in_mount_namespace(script)
    assert done.returncode == 0, done.stderr
    err = (tmp_path / "err").read_text()
    assert (tmp_path / "rc").read_text().strip() == "1", err
    line = err.strip().splitlines()[-1]
    assert "Traceback" not in err and "--resume" in line and "No space left" in line or "full" in line, err
    assert _integrity(copy / DB) == "ok"
    partial = content(copy / DB)
    last = partial["runs"][0][6]
    assert 0 <= last < 5 and len(partial["population"]) == 4 * (last + 1)  # whole generations only

    result = evolve(*args, "--out", copy, "--resume")
    assert result.returncode == 0, result.stderr
    assert content(copy / DB) == content(whole)


def test_a_database_at_its_size_limit_stops_cleanly_everywhere(six, tmp_path, monkeypatch, capsys):
    # Where no small file system can be mounted: SQLite's own size limit gives the same
    # SQLITE_FULL error through the same code path.
    from sim import evolve as evolve_module
    from sim.evolution import storage

    args, whole = six
    connect = storage.connect

    def limited(path, **kwargs):
        connection = connect(path, **kwargs)
        connection.execute("PRAGMA max_page_count = 250")  # 1 MB of 4 kB pages
        return connection

    monkeypatch.setattr(storage, "connect", limited)
    out = tmp_path / "out"
    assert evolve_module.main([*args, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "database or disk is full" in err and "--resume" in err
    monkeypatch.setattr(storage, "connect", connect)
    assert _integrity(out / DB) == "ok"
    assert 0 <= content(out / DB)["runs"][0][6] < 5
    assert evolve_module.main([*args, "--out", str(out), "--resume"]) == 0
    assert content(out / DB) == content(whole)


def test_a_full_disk_before_the_first_generation_leaves_no_database(tmp_path):
    small = tmp_path / "small"
    small.mkdir()
    script = (
        f"mount -t tmpfs -o size=100k tmpfs {small} && "
        f"{python_command('-m', 'sim.evolve', *MICRO, '--workers', '1', '--out', small / 'out')} 2> {tmp_path / 'err'}; "
        f"echo $? > {tmp_path / 'rc'}; ls -A {small / 'out'} > {tmp_path / 'left'}"
    )
    assert in_mount_namespace(script).returncode == 0
    err = (tmp_path / "err").read_text()
    assert (tmp_path / "rc").read_text().strip() == "1", err
    assert "Traceback" not in err
    assert DB not in (tmp_path / "left").read_text().split()  # the next command is not told to --resume


def test_a_database_killed_before_its_schema_committed_is_started_by_resume(six, tmp_path):
    # A kill -9 between SQLite creating the file and the schema's transaction leaves a database
    # with no table (seen in CI: the kill of the test below landed there). --resume starts it.
    args, whole = six
    (tmp_path / "out").mkdir()
    empty = sqlite3.connect(tmp_path / "out" / DB)
    empty.execute("PRAGMA journal_mode=WAL")
    empty.close()
    result = evolve(*args, "--out", tmp_path / "out", "--resume")
    assert result.returncode == 0, result.stderr
    assert content(tmp_path / "out" / DB) == content(whole)
    # Without --resume it is still refused: the command does not touch a file it was not told to.
    (tmp_path / "other").mkdir()
    sqlite3.connect(tmp_path / "other" / DB).close()
    refused = evolve(*args, "--out", tmp_path / "other")
    assert refused.returncode == 2 and "pass --resume" in one_line(refused.stderr)


def test_a_read_only_out_is_one_line_before_any_work(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    script = (
        f"mount -t tmpfs -o ro,size=64k tmpfs {ro} && "
        f"{python_command('-m', 'sim.evolve', *MICRO, '--workers', '1', '--out', ro / 'out')}"
    )
    result = in_mount_namespace(script)
    assert result.returncode == 2
    line = one_line(result.stderr)
    assert "--out" in line and str(ro / "out") in line and "not writable" in line


def test_a_second_writer_is_refused_and_no_worker_outlives_a_kill_9(six, tmp_path):
    args, whole = six
    args = [a if a != "1" or i == 0 or args[i - 1] != "--workers" else "2" for i, a in enumerate(args)]
    out = tmp_path / "out"
    first = subprocess.Popen(
        [sys.executable, "-m", "sim.evolve", *args, "--out", str(out)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        # Wait for the pool: two workers (and the resource tracker) below the driver.
        assert wait_until(lambda: len(descendants(first.pid)) >= 3, timeout=120), first.stderr
        second = evolve(*args, "--out", out, "--resume")
        assert second.returncode == 2
        line = one_line(second.stderr)
        assert "another sim.evolve" in line and f"process {first.pid}" in line and str(out) in line
        children = descendants(first.pid)
    finally:
        os.kill(first.pid, signal.SIGKILL)
        first.wait()
    assert wait_until(lambda: not any(alive(p) for p in children), timeout=30), [p for p in children if alive(p)]

    # The lock died with the driver: the resume runs and ends as if nothing had happened.
    result = evolve(*args, "--out", out, "--resume")
    assert result.returncode == 0, result.stderr
    assert content(out / DB) == content(whole)
