"""Every command line that reads robot.json turns a malformed file into one line and exit code 2.

The robot-file reader is shared (``shared_cpg.load_robot``), but each CLI has its own error
handling; this runs a few representative malformed files through each of them as real
subprocesses. (All malformed cases go through ``python -m shared_cpg check`` in
test_robot_json.py.)
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.shared_cpg.test_robot_json import MALFORMED

ROOT = Path(__file__).resolve().parents[2]
HARDWARE = ROOT / "firmware_pi" / "hardware.example.json"

CLIS = {
    "shared_cpg targets": lambda robot: ["-m", "shared_cpg", "targets", robot],
    "sim.evaluate": lambda robot: ["-m", "sim.evaluate", robot, "--duration", "1"],
    "firmware_pi.run": lambda robot: ["-m", "firmware_pi.run", robot, "--hardware", str(HARDWARE), "--dry-run"],
}
CASES = [
    "cycle",
    "child on an occupied face",
    "more than 10 modules",
    "non-finite weight NaN",
    "unknown version",
    "duplicate key",
]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("cli", sorted(CLIS))
def test_malformed_robot_file_gives_one_line_and_exit_2(cli, case, tmp_path):
    make, field, words = MALFORMED[case]
    path = tmp_path / "bad.robot.json"
    path.write_text(make(), encoding="utf-8")
    result = subprocess.run(
        [sys.executable, *CLIS[cli](str(path))], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert f"{path}: {field}" in lines[0] and words in lines[0], lines[0]
    assert not (tmp_path / "bad.robot.json.tmp").exists()
