#!/usr/bin/env python3
"""Regenerate the shared test vectors: four robots and their CPG joint-target sequences.

    python tests/vectors/generate.py            # rewrite the files in tests/vectors/
    python tests/vectors/generate.py --check    # exit 1 if the committed files are stale

Each robot NAME in :data:`NAMES` gets ``NAME.robot.json`` (canonical robot.json) and
``NAME.targets.json``: the joint targets (rad, hinge order) returned by the first 200 calls of a
fresh :class:`shared_cpg.Controller` ticking at 20 Hz (10 s), once unsteered (``tick(None)``)
and once steered by a fixed theta sequence (``tick(theta[k])``). The simulator's and the
firmware's tests read these same files, so both worlds are held to the same brain; a test
(``tests/shared_cpg/test_vectors.py``) checks they still equal a fresh regeneration.

The robots are written down here by hand, module by module, with fixed weights of order 1, so
the vectors depend on :mod:`shared_cpg` alone (not on any genotype code). Standard library only.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from shared_cpg import (  # noqa: E402
    BrainParameters,
    Connection,
    Controller,
    ModuleSpec,
    Robot,
    build_body,
    dumps_robot,
    neighbour_pairs,
)

NAMES = ("snake", "plus", "spider", "stacked")
CONTROL_HZ = 20.0
TICKS = 200  # 10 s at 20 Hz; tick k happens at t = k / CONTROL_HZ


def _m(module_id: int, module_type: str, parent: int | None = None, face: str | None = None, rotation: int = 0):
    return ModuleSpec(module_id, module_type, parent, face, rotation)


#: The bodies. Grid cells (x forward, y left, z up) are noted beside each module.
BODIES: dict[str, list[ModuleSpec]] = {
    # A chain of hinges through the core, lying across it (y axis), rotations alternating 0/90:
    # three hinges on the left (steered as left joints), two on the right.
    "snake": [
        _m(0, "core"),
        _m(1, "hinge", 0, "left", 0),  # (0, 1, 0)
        _m(2, "hinge", 1, "front", 90),  # (0, 2, 0)
        _m(3, "hinge", 2, "front", 0),  # (0, 3, 0)
        _m(4, "hinge", 0, "right", 90),  # (0, -1, 0)
        _m(5, "hinge", 4, "front", 0),  # (0, -2, 0)
    ],
    # "+": a hinge on each core face and a brick or a hinge beyond each.
    "plus": [
        _m(0, "core"),
        _m(1, "hinge", 0, "front", 0),  # (1, 0, 0)
        _m(2, "hinge", 0, "back", 90),  # (-1, 0, 0)
        _m(3, "hinge", 0, "left", 0),  # (0, 1, 0)
        _m(4, "hinge", 0, "right", 90),  # (0, -1, 0)
        _m(5, "brick", 1, "front", 0),  # (2, 0, 0)
        _m(6, "hinge", 2, "front", 0),  # (-2, 0, 0)
        _m(7, "hinge", 3, "front", 90),  # (0, 2, 0)
        _m(8, "brick", 4, "front", 0),  # (0, -2, 0)
    ],
    # Spider: four legs of two hinges each (a 0 degree hip, a 90 degree knee), nine modules.
    "spider": [
        _m(0, "core"),
        _m(1, "hinge", 0, "front", 0),  # (1, 0, 0)
        _m(2, "hinge", 0, "back", 0),  # (-1, 0, 0)
        _m(3, "hinge", 0, "left", 0),  # (0, 1, 0)
        _m(4, "hinge", 0, "right", 0),  # (0, -1, 0)
        _m(5, "hinge", 1, "front", 90),  # (2, 0, 0)
        _m(6, "hinge", 2, "front", 90),  # (-2, 0, 0)
        _m(7, "hinge", 3, "front", 90),  # (0, 2, 0)
        _m(8, "hinge", 4, "front", 90),  # (0, -2, 0)
    ],
    # Stacked: a brick rolled 90 degrees has its left face pointing up, so hinges 2 and 3 rise
    # above it and share the 2D cell (1, 0) at z = 1 and z = 2 (brain genotype column 13).
    "stacked": [
        _m(0, "core"),
        _m(1, "brick", 0, "front", 90),  # (1, 0, 0)
        _m(4, "hinge", 0, "left", 0),  # (0, 1, 0)
        _m(5, "hinge", 0, "right", 90),  # (0, -1, 0)
        _m(2, "hinge", 1, "left", 0),  # (1, 0, 1)
        _m(6, "hinge", 1, "front", 0),  # (2, 0, 0)
        _m(3, "hinge", 2, "front", 90),  # (1, 0, 2)
        _m(7, "brick", 5, "front", 0),  # (0, -2, 0)
    ],
}

#: Own weights w_i by hinge id; stacked hinges 2 and 3 share one, as the brain genotype makes them.
HINGE_WEIGHTS: dict[str, dict[int, float]] = {
    "snake": {1: 1.9, 2: -1.4, 3: 2.3, 4: -2.1, 5: 1.2},
    "plus": {1: 2.5, 2: -1.8, 3: 1.6, 4: -2.2, 6: 1.1, 7: -0.9},
    "spider": {1: 1.7, 2: -1.7, 3: 2.4, 4: -2.4, 5: 0.8, 6: -1.3, 7: 1.5, 8: -0.6},
    "stacked": {2: 1.8, 3: 1.8, 4: -2.2, 5: 1.4, 6: -1.1},
}

#: Connection weights, cycled over the neighbouring pairs in hinge order (SPEC 3).
CONNECTION_WEIGHTS = (0.75, -1.2, 0.4, -0.55, 1.05, -0.3, 0.9, -0.85, 0.6, -1.5, 0.25, -0.65, 1.3)


def vector_robot(name: str) -> Robot:
    """The test-vector robot ``name`` (one of :data:`NAMES`)."""
    body = build_body(BODIES[name])
    weights = HINGE_WEIGHTS[name]
    hinge_weights = tuple(weights[h.id] for h in body.hinges)
    pairs = neighbour_pairs(body)
    connections = tuple(
        Connection(a, b, CONNECTION_WEIGHTS[k % len(CONNECTION_WEIGHTS)]) for k, (a, b) in enumerate(pairs)
    )
    meta = {"purpose": f"shared test vector '{name}' (tests/vectors/README.md)"}
    return Robot(name, body, BrainParameters(hinge_weights, connections), control_hz=CONTROL_HZ, meta=meta)


def theta_sequence(ticks: int = TICKS) -> list[float]:
    """A fixed theta per tick: every value pi * (m - 99) / 100, m = 0..199, visited in the order
    m = 37 k mod 200, so the sign flips often and the sweep holds 0, +-0.99 pi and exactly pi."""
    return [math.pi * (((37 * k) % 200) - 99) / 100.0 for k in range(ticks)]


def target_sequences(robot: Robot, thetas: list[float]) -> tuple[list[list[float]], list[list[float]]]:
    """(unsteered, steered) joint targets of two fresh controllers over ``len(thetas)`` ticks."""
    free, steered = Controller(robot), Controller(robot)
    return [free.tick(None) for _ in thetas], [steered.tick(theta) for theta in thetas]


def targets_document(name: str, robot: Robot) -> dict:
    thetas = theta_sequence()
    unsteered, steered = target_sequences(robot, thetas)
    return {
        "robot": f"{name}.robot.json",
        "control_hz": robot.control_hz,
        "ticks": len(thetas),
        "hinge_ids": [h.id for h in robot.body.hinges],
        "theta": thetas,
        "unsteered": unsteered,
        "steered": steered,
    }


def dumps_targets(document: dict) -> str:
    """JSON with one tick per line (diffable, and every float written with repr, exactly)."""
    lines = ["{"]
    items = list(document.items())
    for i, (key, value) in enumerate(items):
        comma = "," if i < len(items) - 1 else ""
        if key in ("unsteered", "steered"):
            rows = ",\n".join("    " + json.dumps(row, allow_nan=False) for row in value)
            lines.append(f"  {json.dumps(key)}: [\n{rows}\n  ]{comma}")
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value, allow_nan=False)}{comma}")
    lines.append("}")
    return "\n".join(lines) + "\n"


def rendered_files() -> dict[str, str]:
    """File name -> exact text of every vector file."""
    files = {}
    for name in NAMES:
        robot = vector_robot(name)
        files[f"{name}.robot.json"] = dumps_robot(robot)
        files[f"{name}.targets.json"] = dumps_targets(targets_document(name, robot))
    return files


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=HERE, help="folder to write into (default: %(default)s)")
    parser.add_argument("--check", action="store_true", help="compare with the files in --out instead of writing")
    args = parser.parse_args(argv)
    stale = []
    for file_name, text in rendered_files().items():
        path = args.out / file_name
        if args.check:
            if not path.exists() or path.read_text(encoding="utf-8") != text:
                stale.append(file_name)
        else:
            _write_atomically(path, text)
            print(f"wrote {path}")
    if stale:
        print(f"stale test vectors: {', '.join(stale)} (run python tests/vectors/generate.py)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
