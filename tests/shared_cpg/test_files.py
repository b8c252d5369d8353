"""shared_cpg.files: a write either lands whole or leaves the destination as it was."""

from __future__ import annotations

import json
import os
import stat

import pytest

from shared_cpg.files import atomic_path, temporary_sibling, write_bytes_atomic, write_json_atomic, write_text_atomic


def test_write_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.json"
    path.write_text("old", encoding="utf-8")
    write_json_atomic(path, {"x": 1})
    assert json.loads(path.read_text(encoding="utf-8")) == {"x": 1}
    assert path.read_text(encoding="utf-8").endswith("\n")
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "a.json"
    path.write_text("old", encoding="utf-8")
    with pytest.raises(ValueError):
        write_json_atomic(path, {"x": float("nan")})  # strict JSON: refused before anything is written
    with pytest.raises(TypeError):
        write_bytes_atomic(path, "not bytes")  # type: ignore[arg-type]
    assert path.read_text(encoding="utf-8") == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_atomic_path_replaces_on_success_and_cleans_up_on_error(tmp_path):
    path = tmp_path / "out" / "picture.png"
    with atomic_path(path) as tmp:
        assert tmp.parent == path.parent and tmp.suffix == ".png" and tmp != path
        tmp.write_bytes(b"new")
    assert path.read_bytes() == b"new"
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("the writer crashed")
    assert path.read_bytes() == b"new"
    assert [p.name for p in path.parent.iterdir()] == ["picture.png"]


def test_temporary_names_are_unique_and_hidden(tmp_path):
    names = {temporary_sibling(tmp_path / "run.mcap").name for _ in range(50)}
    assert len(names) == 50
    assert all(n.startswith(".run.") and n.endswith(".mcap") for n in names)


def test_new_files_get_the_usual_mode(tmp_path):
    umask = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "t.txt", "hello")
    finally:
        os.umask(umask)
    assert stat.S_IMODE((tmp_path / "t.txt").stat().st_mode) == 0o644
    assert (tmp_path / "t.txt").read_text(encoding="utf-8") == "hello"
