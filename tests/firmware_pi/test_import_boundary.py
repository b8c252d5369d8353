"""firmware_pi/ and shared_cpg/ never import MuJoCo or sim/ (only --plant sim loads the bridge)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = ("mujoco", "sim")
BRIDGE = "plant_sim.py"


def _imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.level > 0 and node.module:
            roots.add("." + node.module.split(".")[0])
    return roots


def test_no_module_but_the_bridge_names_mujoco_or_sim():
    offenders = {}
    for package in ("firmware_pi", "shared_cpg"):
        for path in sorted((ROOT / package).glob("*.py")):
            if path.name == BRIDGE and package == "firmware_pi":
                continue
            bad = _imported_roots(path) & set(FORBIDDEN)
            if bad:
                offenders[str(path.relative_to(ROOT))] = sorted(bad)
    assert offenders == {}
    assert {"mujoco", "sim"} & _imported_roots(ROOT / "firmware_pi" / BRIDGE)  # the bridge does, as it should
    # run.py reaches the bridge only through a relative import inside the --plant sim branch
    assert ".plant_sim" in _imported_roots(ROOT / "firmware_pi" / "run.py")


CHECK = """
import json, sys
sys.argv = ["run.py", *json.loads(sys.argv[1])]
import firmware_pi.run, firmware_pi.camera, mcap_log, firmware_pi.servos, firmware_pi.fake_bus, firmware_pi.loop
import shared_cpg
rc = firmware_pi.run.main(sys.argv[1:])
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("mujoco", "sim"))
print(json.dumps({"rc": rc, "loaded": loaded}))
"""


def test_a_fake_plant_run_loads_neither(tmp_path: Path):
    from tests.firmware_pi.helpers import VECTORS, hardware_dict, write_json

    hw = write_json(tmp_path / "hw.json", hardware_dict([1, 2, 3, 4, 5, 6, 7, 8]))
    argv = [
        str(VECTORS / "spider.robot.json"),
        "--hardware",
        str(hw),
        "--plant",
        "fake",
        "--duration",
        "0.2",
        "-q",
        "--neutral-hold",
        "0",
    ]
    proc = subprocess.run(
        [sys.executable, "-c", CHECK, json.dumps(argv)], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result == {"rc": 0, "loaded": []}
