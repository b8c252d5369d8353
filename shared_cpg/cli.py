"""The argument parser every command of the toolkit uses: a bad option is one line, exit code 2.

``argparse`` prints the whole usage before its error; on a terminal full of progress output the
one line that matters gets lost. :class:`OneLineParser` prints ``PROG: error: MESSAGE (see --help)``
and exits with :data:`USAGE_ERROR`. The argparse types below (:func:`integer`, :func:`number`,
:func:`seed`, :func:`workers`, :func:`existing_file`, :func:`output_path`, ...) are the one way
every command checks the numbers and paths it is given, before any work. Standard library only
(this package runs on the Pi).
"""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

__all__ = [
    "SEED_MAX",
    "USAGE_ERROR",
    "OneLineParser",
    "Range",
    "check_number",
    "existing_file",
    "existing_folder",
    "integer",
    "max_workers",
    "number",
    "output_file",
    "output_path",
    "seed",
    "workers",
]

USAGE_ERROR = 2
"""Exit code of every command for bad input (a bad option, or a file that fails validation)."""


class OneLineParser(argparse.ArgumentParser):
    """``argparse`` that reports a bad or unknown option as one line (no usage dump), exit code 2.

    The description and epilog keep their line breaks unless a ``formatter_class`` is given, so a
    list of examples stays readable.
    """

    def __init__(
        self, *args, hints: dict[str, str] | None = None, removed: dict[str, str] | None = None, **kwargs
    ) -> None:
        """``hints``: per required option, what it expects, said when it is missing (a command that
        makes its file, say) instead of argparse's bare list. ``removed``: options of an earlier
        release, each with what replaced it, said when one is given."""
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)
        self.hints, self.removed = dict(hints or {}), dict(removed or {})

    def error(self, message: str) -> NoReturn:
        missing = message.removeprefix("the following arguments are required: ")
        if missing != message:
            for option in missing.split(", "):
                if option in self.hints:
                    message = f"{option}: expected {self.hints[option]}"
                    break
        unknown = message.removeprefix("unrecognized arguments: ")
        if unknown != message:
            for word in unknown.split():
                option = word.split("=", 1)[0]
                if option in self.removed:
                    message = f"{option} was removed: {self.removed[option]}"
                    break
        self.exit(USAGE_ERROR, f"{self.prog}: error: {message} (see --help)\n")


# --- numbers and paths from the command line ---------------------------------------------------
#
# Every number a user gives has a range, checked by argparse before any work or any file (the
# message is argparse's one line: ``PROG: error: argument --workers: expected ...``). The same
# ranges check configuration files (:func:`check_number`).

#: Seeds are non-negative and fit in 63 bits (what every generator here accepts unchanged).
SEED_MAX = 2**63 - 1


def max_workers() -> int:
    """The largest worker count accepted: 4 per CPU core (a pool that size is already slower)."""
    return 4 * (os.cpu_count() or 1)


def _shown(value: object) -> str:
    """A value as an error message quotes it, cut short (a 400-digit number stays readable)."""
    text = repr(value) if not isinstance(value, int) else str(value) if value.bit_length() < 200 else ""
    if not text:
        return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    return text if len(text) <= 40 else text[:37] + "..."


@dataclass(frozen=True)
class Range:
    """A closed or open interval of finite numbers; ``integer`` asks for a whole number."""

    low: float | None = None
    high: float | None = None
    integer: bool = False
    low_open: bool = False
    high_open: bool = False

    def _show(self, bound: float) -> str:
        return str(int(bound)) if self.integer else f"{bound:g}"

    def describe(self) -> str:
        kind = "an integer" if self.integer else "a finite number"
        if self.low is not None and self.high is not None and not (self.low_open or self.high_open):
            return f"{kind} from {self._show(self.low)} to {self._show(self.high)}"
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self._show(self.low)}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self._show(self.high)}")
        return kind + (" " + " and ".join(parts) if parts else "")

    def problem(self, value: object) -> str | None:
        """None if ``value`` is in the range, else what was expected and what came."""
        is_int = isinstance(value, int) and not isinstance(value, bool)
        ok = is_int or (not self.integer and isinstance(value, float) and math.isfinite(value))
        if ok and self.low is not None:
            ok = value > self.low if self.low_open else value >= self.low  # type: ignore[operator]
        if ok and self.high is not None:
            ok = value < self.high if self.high_open else value <= self.high  # type: ignore[operator]
        return None if ok else f"expected {self.describe()}, got {_shown(value)}"

    def parse(self, text: str) -> int | float:
        """``text`` as a number in this range; raise ``argparse.ArgumentTypeError`` if it is not."""
        try:
            value: int | float = int(text, 10) if self.integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {_shown(text)}") from None
        problem = self.problem(value)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return value

    def __call__(self, text: str) -> int | float:  # argparse ``type=``
        return self.parse(text)

    def __repr__(self) -> str:  # argparse names the type in some messages
        return self.describe()


def integer(low: int | None = None, high: int | None = None) -> Range:
    """An argparse type for a whole number in ``[low, high]``."""
    return Range(low, high, integer=True)


def number(
    low: float | None = None, high: float | None = None, *, low_open: bool = False, high_open: bool = False
) -> Range:
    """An argparse type for a finite number in the range (never NaN or infinite)."""
    return Range(low, high, low_open=low_open, high_open=high_open)


def seed() -> Range:
    """An argparse type for a seed: an integer from 0 to :data:`SEED_MAX`."""
    return integer(0, SEED_MAX)


def workers() -> Range:
    """An argparse type for a number of worker processes: 1 to :func:`max_workers`."""
    return integer(1, max_workers())


def check_number(where: str, value: object, bounds: Range) -> str | None:
    """One-line problem ``<where>: expected ..., got ...`` for a configuration value, or None."""
    problem = bounds.problem(value)
    return None if problem is None else f"{where}: {problem}"


def existing_file(text: str) -> Path:
    """An argparse type for a file that exists and can be read."""
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder, expected a file")
    if not os.access(path, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text}: cannot be read")
    return path


def existing_folder(text: str) -> Path:
    """An argparse type for a folder that exists and can be read."""
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(
            f"{text}: {'is a file' if path.exists() else 'no such folder'}, expected a folder"
        )
    if not os.access(path, os.R_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text}: cannot be read")
    return path


def output_path(text: str) -> Path:
    """An argparse type for a path to write (a file or a folder): its nearest existing ancestor
    must be a writable folder, and the path must not name an existing folder's ancestor file.
    What may be replaced there is decided by :mod:`shared_cpg.outputs`."""
    if not text or "\0" in text:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a path")
    path = Path(text)
    ancestor = path.parent if not path.exists() else path
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if ancestor != path and not ancestor.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {ancestor} is a file, expected a folder")
    probe = ancestor if ancestor.is_dir() else ancestor.parent
    if not os.access(probe, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text}: {probe} is not writable")
    return path


def output_file_path(text: str) -> Path:
    """An argparse type for a file to write: :func:`output_path`, and not an existing folder."""
    path = output_path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder, expected a file name")
    return path


def frame_size(text: str) -> tuple[int, int]:
    """An argparse type for an image size ``WxH`` (16 to 16384 pixels a side)."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.isdigit() and 16 <= int(p) <= 16384 for p in parts):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels (16-16384) such as 1280x720, got {text!r}")
    return int(parts[0]), int(parts[1])


def output_folder(text: str) -> Path:
    """An argparse type for a folder to write: :func:`output_path`, and not an existing file."""
    path = output_path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a file, expected a folder (new, or one this tool wrote)")
    return path


def output_file(kind: str, is_own):
    """An argparse type for a file to write: :func:`output_path`, then absent or a file of the same
    ``kind`` (``is_own(path)``, see :func:`shared_cpg.outputs.check_output_file`), which is replaced."""
    from .outputs import OutputError, check_output_file

    def parse(text: str) -> Path:
        path = output_path(text)
        try:
            return check_output_file(path, kind=kind, is_own=is_own, option=None)
        except OutputError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    return parse
