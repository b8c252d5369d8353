"""Terrains (SPEC 6): the seeded rugged height field and how MuJoCo sees it."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from shared_cpg import ModuleSpec, build_body
from sim.physics import terrain as terrain_module
from sim.physics.model import build_model
from sim.physics.terrain import FIELD_SAMPLES, FIELD_SIZE_M, MAX_HEIGHT_M, Terrain, heights, perlin, terrain_from_name

CORE_ONLY = build_body([ModuleSpec(0, "core")])


def fresh_heights(seed: int) -> np.ndarray:
    """Computed again, bypassing the per-process cache."""
    return terrain_module._rugged_heights.__wrapped__(seed)


def test_same_seed_same_terrain_bit_for_bit():
    a, b = fresh_heights(3), fresh_heights(3)
    assert a.tobytes() == b.tobytes()
    assert heights(Terrain("rugged", 3)).tobytes() == a.tobytes()


def test_different_seeds_differ():
    a, b = fresh_heights(0), fresh_heights(1)
    assert np.abs(a - b).max() > 0.01


def test_rugged_shape_range_and_grooves():
    h = heights(Terrain("rugged"))
    assert h.shape == (FIELD_SAMPLES, FIELD_SAMPLES) == (80, 80)
    assert h.max() == MAX_HEIGHT_M == 0.06
    assert h.min() == 0.0
    grooves = np.arange(80) % 3 == 2
    assert not h[grooves, :].any() and not h[:, grooves].any()
    bumps = h[~grooves][:, ~grooves]
    assert (bumps > 0).mean() > 0.95  # |noise| is zero only on a measure-zero set
    assert not h.flags.writeable


def test_flat_has_no_height_field():
    assert heights(Terrain("flat")) is None
    assert build_model(CORE_ONLY, terrain=Terrain("flat")).nhfield == 0


def test_perlin_vanishes_on_lattice_points_and_is_bounded():
    permutation = np.random.default_rng(0).permutation(256)
    x, y = np.meshgrid(np.arange(-5, 5), np.arange(-5, 5))
    assert np.all(perlin(x.astype(float), y.astype(float), permutation=permutation) == 0.0)
    rng = np.random.default_rng(1)
    values = perlin(rng.uniform(0, 50, 5000), rng.uniform(0, 50, 5000), permutation=permutation)
    assert np.abs(values).max() <= 1.0 + 1e-12
    assert values.std() > 0.1


def test_compiled_height_field_matches_the_heights_where_mujoco_casts_rays():
    """The layout (row = y, column = x, 8 x 8 m centred) is what MuJoCo's collision sees."""
    terrain = Terrain("rugged", 5)
    model = build_model(CORE_ONLY, terrain=terrain)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    field = heights(terrain)
    spacing = FIELD_SIZE_M / (FIELD_SAMPLES - 1)
    geomgroup = np.zeros(6, dtype=np.uint8)
    geomgroup[0] = 1
    geomid = np.zeros(1, dtype=np.int32)
    rng = np.random.default_rng(0)
    for _ in range(30):
        i, j = (int(v) for v in rng.integers(0, FIELD_SAMPLES, 2))
        x, y = -FIELD_SIZE_M / 2 + j * spacing, -FIELD_SIZE_M / 2 + i * spacing
        if abs(x) < 0.2 and abs(y) < 0.2:
            continue  # the robot stands there
        distance = mujoco.mj_ray(
            model, data, np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0]), geomgroup, 1, -1, geomid
        )
        assert 1.0 - distance == pytest.approx(field[i, j], abs=1e-6)


def test_terrain_names_and_bad_input():
    assert terrain_from_name("rugged:7") == Terrain("rugged", 7)
    assert Terrain("rugged", 7).name == "rugged:7"
    assert terrain_from_name("flat") == Terrain("flat")
    with pytest.raises(ValueError, match="terrain"):
        Terrain("hilly")
    with pytest.raises(ValueError, match="seed"):
        Terrain("rugged", -1)
    with pytest.raises(ValueError, match="KIND:SEED"):
        terrain_from_name("rugged:x")
