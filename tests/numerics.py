"""Another numeric configuration for the replay tests (``python3 dev.py replay``, docs/reliability.md).

:func:`other_numerics` is an environment whose BLAS, LAPACK and NumPy SIMD code paths differ from
this machine's defaults; :func:`replay` runs the tests marked ``replay`` under it, after showing
a fingerprint of both configurations. Standard library only (it runs from dev.py).
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: A few BLAS/LAPACK/NumPy results, printed as exact hex: they differ when the kernels do.
FINGERPRINT = """
import numpy as np
r = np.random.default_rng(0); a, b = r.standard_normal((2, 37, 37))
print((a @ b).sum().hex(), np.abs(np.linalg.eigh(a + a.T)[1]).sum().hex(), np.log(np.abs(a)).sum().hex())
"""


def other_numerics(python: Path) -> dict[str, str]:
    """An environment that sends BLAS, LAPACK and NumPy down other code paths than this
    machine's: OpenBLAS's generic x86-64 kernels (``OPENBLAS_CORETYPE=Prescott``; ignored
    elsewhere) and NumPy's SIMD dispatch narrowed to its baseline (every dispatched target off)."""
    probe = "from numpy._core._multiarray_umath import __cpu_dispatch__ as d; print(' '.join(d))"
    targets = subprocess.run([str(python), "-c", probe], capture_output=True, text=True, check=True).stdout.strip()
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": targets}
    env["OPENBLAS_CORETYPE"] = "Sandybridge" if os.environ.get("OPENBLAS_CORETYPE") == "Prescott" else "Prescott"
    return env


def replay(python: Path, argv: list[str]) -> int:
    """The replay tests under :func:`other_numerics`, after showing that it changes the bits."""
    env = other_numerics(python)
    prints = [
        subprocess.run([str(python), "-c", FINGERPRINT], capture_output=True, text=True, env=e, check=True).stdout
        for e in (os.environ, env)
    ]
    shown = " ".join(f"{k}={env[k]!r}" for k in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES"))
    print(f"dev.py replay: {shown}")
    print(f"  fingerprint here:  {prints[0].strip()}\n  fingerprint there: {prints[1].strip()}")
    if prints[0] == prints[1]:
        print("dev.py replay: the other configuration gives the same bits on this machine: it tests nothing new here")
    return subprocess.run([str(python), "-m", "pytest", "-m", "replay", *argv], cwd=ROOT, env=env).returncode
