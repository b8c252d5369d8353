"""The documented calibration commands still start from their documented names."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["camera", "floor", "servo", "robot_tag"])
def test_python_m_calibration_command_runs(name):
    result = subprocess.run(
        [sys.executable, "-m", f"calibration.{name}", "--help"], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert f"python -m calibration.{name}" in result.stdout
    bad = subprocess.run(
        [sys.executable, "-m", f"calibration.{name}", "--no-such-option"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert (
        bad.returncode == 2 and bad.stderr.count("\n") == 1 and f"python -m calibration.{name}: error: " in bad.stderr
    )
