"""Commands whose code moved into packages still start by their documented names."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT, env=env, timeout=180)


@pytest.mark.parametrize("module", ["sim.report", "tracking.twin", "firmware_pi.run"])
def test_python_m_starts_and_a_bad_option_is_one_line(module):
    result = _run("-m", module, "--help")
    assert result.returncode == 0, result.stderr
    assert f"python -m {module}" in result.stdout
    bad = _run("-m", module, "--no-such-option")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "error: " in bad.stderr


def test_the_firmware_file_form_runs_the_importable_module():
    # python firmware_pi/run.py (the older documented form) runs firmware_pi.run as found on the
    # path; it does not put its own folder's parent on sys.path.
    result = _run(str(ROOT / "firmware_pi" / "run.py"), "--help")
    assert result.returncode == 0, result.stderr
    assert "python -m firmware_pi.run" in result.stdout


def test_every_command_uses_the_one_line_parser():
    # One message format for bad options: PROG: error: MESSAGE (see --help), exit 2 (shared_cpg.cli).
    packages = ("shared_cpg", "mcap_log", "sim", "firmware_pi", "tracking", "calibration")
    direct = [
        str(path.relative_to(ROOT))
        for package in packages
        for path in sorted((ROOT / package).rglob("*.py"))
        if "argparse.ArgumentParser(" in path.read_text(encoding="utf-8")
    ]
    assert direct == []
