"""Small dense linear algebra in pure Python: enough for a CPG of at most 9 oscillators.

The matrix exponential uses scaling and squaring with a truncated Taylor series (Higham, "The
scaling and squaring method for the matrix exponential revisited", 2005, uses Pade; for the
18 x 18 matrices here a Taylor series of degree 18 after scaling the norm below 1/2 is accurate
to machine precision and simpler to check). It runs once per robot, so speed is not a concern.
"""

from __future__ import annotations

import math

Matrix = list[list[float]]


def identity(n: int) -> Matrix:
    return [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]


def matmul(a: Matrix, b: Matrix) -> Matrix:
    bt = list(zip(*b, strict=True))
    return [[math.fsum(x * y for x, y in zip(row, col, strict=True)) for col in bt] for row in a]


def matvec(a: Matrix, v: list[float]) -> list[float]:
    return [math.fsum(x * y for x, y in zip(row, v, strict=True)) for row in a]


def norm_1(a: Matrix) -> float:
    """Largest absolute column sum."""
    if not a:
        return 0.0
    return max(sum(abs(row[j]) for row in a) for j in range(len(a[0])))


def expm(a: Matrix, *, degree: int = 18) -> Matrix:
    """exp(a) for a square matrix ``a`` (list of rows)."""
    n = len(a)
    if n == 0:
        return []
    norm = norm_1(a)
    squarings = 0
    if norm > 0.5:
        squarings = max(0, math.ceil(math.log2(norm / 0.5)))
    scale = 2.0**-squarings
    scaled = [[x * scale for x in row] for row in a]
    # Horner evaluation of sum_k scaled^k / k!
    result = identity(n)
    for k in range(degree, 0, -1):
        result = matmul(scaled, result)
        result = [[x / k for x in row] for row in result]
        for i in range(n):
            result[i][i] += 1.0
    for _ in range(squarings):
        result = matmul(result, result)
    return result
