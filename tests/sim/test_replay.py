"""A short evolution gives the same fitnesses, bit for bit, under other BLAS and NumPy kernels and
on other machines: the committed digest below was made on one x86-64 machine and must come out
on any other with the pinned libraries (docs/reliability.md).

The robot's controller used to go through BLAS (``@``) and NumPy's SIMD ``tanh``, whose results
differ in the last bits by CPU; on rugged ground a simulation makes that a different run. It is
now computed in a fixed order (:mod:`sim.physics.exact`). Marked ``replay``: ``python3 dev.py replay``
runs it again under OpenBLAS's generic kernels and NumPy's baseline dispatch.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sim.evolution import storage

ROOT = Path(__file__).resolve().parents[2]

#: sha256 of every population row's (generation, robot, fitness before, fitness after), exactly
#: (repr), of both systems' run 0 below; made at the commit that added this test.
DIGEST = "c90e650be8e7ba17e83f1d75d16f570bcc47dc219f8ebba6e6c2ac84820f13d4"


def _evolve(out: Path, env: dict) -> str:
    config = out.parent / f"{out.name}.json"
    config.write_text(json.dumps({"generations": 3}))
    subprocess.run(
        [sys.executable, "-m", "sim.evolve", "--preset", "micro", "--env", "rugged_5", "--system", "both",
         "--runs", "1", "--config", str(config), "--out", str(out), "--no-export", "--no-plot", "--workers", "1"],
        capture_output=True, text=True, env={**env, "PYTHONPATH": str(ROOT)}, timeout=600, check=True,
    )  # fmt: skip
    rows = []
    for system in ("lamarckian", "darwinian"):
        connection = storage.connect(out / f"rugged_5-{system}.sqlite")
        try:
            rows += [
                (system, r["generation"], r["robot_id"], repr(r["fitness_before"]), repr(r["fitness_after"]))
                for r in storage.population(connection, 0)
            ]
        finally:
            connection.close()
    return hashlib.sha256(repr(rows).encode()).hexdigest()


@pytest.mark.replay
@pytest.mark.slow
def test_a_rugged_evolution_is_the_same_under_other_kernels_and_matches_the_committed_digest(tmp_path):
    from tests.numerics import other_numerics

    here = _evolve(tmp_path / "here", dict(os.environ))
    there = _evolve(tmp_path / "there", other_numerics(Path(sys.executable)))
    assert here == there
    assert here == DIGEST, f"{here}: not the committed digest; see docs/reliability.md"
