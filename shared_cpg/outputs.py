"""Output folders: the one place that decides what a command may write, replace or delete.

The promise (``docs/reliability.md``): no command deletes or overwrites anything it did not
create. Every command that writes a folder goes through this module:

* A folder a tool writes holds a marker, ``.lamarck-output.json``, naming the tool and listing
  the files it wrote there (relative paths). Only files on that list are ever replaced or
  removed; a file that is not on it is never touched.
* :func:`check_new_folder` is the up-front check for a folder that a tool fills as a whole (a
  report, a tracked run): it must be absent, empty, or a folder the same tool wrote before and
  that holds nothing else. Anything else is refused with one line, before any work is done.
* :func:`publish_folder` moves a folder built in a temporary place (see :func:`staging_folder`)
  into the output path: a previous output of the same tool is swapped out and removed, a
  folder with anything else in it is refused.
* :class:`OutputFolder` is for a folder that a tool adds to over time (``sim.evolve``'s
  results): it may hold other files; the tool writes only names that are absent or on its list.
* :func:`writer_lock` is the one writer lock: an OS-level ``flock`` on ``.lamarck-lock`` in the
  folder, so a second writer is refused up front and a killed writer (``kill -9``) leaves no
  stale lock (the kernel drops the lock with the process).

Standard library only (the firmware writes its logs through it on the Pi).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .files import write_json_atomic

MARKER = ".lamarck-output.json"
LOCK = ".lamarck-lock"
_OWN = (MARKER, LOCK)

try:  # POSIX (Linux, macOS); elsewhere writer_lock is a no-op
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]


class OutputError(ValueError):
    """An output path that cannot be used; ``str()`` is one line ``<option> <path>: <what>``."""


def _where(path: Path, option: str | None) -> str:
    return f"{option} {path}" if option else str(path)


def describe_os_error(error: OSError) -> str:
    """A short reason for an OSError ("No space left on device")."""
    return error.strerror or type(error).__name__


def read_marker(folder: Path) -> dict | None:
    """The marker of ``folder`` (``{"tool": ..., "files": [...]}``), or None if it has none."""
    try:
        data = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("tool"), str) or not isinstance(data.get("files"), list):
        return None
    return {"tool": data["tool"], "files": [f for f in data["files"] if isinstance(f, str)]}


def write_marker(folder: Path, tool: str, files: Iterable[str]) -> None:
    """Write (atomically) the marker saying that ``tool`` wrote ``files`` in ``folder``."""
    folder = Path(folder)
    names = sorted({str(f) for f in files} - set(_OWN))
    write_json_atomic(folder / MARKER, {"tool": tool, "files": names}, indent=1)


def _contents(folder: Path) -> list[str]:
    """Every file and symlink under ``folder``, relative, with '/' separators."""
    found = []
    for root, dirs, files in os.walk(folder):
        for name in files + [d for d in dirs if os.path.islink(os.path.join(root, d))]:
            found.append(Path(os.path.relpath(os.path.join(root, name), folder)).as_posix())
    return sorted(found)


def _foreign(folder: Path, tool: str) -> list[str]:
    """Files in ``folder`` that ``tool`` did not write (per the marker); all of them if no marker."""
    marker = read_marker(folder)
    # Another tool's marker or lock deeper down is foreign too, but named last: the message names a real file.
    present = sorted((f for f in _contents(folder) if f not in _OWN), key=lambda f: (Path(f).name in _OWN, f))
    if marker is None or marker["tool"] != tool:
        return present
    own = set(marker["files"])
    return [f for f in present if f not in own]


def _check_parent_writable(path: Path, option: str | None) -> None:
    """The nearest existing ancestor of ``path`` is a folder we can create entries in."""
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(f"{_where(path, option)}: {ancestor} is a file, expected a folder that can be created")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputError(f"{_where(path, option)}: {ancestor} is not writable")


def check_new_folder(path: str | Path, *, tool: str, option: str | None = "--out") -> Path:
    """Check that ``tool`` may fill ``path`` as a whole; raise :class:`OutputError` if not.

    Accepted: a path that does not exist yet (and can be created), an empty folder, or a folder
    that ``tool`` wrote before holding only what it wrote (it will be replaced). Refused: a file,
    a folder holding anything else, a folder that cannot be written.
    """
    path = Path(path)
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            raise OutputError(f"{_where(path, option)}: is a file, expected a folder")
        foreign = _foreign(path, tool)
        if foreign:
            example = foreign[0]
            more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
            raise OutputError(
                f"{_where(path, option)}: holds files that {tool} did not write ({example}{more}); "
                "choose a new or empty folder"
            )
        if not os.access(path, os.W_OK | os.X_OK) or not os.access(path.parent, os.W_OK | os.X_OK):
            raise OutputError(f"{_where(path, option)}: is not writable")
    else:
        _check_parent_writable(path, option)
    return path


@contextlib.contextmanager
def staging_folder(path: str | Path, *, tool: str, option: str | None = "--out") -> Iterator[Path]:
    """A temporary folder beside ``path`` to build the output in; published into ``path`` when
    the block ends without an error, removed (with everything in it) when it fails.

    Raises:
        OutputError: ``path`` cannot be used (:func:`check_new_folder`), or the disk refused.
    """
    path = check_new_folder(path, tool=tool, option=option)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}-", dir=path.parent))
    except OSError as error:
        raise OutputError(f"{_where(path, option)}: cannot be written ({describe_os_error(error)})") from None
    try:
        yield tmp
        publish_folder(tmp, path, tool=tool, option=option)
    except OSError as error:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"{_where(path, option)}: cannot be written ({describe_os_error(error)})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def publish_folder(built: Path, path: Path, *, tool: str, option: str | None = "--out") -> None:
    """Move the folder ``built`` (beside ``path``) into ``path`` with ``tool``'s marker.

    A previous output of ``tool`` at ``path`` holding only its own files is swapped out and then
    removed; a folder holding anything else is refused (checked again here: the folder may have
    changed since the up-front check).
    """
    built, path = Path(built), Path(path)
    write_marker(built, tool, _contents(built))
    check_new_folder(path, tool=tool, option=option)
    old = None
    if path.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{path.name}-old-", dir=path.parent))
        os.replace(path, old / "previous")
    try:
        os.replace(built, path)
    except BaseException:
        if old is not None:
            os.replace(old / "previous", path)
            old.rmdir()
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


class OutputFolder:
    """A folder a tool adds to over time; it may hold other files, which are never touched.

    :meth:`may_write` says whether a name is free or the tool's own; :meth:`record` adds names
    to the marker after they were written.
    """

    def __init__(self, path: str | Path, *, tool: str, option: str | None = "--out"):
        self.path = Path(path)
        self.tool = tool
        self.option = option

    def create(self) -> None:
        """Create the folder (and parents); raise :class:`OutputError` if that is impossible."""
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"{_where(self.path, self.option)}: is a file, expected a folder")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise OutputError(
                f"{_where(self.path, self.option)}: expected a folder that can be created ({describe_os_error(error)})"
            ) from None
        if not os.access(self.path, os.W_OK | os.X_OK):
            raise OutputError(f"{_where(self.path, self.option)}: is not writable")

    def owned(self) -> set[str]:
        marker = read_marker(self.path)
        return set(marker["files"]) if marker and marker["tool"] == self.tool else set()

    def may_write(self, name: str) -> bool:
        """True if ``name`` (relative) does not exist or was written by this tool."""
        target = self.path / name
        return not (target.exists() or target.is_symlink()) or Path(name).as_posix() in self.owned()

    def check_writable(self, names: Iterable[str]) -> None:
        """Raise :class:`OutputError` for the first name that exists and is not this tool's."""
        for name in names:
            if not self.may_write(name):
                raise OutputError(
                    f"{_where(self.path, self.option)}: {name} exists and was not written by {self.tool}; "
                    "move it away or choose another folder"
                )

    def record(self, names: Iterable[str]) -> None:
        """Add ``names`` (relative to the folder) to this tool's marker."""
        names = {Path(n).as_posix() for n in names}
        owned = self.owned()
        if not names - owned and (self.path / MARKER).exists():
            return
        write_marker(self.path, self.tool, owned | names)


class LockedError(OutputError):
    """Another live process holds the folder's writer lock."""


@contextlib.contextmanager
def writer_lock(folder: str | Path, *, tool: str, option: str | None = "--out") -> Iterator[None]:
    """Hold the one writer lock of ``folder`` for the block; refuse at once if another process has it.

    The lock is ``flock(LOCK_EX | LOCK_NB)`` on ``folder/.lamarck-lock``: the kernel releases it
    when the holder exits in any way, so a ``kill -9`` never leaves a stale lock behind.

    Raises:
        LockedError: another process writes into ``folder`` now.
    """
    folder = Path(folder)
    if fcntl is None:  # pragma: no cover
        yield
        return
    try:
        fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as error:
        raise OutputError(f"{_where(folder, option)}: cannot be written ({describe_os_error(error)})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                holder = ""
                with contextlib.suppress(OSError, ValueError):
                    pid = int(os.pread(fd, 32, 0).decode().strip() or 0)
                    holder = f" (process {pid})" if pid else ""
                raise LockedError(
                    f"{_where(folder, option)}: another {tool}{holder} is writing into this folder; "
                    "wait for it to finish or choose another folder"
                ) from None
            raise
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


# --- single output files -------------------------------------------------------------------------


def json_of_format(fmt: str):
    """A test for :func:`check_output_file`: the file is a JSON document with ``"format": fmt``."""

    def test(path: Path) -> bool:
        try:
            with open(path, "rb") as f:
                data = json.loads(f.read(4_000_000))
        except (OSError, ValueError, RecursionError):
            return False
        return isinstance(data, dict) and data.get("format") == fmt

    return test


def starts_with(*magics: bytes, offset: int = 0):
    """A test for :func:`check_output_file`: the file's bytes at ``offset`` start with one of ``magics``."""

    def test(path: Path) -> bool:
        try:
            with open(path, "rb") as f:
                f.seek(offset)
                head = f.read(max(len(m) for m in magics))
        except OSError:
            return False
        return any(head.startswith(m) for m in magics)

    return test


def check_output_file(path: str | Path, *, kind: str, is_own, option: str | None = "--out") -> Path:
    """A file a command is about to write: absent, or a file of the same kind (``is_own(path)``,
    e.g. an earlier calibration), which it replaces. A file of any other kind (a robot file
    named as a calibration's ``--out``, say) is refused with one line.

    Raises:
        OutputError: the path is a folder, or an existing file of another kind.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{_where(path, option)}: is a folder, expected a file")
    if (path.exists() or path.is_symlink()) and not is_own(path):
        raise OutputError(
            f"{_where(path, option)}: exists and is not {kind}; it is never overwritten (choose another name)"
        )
    return path
