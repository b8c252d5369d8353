#!/usr/bin/env python3
"""One entry point for a fresh machine: sets up ``.venv`` and runs the toolkit or its tests.

    python3 dev.py run [ARGS...]    # install the simulator and run ``python -m sim.evolve ARGS``
    python3 dev.py test [ARGS...]   # install everything and run the whole test suite (pytest ARGS)
    python3 dev.py lint             # ruff check and ruff format --check, as CI runs them

Needs only Python 3.11+. The virtual environment is made once and reused; it is refreshed when
``pyproject.toml`` changes.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
EXTRAS = {"run": "sim", "test": "all", "lint": "all"}


def python_in_venv() -> Path:
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def ensure_environment(extras: str) -> Path:
    if sys.version_info < (3, 11):  # noqa: UP036 - dev.py may be started by an older python3
        sys.exit(f"dev.py: Python 3.11 or newer is needed, this is {sys.version.split()[0]}")
    python = python_in_venv()
    if not python.exists():
        print(f"dev.py: creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()[:16]
    stamp = VENV / f".installed-{extras}-{digest}"
    covered = stamp.exists() or (VENV / f".installed-all-{digest}").exists()  # [all] includes every extra
    if not covered:
        print(f"dev.py: installing the toolkit with extras [{extras}] (first run only)", flush=True)
        log = VENV / "install.log"
        pip = [str(python), "-m", "pip", "--disable-pip-version-check", "-q"]
        with log.open("w") as out:
            for step in (["install", "--upgrade", "pip"], ["install", "-e", f"{ROOT}[{extras}]"]):
                if subprocess.run(pip + step, stdout=out, stderr=subprocess.STDOUT).returncode != 0:
                    tail = log.read_text(errors="replace").splitlines()[-20:]
                    print("\n".join(tail), file=sys.stderr)
                    sys.exit(f"dev.py: 'pip {' '.join(step)}' failed; the full log is {log}")
        stamp.touch()
    return python


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in EXTRAS:
        print(__doc__.strip())
        return 2
    command, rest = argv[0], argv[1:]
    python = ensure_environment(EXTRAS[command])
    if command == "run":
        args = [str(python), "-m", "sim.evolve", *rest]
    elif command == "lint":
        ruff = [str(python), "-m", "ruff"]
        for check in (["check", "."], ["format", "--check", "."]):
            code = subprocess.run(ruff + check, cwd=ROOT).returncode
            if code != 0:
                return code
        return 0
    else:
        args = [str(python), "-m", "pytest", *rest]
    return subprocess.run(args, cwd=ROOT).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
