"""Atomic file writes: a crash, a full disk or Ctrl-C leaves the old file or the new one, never half.

Every writer in the toolkit goes through here. The bytes go to a temporary file with a unique name
in the destination's folder (so two processes never share one, and ``os.replace`` stays on one
file system), are flushed to disk with ``fsync``, and the temporary file then replaces the
destination in one step. On any error the temporary file is removed and the destination is as
it was. New files get the usual ``0o666 & ~umask`` mode. Standard library only (runs on the Pi).
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "atomic_path",
    "publish",
    "temporary_sibling",
    "write_bytes_atomic",
    "write_json_atomic",
    "write_text_atomic",
]


def temporary_sibling(path: str | Path) -> Path:
    """A fresh, hidden name next to ``path`` that keeps its suffix (writers pick formats by suffix)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.{os.getpid()}-{secrets.token_hex(4)}.part{path.suffix}")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(folder: Path) -> None:
    # Makes the rename itself durable; not every platform can open a folder, which is fine.
    with contextlib.suppress(OSError):
        _fsync(folder)


def publish(tmp: str | Path, path: str | Path) -> None:
    """Flush the finished temporary file ``tmp`` to disk and put it in place of ``path`` in one
    step (for writers that stream into a file over time, such as a video encoder)."""
    _fsync(Path(tmp))
    os.replace(tmp, path)
    _fsync_folder(Path(path).parent)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write to; on success it replaces ``path``, on error it is removed.

    For writers that want a file name rather than bytes (``savefig``, a video encoder)::

        with atomic_path(out / "fitness.png") as tmp:
            fig.savefig(tmp)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    try:
        yield tmp
        publish(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | Path, payload: bytes) -> None:
    """Write ``payload`` to ``path`` atomically (the folder is created if missing)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_folder(path.parent)


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` as UTF-8 to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | Path, data: Any, *, indent: int | None = 2) -> None:
    """Write ``data`` as strict JSON (no NaN or infinity) with a final newline to ``path`` atomically."""
    write_text_atomic(path, json.dumps(data, indent=indent, allow_nan=False) + "\n")
