"""The experiment database layer: array blobs, schema checks, transactions."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from sim.evolution import storage


def test_arrays_round_trip_exactly():
    rng = np.random.default_rng(0)
    genotype = rng.normal(size=storage.GENOTYPE_SHAPE) * 1e3
    genotype[0, 0] = np.nextafter(1.0, 2.0)
    blob = storage.encode_array(genotype)
    assert np.array_equal(storage.decode_array(blob, storage.GENOTYPE_SHAPE), genotype)
    trajectory = rng.normal(size=(301, 3))
    assert np.array_equal(storage.decode_array(storage.encode_array(trajectory), (-1, 3)), trajectory)
    assert storage.decode_array(storage.encode_array(np.zeros((0, 3))), (-1, 3)).shape == (0, 3)
    # A genotype is stored compressed: far below 440 x 14 x 8 bytes when it is sparse.
    assert len(storage.encode_array(np.zeros(storage.GENOTYPE_SHAPE))) < 1000


def test_a_new_database_has_every_table_in_wal_mode(tmp_path):
    connection = storage.connect(tmp_path / "x.sqlite", create=True)
    tables = {r[0] for r in connection.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert set(storage.TABLES) <= tables
    assert connection.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    columns = {r[1] for r in connection.execute("PRAGMA table_info(robots)")}
    assert set(storage.DESCRIPTOR_COLUMNS) <= columns


def test_bad_files_give_one_line(tmp_path):
    with pytest.raises(storage.StorageError, match="no such database file"):
        storage.connect(tmp_path / "absent.sqlite")
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(bytes(range(256)) * 20)
    with pytest.raises(storage.StorageError, match="not an experiment database"):
        storage.connect(garbage)
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE metadata (key TEXT, value TEXT)").connection.commit()
    with pytest.raises(storage.StorageError, match="table 'runs' is missing") as error:
        storage.connect(other)
    assert "\n" not in str(error.value)


def test_a_failed_transaction_leaves_nothing(tmp_path):
    connection = storage.connect(tmp_path / "x.sqlite", create=True)
    storage.write_metadata(connection, {"seed": 3})
    with pytest.raises(RuntimeError), storage.transaction(connection):
        connection.execute("INSERT INTO metadata (key, value) VALUES ('half', '1')")
        raise RuntimeError("crash in the middle of a generation")
    assert storage.metadata(connection) == {"seed": 3}
