"""Arithmetic whose bits do not depend on the CPU: matrix products in a fixed order, libm's tanh.

NumPy's ``@`` calls BLAS, whose kernels (OpenBLAS picks one per CPU generation) sum products in
their own order and with or without fused multiply-adds, and NumPy's ``tanh`` has SIMD versions
chosen at run time by the CPU's features (AVX2, AVX-512). Either changes a robot's joint targets
in the last bits from one machine to the next, and a simulation with contacts makes that a
different trajectory. The products here are sums of elementwise products taken in index order
(each operation correctly rounded, whatever the vector width), and ``tanh`` is the C library's,
value by value (docs/reliability.md: what this buys, measured).
"""

from __future__ import annotations

import math

import numpy as np

_tanh = np.frompyfunc(math.tanh, 1, 1)


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for ``a`` of shape (..., m, k) and ``b`` of shape (k, n) or (k,), summed over k
    in index order: the same bits on every machine."""
    if b.shape[0] == 0:  # a robot without hinges: an empty sum
        return np.zeros(a.shape[:-1] + b.shape[1:])
    if b.ndim == 1:
        out = a[..., 0] * b[0]
        for j in range(1, b.shape[0]):
            out = out + a[..., j] * b[j]
        return out
    out = a[..., :, 0:1] * b[0]
    for j in range(1, b.shape[0]):
        out = out + a[..., :, j : j + 1] * b[j]
    return out


def tanh(x: np.ndarray) -> np.ndarray:
    """``tanh`` of every value by the C library (``math.tanh``), as float64."""
    return _tanh(x).astype(np.float64) if x.size else np.zeros_like(x, dtype=np.float64)
