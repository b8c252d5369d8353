"""``python -m sim.studies.bench --controller``: the controller's machine-independent arithmetic
(:mod:`sim.physics.exact`) against the BLAS version it replaced, measured in the same run, and
against one whole evaluation of the same robot (docs/performance.md).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from sim.physics.evaluator import Protocol


def _blas_cpg_outputs(brain, *, control_hz: float, ticks: int) -> np.ndarray:
    """The reference: the controller as it was computed before ``sim.physics.exact`` (BLAS's ``@`` and
    NumPy's SIMD ``tanh``); the same algorithm, machine-dependent last bits."""
    from sim.physics.evaluator import _BLOCK, INITIAL_STATE, TAYLOR_DEGREE, cpg_matrix

    n = len(brain.hinge_weights)
    w = np.asarray(cpg_matrix(brain), dtype=np.float64).reshape(2 * n, 2 * n) / control_hz
    norm = float(np.abs(w).sum(axis=0).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    scaled, phi = w * 2.0**-squarings, np.eye(2 * n)
    for k in range(TAYLOR_DEGREE, 0, -1):
        phi = (scaled @ phi) / k
        phi[np.diag_indices(2 * n)] += 1.0
    for _ in range(squarings):
        phi = phi @ phi
    powers = np.empty((_BLOCK, 2 * n, 2 * n))
    powers[0] = np.eye(2 * n)
    for j in range(1, _BLOCK):
        powers[j] = phi @ powers[j - 1]
    jump, state = phi @ powers[-1], np.full(2 * n, INITIAL_STATE)
    states = np.empty((ticks + _BLOCK, 2 * n))
    for start in range(0, ticks, _BLOCK):
        states[start : start + _BLOCK] = powers @ state
        state = jump @ state
    return np.tanh(states[:ticks, :n])


def controller(*, repeats: int, duration_s: float = 24.0) -> None:
    """The controller's cost (``sim.physics.evaluator.cpg_outputs``, machine-independent arithmetic)
    against the BLAS version it replaced and against one whole evaluation, per example robot."""
    from shared_cpg import SIM_TARGETS, load_robot
    from sim.physics.evaluator import cpg_outputs, evaluate

    examples = Path(__file__).resolve().parents[2] / "examples"
    print(f"controller for {duration_s:g} s at the robot's rate: exact (sim.exact) against BLAS, and its share")
    print("| robot | exact | BLAS (reference) | ratio | one evaluation, flat | share of it |")
    print("|---|---|---|---|---|---|")

    def best(f, *args, times: int = 1, **kwargs) -> float:  # seconds per call, best of ``repeats``
        spent = []
        for _ in range(repeats):
            started = time.perf_counter()
            for _ in range(times):
                f(*args, **kwargs)
            spent.append((time.perf_counter() - started) / times)
        return min(spent)

    for name in ("spider", "snake", "gecko"):
        robot = load_robot(examples / f"{name}.robot.json")
        kw = {"control_hz": robot.control_hz, "ticks": int(round(duration_s * robot.control_hz))}
        exact = best(cpg_outputs, robot.brain, times=20, **kw)
        blas = best(_blas_cpg_outputs, robot.brain, times=20, **kw)
        whole = best(evaluate, robot, protocol=Protocol(duration_s, SIM_TARGETS[:2]))
        print(
            f"| {name} | {exact * 1e3:.2f} ms | {blas * 1e3:.2f} ms | {exact / blas:.1f} x | {whole * 1e3:.0f} ms "
            f"| {exact / whole:.1%} |"
        )
