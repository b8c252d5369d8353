"""Merged collision boxes and contact exclusion (sim.collision): same shape and mass, exact
exclusions, and the model without them (the stage-1 default) left as it was."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from shared_cpg import ModuleSpec, build_body, load_robot
from sim.evolution.config import recorded_physics
from sim.physics.collision import MERGED_GROUP, AlignedBox, merge_aligned_boxes, self_contact_pairs, union_if_box
from sim.physics.evaluator import Simulation
from sim.physics.model import LEGACY_PHYSICS, STAGE1_PHYSICS, PhysicsSettings, build_model, build_spec
from sim.physics.terrain import Terrain

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
DIGESTS = Path(__file__).resolve().parent / "default_mjcf_digests.json"
FLAT = Terrain("flat")
#: Each option alone on the stage-1 default (the models the digests below were recorded from).
MERGED = dataclasses.replace(STAGE1_PHYSICS, merged_collision_boxes=True)
EXCLUDED = dataclasses.replace(STAGE1_PHYSICS, exclude_unreachable_pairs=True)

#: Bricks 1-2 in line on the core's front and 5-6 behind a hinge merge; brick 3 (on 1's left) could
#: merge with 1 alone but 1 merges with 2 first; brick 7 (rotation 90: another cross section) never.
BRICKS = build_body(
    [
        ModuleSpec(0, "core"),
        ModuleSpec(1, "brick", 0, "front"),
        ModuleSpec(2, "brick", 1, "front"),
        ModuleSpec(3, "brick", 1, "left"),
        ModuleSpec(7, "brick", 1, "right", 90),
        ModuleSpec(4, "hinge", 2, "front"),
        ModuleSpec(5, "brick", 4, "front"),
        ModuleSpec(6, "brick", 5, "front"),
    ]
)
#: Two sideways limbs on the core's front and left (they can swing into each other) and one on its
#: back (it can reach neither).
LIMBS = build_body(
    [
        ModuleSpec(0, "core"),
        ModuleSpec(1, "hinge", 0, "front", 90),
        ModuleSpec(2, "brick", 1, "front"),
        ModuleSpec(3, "brick", 2, "front"),
        ModuleSpec(4, "hinge", 0, "left", 90),
        ModuleSpec(5, "brick", 4, "front"),
        ModuleSpec(6, "brick", 5, "front"),
        ModuleSpec(7, "hinge", 0, "back"),
        ModuleSpec(8, "brick", 7, "front"),
    ]
)


def _box(lo, hi, member=0) -> AlignedBox:
    return AlignedBox(tuple(map(float, lo)), tuple(map(float, hi)), (member,))


def test_two_boxes_merge_only_when_their_union_is_a_box():
    a = _box((0, 0, 0), (1, 1, 1), 0)
    assert union_if_box(a, _box((1, 0, 0), (3, 1, 1), 1)) == AlignedBox((0.0, 0.0, 0.0), (3.0, 1.0, 1.0), (0, 1))
    assert union_if_box(a, _box((1, 0, 0), (3, 2, 1))) is None  # an L
    assert union_if_box(a, _box((1.5, 0, 0), (3, 1, 1))) is None  # a gap
    assert union_if_box(a, _box((0, 1, 0), (1, 2, 1))) is not None  # side by side in y
    # Three in a row become one; an odd one out stays.
    row = [_box((i, 0, 0), (i + 1, 1, 1), i) for i in range(3)] + [_box((0, 5, 0), (1, 6, 2), 9)]
    merged = merge_aligned_boxes(row)
    assert sorted(b.members for b in merged) == [(0, 1, 2), (9,)]


def _colliding_robot_boxes(model: mujoco.MjModel) -> list[int]:
    return [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] != 0 and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]


def _covered(model: mujoco.MjModel, grid: list[np.ndarray]) -> np.ndarray:
    """Which cells of a grid (cell centres per axis) the model's colliding robot boxes cover at
    the spawn pose (the boxes are axis-aligned there)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    x, y, z = np.meshgrid(*grid, indexing="ij")
    covered = np.zeros(x.shape, dtype=bool)
    for g in _colliding_robot_boxes(model):
        half = np.abs(data.geom_xmat[g].reshape(3, 3)) @ model.geom_size[g]
        lo, hi = data.geom_xpos[g] - half, data.geom_xpos[g] + half
        covered |= (x > lo[0]) & (x < hi[0]) & (y > lo[1]) & (y < hi[1]) & (z > lo[2]) & (z < hi[2])
    return covered


def _grid(*models: mujoco.MjModel) -> list[np.ndarray]:
    ends: list[set[float]] = [set(), set(), set()]
    for model in models:
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        for g in _colliding_robot_boxes(model):
            half = np.abs(data.geom_xmat[g].reshape(3, 3)) @ model.geom_size[g]
            for k in range(3):
                ends[k] |= {round(data.geom_xpos[g][k] - half[k], 9), round(data.geom_xpos[g][k] + half[k], 9)}
    return [(np.array(sorted(e))[1:] + np.array(sorted(e))[:-1]) / 2 for e in ends]


def test_merged_boxes_keep_masses_inertias_and_the_collision_shape():
    plain, merged = build_model(BRICKS, terrain=FLAT), build_model(BRICKS, terrain=FLAT, physics=MERGED)
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_subtreemass"):
        np.testing.assert_allclose(getattr(merged, field), getattr(plain, field), rtol=0, atol=1e-12)
    # Fewer boxes collide: bricks 1+2 and 5+6 are one box each, the rest as before.
    names = sorted(merged.geom(g).name for g in _colliding_robot_boxes(merged))
    assert len(names) == len(_colliding_robot_boxes(plain)) - 2
    assert "merged_m1_brick_m2_brick" in names and "merged_m5_brick_m6_brick" in names
    for name in ("m1_brick", "m2_brick", "m5_brick", "m6_brick"):
        g = merged.geom(name)
        assert (g.contype[0], g.conaffinity[0]) == (0, 0) and g.group[0] == 0  # mass and visual only
    box = merged.geom("merged_m1_brick_m2_brick")
    assert box.group[0] == MERGED_GROUP and box.conaffinity[0] == 1
    np.testing.assert_allclose(box.size, [0.0629, 0.0629 / 2, 0.0603 / 2], atol=1e-12)
    # The colliding geometry covers exactly the same space.
    grid = _grid(plain, merged)
    assert np.array_equal(_covered(merged, grid), _covered(plain, grid))
    # On the ground it stands where the unmerged robot stands.
    np.testing.assert_allclose(merged.body("core").pos, plain.body("core").pos, atol=1e-12)


def _excluded_pairs(model: mujoco.MjModel) -> set[frozenset[str]]:
    return {
        frozenset((model.body(int(s) >> 16).name, model.body(int(s) & 0xFFFF).name)) for s in model.exclude_signature
    }


@pytest.mark.parametrize("body", ["limbs", "spider", "gecko"])
def test_the_excluded_pairs_are_exactly_those_proven_unreachable(body):
    body = LIMBS if body == "limbs" else load_robot(EXAMPLES / f"{body}.robot.json").body
    plain, excluded = build_model(body, terrain=FLAT), build_model(body, terrain=FLAT, physics=EXCLUDED)
    verdicts = self_contact_pairs(plain)
    proven = {frozenset((v.body1, v.body2)) for v in verdicts if v.verdict == "unreachable"}
    assert proven and _excluded_pairs(excluded) == _excluded_pairs(plain) | proven
    assert not _excluded_pairs(plain) & proven  # MuJoCo's own exclusions are not proven again
    data = mujoco.MjData(plain)
    for v in verdicts:
        if v.verdict != "touches":
            continue
        # MuJoCo's own collision confirms the witness: two boxes of the pair touch there.
        data.qpos[:] = plain.qpos0
        for joint, angle in v.witness.items():
            data.qpos[plain.joint(joint).qposadr[0]] = angle
        mujoco.mj_kinematics(plain, data)
        geoms = [
            [g for g in _colliding_robot_boxes(plain) if plain.geom_bodyid[g] == plain.body(name).id]
            for name in (v.body1, v.body2)
        ]
        distance = min(mujoco.mj_geomDistance(plain, data, a, b, 0.01, None) for a in geoms[0] for b in geoms[1])
        assert distance <= 1e-9, (v, distance)


def test_limbs_that_can_meet_are_kept_and_limbs_that_cannot_are_excluded():
    verdicts = {frozenset((v.body1, v.body2)): v.verdict for v in self_contact_pairs(build_model(LIMBS, terrain=FLAT))}
    # The front and left limbs swing sideways into each other; the back limb reaches neither.
    assert verdicts[frozenset(("hinge_1", "hinge_4"))] == "touches"
    assert verdicts[frozenset(("hinge_1", "hinge_7"))] == "unreachable"
    assert verdicts[frozenset(("hinge_4", "hinge_7"))] == "unreachable"
    # Sampling is no proof, but a proven pair must never touch at a sampled configuration either.
    model = build_model(LIMBS, terrain=FLAT)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    unreachable = {pair for pair, verdict in verdicts.items() if verdict == "unreachable"}
    touched = set()
    for _ in range(300):
        data.qpos[:] = model.qpos0
        data.qpos[model.jnt_qposadr[hinges]] = rng.uniform(-1.047, 1.047, len(hinges))
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        for contact in data.contact[: data.ncon]:
            b1, b2 = model.geom_bodyid[contact.geom1], model.geom_bodyid[contact.geom2]
            if b1 and b2:
                touched.add(frozenset((model.body(b1).name, model.body(b2).name)))
    assert touched and not touched & unreachable


def test_excluding_unreachable_pairs_leaves_the_trajectory_bit_identical():
    """The front and left limbs are driven into each other (towards the witness of their
    contact): the kept pair collides, and the run with the exclusions is the same bit for bit."""
    verdicts = self_contact_pairs(build_model(LIMBS, terrain=FLAT))
    kept = {frozenset((v.body1, v.body2)) for v in verdicts if v.verdict != "unreachable"}
    (witness,) = [v.witness for v in verdicts if {v.body1, v.body2} == {"hinge_1", "hinge_4"}]
    targets = [np.clip(witness.get(f"hinge_{m.id}", 0.0), -1.0, 1.0) for m in LIMBS.hinges]
    runs, met = [], set()
    for physics in (STAGE1_PHYSICS, EXCLUDED):
        sim = Simulation(LIMBS, terrain=FLAT, physics=physics)
        assert (sim.model.nexclude > len(LIMBS.hinges)) == (physics is EXCLUDED)  # beyond frame-servo pairs
        sim.set_joint_targets(targets)
        for _ in range(20):
            sim.advance(0.05)
            for contact in sim.data.contact[: sim.data.ncon]:
                bodies = {sim.model.body(sim.model.geom_bodyid[g]).name for g in (contact.geom1, contact.geom2)}
                met |= {frozenset(bodies)} if "world" not in bodies else set()
        runs.append(sim.data.qpos.copy())
    assert met & kept  # a pair that was not excluded did collide
    assert np.array_equal(runs[0], runs[1])


def test_the_model_without_the_options_is_byte_identical_to_the_one_before_them():
    """MJCF digests of the examples' models, and of the two bodies above (bricks that merge, pairs
    that are excluded), as main built them before sim.physics.collision existed (commit 129bafc, MuJoCo
    4.1.0; "default" was then the stage-1 default, STAGE1_PHYSICS)."""
    recorded = json.loads(DIGESTS.read_text())
    if recorded["mujoco"] != mujoco.__version__:
        pytest.skip(f"digests recorded with MuJoCo {recorded['mujoco']}, running {mujoco.__version__}")
    for key, digest in recorded.items():
        if key == "mujoco":
            continue
        name, terrain, physics = key.split("|")
        body = {"BRICKS": BRICKS, "LIMBS": LIMBS}.get(name) or load_robot(EXAMPLES / f"{name}.robot.json").body
        ground = FLAT if terrain == "flat" else Terrain("rugged", seed=0)
        spec = build_spec(
            body,
            terrain=ground,
            physics=STAGE1_PHYSICS if physics == "default" else LEGACY_PHYSICS,
            targets=((1.0, -1.0),),
        )
        spec.compile()
        assert hashlib.sha256(spec.to_xml().encode()).hexdigest() == digest, key


def test_the_options_are_off_by_default_validated_and_off_in_old_databases():
    assert not PhysicsSettings().merged_collision_boxes and not PhysicsSettings().exclude_unreachable_pairs
    assert not LEGACY_PHYSICS.merged_collision_boxes and not LEGACY_PHYSICS.exclude_unreachable_pairs
    assert not STAGE1_PHYSICS.merged_collision_boxes and not STAGE1_PHYSICS.exclude_unreachable_pairs
    with pytest.raises(ValueError, match="merged_collision_boxes"):
        PhysicsSettings(merged_collision_boxes=1)
    stored = dataclasses.asdict(PhysicsSettings())
    del stored["merged_collision_boxes"], stored["exclude_unreachable_pairs"]  # written before they existed
    physics = recorded_physics({"physics": stored})
    assert not physics.merged_collision_boxes and not physics.exclude_unreachable_pairs
    assert recorded_physics({"physics": {**stored, "merged_collision_boxes": True}}).merged_collision_boxes
    # a database made with the stage-1 default (the reproduction study's) resumes with it
    assert recorded_physics({"physics": dataclasses.asdict(STAGE1_PHYSICS)}) == STAGE1_PHYSICS
