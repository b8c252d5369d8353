"""shared_cpg.outputs: what a tool may write, replace or delete in an output folder, and the writer lock."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared_cpg.outputs import (
    MARKER,
    LockedError,
    OutputError,
    OutputFolder,
    check_new_folder,
    read_marker,
    staging_folder,
    writer_lock,
)

ROOT = Path(__file__).resolve().parents[2]


def test_a_new_folder_is_built_aside_and_published_with_its_marker(tmp_path):
    out = tmp_path / "a" / "report"
    with staging_folder(out, tool="t") as tmp:
        assert tmp.parent == out.parent and tmp != out
        (tmp / "x.csv").write_text("1")
        (tmp / "sub").mkdir()
        (tmp / "sub" / "y.png").write_bytes(b"p")
        assert not out.exists()
    assert (out / "x.csv").read_text() == "1"
    assert read_marker(out) == {"tool": "t", "files": ["sub/y.png", "x.csv"]}
    assert sorted(p.name for p in out.parent.iterdir()) == ["report"]


def test_a_failed_build_leaves_the_earlier_output_and_no_temporary_folder(tmp_path):
    out = tmp_path / "report"
    with staging_folder(out, tool="t") as tmp:
        (tmp / "old.txt").write_text("old")
    with pytest.raises(RuntimeError), staging_folder(out, tool="t") as tmp:
        (tmp / "new.txt").write_text("new")
        raise RuntimeError("boom")
    assert (out / "old.txt").read_text() == "old" and not (out / "new.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_only_the_tools_own_earlier_output_is_replaced(tmp_path):
    out = tmp_path / "report"
    with staging_folder(out, tool="t") as tmp:
        (tmp / "a").write_text("1")
    with staging_folder(out, tool="t") as tmp:
        (tmp / "b").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "b"]
    with pytest.raises(OutputError, match="did not write"):
        check_new_folder(out, tool="other")  # another tool's folder
    (out / "mine.txt").write_text("keep")
    with pytest.raises(OutputError, match=r"mine\.txt"), staging_folder(out, tool="t"):
        pass
    assert (out / "mine.txt").read_text() == "keep" and (out / "b").read_text() == "2"


@pytest.mark.parametrize("setup", ["file", "foreign", "empty", "absent"])
def test_check_new_folder(tmp_path, setup):
    out = tmp_path / "out"
    if setup == "file":
        out.write_text("x")
    elif setup == "foreign":
        out.mkdir()
        (out / "results.sqlite").write_bytes(b"")
    elif setup == "empty":
        out.mkdir()
    if setup in ("file", "foreign"):
        with pytest.raises(OutputError) as error:
            check_new_folder(out, tool="t", option="--out")
        assert str(error.value).startswith(f"--out {out}: ") and "\n" not in str(error.value)
    else:
        assert check_new_folder(out, tool="t") == out


def test_a_path_under_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match="is a file"):
        check_new_folder(tmp_path / "f" / "out", tool="t")
    with pytest.raises(OutputError, match="is a file"):
        OutputFolder(tmp_path / "f", tool="t").create()


def test_output_folder_writes_only_free_names_or_its_own(tmp_path):
    folder = OutputFolder(tmp_path, tool="t")
    folder.create()
    (tmp_path / "theirs.png").write_text("x")
    assert folder.may_write("new.png") and not folder.may_write("theirs.png")
    with pytest.raises(OutputError, match=r"theirs\.png exists"):
        folder.check_writable(["new.png", "theirs.png"])
    (tmp_path / "new.png").write_text("y")
    folder.record(["new.png"])
    assert folder.may_write("new.png")
    assert not OutputFolder(tmp_path, tool="other").may_write("new.png")


HOLD = """
import sys, time
from shared_cpg.outputs import writer_lock
with writer_lock(sys.argv[1], tool="t"):
    print("locked", flush=True)
    time.sleep(60)
"""


def _holder(folder: Path) -> subprocess.Popen:
    process = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder)], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )  # fmt: skip
    assert process.stdout.readline().strip() == "locked"
    return process


def test_a_second_writer_is_refused_and_a_killed_one_leaves_no_stale_lock(tmp_path):
    holder = _holder(tmp_path)
    try:
        with pytest.raises(LockedError) as error, writer_lock(tmp_path, tool="t"):
            pass
        assert f"process {holder.pid}" in str(error.value) and "\n" not in str(error.value)
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    deadline = time.monotonic() + 10
    while True:  # the kernel drops the lock with the process: no stale lock file to clean up
        try:
            with writer_lock(tmp_path, tool="t"):
                break
        except LockedError:
            assert time.monotonic() < deadline
            time.sleep(0.05)
