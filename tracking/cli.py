"""The argument parser of the tracking and calibration tools: a bad option is one line, exit 2."""

from __future__ import annotations

import argparse
import sys


class OneLineParser(argparse.ArgumentParser):
    """``argparse`` that reports a bad or unknown option as one line (no usage dump), exit code 2.

    The description and epilog keep their line breaks, so a command list stays readable.
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # type: ignore[override]
        print(f"{self.prog}: {message} (see --help)", file=sys.stderr)
        sys.exit(2)
