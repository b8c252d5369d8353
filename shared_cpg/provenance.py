"""Where a result came from: the toolkit's version control state, recorded in every log and database."""

from __future__ import annotations

import subprocess
from pathlib import Path

__all__ = ["git_version"]

_CHECKOUT = Path(__file__).resolve().parent.parent


def git_version() -> str:
    """``git describe --always --dirty`` of the toolkit's checkout, or ``"unknown"`` (an installed
    copy without git, or no git on the machine)."""
    try:
        out = subprocess.run(
            ["git", "-C", str(_CHECKOUT), "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"
