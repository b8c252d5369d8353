"""Cheaper robot self-collision: merged collision boxes and contact exclusion.

Two options of :class:`sim.physics.model.PhysicsSettings`, both off by default. Each edits the spec that
:func:`sim.physics.model.build_spec` has built, from what MuJoCo compiles of it (a probe compile of a copy),
so they see exactly MuJoCo's bodies, rigid groups and boxes.

**Merged collision boxes** (:func:`merge_collision_boxes`). Within one rigid group (bodies welded
together: a module and the bricks and hinge frames rigidly attached to it; MuJoCo's ``weldid``),
two colliding boxes whose union is itself a box (equal extents along two axes, touching or
overlapping along the third) collide as that one box, repeatedly until no two merge. The union of
the colliding geometry is unchanged. The original boxes stay, as mass and visuals that collide
with nothing; the merged box has no mass and sits in geom group 3 (not drawn by default), so body
masses, centres of mass and inertias are those of the unmerged model by construction. Inside one
module nothing merges (a hinge's servo and plate form a T, and its frame is in another rigid
group than its servo); what merges is bricks welded to each other with the same cross section:
a brick on a brick's front, left or right face with rotation 0.

**Contact exclusion** (:func:`self_contact_pairs`, :func:`exclude_unreachable_pairs`). MuJoCo
never tests two bodies of one rigid group, nor two bodies whose rigid groups are parent and child
(one hinge between them; ``filterparent``). What is left are pairs with two or more hinges on the
tree path between them (a limb and its grandparent group, two limbs on one module, ...). For each
such pair, and each pair of their boxes, a branch and bound over the joint angles of that path
proves the boxes never touch, finds a configuration where they touch, or gives up:

* the configuration space is the box of joint ranges on the path, each widened by
  :data:`ANGLE_MARGIN_RAD` (MuJoCo's joint limits are soft);
* for a cell of it with centre ``c`` and half-widths ``w_i``, every point of a box moves at most
  ``delta = sum_i 2 rho_i sin(w_i / 2)`` from where it is at ``c``: changing joint ``i`` alone
  turns the point about joint ``i``'s axis, along a chord of at most ``2 r sin(w_i / 2)``, with
  ``r`` at most ``rho_i``, the distance from joint ``i``'s anchor to the next anchor on the path,
  plus the next, ..., plus the farthest corner of the box (each a fixed distance in one rigid
  group, so a bound over every configuration);
* the separating-axis test at ``c`` (15 axes) gives a lower bound of the distance between the two
  boxes (the largest gap between their projections on one axis); if it exceeds
  ``delta_1 + delta_2 + DISTANCE_MARGIN_M``, the boxes do not touch anywhere in the cell;
* if the boxes overlap at ``c`` (no axis separates them), the pair can touch: ``c`` is the witness;
* otherwise the cell is split in two along the joint with the largest ``rho_i w_i``.

A pair is excluded only when every cell of every pair of its boxes is proven separated; a pair
left undecided after :data:`MAX_CELLS` cells is not excluded. The proof is exact arithmetic on
bounds except for floating-point rounding, which the distance margin covers by orders of
magnitude. It uses the model's geometry only: a pair that never touches never produces a contact,
so excluding it leaves every trajectory bit for bit as it was (tested).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import mujoco
import numpy as np

#: Joint ranges are widened by this much in the proof: a limit is a soft constraint, and a joint
#: pushed by the ground or by its neighbours passes it by a little.
ANGLE_MARGIN_RAD = 0.1
#: Two boxes are proven apart only with at least this much room to spare.
DISTANCE_MARGIN_M = 0.002
#: Cells of the branch and bound per pair of boxes before a pair is left undecided (kept).
MAX_CELLS = 20_000
#: Merged boxes are in this geom group (MuJoCo draws groups 0-2 by default).
MERGED_GROUP = 3
_TOLERANCE_M = 1e-9


# --- merged collision boxes ---


@dataclass(frozen=True)
class AlignedBox:
    """An axis-aligned box ``lo``..``hi`` (m) in a rigid group's frame; ``members``: geom ids."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    members: tuple[int, ...]


def union_if_box(a: AlignedBox, b: AlignedBox, *, tolerance_m: float = _TOLERANCE_M) -> AlignedBox | None:
    """The union of two boxes when it is a box (two axes' extents equal, the third touching or
    overlapping), else None."""
    same = [abs(a.lo[k] - b.lo[k]) <= tolerance_m and abs(a.hi[k] - b.hi[k]) <= tolerance_m for k in range(3)]
    if sum(same) < 2:
        return None
    k = same.index(False) if not all(same) else 0
    if b.lo[k] > a.hi[k] + tolerance_m or a.lo[k] > b.hi[k] + tolerance_m:
        return None
    lo = tuple(min(x, y) for x, y in zip(a.lo, b.lo, strict=True))
    hi = tuple(max(x, y) for x, y in zip(a.hi, b.hi, strict=True))
    return AlignedBox(lo, hi, a.members + b.members)  # type: ignore[arg-type]


def merge_aligned_boxes(boxes: list[AlignedBox]) -> list[AlignedBox]:
    """Merge pairs whose union is a box until none does (the union of all is unchanged)."""
    boxes = list(boxes)
    merged = True
    while merged:
        merged = False
        for i, j in itertools.combinations(range(len(boxes)), 2):
            union = union_if_box(boxes[i], boxes[j])
            if union is not None:
                boxes[i] = union
                del boxes[j]
                merged = True
                break
    return boxes


def _colliding_boxes(model: mujoco.MjModel) -> list[int]:
    """Robot box geoms that collide with something."""
    return [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] != 0
        and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]


def _contact_properties(model: mujoco.MjModel, g: int) -> tuple:
    return (
        int(model.geom_contype[g]),
        int(model.geom_conaffinity[g]),
        int(model.geom_condim[g]),
        int(model.geom_priority[g]),
        *np.round(model.geom_friction[g], 12),
        *np.round(model.geom_solref[g], 12),
        *np.round(model.geom_solimp[g], 12),
        float(model.geom_margin[g]),
        float(model.geom_gap[g]),
    )


def mergeable_boxes(model: mujoco.MjModel) -> list[AlignedBox]:
    """The merged boxes of a compiled model (only those of two or more members), each in the frame
    of its rigid group's root body at the model's reference pose."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    groups: dict[tuple, list[AlignedBox]] = {}
    for g in _colliding_boxes(model):
        weld = int(model.body_weldid[model.geom_bodyid[g]])
        frame = data.xmat[weld].reshape(3, 3)
        rotation = frame.T @ data.geom_xmat[g].reshape(3, 3)
        if not np.allclose(np.abs(rotation), np.round(np.abs(rotation)), atol=1e-9):
            continue  # not aligned with its group's axes: left as it is
        centre = frame.T @ (data.geom_xpos[g] - data.xpos[weld])
        half = np.abs(rotation) @ model.geom_size[g]
        box = AlignedBox(tuple(centre - half), tuple(centre + half), (g,))
        groups.setdefault((weld, _contact_properties(model, g)), []).append(box)
    return [box for boxes in groups.values() for box in merge_aligned_boxes(boxes) if len(box.members) > 1]


def merge_collision_boxes(spec: mujoco.MjSpec) -> list[tuple[str, tuple[str, ...]]]:
    """Replace, for collisions, the boxes of each rigid group by their merged boxes (module
    docstring). Returns (merged geom name, names of the boxes it replaces)."""
    model = spec.copy().compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    added = []
    for box in mergeable_boxes(model):
        names = tuple(model.geom(g).name for g in box.members)
        host = int(model.geom_bodyid[box.members[0]])
        weld = int(model.body_weldid[host])
        frame, host_frame = data.xmat[weld].reshape(3, 3), data.xmat[host].reshape(3, 3)
        centre = data.xpos[weld] + frame @ ((np.asarray(box.lo) + np.asarray(box.hi)) / 2)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(host_frame.T @ frame).ravel())
        template = spec.geom(names[0])
        name = "merged_" + "_".join(names)
        spec.body(model.body(host).name).add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=((np.asarray(box.hi) - np.asarray(box.lo)) / 2).tolist(),
            pos=(host_frame.T @ (centre - data.xpos[host])).tolist(),
            quat=quat.tolist(),
            mass=0.0,
            contype=template.contype,
            conaffinity=template.conaffinity,
            condim=template.condim,
            priority=template.priority,
            friction=list(template.friction),
            solref=list(template.solref),
            solimp=list(template.solimp),
            margin=template.margin,
            gap=template.gap,
            group=MERGED_GROUP,
            rgba=[0.5, 0.5, 0.5, 0.3],
        )
        for member in names:
            spec.geom(member).contype, spec.geom(member).conaffinity = 0, 0
        added.append((name, names))
    return added


# --- contact exclusion ---


@dataclass(frozen=True)
class PairVerdict:
    """A pair of robot bodies MuJoCo would test for contact.

    Attributes:
        body1, body2: body names.
        verdict: ``unreachable`` (proven never to touch), ``touches`` (a witness configuration
            exists) or ``undecided`` (neither within :data:`MAX_CELLS`; not excluded).
        witness: joint name -> angle (rad) of a configuration where two of their boxes overlap.
    """

    body1: str
    body2: str
    verdict: str
    witness: dict[str, float] | None = None


@dataclass(frozen=True)
class _Link:
    """One body on the path from the common ancestor: its offset and its hinge (if any)."""

    position: np.ndarray
    rotation: np.ndarray
    anchor: np.ndarray | None
    axis: np.ndarray | None
    joint: int


def _filtered_by_mujoco(model: mujoco.MjModel, b1: int, b2: int) -> bool:
    """MuJoCo's own body-pair filter (same rigid group, or parent and child groups)."""
    w1, w2 = int(model.body_weldid[b1]), int(model.body_weldid[b2])
    if w1 == w2:
        return True
    if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT or w1 == 0 or w2 == 0:
        return False
    p1 = int(model.body_weldid[model.body_parentid[w1]])
    p2 = int(model.body_weldid[model.body_parentid[w2]])
    return w1 == p2 or w2 == p1


def _excluded(model: mujoco.MjModel, b1: int, b2: int) -> bool:
    lo, hi = min(b1, b2), max(b1, b2)
    return bool(np.any(model.exclude_signature == (lo << 16) + hi))


def _ancestors(model: mujoco.MjModel, b: int) -> list[int]:
    path = [b]
    while path[-1] != 0:
        path.append(int(model.body_parentid[path[-1]]))
    return path


def _chain(model: mujoco.MjModel, ancestor: int, b: int) -> list[_Link] | None:
    """The bodies from below ``ancestor`` down to ``b``; None if one has a joint other than one hinge."""
    bodies = []
    while b != ancestor:
        bodies.append(b)
        b = int(model.body_parentid[b])
    links = []
    for body in reversed(bodies):
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, model.body_quat[body])
        count, first = int(model.body_jntnum[body]), int(model.body_jntadr[body])
        if count == 0:
            links.append(_Link(model.body_pos[body].copy(), rotation.reshape(3, 3), None, None, -1))
            continue
        if count > 1 or model.jnt_type[first] != mujoco.mjtJoint.mjJNT_HINGE or not model.jnt_limited[first]:
            return None
        axis = model.jnt_axis[first] / np.linalg.norm(model.jnt_axis[first])
        links.append(
            _Link(model.body_pos[body].copy(), rotation.reshape(3, 3), model.jnt_pos[first].copy(), axis, first)
        )
    return links


def _pose(links: list[_Link], angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (n, 3, 3) and positions (n, 3) of the chain's last body in the ancestor's frame."""
    n = angles.shape[0]
    rotation = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    position = np.zeros((n, 3))
    column = 0
    for link in links:
        position = position + rotation @ link.position
        rotation = rotation @ link.rotation
        if link.axis is None:
            continue
        theta = angles[:, column]
        column += 1
        k = np.array([[0.0, -link.axis[2], link.axis[1]], [link.axis[2], 0.0, -link.axis[0]],
                      [-link.axis[1], link.axis[0], 0.0]])  # fmt: skip
        turn = np.eye(3) + np.sin(theta)[:, None, None] * k + (1 - np.cos(theta))[:, None, None] * (k @ k)
        # x -> anchor + turn (x - anchor), in the body's frame
        position = position + rotation @ link.anchor - (rotation @ turn) @ link.anchor
        rotation = rotation @ turn
    return rotation, position


def _sat_gap(c1, a1, h1, c2, a2, h2) -> np.ndarray:
    """Largest gap between the projections of two boxes over the 15 separating axes: a lower
    bound of their distance, <= 0 exactly when they overlap. Centres (n, 3), axes (n, 3, 3)
    as columns, half sizes (3,)."""
    crosses = np.cross(a1[:, :, :, None], a2[:, :, None, :], axis=1).reshape(len(c1), 3, 9)
    axes = np.concatenate([a1, a2, crosses], axis=2)  # (n, 3, 15)
    norms = np.linalg.norm(axes, axis=1)
    valid = norms > 1e-9
    axes = axes / np.where(valid, norms, 1.0)[:, None, :]
    distance = np.abs(np.einsum("ni,nia->na", c2 - c1, axes))
    radius1 = np.abs(np.einsum("nik,nia->nak", a1, axes)) @ h1
    radius2 = np.abs(np.einsum("nik,nia->nak", a2, axes)) @ h2
    return np.where(valid, distance - radius1 - radius2, -np.inf).max(axis=1)


def _box_pair_verdict(model, chains, rhos, geoms, ranges) -> tuple[str, np.ndarray | None]:
    (links1, links2), (g1, g2) = chains, geoms
    m1 = sum(link.axis is not None for link in links1)
    lo, hi = ranges[:, 0][None, :].copy(), ranges[:, 1][None, :].copy()
    rho = np.concatenate(rhos)
    boxes = []
    for g in (g1, g2):
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, model.geom_quat[g])
        boxes.append((model.geom_pos[g], rotation.reshape(3, 3), model.geom_size[g]))
    cells = 0
    while len(lo):
        cells += len(lo)
        if cells > MAX_CELLS:
            return "undecided", None
        centre, half = (lo + hi) / 2, (hi - lo) / 2
        placed = []
        for links, angles, (pos, rot, _) in ((links1, centre[:, :m1], boxes[0]), (links2, centre[:, m1:], boxes[1])):
            rotation, position = _pose(links, angles)
            placed.append((position + rotation @ pos, rotation @ rot))
        gap = _sat_gap(placed[0][0], placed[0][1], boxes[0][2], placed[1][0], placed[1][1], boxes[1][2])
        if np.any(gap <= 0):
            return "touches", centre[int(np.argmin(gap))]
        keep = gap <= (2 * np.sin(half / 2)) @ rho + DISTANCE_MARGIN_M
        lo, hi, half = lo[keep], hi[keep], half[keep]
        axis = np.argmax(half * rho, axis=1)
        rows = np.arange(len(lo))
        middle = (lo[rows, axis] + hi[rows, axis]) / 2
        upper_lo, lower_hi = lo.copy(), hi.copy()
        upper_lo[rows, axis], lower_hi[rows, axis] = middle, middle
        lo, hi = np.concatenate([lo, upper_lo]), np.concatenate([lower_hi, hi])
    return "unreachable", None


def self_contact_pairs(model: mujoco.MjModel) -> tuple[PairVerdict, ...]:
    """Every pair of robot bodies whose boxes MuJoCo would test against each other (not
    filtered by MuJoCo, not already excluded), with the verdict of the proof (module docstring)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    boxes: dict[int, list[int]] = {}
    others: set[int] = set()
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        if b == 0 or not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            boxes.setdefault(b, []).append(g)
        else:
            others.add(b)
    verdicts = []
    for b1, b2 in itertools.combinations(sorted(boxes.keys() | others), 2):
        if _filtered_by_mujoco(model, b1, b2) or _excluded(model, b1, b2):
            continue
        pairs = [
            (g1, g2)
            for g1 in boxes.get(b1, [])
            for g2 in boxes.get(b2, [])
            if model.geom_contype[g1] & model.geom_conaffinity[g2]
            or model.geom_contype[g2] & model.geom_conaffinity[g1]
        ]
        if not pairs and b1 not in others and b2 not in others:
            continue  # their bitmasks never collide
        name1, name2 = model.body(b1).name, model.body(b2).name
        ancestor = next(a for a in _ancestors(model, b1) if a in set(_ancestors(model, b2)))
        chains = (_chain(model, ancestor, b1), _chain(model, ancestor, b2))
        if b1 in others or b2 in others or chains[0] is None or chains[1] is None:
            verdicts.append(PairVerdict(name1, name2, "undecided"))
            continue
        joints = [link.joint for chain in chains for link in chain if link.axis is not None]
        ranges = model.jnt_range[joints] + np.array([-ANGLE_MARGIN_RAD, ANGLE_MARGIN_RAD])
        verdict, witness = "unreachable", None
        for g1, g2 in pairs:
            rhos = [_reach(model, data, chain, g) for chain, g in zip(chains, (g1, g2), strict=True)]
            verdict, angles = _box_pair_verdict(model, chains, rhos, (g1, g2), ranges)
            if verdict == "touches":
                witness = {model.joint(j).name: float(a) for j, a in zip(joints, angles, strict=True)}
            if verdict != "unreachable":
                break
        verdicts.append(PairVerdict(name1, name2, verdict, witness))
    return tuple(verdicts)


def _reach(model: mujoco.MjModel, data: mujoco.MjData, links: list[_Link], g: int) -> np.ndarray:
    """rho_i of each hinge on the chain: a bound, over every configuration, of the distance from
    its anchor to any point of box ``g`` (anchor to anchor down the chain, then the farthest corner)."""
    anchors = [data.xanchor[link.joint] for link in links if link.axis is not None]
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    corners = data.geom_xpos[g] + (signs * model.geom_size[g]) @ data.geom_xmat[g].reshape(3, 3).T
    rho = np.zeros(len(anchors))
    if anchors:
        rho[-1] = np.linalg.norm(corners - anchors[-1], axis=1).max()
        for i in range(len(anchors) - 2, -1, -1):
            rho[i] = rho[i + 1] + np.linalg.norm(anchors[i + 1] - anchors[i])
    return rho


def exclude_unreachable_pairs(spec: mujoco.MjSpec) -> list[tuple[str, str]]:
    """Add an ``<exclude>`` for every robot body pair proven never to touch; returns the pairs."""
    pairs = [(v.body1, v.body2) for v in self_contact_pairs(spec.copy().compile()) if v.verdict == "unreachable"]
    for body1, body2 in pairs:
        spec.add_exclude(bodyname1=body1, bodyname2=body2)
    return pairs
