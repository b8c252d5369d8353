"""The brain genotype of SPEC 3: 440 x 14 array, cell index, offsets, forward and inverse maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_cpg import Body, ModuleSpec, build_body, cpg_matrix, load_robot, neighbour_pairs
from sim.genome.brain_genotype import (
    N_CELLS,
    NO_GENE,
    OFFSETS,
    SHAPE,
    STACKED,
    brain_parameters,
    brain_vector,
    cell_index,
    forward,
    gene_slots,
    inverse,
    mutate,
    random_brain_genotype,
)
from tests.strategies import bodies

VECTORS = Path(__file__).resolve().parents[1] / "vectors"
PROPERTY = settings(max_examples=60, deadline=None)
seeds = st.integers(0, 2**32 - 1)


def test_shape_is_440_by_14():
    assert SHAPE == (440, 14) and N_CELLS == 21 * 21 - 1
    assert random_brain_genotype(np.random.default_rng(0)).shape == (440, 14)


@pytest.mark.parametrize(
    "cell, row",
    [
        ((-10, -10), 0),
        ((10, -10), 20),
        ((-10, 10), 419),
        ((10, 10), 439),
        ((-1, 0), 219),
        ((1, 0), 220),
        ((0, 1), 240),
        ((0, -1), 199),
    ],
)
def test_cell_index_corners_and_around_the_centre(cell, row):
    assert cell_index(*cell) == row


@pytest.mark.parametrize("cell", [(0, 0), (11, 0), (0, -11), (-11, 10)])
def test_cell_index_refuses_the_centre_and_outside(cell):
    with pytest.raises(ValueError):
        cell_index(*cell)


def test_cell_index_is_a_bijection_onto_the_rows():
    rows = [cell_index(x, y) for y in range(-10, 11) for x in range(-10, 11) if (x, y) != (0, 0)]
    assert sorted(rows) == list(range(440))
    assert rows == sorted(rows)  # row order is y-major, x-minor


def test_offsets_are_the_distance_two_neighbourhood_in_spec_order():
    assert OFFSETS == (
        (1, 0),
        (1, 1),
        (0, 1),
        (-1, 0),
        (-1, -1),
        (0, -1),
        (-1, 1),
        (1, -1),
        (2, 0),
        (0, 2),
        (-2, 0),
        (0, -2),
    )
    # Delannoy D(2,2) = 13 cells of a king-step-2 neighbourhood (|dx| + |dy| <= 2 or both <= 1), minus the centre.
    cells = {
        (dx, dy) for dx in range(-2, 3) for dy in range(-2, 3) if max(abs(dx), abs(dy)) <= 1 or abs(dx) + abs(dy) <= 2
    }
    assert len(cells) == 13
    assert set(OFFSETS) == cells - {(0, 0)}
    assert STACKED == 13


def _plus() -> Body:
    specs = [ModuleSpec(0, "core")] + [
        ModuleSpec(1 + k, "hinge", 0, f) for k, f in enumerate(("front", "back", "left", "right"))
    ]
    return build_body(specs)


def test_plus_robot_mapping_by_hand():
    # Paper Fig. brain_geno: hinges at (1,0), (-1,0), (0,1), (0,-1); rows 220, 219, 240, 199.
    # Every pair is at tree distance 2. Each connection lives in the row of the larger cell
    # index with the offset from that hinge to the other:
    #   (1,0)-(-1,0): row 220, offset (-2,0) -> column 11     (1,0)-(0,1): row 240, (1,-1) -> 8
    #   (1,0)-(0,-1): row 220, offset (-1,-1) -> column 5     (-1,0)-(0,1): row 240, (-1,-1) -> 5
    #   (-1,0)-(0,-1): row 219, offset (1,-1) -> column 8     (0,1)-(0,-1): row 240, (0,-2) -> 12
    body = _plus()
    slots = gene_slots(body)
    assert [h.position[:2] for h in body.hinges] == [(1, 0), (-1, 0), (0, 1), (0, -1)]
    assert slots.genes == (
        (220, 0),
        (219, 0),
        (240, 0),
        (199, 0),
        (220, 11),
        (240, 8),
        (220, 5),
        (240, 5),
        (219, 8),
        (240, 12),
    )
    # Signs: +1 when the row hinge comes first in the hinge order.
    assert [(a, b, sign) for a, b, _, sign in slots.connection_gene] == [
        (0, 1, 1), (0, 2, -1), (0, 3, 1), (1, 2, -1), (1, 3, 1), (2, 3, 1),
    ]  # fmt: skip
    genotype = np.zeros(SHAPE)
    genotype[220, 0], genotype[220, 11], genotype[240, 8] = 1.5, 0.25, -0.75
    params = forward(genotype, body)
    assert params.hinge_weights == (1.5, 0.0, 0.0, 0.0)
    w = cpg_matrix(params)
    # Gene (240, 8) = -0.75: hinge (0,1) (order 2) receives -0.75 x of hinge (1,0) (order 0).
    assert w[2][0] == -0.75 and w[0][2] == 0.75
    # Gene (220, 11) = 0.25: hinge (1,0) receives 0.25 x of hinge (-1,0).
    assert w[0][1] == 0.25 and w[1][0] == -0.25


def test_stacked_hinges_share_their_rows_own_weight_and_use_column_13():
    robot = load_robot(VECTORS / "stacked.robot.json")
    body = robot.body
    slots = gene_slots(body)
    order = {h.id: k for k, h in enumerate(body.hinges)}
    lower, upper = order[2], order[3]  # both in cell (1, 0), z = 1 and 2
    assert slots.hinge_gene[lower] == slots.hinge_gene[upper]
    assert slots.genes[slots.hinge_gene[lower]] == (cell_index(1, 0), 0)
    stacked = [(a, b, g, s) for a, b, g, s in slots.connection_gene if {a, b} == {lower, upper}]
    assert len(stacked) == 1
    assert slots.genes[stacked[0][2]] == (cell_index(1, 0), STACKED)
    # The upper hinge is the row hinge: it receives +gene times the lower hinge's x.
    genotype = np.zeros(SHAPE)
    genotype[cell_index(1, 0), STACKED] = 0.6
    w = cpg_matrix(forward(genotype, body))
    assert w[upper][lower] == 0.6 and w[lower][upper] == -0.6
    assert slots.size == len(set(slots.genes)) == 4 + 3  # 5 hinges share 4 own weights; 3 pairs


def _raw_cell(x: int, y: int) -> int:
    return (y + 10) * 21 + (x + 10)  # SPEC 3's c before removing the centre


def _row_hinge(body: Body, a: int, b: int) -> tuple[int, int]:
    """(row hinge, other hinge) of a pair, straight from SPEC 3: larger cell index, then larger z."""
    ha, hb = body.hinges[a], body.hinges[b]
    key_a = (_raw_cell(*ha.position[:2]), ha.position[2])
    key_b = (_raw_cell(*hb.position[:2]), hb.position[2])
    return (a, b) if key_a > key_b else (b, a)


def _gene(genotype: np.ndarray, cell: tuple[int, int], column: int) -> float:
    """The gene of a cell's column, 0 for the core's column (0, 0), which has no row."""
    return 0.0 if cell == (0, 0) else genotype[cell_index(*cell), column]


@PROPERTY
@given(bodies(), seeds)
def test_forward_reads_each_weight_from_its_gene(body: Body, seed: int):
    genotype = random_brain_genotype(np.random.default_rng(seed))
    params = forward(genotype, body)
    n = len(body.hinges)
    w = cpg_matrix(params)
    for i, hinge in enumerate(body.hinges):
        assert w[i][n + i] == _gene(genotype, hinge.position[:2], 0)
    for a, b in neighbour_pairs(body):
        row, other = _row_hinge(body, a, b)
        rp, op = body.hinges[row].position, body.hinges[other].position
        offset = (op[0] - rp[0], op[1] - rp[1])
        column = STACKED if offset == (0, 0) else 1 + OFFSETS.index(offset)
        gene = _gene(genotype, rp[:2], column)
        assert w[row][other] == gene  # x_row' += gene * x_other (paper eq. 1)
    assert len(params.connections) == len(neighbour_pairs(body))


@PROPERTY
@given(bodies(), seeds)
def test_forward_of_inverse_is_identity(body: Body, seed: int):
    rng = np.random.default_rng(seed)
    genotype = random_brain_genotype(rng)
    slots = gene_slots(body)
    learned = rng.normal(0.0, 2.0, size=slots.size)
    written = inverse(genotype, slots, learned)
    assert np.array_equal(brain_vector(written, slots), learned)
    assert forward(written, body) == brain_parameters(slots, learned)


@PROPERTY
@given(bodies(), seeds)
def test_inverse_touches_exactly_the_genes_forward_reads(body: Body, seed: int):
    rng = np.random.default_rng(seed)
    genotype = random_brain_genotype(rng)
    before = genotype.copy()
    slots = gene_slots(body)
    learned = brain_vector(genotype, slots) + 1.0 + rng.random(slots.size)  # every used gene changes
    written = inverse(genotype, slots, learned)
    assert np.array_equal(genotype, before)  # the input is not modified
    changed = {(int(r), int(c)) for r, c in zip(*np.nonzero(written != genotype), strict=True)}
    assert changed == set(slots.genes)
    # ...and the genes forward reads are exactly the slots: perturbing any other gene leaves the brain alone.
    poked = genotype.copy()
    unused = np.ones(SHAPE, dtype=bool)
    rows, cols = slots.rows_cols()
    unused[rows, cols] = False
    poked[unused] += 7.0
    assert forward(poked, body) == forward(genotype, body)


@PROPERTY
@given(bodies())
def test_gene_slots_are_distinct_and_stable(body: Body):
    slots = gene_slots(body)
    assert len(set(slots.genes)) == len(slots.genes)
    assert gene_slots(body) == slots
    assert len(slots.hinge_gene) == len(body.hinges)
    assert all(0 <= r < 440 and 0 <= c < 14 for r, c in slots.genes)
    used = set(slots.hinge_gene) | {g for _, _, g, _ in slots.connection_gene}
    assert used - {NO_GENE} == set(range(slots.size))
    centre = {i for i, h in enumerate(body.hinges) if h.position[:2] == (0, 0)}
    assert {i for i, g in enumerate(slots.hinge_gene) if g == NO_GENE} == centre


def test_a_hinge_above_the_core_reads_no_gene():
    # core -> brick (front, rolled 90: its left face points up) -> brick up at (1,0,1) whose
    # left face points back -> hinge at (0,0,1), in the core's 2D cell, which has no row. A
    # hinge on the upper brick's front, (1,0,2), is its neighbour (tree distance 2).
    body = build_body(
        [
            ModuleSpec(0, "core"),
            ModuleSpec(1, "brick", 0, "front", 90),
            ModuleSpec(2, "brick", 1, "left"),
            ModuleSpec(3, "hinge", 2, "left"),
            ModuleSpec(4, "hinge", 2, "front"),
        ]
    )
    assert [(h.id, h.position) for h in body.hinges] == [(4, (1, 0, 2)), (3, (0, 0, 1))]
    slots = gene_slots(body)
    row = cell_index(1, 0)
    # Hinge 4 owns its row; the pair's gene is in the row of the larger cell index: (1,0) > centre.
    assert slots.genes == ((row, 0), (row, 4))  # column 4 is offset (-1, 0)
    assert slots.hinge_gene == (0, NO_GENE)
    genotype = random_brain_genotype(np.random.default_rng(0))
    params = forward(genotype, body)
    assert params.hinge_weights == (genotype[row, 0], 0.0)
    assert [(c.a, c.b, c.weight) for c in params.connections] == [(0, 1, genotype[row, 4])]
    learned = np.array([0.3, -0.7])
    assert forward(inverse(genotype, slots, learned), body) == brain_parameters(slots, learned)


def test_a_connection_held_by_a_hinge_in_the_core_s_cell_reads_no_gene():
    # The mirror image of the body above, on the core's back: the hinge above the core, (0,0,1),
    # now has the larger cell index (the centre's, 220, against (-1,0)'s 219), so the pair's gene
    # would sit in the centre's row, which does not exist: the connection reads no gene, weight 0.
    body = build_body(
        [
            ModuleSpec(0, "core"),
            ModuleSpec(1, "brick", 0, "back", 90),
            ModuleSpec(2, "brick", 1, "left"),
            ModuleSpec(3, "hinge", 2, "left"),
            ModuleSpec(4, "hinge", 2, "front"),
        ]
    )
    assert [(h.id, h.position) for h in body.hinges] == [(4, (-1, 0, 2)), (3, (0, 0, 1))]
    slots = gene_slots(body)
    assert slots.genes == ((cell_index(-1, 0), 0),)
    assert slots.hinge_gene == (0, NO_GENE)
    assert slots.connection_gene == ((0, 1, NO_GENE, -1),)
    genotype = random_brain_genotype(np.random.default_rng(0))
    params = forward(genotype, body)
    assert params.hinge_weights == (genotype[cell_index(-1, 0), 0], 0.0)
    assert [(c.a, c.b, c.weight) for c in params.connections] == [(0, 1, 0.0)]


def test_mutation_follows_the_spec_and_the_seed():
    genotype = random_brain_genotype(np.random.default_rng(1))
    child = mutate(genotype, np.random.default_rng(2))
    assert np.array_equal(child, mutate(genotype, np.random.default_rng(2)))
    changed = child != genotype
    assert 0.78 < changed.mean() < 0.82  # probability 0.8 per gene (6160 genes)
    assert np.std((child - genotype)[changed]) == pytest.approx(0.5, rel=0.05)
    assert not np.array_equal(child, mutate(genotype, np.random.default_rng(3)))


class ZeroDraws:
    """A generator whose uniform draws are all 0.0 (the smallest ``random()`` returns) and whose
    normal draws are all one standard deviation."""

    def random(self, size):
        return np.zeros(size)

    def normal(self, loc, scale, size):
        return np.full(size, loc + scale)


def test_a_mutation_probability_of_zero_never_changes_a_gene():
    genotype = random_brain_genotype(np.random.default_rng(3))
    np.testing.assert_array_equal(mutate(genotype, ZeroDraws(), probability=0.0), genotype)
    # Any positive probability takes a draw of 0.0: every gene gets its N(0, sigma) step.
    np.testing.assert_array_equal(mutate(genotype, ZeroDraws(), probability=1e-9, sigma=0.25), genotype + 0.25)


def test_random_genotype_is_seeded_and_bounded():
    # The default scale is 1: every gene uniform in [-1, 1], the generator's first draws.
    default = random_brain_genotype(np.random.default_rng(5))
    np.testing.assert_array_equal(default, np.random.default_rng(5).uniform(-1.0, 1.0, size=SHAPE))
    a = random_brain_genotype(np.random.default_rng(5), scale=2.0)
    assert np.array_equal(a, random_brain_genotype(np.random.default_rng(5), scale=2.0))
    assert a.min() >= -2.0 and a.max() <= 2.0 and a.std() > 1.0


def test_inverse_writes_floats_into_an_integer_genotype():
    body = _plus()
    slots = gene_slots(body)
    learned = np.linspace(-0.75, 0.75, slots.size)
    written = inverse(np.zeros(SHAPE, dtype=int), slots, learned)
    assert written.dtype == np.float64
    np.testing.assert_array_equal(brain_vector(written, slots), learned)
