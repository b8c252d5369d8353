"""MCAP logs: well-known Foxglove schemas, plain JSON channels, metadata, atomic finish."""

from __future__ import annotations

import base64
import json
import math
import threading
from pathlib import Path

import pytest
from mcap.reader import make_reader

from mcap_log import FOXGLOVE_SCHEMAS, McapLog, read_messages, read_metadata, read_schemas


def test_channels_schemas_and_metadata(tmp_path: Path):
    path = tmp_path / "run.mcap"
    with McapLog(path) as log:
        assert not path.exists() and log.part_path.exists()  # only published when finished
        log.metadata("run", {"robot_id": "snake", "ticks": 40})
        log.pose("/pose", time_ns=1_500_000_000, x=1.0, y=-2.0, yaw_rad=math.pi / 2)
        log.image("/camera/image", time_ns=1_600_000_000, data=b"\xff\xd8jpeg")
        log.text("no target seen", time_ns=1_700_000_000, level="WARNING")
        log.log("/loop", {"tick": 3, "lateness_ms": 0.25, "theta_rad": None}, time_ns=1_800_000_000)
    assert path.exists() and not log.part_path.exists()
    schemas = read_schemas(path)
    assert schemas == {
        "/pose": "foxglove.PoseInFrame",
        "/camera/image": "foxglove.CompressedImage",
        "/log": "foxglove.Log",
        "/loop": "loop",
    }
    messages = list(read_messages(path))
    assert [m[0] for m in messages] == ["/pose", "/camera/image", "/log", "/loop"]
    pose = messages[0][2]
    assert pose["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    assert pose["pose"]["orientation"]["z"] == pytest.approx(math.sqrt(0.5))
    assert base64.b64decode(messages[1][2]["data"]) == b"\xff\xd8jpeg"
    assert messages[2][2]["level"] == 3
    assert messages[3] == ("/loop", 1_800_000_000, {"tick": 3, "lateness_ms": 0.25, "theta_rad": None})
    assert read_metadata(path) == {"run": {"robot_id": "snake", "ticks": "40"}}


def test_schemas_are_valid_json_schema_documents(tmp_path: Path):
    path = tmp_path / "s.mcap"
    with McapLog(path) as log:
        log.pose("/pose", time_ns=0, x=0, y=0)
        log.log("/joints", {"targets_rad": [0.1, 0.2], "seen": True, "n": 2}, time_ns=1)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    by_name = {s.name: json.loads(s.data) for s in summary.schemas.values()}
    assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
    assert by_name["foxglove.PoseInFrame"] == FOXGLOVE_SCHEMAS["foxglove.PoseInFrame"]
    joints = by_name["joints"]
    assert joints["properties"]["targets_rad"] == {"type": "array", "items": {"type": "number"}}
    assert joints["properties"]["seen"] == {"type": "boolean"} and joints["properties"]["n"] == {"type": "integer"}


def test_concurrent_writers_lose_nothing(tmp_path: Path):
    path = tmp_path / "c.mcap"
    with McapLog(path) as log:

        def write(topic: str) -> None:
            for k in range(200):
                log.log(topic, {"k": k}, time_ns=k)

        threads = [threading.Thread(target=write, args=(f"/t{i}",)) for i in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    counts = {}
    for topic, _, msg in read_messages(path):
        counts.setdefault(topic, []).append(msg["k"])
    assert {t: sorted(v) for t, v in counts.items()} == {f"/t{i}": list(range(200)) for i in range(3)}


def test_closed_log_refuses_writes_and_abandon_leaves_nothing(tmp_path: Path):
    log = McapLog(tmp_path / "a.mcap")
    log.close()
    with pytest.raises(ValueError, match="closed"):
        log.log("/x", {"a": 1}, time_ns=0)
    other = McapLog(tmp_path / "b.mcap")
    other.abandon()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap"]
