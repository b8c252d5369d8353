"""shared_cpg runs as root on a Raspberry Pi: it must import nothing outside the standard library."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PROBE = """
import json, sys
before = set(sys.modules)
import shared_cpg, shared_cpg.__main__
print(json.dumps(sorted(set(sys.modules) - before)))
"""


def test_shared_cpg_imports_only_the_standard_library():
    result = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, cwd=ROOT, check=True)
    new_modules = json.loads(result.stdout)
    assert "shared_cpg" in new_modules
    outside = [
        name
        for name in new_modules
        if name.split(".")[0] != "shared_cpg" and name.split(".")[0] not in sys.stdlib_module_names
    ]
    assert outside == []
    assert "numpy" not in new_modules


def test_no_object_loaders_in_shared_cpg():
    # Data only: json, never pickle / eval / yaml object construction (runs as root on the Pi).
    for path in (ROOT / "shared_cpg").glob("*.py"):
        source = path.read_text(encoding="utf-8")
        for forbidden in ("import pickle", "eval(", "exec(", "import yaml", "marshal"):
            assert forbidden not in source, f"{path.name} uses {forbidden}"
