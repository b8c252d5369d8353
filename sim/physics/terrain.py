"""Terrains of SPEC 6: a flat plane, or the seeded rugged height field of the published code.

The rugged terrain is an 8 x 8 m height field of 80 x 80 samples, centred on the arena origin:
the absolute value of 10-octave Perlin noise, kept on 2 of every 3 samples in each direction
(every third row and column is a groove at height 0), normalised so the highest bump is 0.06 m.
Outside the height field lies the plane z = 0, so the 10 x 10 m arena has ground everywhere.

Perlin noise is written here in NumPy (classic gradient noise with a permutation table and the
quintic fade curve, Perlin 2002) so that nothing outside this file decides the terrain: the
permutation comes from ``numpy.random.default_rng(seed)``, and the same seed gives the same
heights bit for bit. :func:`heights` is cached per terrain, since every evaluation in a
generation uses the same one.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from shared_cpg.terrains import TERRAIN_KINDS

KINDS = TERRAIN_KINDS
#: Height field geometry (SPEC 6).
FIELD_SIZE_M = 8.0
FIELD_SAMPLES = 80
MAX_HEIGHT_M = 0.06
OCTAVES = 10
#: Noise periods across the field for the first octave; octave k has 2**k times as many.
BASE_PERIODS = 2.0
PERSISTENCE = 0.5
#: Every GROOVE_PERIOD-th row and column is set to 0 (bumps on 2 of every 3 samples).
GROOVE_PERIOD = 3


@dataclass(frozen=True)
class Terrain:
    """A terrain: ``kind`` is ``"flat"`` or ``"rugged"``; ``seed`` decides the rugged bumps.

    Raises:
        ValueError: for an unknown kind or a negative seed.
    """

    kind: str = "flat"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"terrain: expected one of {', '.join(KINDS)}, got {self.kind!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"terrain seed: expected a non-negative integer, got {self.seed!r}")

    @property
    def name(self) -> str:
        """``flat`` or ``rugged`` (seed 0), ``rugged:SEED`` otherwise: the CLI spelling."""
        return self.kind if self.seed == 0 else f"{self.kind}:{self.seed}"


#: The flat terrain, the default everywhere.
FLAT = Terrain("flat")


def terrain_from_name(name: str) -> Terrain:
    """Parse ``flat``, ``rugged`` or ``rugged:SEED`` (as printed by :attr:`Terrain.name`)."""
    kind, _, seed = name.partition(":")
    if seed and not seed.isdigit():
        raise ValueError(f"terrain: expected KIND or KIND:SEED with an integer seed, got {name!r}")
    return Terrain(kind, int(seed) if seed else 0)


def _fade(t: np.ndarray) -> np.ndarray:
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def perlin(x: np.ndarray, y: np.ndarray, *, permutation: np.ndarray) -> np.ndarray:
    """Classic 2D Perlin gradient noise at points (x, y), in roughly [-1, 1]; 0 on integer points.

    Args:
        x, y: coordinates in noise cells (arrays of one shape).
        permutation: a permutation of 0..255 deciding the gradients.
    """
    perm = np.concatenate([permutation, permutation]).astype(np.int64)
    xi = np.floor(x).astype(np.int64)
    yi = np.floor(y).astype(np.int64)
    xf = x - xi
    yf = y - yi
    xi &= 255
    yi &= 255
    # Eight unit gradients, chosen per lattice corner by the hash.
    angles = np.arange(8) * (np.pi / 4.0)
    gx, gy = np.cos(angles), np.sin(angles)

    def corner(dx: int, dy: int) -> np.ndarray:
        h = perm[perm[xi + dx] + yi + dy] & 7
        return gx[h] * (xf - dx) + gy[h] * (yf - dy)

    u, v = _fade(xf), _fade(yf)
    bottom = corner(0, 0) + u * (corner(1, 0) - corner(0, 0))
    top = corner(0, 1) + u * (corner(1, 1) - corner(0, 1))
    return (bottom + v * (top - bottom)) * np.sqrt(2.0)


@functools.lru_cache(maxsize=16)
def _rugged_heights(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = FIELD_SAMPLES
    grid = np.arange(n, dtype=np.float64) / n
    gx, gy = np.meshgrid(grid, grid, indexing="xy")  # rows follow y, columns follow x
    noise = np.zeros((n, n))
    amplitude, frequency = 1.0, BASE_PERIODS
    for _ in range(OCTAVES):
        permutation = rng.permutation(256)
        offset = rng.random(2) * 256.0  # keeps octaves from sharing a zero at the origin
        noise += amplitude * perlin(gx * frequency + offset[0], gy * frequency + offset[1], permutation=permutation)
        amplitude *= PERSISTENCE
        frequency *= 2.0
    bumps = np.abs(noise)
    index = np.arange(n)
    groove = (index % GROOVE_PERIOD) == GROOVE_PERIOD - 1
    bumps[groove, :] = 0.0
    bumps[:, groove] = 0.0
    bumps *= MAX_HEIGHT_M / bumps.max()
    bumps.setflags(write=False)
    return bumps


def heights(terrain: Terrain) -> np.ndarray | None:
    """The height field (metres, shape (80, 80), row i at y, column j at x), None when flat.

    Sample (i, j) lies at x = -4 + 8 j / 79, y = -4 + 8 i / 79 (MuJoCo's height field layout).
    The array is read-only and shared: copy it before changing it.
    """
    if terrain.kind == "flat":
        return None
    return _rugged_heights(terrain.seed)


def sample_x_m(j: np.ndarray | int) -> np.ndarray | float:
    """World x (m) of height field column j."""
    return -FIELD_SIZE_M / 2 + FIELD_SIZE_M * np.asarray(j) / (FIELD_SAMPLES - 1)


def max_height_under(terrain: Terrain, x_range: tuple[float, float], y_range: tuple[float, float]) -> float:
    """The highest ground (m) under the rectangle x_range x y_range, conservatively.

    The height field is a triangle mesh over its samples, so its surface above the rectangle
    never exceeds the highest sample of the cells the rectangle touches.
    """
    field = heights(terrain)
    if field is None:
        return 0.0
    spacing = FIELD_SIZE_M / (FIELD_SAMPLES - 1)
    half = FIELD_SIZE_M / 2

    def cells(lo: float, hi: float) -> slice:
        first = int(np.floor((lo + half) / spacing))
        last = int(np.ceil((hi + half) / spacing))
        return slice(max(first, 0), min(last, FIELD_SAMPLES - 1) + 1)

    cols, rows = cells(*x_range), cells(*y_range)
    patch = field[rows, cols]
    return float(patch.max()) if patch.size else 0.0


def height_at(terrain: Terrain, x: float, y: float) -> float:
    """Ground height (m) at one point (the highest sample of the cell around it)."""
    return max_height_under(terrain, (x, x), (y, y))
