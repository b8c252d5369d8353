"""Random robots for property tests: hypothesis strategies and a seeded plain helper.

Everyone's tests import these (``from tests.strategies import bodies, robots, random_robot``).
Bodies are grown the way SPEC 1-2 develops a body: start from the core, repeatedly pick an
open face of a placed module, give it a random module type and rotation, and skip the face if
the new module would land on an occupied grid cell. So every generated body is valid (a tree
rooted at the core, at most :data:`shared_cpg.MAX_MODULES` modules, no two modules in one cell),
and every module type, face, rotation, 3D shape (hinges stacked in z) and hinge count from 0 to
9 can occur. Weights are finite floats; the neighbourhood of each hinge follows from the body.

* :func:`module_specs` - a list of :class:`shared_cpg.ModuleSpec` (what ``robot.json`` holds);
* :func:`bodies` - placed :class:`shared_cpg.Body` objects;
* :func:`robots` - :class:`shared_cpg.Robot` objects with random brains;
* :func:`robot_documents` - their ``robot.json`` dictionaries;
* :func:`random_robot` - one robot from an integer seed, without hypothesis (benchmarks,
  fixtures, scripts).

Every random choice of :func:`random_robot` flows from its seed (``random.Random(seed)``).
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from typing import Any

from hypothesis import strategies as st

from shared_cpg import (
    BRICK,
    CORE,
    FACES,
    HINGE,
    MAX_MODULES,
    Body,
    BrainParameters,
    Connection,
    ModuleSpec,
    PlacedModule,
    Robot,
    build_body,
    neighbour_pairs,
    robot_to_dict,
)
from shared_cpg.body import child_frame, core_module

__all__ = [
    "bodies",
    "brains",
    "grow_specs",
    "module_specs",
    "random_robot",
    "robot_documents",
    "robots",
]

CHILD_TYPES = (BRICK, HINGE)
ROTATIONS = (0, 90)


def grow_specs(
    choose: Callable[[int], int],
    *,
    n_modules: int,
    hinge_bias: Callable[[], str],
    rotation: Callable[[], int],
) -> list[ModuleSpec]:
    """Grow a body of up to ``n_modules`` modules from the core (ids 0, 1, ... in growth order).

    Args:
        choose: ``choose(k)`` returns an index in ``range(k)``: which open face to fill next.
        n_modules: the number of modules to aim for (1-10); growth stops earlier only when no
            open face is left.
        hinge_bias: returns the type of the next module (``"brick"`` or ``"hinge"``).
        rotation: returns the rotation of the next module (0 or 90).

    Returns:
        Module specs in growth order; :func:`shared_cpg.build_body` accepts them.
    """
    placed = {0: core_module(0)}
    specs = [ModuleSpec(0, CORE)]
    occupied = {(0, 0, 0)}
    open_faces = [(0, face) for face in FACES[CORE]]
    while len(specs) < n_modules and open_faces:
        parent_id, face = open_faces.pop(choose(len(open_faces)))
        module_type, module_rotation = hinge_bias(), rotation()
        position, orientation = child_frame(placed[parent_id], face, module_rotation)
        if position in occupied:
            continue  # SPEC 1: a module that would land on an occupied cell is not placed
        module_id = len(specs)
        spec = ModuleSpec(module_id, module_type, parent_id, face, module_rotation)
        parent = placed[parent_id]
        placed[module_id] = PlacedModule(
            module_id, module_type, parent_id, face, module_rotation, position, orientation, parent.depth + 1
        )
        specs.append(spec)
        occupied.add(position)
        open_faces.extend((module_id, f) for f in FACES[module_type])
    return specs


@st.composite
def module_specs(
    draw: st.DrawFn,
    *,
    min_modules: int = 1,
    max_modules: int = MAX_MODULES,
    hinge_probability: float | None = None,
    rotations: Sequence[int] = ROTATIONS,
    shuffle: bool = True,
) -> list[ModuleSpec]:
    """Module lists of valid random bodies.

    Args:
        min_modules: fewest modules to aim for (growth only stops short if no face is open).
        max_modules: most modules (at most 10).
        hinge_probability: if given, the chance that a module is a hinge; otherwise the type is
            drawn freely (hypothesis explores all-brick and all-hinge bodies too).
        rotations: the rotations allowed; ``(0,)`` gives bodies that stay in the ground plane.
        shuffle: also shuffle the list order and renumber ids, as a hand-written file may.
    """
    n_modules = draw(st.integers(min_modules, max_modules))
    if hinge_probability is None:
        pick_type = lambda: draw(st.sampled_from(CHILD_TYPES))  # noqa: E731
    else:
        pick_type = lambda: HINGE if draw(st.floats(0.0, 1.0, exclude_max=True)) < hinge_probability else BRICK  # noqa: E731
    specs = grow_specs(
        lambda k: draw(st.integers(0, k - 1)),
        n_modules=n_modules,
        hinge_bias=pick_type,
        rotation=lambda: draw(st.sampled_from(tuple(rotations))),
    )
    if shuffle and len(specs) > 1:
        new_ids = draw(st.permutations(range(len(specs))))
        order = draw(st.permutations(range(len(specs))))
        renamed = [
            ModuleSpec(new_ids[s.id], s.type, None if s.parent is None else new_ids[s.parent], s.face, s.rotation)
            for s in specs
        ]
        specs = [renamed[i] for i in order]
    return specs


def bodies(**kwargs: Any) -> st.SearchStrategy[Body]:
    """Placed random bodies; keyword arguments as for :func:`module_specs`."""
    return module_specs(**kwargs).map(build_body)


def _weights(scale: float) -> st.SearchStrategy[float]:
    return st.floats(-scale, scale, allow_nan=False, allow_infinity=False)


@st.composite
def brains(draw: st.DrawFn, body: Body, *, scale: float = 3.0) -> BrainParameters:
    """Random finite CPG weights in [-scale, scale] for ``body``: one per hinge and one per
    neighbouring pair (tree distance <= 2)."""
    hinge_weights = tuple(draw(_weights(scale)) for _ in body.hinges)
    connections = tuple(Connection(a, b, draw(_weights(scale))) for a, b in neighbour_pairs(body))
    return BrainParameters(hinge_weights, connections)


@st.composite
def robots(
    draw: st.DrawFn,
    *,
    min_hinges: int = 0,
    scale: float = 3.0,
    control_hz: st.SearchStrategy[float] | None = None,
    **body_kwargs: Any,
) -> Robot:
    """Random robots: a body from :func:`bodies` (``body_kwargs``), a brain from :func:`brains`.

    Args:
        min_hinges: reject bodies with fewer hinges (keep it small: growth draws are rejected).
        scale: weights are drawn from [-scale, scale].
        control_hz: strategy for the control rate; default always 20 Hz.
    """
    body = draw(bodies(**body_kwargs).filter(lambda b: len(b.hinges) >= min_hinges))
    brain = draw(brains(body, scale=scale))
    rate = 20.0 if control_hz is None else draw(control_hz)
    return Robot(id=f"random-{len(body.modules)}m-{len(body.hinges)}h", body=body, brain=brain, control_hz=rate)


def robot_documents(**kwargs: Any) -> st.SearchStrategy[dict[str, Any]]:
    """Canonical ``robot.json`` dictionaries of :func:`robots`."""
    return robots(**kwargs).map(robot_to_dict)


def random_robot(
    rng_seed: int,
    *,
    n_modules: int | None = None,
    hinge_probability: float = 0.6,
    scale: float = 1.5,
    rotations: Sequence[int] = ROTATIONS,
    control_hz: float = 20.0,
) -> Robot:
    """One random robot from an integer seed (same seed, same robot), without hypothesis.

    Args:
        rng_seed: seed of the ``random.Random`` every choice is drawn from.
        n_modules: modules to aim for; default drawn from 1-10.
        hinge_probability: chance that a grown module is a hinge.
        scale: weights are uniform in [-scale, scale].
        rotations: the rotations allowed.
        control_hz: the robot's control rate.
    """
    rng = random.Random(rng_seed)
    target = rng.randint(1, MAX_MODULES) if n_modules is None else n_modules
    specs = grow_specs(
        lambda k: rng.randrange(k),
        n_modules=target,
        hinge_bias=lambda: HINGE if rng.random() < hinge_probability else BRICK,
        rotation=lambda: rng.choice(tuple(rotations)),
    )
    body = build_body(specs)
    brain = BrainParameters(
        tuple(rng.uniform(-scale, scale) for _ in body.hinges),
        tuple(Connection(a, b, rng.uniform(-scale, scale)) for a, b in neighbour_pairs(body)),
    )
    return Robot(id=f"random-{rng_seed}", body=body, brain=brain, control_hz=control_hz)
