"""The robot body: a tree of RoboGen-like modules placed on an integer 3D grid (SPEC 1).

A body is built from a list of :class:`ModuleSpec` (what a ``robot.json`` file holds): each
module names its parent, the parent's face it hangs on and its rotation (0 or 90 degrees about
the parent-child axis). :func:`build_body` checks the tree and places every module:

* grid position: the core is (0, 0, 0); body frame x forward, y left, z up, so a module on the
  core's front face is at (1, 0, 0);
* orientation: an integer rotation matrix whose columns are the module's own x (away from its
  parent), y and z axes in the body frame. A child on face ``f`` of its parent is turned about the
  parent's z axis so that its x points out of ``f``, then rotated about its own x by its rotation.

An active hinge turns about its own y axis: with rotation 0 it bends up and down (the joint axis
lies in the horizontal plane), with rotation 90 it bends sideways. Hinges are numbered in
breadth-first order from the core, visiting faces in :data:`FACE_ORDER`; that order is the order
of the CPGs, of the joint targets and of the servo channels everywhere in the toolkit.

Standard library only: this module runs on the robot too.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

CORE = "core"
BRICK = "brick"
HINGE = "hinge"
MODULE_TYPES = (CORE, BRICK, HINGE)

#: Attachment faces of each module type, in the order breadth-first traversal visits them.
FACES = {
    CORE: ("front", "back", "left", "right"),
    BRICK: ("front", "left", "right"),
    HINGE: ("front",),
}
FACE_ORDER = ("front", "back", "left", "right")
ROTATIONS = (0, 90)
MAX_MODULES = 10

Vec3 = tuple[int, int, int]
Mat3 = tuple[Vec3, Vec3, Vec3]  # rows

IDENTITY: Mat3 = ((1, 0, 0), (0, 1, 0), (0, 0, 1))

# Rotation about z that turns a module's x axis to point out of each face (local frame).
_FACE_YAW: dict[str, Mat3] = {
    "front": IDENTITY,
    "left": ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    "back": ((-1, 0, 0), (0, -1, 0), (0, 0, 1)),
    "right": ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
}
_ROLL: dict[int, Mat3] = {
    0: IDENTITY,
    90: ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
}


class BodyError(ValueError):
    """A body description that cannot be a robot; ``field`` names the offending part."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


@dataclass(frozen=True)
class ModuleSpec:
    """One module as described in ``robot.json``; the core has no parent."""

    id: int
    type: str
    parent: int | None = None
    face: str | None = None
    rotation: int = 0


@dataclass(frozen=True)
class PlacedModule:
    """A module with its place in the body: grid cell, orientation and tree depth."""

    id: int
    type: str
    parent: int | None
    face: str | None
    rotation: int
    position: Vec3
    orientation: Mat3  # rows of the matrix whose columns are the module's x, y, z axes
    depth: int

    @property
    def axis_x(self) -> Vec3:
        return _column(self.orientation, 0)

    @property
    def axis_y(self) -> Vec3:
        return _column(self.orientation, 1)

    @property
    def axis_z(self) -> Vec3:
        return _column(self.orientation, 2)


@dataclass(frozen=True)
class Body:
    """A placed body tree. ``modules`` are in breadth-first order, the core first."""

    modules: tuple[PlacedModule, ...]

    @property
    def core(self) -> PlacedModule:
        return self.modules[0]

    @property
    def hinges(self) -> tuple[PlacedModule, ...]:
        """Active hinges in the toolkit's stable order (breadth-first, faces in FACE_ORDER)."""
        return tuple(m for m in self.modules if m.type == HINGE)

    def module(self, module_id: int) -> PlacedModule:
        for m in self.modules:
            if m.id == module_id:
                return m
        raise KeyError(module_id)

    def specs(self) -> tuple[ModuleSpec, ...]:
        return tuple(ModuleSpec(m.id, m.type, m.parent, m.face, m.rotation) for m in self.modules)

    def tree_distance(self, a: int, b: int) -> int:
        """Number of edges between modules ``a`` and ``b`` in the body tree."""
        parents = {m.id: m.parent for m in self.modules}
        depth = {m.id: m.depth for m in self.modules}
        distance = 0
        while a != b:
            if depth[a] >= depth[b]:
                a = parents[a]
            else:
                b = parents[b]
            distance += 1
        return distance


def _column(m: Mat3, j: int) -> Vec3:
    return (m[0][j], m[1][j], m[2][j])


def _matmul(a: Mat3, b: Mat3) -> Mat3:
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)) for i in range(3))  # type: ignore[return-value]


def child_frame(parent: PlacedModule, face: str, rotation: int) -> tuple[Vec3, Mat3]:
    """Grid cell and orientation of a module attached to ``face`` of ``parent``."""
    orientation = _matmul(parent.orientation, _matmul(_FACE_YAW[face], _ROLL[rotation]))
    step = _column(orientation, 0)
    position = tuple(p + s for p, s in zip(parent.position, step, strict=True))
    return position, orientation  # type: ignore[return-value]


def core_module(module_id: int) -> PlacedModule:
    """The core, with id ``module_id``, at the origin in the body frame."""
    return PlacedModule(module_id, CORE, None, None, 0, (0, 0, 0), IDENTITY, 0)


def build_body(specs: list[ModuleSpec] | tuple[ModuleSpec, ...], *, field: str = "body.modules") -> Body:
    """Check a module list and place it on the grid.

    Raises:
        BodyError: naming the offending module for an unknown type or face, a bad rotation, a
            missing or repeated id, a missing parent, a cycle, two children on one face, two
            modules in one grid cell, or more than :data:`MAX_MODULES` modules.
    """
    if len(specs) > MAX_MODULES:
        raise BodyError(field, f"expected at most {MAX_MODULES} modules, got {len(specs)}")
    by_id: dict[int, ModuleSpec] = {}
    for i, spec in enumerate(specs):
        where = f"{field}[{i}]"
        if spec.type not in MODULE_TYPES:
            raise BodyError(f"{where}.type", f"expected one of {', '.join(MODULE_TYPES)}, got {spec.type!r}")
        if spec.id in by_id:
            raise BodyError(f"{where}.id", f"expected a unique id, {spec.id} is used twice")
        if spec.rotation not in ROTATIONS:
            raise BodyError(f"{where}.rotation", f"expected 0 or 90, got {spec.rotation!r}")
        by_id[spec.id] = spec
    cores = [i for i, s in enumerate(specs) if s.type == CORE]
    if len(cores) != 1:
        raise BodyError(field, f"expected exactly one core module, got {len(cores)}")
    root = specs[cores[0]]
    if root.parent is not None:
        raise BodyError(f"{field}[{cores[0]}].parent", "expected no parent for the core")

    children: dict[int, dict[str, ModuleSpec]] = {s.id: {} for s in specs}
    index = {s.id: i for i, s in enumerate(specs)}
    for i, spec in enumerate(specs):
        if spec.type == CORE:
            continue
        where = f"{field}[{i}]"
        if spec.parent is None or spec.parent not in by_id:
            raise BodyError(f"{where}.parent", f"expected the id of another module, got {spec.parent!r}")
        parent = by_id[spec.parent]
        if spec.face not in FACES[parent.type]:
            raise BodyError(
                f"{where}.face",
                f"expected one of {', '.join(FACES[parent.type])} (faces of a {parent.type}), got {spec.face!r}",
            )
        if spec.face in children[spec.parent]:
            other = children[spec.parent][spec.face]
            raise BodyError(
                f"{where}.face",
                f"face {spec.face!r} of module {spec.parent} is already occupied by module {other.id}",
            )
        children[spec.parent][spec.face] = spec

    placed: list[PlacedModule] = [core_module(root.id)]
    occupied: dict[Vec3, int] = {(0, 0, 0): root.id}
    queue = deque(placed)
    while queue:
        parent = queue.popleft()
        for face in FACE_ORDER:
            spec = children[parent.id].get(face)
            if spec is None:
                continue
            position, orientation = child_frame(parent, face, spec.rotation)
            if position in occupied:
                raise BodyError(
                    f"{field}[{index[spec.id]}]",
                    f"expected a free grid cell, module {spec.id} lands on {position} held by module {occupied[position]}",
                )
            occupied[position] = spec.id
            module = PlacedModule(
                spec.id, spec.type, parent.id, face, spec.rotation, position, orientation, parent.depth + 1
            )
            placed.append(module)
            queue.append(module)
    if len(placed) != len(specs):
        reached = {m.id for m in placed}
        stray = next(i for i, s in enumerate(specs) if s.id not in reached)
        raise BodyError(
            f"{field}[{stray}].parent",
            f"expected a chain of parents leading to the core; module {specs[stray].id} is in a cycle",
        )
    return Body(tuple(placed))
