"""Reading and writing ``robot.json`` (format documented in ``docs/robot-json.md``).

Reading is strict: anything that is not exactly a valid robot raises :class:`RobotFileError`,
whose message is one line naming the file, the field and what was expected. Writing is
canonical (fixed key order, modules in breadth-first order, connections in hinge order), so a
canonical file read and written again is the same bytes. Only ``json`` is used: this runs as
root on the Pi and must never build objects from data.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from .body import Body, BodyError, ModuleSpec, build_body
from .cpg import BrainParameters, Connection, neighbour_pairs
from .files import write_text_atomic
from .robot import DEFAULT_CONTROL_HZ, Robot
from .strict_json import DataFileError, FieldReader, describe, first_non_finite, is_int, parse

FORMAT = "robot.json"
VERSION = 1
SUPPORTED_VERSIONS = (1,)

#: The ranges the code runs (docs/robot-json.md): the CPG's exact propagation stays accurate and
#: finite for |weight| x 13 / control_hz up to about 1e7, the firmware and MuJoCo tick at 1 to 1000 Hz.
WEIGHT_MAX = 1e6
CONTROL_HZ_MIN = 1.0
CONTROL_HZ_MAX = 1000.0

_TOP_KEYS = {"format", "version", "id", "control_hz", "body", "brain", "meta"}
_MODULE_KEYS = {"id", "type", "parent", "face", "rotation"}


class RobotFileError(DataFileError):
    """A robot description that cannot be used; the message is one line."""


def robot_from_dict(data: Any, *, source: str = "<robot>", body: Body | None = None) -> Robot:
    """Validate a parsed ``robot.json`` document and build the :class:`Robot`.

    ``body``: the :class:`Body` that ``data["body"]`` builds, where the caller built it before
    from the same document (sim.physics.parallel keeps one per body document and worker); its modules
    are then not read and placed again. The rest of the document is read as always.
    """
    r = FieldReader(source, RobotFileError)
    # Format and version first: a file from a newer toolkit should say so, not list its new fields.
    top = r.obj(data, "", required=("format", "version"))
    if top["format"] != FORMAT:
        raise r.fail("format", f"expected {FORMAT!r}, got {describe(top['format'])}")
    version = top["version"]
    if not is_int(version) or version not in SUPPORTED_VERSIONS:
        raise r.fail(
            "version", f"expected one of {SUPPORTED_VERSIONS} (this toolkit's formats), got {describe(version)}"
        )
    r.obj(top, "", allowed=_TOP_KEYS, required=("id", "body", "brain"))
    robot_id = r.string(top["id"], "id")
    if not robot_id.isprintable():  # a lone surrogate or a control character cannot be printed or logged
        raise r.fail("id", f"expected printable text (no control characters or lone surrogates), got {ascii(robot_id)}")
    control_hz = r.number(
        top.get("control_hz", DEFAULT_CONTROL_HZ), "control_hz", low=CONTROL_HZ_MIN, high=CONTROL_HZ_MAX
    )
    meta = top.get("meta", {})
    r.obj(meta, "meta")
    bad = first_non_finite(meta, "meta")
    if bad:
        raise r.fail(bad, "expected a finite number (robot.json is strict JSON)")

    if body is None:
        body = _body_from_dict(r, top["body"])

    brain = _brain_from_dict(r, top["brain"], body)
    return Robot(id=robot_id, body=body, brain=brain, control_hz=control_hz, meta=meta)


def _brain_from_dict(r: FieldReader, brain_data: Any, body: Body) -> BrainParameters:
    """The CPG brain of a ``robot.json`` document (its ``brain`` field), checked against ``body``."""
    brain_obj = r.obj(brain_data, "brain", allowed={"type", "hinges", "connections"}, required=("type", "hinges"))
    if brain_obj["type"] != "cpg":
        raise r.fail("brain.type", f"expected 'cpg', got {describe(brain_obj['type'])}")
    hinge_ids = [h.id for h in body.hinges]
    order = {module_id: k for k, module_id in enumerate(hinge_ids)}
    weights = _hinge_weights(r, brain_obj["hinges"], hinge_ids, order)
    coupling = _coupling_weights(r, brain_obj.get("connections", []), body, hinge_ids, order)
    return BrainParameters(
        hinge_weights=tuple(weights[m] for m in hinge_ids),
        connections=tuple(Connection(a, b, coupling[(a, b)]) for a, b in sorted(coupling)),
    )


def _hinge_weights(r: FieldReader, hinges: Any, hinge_ids: list[int], order: dict[int, int]) -> dict[int, float]:
    """``brain.hinges``: one weight per hinge module, by module id."""
    weights: dict[int, float] = {}
    for i, h in enumerate(r.array(hinges, "brain.hinges")):
        where = f"brain.hinges[{i}]"
        r.obj(h, where, allowed={"module", "weight"}, required=("module", "weight"))
        module_id = r.integer(h["module"], f"{where}.module")
        if module_id not in order:
            raise r.fail(f"{where}.module", f"expected the id of a hinge module, got {module_id}")
        if module_id in weights:
            raise r.fail(f"{where}.module", f"hinge {module_id} is listed twice")
        weights[module_id] = r.number(h["weight"], f"{where}.weight", low=-WEIGHT_MAX, high=WEIGHT_MAX)
    missing = [m for m in hinge_ids if m not in weights]
    if missing:
        raise r.fail("brain.hinges", f"expected a weight for every hinge; hinge {missing[0]} has none")
    return weights


def _coupling_weights(
    r: FieldReader, connections: Any, body: Body, hinge_ids: list[int], order: dict[int, int]
) -> dict[tuple[int, int], float]:
    """``brain.connections``: one weight per pair of neighbouring hinges (a, b), a < b in hinge order."""
    pairs = set(neighbour_pairs(body))
    coupling: dict[tuple[int, int], float] = {}
    for i, c in enumerate(r.array(connections, "brain.connections")):
        where = f"brain.connections[{i}]"
        r.obj(c, where, allowed={"from", "to", "weight"}, required=("from", "to", "weight"))
        ends = []
        for key in ("from", "to"):
            module_id = r.integer(c[key], f"{where}.{key}")
            if module_id not in order:
                raise r.fail(f"{where}.{key}", f"expected the id of a hinge module, got {module_id}")
            ends.append(order[module_id])
        weight = r.number(c["weight"], f"{where}.weight", low=-WEIGHT_MAX, high=WEIGHT_MAX)
        a, b = ends
        if a > b:
            a, b, weight = b, a, -weight  # x_from' += w x_to is x_to' -= w x_from
        if (a, b) not in pairs:
            raise r.fail(where, f"expected hinges at tree distance <= 2; {c['from']} and {c['to']} are not neighbours")
        if (a, b) in coupling:
            raise r.fail(where, f"the connection between {c['from']} and {c['to']} is listed twice")
        coupling[(a, b)] = weight
    absent = sorted(pairs - set(coupling))
    if absent:
        a, b = absent[0]
        raise r.fail(
            "brain.connections",
            f"expected a weight for every neighbouring pair; {hinge_ids[a]}-{hinge_ids[b]} has none",
        )
    return coupling


def _body_from_dict(r: FieldReader, body_data: Any) -> Body:
    """The body of a ``robot.json`` document (its ``body`` field), checked and placed."""
    body_obj = r.obj(body_data, "body", allowed={"modules"}, required=("modules",))
    modules = r.array(body_obj["modules"], "body.modules")
    specs = []
    for i, m in enumerate(modules):
        where = f"body.modules[{i}]"
        r.obj(m, where, allowed=_MODULE_KEYS, required=("id", "type"))
        module_type = r.string(m["type"], f"{where}.type")
        is_core = module_type == "core"
        parent = m.get("parent")
        face = m.get("face")
        if not is_core:
            if "parent" not in m:
                raise r.fail(f"{where}.parent", "missing required field")
            parent = r.integer(parent, f"{where}.parent")
            face = r.string(face, f"{where}.face") if "face" in m else None
            if face is None:
                raise r.fail(f"{where}.face", "missing required field")
        elif parent is not None:
            raise r.fail(f"{where}.parent", "expected no parent for the core")
        elif face is not None:
            raise r.fail(f"{where}.face", "expected no face for the core")
        elif m.get("rotation", 0) != 0:
            raise r.fail(f"{where}.rotation", "expected no rotation (or 0) for the core")
        specs.append(
            ModuleSpec(
                id=r.integer(m["id"], f"{where}.id"),
                type=module_type,
                parent=parent,
                face=face,
                rotation=r.integer(m.get("rotation", 0), f"{where}.rotation"),
            )
        )
    try:
        return build_body(specs)
    except BodyError as error:
        raise r.fail(error.field, error.message) from None


def robot_to_dict(robot: Robot) -> dict[str, Any]:
    """The canonical ``robot.json`` document of a robot."""
    hinges = robot.body.hinges
    modules = []
    for m in robot.body.modules:
        entry: dict[str, Any] = {"id": m.id, "type": m.type}
        if m.parent is not None:
            entry.update(parent=m.parent, face=m.face, rotation=m.rotation)
        modules.append(entry)
    data: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "id": robot.id,
        "control_hz": robot.control_hz,
        "body": {"modules": modules},
        "brain": {
            "type": "cpg",
            "hinges": [{"module": h.id, "weight": w} for h, w in zip(hinges, robot.brain.hinge_weights, strict=True)],
            "connections": [
                {"from": hinges[c.a].id, "to": hinges[c.b].id, "weight": c.weight} for c in robot.brain.connections
            ],
        },
    }
    if robot.meta:
        data["meta"] = robot.meta
    return data


def dumps_robot(robot: Robot) -> str:
    return json.dumps(robot_to_dict(robot), indent=2, allow_nan=False) + "\n"


def robot_sha256(robot: Robot) -> str:
    """The SHA-256 (hex) of the robot's canonical description without ``meta``: its id, body,
    brain and control rate. Two files of one robot hash alike whatever their spacing, key order
    or notes; another brain or body hashes differently. Tracked runs record it (``sim.gap``
    pairs runs with robot files by it)."""
    data = robot_to_dict(robot)
    data.pop("meta", None)
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def loads_robot(text: str, *, source: str = "<robot>") -> Robot:
    return robot_from_dict(parse(text, source=source, error=RobotFileError, what="a robot description"), source=source)


def load_robot(path: str | Path) -> Robot:
    """Read and validate a ``robot.json`` file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise RobotFileError(
            str(path),
            "file",
            f"expected a readable UTF-8 text file ({error.__class__.__name__}: {error.strerror if isinstance(error, OSError) else error})",
        ) from None
    return loads_robot(text, source=str(path))


def save_robot(robot: Robot, path: str | Path) -> None:
    """Write ``robot.json`` atomically (a crash leaves the old file or the new one, never half)."""
    write_text_atomic(path, dumps_robot(robot))
