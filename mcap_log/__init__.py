"""A small MCAP writer for logs that open in Foxglove: JSON messages against JSON schemas.

Foxglove recognises a channel's messages by the *name* of its schema: a channel whose schema is
called ``foxglove.PoseInFrame`` shows in the 3D panel, ``foxglove.CompressedImage`` in the image
panel, ``foxglove.Log`` in the log panel. Any other JSON channel can be plotted field by field
(``/loop.lateness_ms``) and browsed in the raw-message panel. This module writes:

* well-known channels through :meth:`McapLog.pose`, :meth:`McapLog.image` and :meth:`McapLog.text`
  (schemas in :data:`FOXGLOVE_SCHEMAS`, the subset of Foxglove's published JSON schemas we use);
* plain JSON channels through :meth:`McapLog.log` (the schema is derived from the first message,
  named after the topic);
* run metadata (robot id, git version, hardware file, ...) as MCAP metadata records, which
  Foxglove lists under "metadata", through :meth:`McapLog.metadata`.

Times are integer nanoseconds. Foxglove's own ``timestamp`` fields are ``{"sec", "nsec"}``
(:func:`foxglove_time`); binary data (JPEG bytes) is base64, as its JSON encoding requires.

The file is written under a temporary name and renamed when :meth:`McapLog.close` finishes it,
so a path either holds a complete, indexed MCAP file or does not exist (a crash leaves only the
``.part`` file, which MCAP's recovery tools can still read). Writing is thread-safe.
Dependencies: ``mcap`` (and its zstd codec) only; used on the Pi and by the tracking tools.
"""

from __future__ import annotations

import base64
import json
import math
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_VECTOR3 = {
    "type": "object",
    "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}},
}
_QUATERNION = {
    "type": "object",
    "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}},
}

#: JSON schemas of the Foxglove well-known message types this toolkit writes.
FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": {"type": "object", "properties": {"position": _VECTOR3, "orientation": _QUATERNION}},
        },
    },
    "foxglove.CompressedImage": {
        "title": "foxglove.CompressedImage",
        "description": "A compressed image",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "data": {"type": "string", "contentEncoding": "base64"},
            "format": {"type": "string"},
        },
    },
    "foxglove.Log": {
        "title": "foxglove.Log",
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5]},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
    },
}

#: foxglove.Log levels.
LOG_LEVELS = {"DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def foxglove_time(time_ns: int) -> dict[str, int]:
    """Foxglove's ``{"sec", "nsec"}`` timestamp for integer nanoseconds."""
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def yaw_quaternion(yaw_rad: float) -> dict[str, float]:
    """The unit quaternion of a rotation by ``yaw_rad`` about +z."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw_rad / 2.0), "w": math.cos(yaw_rad / 2.0)}


def _json_type(value: Any) -> dict[str, Any]:
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int):
        return {"type": "integer"}
    if isinstance(value, float):
        return {"type": "number"}
    if isinstance(value, str):
        return {"type": "string"}
    if value is None:
        return {}
    if isinstance(value, dict):
        return {"type": "object", "properties": {k: _json_type(v) for k, v in value.items()}}
    if isinstance(value, (list, tuple)):
        return {"type": "array", "items": _json_type(value[0]) if value else {}}
    raise TypeError(f"cannot log a {type(value).__name__} as JSON")


def schema_for(message: dict[str, Any], *, title: str) -> dict[str, Any]:
    """A JSON schema describing ``message``'s fields (nullable fields are left untyped)."""
    schema = _json_type(message)
    schema["title"] = title
    return schema


def _dumps(message: dict[str, Any]) -> bytes:
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()


class McapLog:
    """An MCAP file being written; use as a context manager or call :meth:`close`.

    Args:
        path: the finished file's path (written as ``<path>.part`` until closed).
        profile: the MCAP profile string ("" for plain JSON channels).
        compression: "zstd" (default), "lz4" or "none".
    """

    def __init__(self, path: str | Path, *, profile: str = "", compression: str = "zstd"):
        if compression not in _COMPRESSION:
            raise ValueError(f"compression: expected one of {', '.join(_COMPRESSION)}, got {compression!r}")
        self.path = Path(path)
        self.part_path = self.path.with_name(self.path.name + ".part")
        self._file = open(self.part_path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, compression=_COMPRESSION[compression])
        self._writer.start(profile=profile, library="lamarck-robots mcap_log")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self.closed = False
        self.message_count = 0

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def channel(self, topic: str, *, schema_name: str, schema: dict[str, Any]) -> int:
        """Register ``topic`` with a JSON schema (once; later calls return the same id)."""
        with self._lock:
            return self._channel_locked(topic, schema_name=schema_name, schema=schema)

    def _channel_locked(self, topic: str, *, schema_name: str, schema: dict[str, Any]) -> int:
        if topic in self._channels:
            return self._channels[topic]
        if schema_name not in self._schemas:
            self._schemas[schema_name] = self._writer.register_schema(
                name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()
            )
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=self._schemas[schema_name]
        )
        self._channels[topic] = channel_id
        return channel_id

    def log(
        self,
        topic: str,
        message: dict[str, Any],
        *,
        time_ns: int,
        schema_name: str | None = None,
        schema: dict[str, Any] | None = None,
    ) -> None:
        """Write one JSON message. A new topic gets ``schema`` or one derived from ``message``."""
        with self._lock:
            if self.closed:
                raise ValueError(f"{self.path}: the log is closed")
            if topic not in self._channels:
                name = schema_name or topic.strip("/").replace("/", ".") or "message"
                if schema is None:
                    schema = FOXGLOVE_SCHEMAS.get(name) or schema_for(message, title=name)
                self._channel_locked(topic, schema_name=name, schema=schema)
            self._writer.add_message(
                channel_id=self._channels[topic], log_time=int(time_ns), publish_time=int(time_ns), data=_dumps(message)
            )
            self.message_count += 1

    def pose(
        self,
        topic: str,
        *,
        time_ns: int,
        x: float,
        y: float,
        z: float = 0.0,
        yaw_rad: float = 0.0,
        frame_id: str = "world",
    ) -> None:
        """A ``foxglove.PoseInFrame`` (position in metres, heading as a yaw about +z)."""
        message = {
            "timestamp": foxglove_time(time_ns),
            "frame_id": frame_id,
            "pose": {"position": {"x": float(x), "y": float(y), "z": float(z)}, "orientation": yaw_quaternion(yaw_rad)},
        }
        self.log(topic, message, time_ns=time_ns, schema_name="foxglove.PoseInFrame")

    def image(self, topic: str, *, time_ns: int, data: bytes, format: str = "jpeg", frame_id: str = "camera") -> None:
        """A ``foxglove.CompressedImage`` (``data`` are the encoded bytes, e.g. a JPEG)."""
        message = {
            "timestamp": foxglove_time(time_ns),
            "frame_id": frame_id,
            "data": base64.b64encode(data).decode("ascii"),
            "format": format,
        }
        self.log(topic, message, time_ns=time_ns, schema_name="foxglove.CompressedImage")

    def text(
        self, message: str, *, time_ns: int, level: str = "INFO", name: str = "firmware", topic: str = "/log"
    ) -> None:
        """A ``foxglove.Log`` line (level DEBUG, INFO, WARNING, ERROR or FATAL)."""
        record = {
            "timestamp": foxglove_time(time_ns),
            "level": LOG_LEVELS[level],
            "message": message,
            "name": name,
            "file": "",
            "line": 0,
        }
        self.log(topic, record, time_ns=time_ns, schema_name="foxglove.Log")

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        """An MCAP metadata record; values that are not strings are stored as JSON text."""
        with self._lock:
            if self.closed:
                raise ValueError(f"{self.path}: the log is closed")
            self._writer.add_metadata(
                name=name,
                data={k: v if isinstance(v, str) else json.dumps(v, allow_nan=False) for k, v in data.items()},
            )

    def close(self) -> None:
        """Finish the file (summary and index), flush it to disk and move it into place."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            try:
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            finally:
                self._file.close()
            self.part_path.replace(self.path)

    def abandon(self) -> None:
        """Close without publishing: the ``.part`` file is removed (used when a run never started)."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            self._file.close()
            self.part_path.unlink(missing_ok=True)


def read_messages(path: str | Path, *, topics: list[str] | None = None) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time_ns, message) for every JSON message of an MCAP file, in log-time order."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(topics=topics):
            yield channel.topic, message.log_time, json.loads(message.data)


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """All metadata records of an MCAP file by name."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        return {record.name: dict(record.metadata) for record in reader.iter_metadata()}


def read_schemas(path: str | Path) -> dict[str, str]:
    """The schema name of every channel, by topic (what Foxglove uses to pick a panel)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None:
        return {}
    return {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}


class NullLog:
    """A log that keeps nothing: the methods of :class:`McapLog`, for a run without ``--log``
    (so the code that logs never asks whether there is a log)."""

    path = None

    def channel(self, topic: str, *, schema_name: str, schema: dict[str, Any]) -> int:
        return 0

    def log(self, topic: str, message: dict[str, Any], *, time_ns: int, **_schema: Any) -> None:
        pass

    def pose(self, topic: str, **_fields: Any) -> None:
        pass

    def image(self, topic: str, **_fields: Any) -> None:
        pass

    def text(self, message: str, **_fields: Any) -> None:
        pass

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        pass

    def close(self) -> None:
        pass

    def abandon(self) -> None:
        pass
