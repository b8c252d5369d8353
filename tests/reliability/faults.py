"""Real faults for the reliability tests: small and read-only file systems, process trees.

A full disk and a read-only folder are real file systems (tmpfs) mounted in a private mount
namespace (``unshare -m`` as root, ``unshare -Urm`` otherwise), so nothing leaks to the
machine and nothing needs unmounting; where namespaces are not allowed the test is skipped with
the reason. Process trees are read from ``/proc`` (Linux).
"""

from __future__ import annotations

import functools
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@functools.cache
def _unshare_prefix() -> tuple[str, ...] | None:
    unshare = shutil.which("unshare")
    if unshare is None or not sys.platform.startswith("linux"):
        return None
    for prefix in ((unshare, "-m"), (unshare, "-Urm")) if os.geteuid() == 0 else ((unshare, "-Urm"),):
        probe = subprocess.run(
            [*prefix, "sh", "-c", "d=$(mktemp -d) && mount -t tmpfs -o size=64k tmpfs $d && umount $d && rmdir $d"],
            capture_output=True,
            timeout=30,
        )
        if probe.returncode == 0:
            return prefix
    return None


def in_mount_namespace(script: str, *, timeout: float = 300, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run a ``sh`` script in a private mount namespace where it may ``mount -t tmpfs``."""
    prefix = _unshare_prefix()
    if prefix is None:
        pytest.skip("no private mount namespace here (unshare -m / -Urm refused): cannot mount a small file system")
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run(
        [*prefix, "sh", "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=full_env
    )


def python_command(*args: str | Path) -> str:
    """A shell-quoted ``python -m ...`` line with this interpreter."""
    return shlex.join([sys.executable, *map(str, args)])


def descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (from /proc)."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        parents.setdefault(ppid, []).append(int(entry.name))
    found, todo = set(), [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_until(condition, *, timeout: float, step: float = 0.05) -> bool:
    """Poll ``condition()`` until it is true or ``timeout`` seconds passed; returns its last value."""
    deadline = time.monotonic() + timeout
    while True:
        if condition():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(step)


def one_line(stderr: str) -> str:
    """The single line of ``stderr`` (asserts there is exactly one and no traceback)."""
    lines = [line for line in stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]
