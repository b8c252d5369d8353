"""The brain genotype of SPEC 3: a fixed 440 x 14 array read through the body grid.

Row: the 2D cell (x, y) of a hinge (z dropped), ``c = (y + 10) * 21 + (x + 10)``, minus one past
the centre (the core's cell has no row). Column 0: the hinge's own weight. Columns 1-12: the
connection to the hinge at each relative offset of :data:`OFFSETS`. Column 13: the connection
to a hinge in the same 2D cell (stacked in z).

A connection is stored once, in the row of the hinge with the larger cell index, with the
offset pointing from that hinge to the other (the authors' published convention). For two
stacked hinges (same cell) the row hinge is the upper one (larger z). The gene's value is the
weight ``w`` with which the row hinge's x' receives the other hinge's x (paper eq. 1: w_ji for
row hinge i); in :class:`shared_cpg.Connection` terms that is ``+w`` when the row hinge comes
first in the hinge order and ``-w`` otherwise.

Parameters that map to one gene share its value. A robot's brain parameter vector is the
vector of the distinct genes it reads (:func:`gene_slots`), the search space of RevDE.

A 3D body can put a hinge in the core's own 2D cell (0, 0), above or below the core (e.g. core,
a brick on its front rotated 90, a brick on that one's left pointing up, a hinge on that one's
left). The centre has no row, so such a hinge reads no gene for its own weight, nor for the
connections its row would hold: those parameters are 0 (:data:`NO_GENE`) and are not learned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared_cpg import Body, BrainParameters, Connection, neighbour_pairs

GRID_RADIUS = 10
GRID_SIDE = 2 * GRID_RADIUS + 1
CENTRE = GRID_RADIUS * GRID_SIDE + GRID_RADIUS  # 220
N_CELLS = GRID_SIDE * GRID_SIDE - 1  # 440
N_COLUMNS = 14
SHAPE = (N_CELLS, N_COLUMNS)
OWN_WEIGHT = 0
STACKED = 13
#: Relative offsets of columns 1-12 (SPEC 3), the distance-2 neighbourhood minus the centre.
OFFSETS: tuple[tuple[int, int], ...] = (
    (1, 0), (1, 1), (0, 1), (-1, 0), (-1, -1), (0, -1), (-1, 1), (1, -1), (2, 0), (0, 2), (-2, 0), (0, -2),
)  # fmt: skip
_OFFSET_COLUMN = {offset: k + 1 for k, offset in enumerate(OFFSETS)}
#: Gene index of a parameter with no gene (a hinge in the core's column owns no row): value 0.
NO_GENE = -1


def cell_index(x: int, y: int) -> int:
    """Row of the 2D cell (x, y); the centre (0, 0) has none."""
    if not (-GRID_RADIUS <= x <= GRID_RADIUS and -GRID_RADIUS <= y <= GRID_RADIUS):
        raise ValueError(f"cell ({x}, {y}) is outside the {GRID_SIDE} x {GRID_SIDE} grid")
    c = (y + GRID_RADIUS) * GRID_SIDE + (x + GRID_RADIUS)
    if c == CENTRE:
        raise ValueError("the centre cell belongs to the core and has no row")
    return c - 1 if c > CENTRE else c


@dataclass(frozen=True)
class GeneSlots:
    """Where a body's brain parameters live in the genotype.

    Attributes:
        genes: the distinct (row, column) genes the body reads, in a stable order.
        hinge_gene: for each hinge (hinge order), its index into ``genes`` (or :data:`NO_GENE`).
        connection_gene: for each neighbour pair (a, b), its index into ``genes`` (or
            :data:`NO_GENE`) and the sign that turns the gene into the
            :class:`~shared_cpg.Connection` weight.
    """

    genes: tuple[tuple[int, int], ...]
    hinge_gene: tuple[int, ...]
    connection_gene: tuple[tuple[int, int, int, int], ...]  # (a, b, gene index, sign)

    @property
    def size(self) -> int:
        return len(self.genes)

    def rows_cols(self) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = zip(*self.genes, strict=True) if self.genes else ((), ())
        return np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp)


def gene_slots(body: Body) -> GeneSlots:
    """The genes a body reads: own weights first (hinge order), then connections (pair order)."""
    hinges = body.hinges
    genes: list[tuple[int, int]] = []
    index: dict[tuple[int, int], int] = {}

    def slot(gene: tuple[int, int]) -> int:
        if gene not in index:
            index[gene] = len(genes)
            genes.append(gene)
        return index[gene]

    # Raw index (y + 10) * 21 + (x + 10) orders the cells like cell_index and covers the centre too.
    raw = [(h.position[1] + GRID_RADIUS) * GRID_SIDE + (h.position[0] + GRID_RADIUS) for h in hinges]
    cells = [
        None if c == CENTRE else cell_index(h.position[0], h.position[1]) for c, h in zip(raw, hinges, strict=True)
    ]
    hinge_gene = tuple(NO_GENE if cell is None else slot((cell, OWN_WEIGHT)) for cell in cells)
    connection_gene = []
    for a, b in neighbour_pairs(body):
        pa, pb = hinges[a].position, hinges[b].position
        # The row hinge: larger cell index; for a stacked pair, the upper one.
        a_is_row = (raw[a], pa[2]) > (raw[b], pb[2])
        row_pos, other_pos = (pa, pb) if a_is_row else (pb, pa)
        offset = (other_pos[0] - row_pos[0], other_pos[1] - row_pos[1])
        column = STACKED if offset == (0, 0) else _OFFSET_COLUMN[offset]
        row = cells[a] if a_is_row else cells[b]
        # Gene g: x_row' += g x_other. Connection(a, b, w): x_a' += w x_b.
        gene = NO_GENE if row is None else slot((row, column))
        connection_gene.append((a, b, gene, 1 if a_is_row else -1))
    return GeneSlots(tuple(genes), hinge_gene, tuple(connection_gene))


def random_brain_genotype(rng: np.random.Generator, *, scale: float = 1.0) -> np.ndarray:
    """A fresh genotype with every gene drawn uniformly from [-scale, scale]."""
    return rng.uniform(-scale, scale, size=SHAPE)


def brain_vector(genotype: np.ndarray, slots: GeneSlots) -> np.ndarray:
    """The robot's brain parameter vector: the values of the genes it reads."""
    rows, cols = slots.rows_cols()
    return genotype[rows, cols].astype(float)


def brain_parameters(slots: GeneSlots, vector: np.ndarray) -> BrainParameters:
    """Resolved CPG weights from a brain parameter vector."""
    values = [float(v) for v in vector] + [0.0]  # values[NO_GENE] is 0
    return BrainParameters(
        hinge_weights=tuple(values[g] for g in slots.hinge_gene),
        connections=tuple(Connection(a, b, sign * values[g]) for a, b, g, sign in slots.connection_gene),
    )


def forward(genotype: np.ndarray, body: Body) -> BrainParameters:
    """Genotype + body -> brain parameters (the controller the body is born with)."""
    return brain_parameters(slots := gene_slots(body), brain_vector(genotype, slots))


def inverse(genotype: np.ndarray, slots: GeneSlots, vector: np.ndarray) -> np.ndarray:
    """Write a (learned) brain parameter vector back: a copy of ``genotype`` with exactly the
    genes :func:`brain_vector` reads set to ``vector`` (Lamarckian inheritance)."""
    rows, cols = slots.rows_cols()
    written = np.array(genotype, dtype=float, copy=True)
    written[rows, cols] = vector
    return written


def mutate(
    genotype: np.ndarray, rng: np.random.Generator, *, probability: float = 0.8, sigma: float = 0.5
) -> np.ndarray:
    """Each gene, with ``probability``, gets N(0, sigma) added (SPEC 3)."""
    mask = rng.random(SHAPE) < probability
    return genotype + mask * rng.normal(0.0, sigma, size=SHAPE)
