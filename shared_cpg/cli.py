"""The argument parser every command of the toolkit uses: a bad option is one line, exit code 2.

``argparse`` prints the whole usage before its error; on a terminal full of progress output the
one line that matters gets lost. :class:`OneLineParser` prints ``PROG: error: MESSAGE (see --help)``
and exits with :data:`USAGE_ERROR`. Standard library only (this package runs on the Pi).
"""

from __future__ import annotations

import argparse
from typing import NoReturn

__all__ = ["USAGE_ERROR", "OneLineParser"]

USAGE_ERROR = 2
"""Exit code of every command for bad input (a bad option, or a file that fails validation)."""


class OneLineParser(argparse.ArgumentParser):
    """``argparse`` that reports a bad or unknown option as one line (no usage dump), exit code 2.

    The description and epilog keep their line breaks unless a ``formatter_class`` is given, so a
    list of examples stays readable.
    """

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(USAGE_ERROR, f"{self.prog}: error: {message} (see --help)\n")
