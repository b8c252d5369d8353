"""Morphological descriptors and tree edit distance of a robot body (SPEC 10).

The eight traits are the relative descriptors of Miras et al. (2018, "Search space analysis of
evolvable robot morphologies" and "Effects of environmental conditions on evolved robot
morphologies and behavior"), as implemented in the Revolve framework those papers used, adapted
to this toolkit's module set (core with 4 faces, brick with 3, active hinge with 1; at most
:data:`shared_cpg.MAX_MODULES` modules). Every trait lies in [0, 1]. With ``m`` modules in the
body (the core included), ``M`` = :data:`shared_cpg.MAX_MODULES`:

* ``size`` = m / M.
* ``proportion`` = short side / long side of the body's bounding box in the horizontal plane
  (grid cells, z dropped).
* ``limbs`` = extremities / their practical maximum, extremities being non-core modules without
  children; the maximum is ``m - 1`` for m < 6 and ``2 floor((m - 6) / 3) + (m - 6) mod 3 + 4``
  otherwise (Miras's closed form for trees of 4-face cores and 3-face bricks).
* ``symmetry`` = the better of the two mirror symmetries through the core in the horizontal plane
  (y -> -y and x -> -x): of the modules off the mirror plane, the fraction whose mirror cell holds
  a module of the same type. A body with no module off a plane scores 0 for that plane, as in
  Revolve (a straight snake along x scores 0).
* ``branching`` = fully branching modules (a core with 4 children, a brick with 3) / their
  practical maximum ``floor((m - 2) / 3)``; 0 for m < 5.
* ``coverage`` = occupied cells of the horizontal projection / area of its bounding box. For a
  flat body this is Miras's modules / (width x length); a module stacked above another counts once,
  so coverage stays within [0, 1] for 3D bodies.
* ``bricks`` = number of bricks / (M - 1), the share of the non-core module budget spent on bricks.
* ``hinges`` = number of active hinges / (M - 1).

Miras normalises the joints by the robot's own ``m - 2`` because Revolve counted only hinges with
a child; here every hinge is actuated, so both counts are taken relative to the same budget,
which keeps them comparable across bodies of different size.

The tree edit distance is computed with APTED (Pawlik and Augsten 2016, the ``apted`` package) on
the ordered module tree: one node per module, labelled ``face:type:rotation`` (the parent face it
hangs on, its type, its rotation; the core is ``core``), children ordered by
:data:`shared_cpg.body.FACE_ORDER`. Deleting, inserting or relabelling a node costs 1, so two
bodies that differ only in where a limb is attached (left versus right face) are one relabel
apart, and a limb moved elsewhere costs a deletion plus an insertion per module.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from apted import APTED, Config

from shared_cpg import BRICK, CORE, HINGE, MAX_MODULES, Body
from shared_cpg.body import FACE_ORDER

#: The eight traits, in the order of :func:`descriptor_vector`.
DESCRIPTOR_NAMES: tuple[str, ...] = (
    "size",
    "proportion",
    "limbs",
    "symmetry",
    "branching",
    "coverage",
    "bricks",
    "hinges",
)

_FULL_BRANCH = {CORE: 4, BRICK: 3}


def _children(body: Body) -> dict[int, list]:
    children: dict[int, list] = {m.id: [] for m in body.modules}
    for m in body.modules:
        if m.parent is not None:
            children[m.parent].append(m)
    return children


def limbs_limit(n_modules: int) -> int:
    """Practical maximum number of extremities of a body of ``n_modules`` (Miras et al. 2018)."""
    if n_modules < 6:
        return n_modules - 1
    return 2 * ((n_modules - 6) // 3) + (n_modules - 6) % 3 + 4


def branching_limit(n_modules: int) -> int:
    """Practical maximum number of fully branching modules (0 below 5 modules)."""
    return 0 if n_modules < 5 else (n_modules - 2) // 3


def _mirror_symmetry(cells: dict[tuple[int, int, int], str], axis: int) -> float:
    off_plane = [(p, kind) for p, kind in cells.items() if p[axis] != 0]
    if not off_plane:
        return 0.0
    mirrored = 0
    for p, kind in off_plane:
        q = list(p)
        q[axis] = -q[axis]
        if cells.get(tuple(q)) == kind:
            mirrored += 1
    return mirrored / len(off_plane)


def descriptors(body: Body) -> dict[str, float]:
    """The eight relative morphological traits of ``body`` (module docstring), each in [0, 1].

    Args:
        body: a placed body.

    Returns:
        A dict keyed by :data:`DESCRIPTOR_NAMES`, in that order.
    """
    m = len(body.modules)
    children = _children(body)
    cells = {mod.position: mod.type for mod in body.modules}
    xs = [p[0] for p in cells]
    ys = [p[1] for p in cells]
    extent_x = max(xs) - min(xs) + 1
    extent_y = max(ys) - min(ys) + 1
    projected = {(p[0], p[1]) for p in cells}

    extremities = sum(1 for mod in body.modules if mod.type != CORE and not children[mod.id])
    limit = limbs_limit(m)
    branching_modules = sum(
        1 for mod in body.modules if mod.type in _FULL_BRANCH and len(children[mod.id]) == _FULL_BRANCH[mod.type]
    )
    b_limit = branching_limit(m)
    n_bricks = sum(1 for mod in body.modules if mod.type == BRICK)
    n_hinges = sum(1 for mod in body.modules if mod.type == HINGE)
    budget = MAX_MODULES - 1
    return {
        "size": m / MAX_MODULES,
        "proportion": min(extent_x, extent_y) / max(extent_x, extent_y),
        "limbs": extremities / limit if limit > 0 else 0.0,
        "symmetry": max(_mirror_symmetry(cells, 1), _mirror_symmetry(cells, 0)),
        "branching": branching_modules / b_limit if b_limit > 0 else 0.0,
        "coverage": len(projected) / (extent_x * extent_y),
        "bricks": n_bricks / budget,
        "hinges": n_hinges / budget,
    }


def descriptor_vector(body: Body) -> np.ndarray:
    """The traits of :func:`descriptors` as an array in :data:`DESCRIPTOR_NAMES` order."""
    d = descriptors(body)
    return np.array([d[name] for name in DESCRIPTOR_NAMES], dtype=float)


def descriptor_distance(a: Body | Sequence[float], b: Body | Sequence[float]) -> float:
    """Euclidean distance between two bodies' descriptor vectors (the paper's "dd").

    Either argument may be a body or an already computed vector of the eight traits, so a
    stored population can be compared without rebuilding bodies.
    """
    va = descriptor_vector(a) if isinstance(a, Body) else np.asarray(a, dtype=float)
    vb = descriptor_vector(b) if isinstance(b, Body) else np.asarray(b, dtype=float)
    return float(np.linalg.norm(va - vb))


class _Node:
    __slots__ = ("label", "children")

    def __init__(self, label: str, children: list[_Node]):
        self.label = label
        self.children = children


class _UnitCost(Config):
    def rename(self, node1: _Node, node2: _Node) -> int:
        return int(node1.label != node2.label)

    def children(self, node: _Node) -> list[_Node]:
        return node.children


def module_tree(body: Body) -> _Node:
    """The ordered, labelled tree APTED compares (labels ``face:type:rotation``, core ``core``)."""
    children = _children(body)
    rank = {face: k for k, face in enumerate(FACE_ORDER)}

    def node(mod) -> _Node:
        label = CORE if mod.type == CORE else f"{mod.face}:{mod.type}:{mod.rotation}"
        kids = sorted(children[mod.id], key=lambda c: rank[c.face])
        return _Node(label, [node(c) for c in kids])

    return node(body.core)


def tree_edit_distance(a: Body, b: Body) -> float:
    """APTED tree edit distance between two bodies' module trees (unit costs; the paper's "td")."""
    return float(APTED(module_tree(a), module_tree(b), _UnitCost()).compute_edit_distance())


def max_normalised_similarity(distances: Sequence[float]) -> np.ndarray:
    """Turn distances into similarities, 1 - d / max(d) over the compared population (SPEC 10).

    All-zero distances (every child identical to its parent) give similarity 1. Non-finite
    entries (no parent) stay NaN.
    """
    d = np.asarray(distances, dtype=float)
    finite = d[np.isfinite(d)]
    top = finite.max() if finite.size else 0.0
    if top <= 0.0:
        return np.where(np.isfinite(d), 1.0, math.nan)
    return 1.0 - d / top
