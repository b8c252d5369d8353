"""One SQLite database per experiment (one environment x one system, all its repetitions).

The schema is documented for readers in ``docs/database.md``; :data:`SCHEMA` below is the
source of truth. The database is embedded (standard-library ``sqlite3``), in WAL mode, and the
evolution commits each generation of a run in one transaction, so a crash (even ``kill -9``)
leaves whole generations only: :func:`last_generation` says which one to resume after.

Arrays (brain genotypes, learning curves, trajectories) are stored as :func:`encode_array`
blobs: zlib-compressed little-endian float64 bytes, an exact round trip. Their shapes are fixed
by the column (genotypes 440 x 14, trajectories (k, 3) rows of (t, x, y), curves 1-D).

The read helpers at the bottom are what the report (``sim.report``) and the tests use; they
return plain dicts and NumPy arrays, never ORM objects.
"""

from __future__ import annotations

import json
import sqlite3
import zlib
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np

SCHEMA_VERSION = 1
GENOTYPE_SHAPE = (440, 14)
DESCRIPTOR_COLUMNS = ("size", "proportion", "limbs", "symmetry", "branching", "coverage", "bricks", "hinges")

SCHEMA = f"""
CREATE TABLE IF NOT EXISTS metadata (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL            -- JSON
);
CREATE TABLE IF NOT EXISTS runs (
    run_id            INTEGER PRIMARY KEY,   -- repetition index 0..runs-1
    system            TEXT NOT NULL,         -- 'lamarckian' | 'darwinian'
    env               TEXT NOT NULL,         -- 'flat_0' | 'rugged_0' | 'flat_2' | ...
    seed              INTEGER NOT NULL,      -- the experiment seed the run's streams derive from
    config            TEXT NOT NULL,         -- JSON of the EvolutionConfig
    schedule          TEXT NOT NULL,         -- JSON list: terrain kind of every generation
    last_generation   INTEGER NOT NULL,      -- last fully committed generation, -1 before gen 0
    finished          INTEGER NOT NULL,      -- 1 when all generations are committed
    started_utc       TEXT NOT NULL,
    finished_utc      TEXT
);
CREATE TABLE IF NOT EXISTS robots (
    run_id            INTEGER NOT NULL,
    robot_id          INTEGER NOT NULL,      -- 0.. in birth order within the run
    generation        INTEGER NOT NULL,      -- birth generation
    parent1_id        INTEGER,               -- tournament winners; NULL in generation 0
    parent2_id        INTEGER,
    fitter_parent_id  INTEGER,               -- the parent whose brain was inherited
    terrain           TEXT NOT NULL,         -- terrain of the birth evaluation: 'flat' | 'rugged'
    body_genotype     TEXT NOT NULL,         -- JSON (sim.genome.body_genotype.genotype_to_dict)
    brain_inherited   BLOB NOT NULL,         -- 440x14 brain genotype before learning
    brain_learned     BLOB NOT NULL,         -- 440x14: brain_inherited with the learned vector written in
    robot_json        TEXT NOT NULL,         -- phenotype: canonical robot.json, learned brain
    n_modules         INTEGER NOT NULL,
    n_hinges          INTEGER NOT NULL,
    brain_size        INTEGER NOT NULL,      -- length of the brain parameter vector RevDE searched
    evaluations       INTEGER NOT NULL,      -- simulations actually run (1 for a body with no hinge)
    fitness_before    REAL NOT NULL,         -- inherited brain, before learning
    fitness_after     REAL NOT NULL,         -- best found by learning
    targets_reached   INTEGER NOT NULL,      -- of the learned brain
    path_length       REAL NOT NULL,
    trajectory        BLOB NOT NULL,         -- (k, 3) samples (t, x, y) of the learned brain
    {", ".join(f"{name} REAL NOT NULL" for name in DESCRIPTOR_COLUMNS)},
    PRIMARY KEY (run_id, robot_id)
);
CREATE TABLE IF NOT EXISTS population (
    run_id            INTEGER NOT NULL,
    generation        INTEGER NOT NULL,
    robot_id          INTEGER NOT NULL,
    role              TEXT NOT NULL,         -- 'offspring' (born this generation) | 'survivor'
    terrain           TEXT NOT NULL,         -- terrain of this generation
    fitness_before    REAL NOT NULL,         -- the fitness the member carries in this generation
    fitness_after     REAL NOT NULL,         --   (after a re-evaluation: the new terrain's)
    PRIMARY KEY (run_id, generation, robot_id)
);
CREATE TABLE IF NOT EXISTS reevaluations (
    run_id            INTEGER NOT NULL,
    generation        INTEGER NOT NULL,      -- the first generation in the new terrain
    robot_id          INTEGER NOT NULL,      -- a survivor
    terrain_old       TEXT NOT NULL,
    terrain_new       TEXT NOT NULL,
    fitness_old       REAL NOT NULL,         -- its fitness after learning in the old terrain
    fitness_before    REAL NOT NULL,         -- new terrain, its genotype's brain before learning
    fitness_after     REAL NOT NULL,         -- new terrain, after learning again
    brain_start       BLOB NOT NULL,         -- 440x14 genotype the re-learning started from
    brain_learned     BLOB NOT NULL,         -- 440x14 with the re-learned vector written in
    robot_json        TEXT NOT NULL,         -- phenotype with the re-learned brain
    evaluations       INTEGER NOT NULL,
    targets_reached   INTEGER NOT NULL,
    path_length       REAL NOT NULL,
    trajectory        BLOB NOT NULL,
    PRIMARY KEY (run_id, generation, robot_id)
);
CREATE TABLE IF NOT EXISTS learning_curves (
    run_id            INTEGER NOT NULL,
    robot_id          INTEGER NOT NULL,
    generation        INTEGER NOT NULL,      -- birth generation, or the re-evaluation's
    kind              TEXT NOT NULL,         -- 'birth' | 'reevaluation'
    rewards           BLOB NOT NULL,         -- every assessment's reward in order (280 in the paper)
    PRIMARY KEY (run_id, robot_id, generation)
);
CREATE INDEX IF NOT EXISTS robots_by_generation ON robots (run_id, generation);
"""

TABLES = ("metadata", "runs", "robots", "population", "reevaluations", "learning_curves")


class StorageError(ValueError):
    """A database that is not an experiment database of this toolkit; one line."""


class DiskError(StorageError):
    """The disk refused a database write or read (full, read-only, failing); nothing committed is lost."""


_DISK_CODES = {sqlite3.SQLITE_FULL, sqlite3.SQLITE_IOERR, sqlite3.SQLITE_READONLY, sqlite3.SQLITE_CANTOPEN}


def is_disk_error(error: BaseException) -> bool:
    """True for an SQLite error that the disk caused (full, read-only, I/O), not the file's content."""
    code = getattr(error, "sqlite_errorcode", None)
    return isinstance(error, sqlite3.Error) and code is not None and (code & 0xFF) in _DISK_CODES


def encode_array(array: np.ndarray) -> bytes:
    """zlib of the little-endian float64 bytes (exact round trip)."""
    return zlib.compress(np.ascontiguousarray(array, dtype="<f8").tobytes(), 6)


def decode_array(blob: bytes, shape: Sequence[int] | None = None) -> np.ndarray:
    """Inverse of :func:`encode_array`; ``shape`` (e.g. ``(-1, 3)``) reshapes the flat result."""
    array = np.frombuffer(zlib.decompress(blob), dtype="<f8").astype(float)
    return array.reshape(shape) if shape is not None else array


def connect(path: str | Path, *, create: bool = False) -> sqlite3.Connection:
    """Open an experiment database (WAL mode). ``create`` makes the file and schema if absent.

    Raises:
        DiskError: the disk refused (full, read-only, cannot open).
        StorageError: the file is missing (and ``create`` is false), is not SQLite, or lacks a table.
    """
    path = Path(path)
    if not create and not path.is_file():
        raise StorageError(f"{path}: no such database file")
    try:
        connection = sqlite3.connect(str(path), timeout=30.0, isolation_level=None)
        connection.row_factory = sqlite3.Row
        connection.execute("PRAGMA journal_mode=WAL")
        connection.execute("PRAGMA synchronous=NORMAL")
        if create:  # one transaction: a kill leaves every table or none (see is_unstarted)
            connection.executescript(f"BEGIN IMMEDIATE;\n{SCHEMA}\nCOMMIT;")
        present = {r[0] for r in connection.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    except sqlite3.DatabaseError as error:
        if is_disk_error(error):
            raise DiskError(f"{path}: cannot be written ({error})") from None
        raise StorageError(f"{path}: not an experiment database ({error})") from None
    missing = [t for t in TABLES if t not in present]
    if missing:
        connection.close()
        raise StorageError(f"{path}: not an experiment database (table {missing[0]!r} is missing)")
    return connection


def is_unstarted(path: str | Path) -> bool:
    """Whether ``path`` is a database whose creation was cut short: SQLite made the file, but the
    schema's one transaction never committed (a kill at that moment), so it holds no table at all.
    Resuming starts such a database afresh; nothing is lost, as there is nothing in it."""
    try:
        connection = sqlite3.connect(f"{Path(path).resolve().as_uri()}?mode=ro", uri=True)
        try:
            return connection.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()[0] == 0
        finally:
            connection.close()
    except sqlite3.DatabaseError:
        return False  # not SQLite, or unreadable: connect() says which


@contextmanager
def transaction(connection: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """One explicit transaction (the connection is in autocommit mode): all or nothing."""
    connection.execute("BEGIN IMMEDIATE")
    try:
        yield connection
        connection.execute("COMMIT")
    except BaseException:
        # SQLite may already have rolled back (a full disk at COMMIT): then there is nothing to undo.
        if connection.in_transaction:
            with suppress(sqlite3.Error):
                connection.execute("ROLLBACK")
        raise


def write_metadata(connection: sqlite3.Connection, items: dict[str, Any]) -> None:
    with transaction(connection):
        connection.executemany(
            "INSERT OR REPLACE INTO metadata (key, value) VALUES (?, ?)",
            [(k, json.dumps(v, sort_keys=True)) for k, v in items.items()],
        )


def insert_rows(connection: sqlite3.Connection, table: str, rows: Iterable[dict[str, Any]]) -> None:
    """Insert dict rows (keys = columns) into ``table``; call inside a transaction."""
    rows = list(rows)
    if not rows:
        return
    columns = list(rows[0])
    sql = f"INSERT INTO {table} ({', '.join(columns)}) VALUES ({', '.join('?' for _ in columns)})"
    connection.executemany(sql, [tuple(r[c] for c in columns) for r in rows])


# --- read helpers ----------------------------------------------------------------------------


def metadata(connection: sqlite3.Connection) -> dict[str, Any]:
    """The experiment metadata (schema version, config, seed, versions, host, command)."""
    return {r["key"]: json.loads(r["value"]) for r in connection.execute("SELECT key, value FROM metadata")}


def runs(connection: sqlite3.Connection) -> list[dict[str, Any]]:
    """One dict per run; ``config`` and ``schedule`` are parsed from JSON."""
    out = []
    for r in connection.execute("SELECT * FROM runs ORDER BY run_id"):
        row = dict(r)
        row["config"] = json.loads(row["config"])
        row["schedule"] = json.loads(row["schedule"])
        out.append(row)
    return out


def run_row(connection: sqlite3.Connection, run_id: int) -> sqlite3.Row | None:
    """The ``runs`` row of one run as stored (``config`` and ``schedule`` still JSON text), or None."""
    return connection.execute("SELECT * FROM runs WHERE run_id = ?", (run_id,)).fetchone()


def set_last_generation(connection: sqlite3.Connection, run_id: int, generation: int) -> None:
    """Mark ``generation`` as the run's last committed one (call inside the generation's transaction)."""
    connection.execute("UPDATE runs SET last_generation = ? WHERE run_id = ?", (generation, run_id))


def mark_run_finished(connection: sqlite3.Connection, run_id: int, *, finished_utc: str) -> None:
    """Mark a run finished; the first finishing time stays (a re-run of a finished run keeps it)."""
    connection.execute(
        "UPDATE runs SET finished = 1, finished_utc = COALESCE(finished_utc, ?) WHERE run_id = ?",
        (finished_utc, run_id),
    )


def next_robot_id(connection: sqlite3.Connection, run_id: int) -> int:
    """One more than the largest robot id of the run (0 for a run without robots)."""
    r = connection.execute("SELECT MAX(robot_id) FROM robots WHERE run_id = ?", (run_id,)).fetchone()
    return 0 if r[0] is None else int(r[0]) + 1


def robot_genotypes(connection: sqlite3.Connection, run_id: int, robot_id: int) -> sqlite3.Row:
    """``generation``, ``body_genotype`` (JSON text) and ``brain_inherited`` (blob) of one robot."""
    row = connection.execute(
        "SELECT generation, body_genotype, brain_inherited FROM robots WHERE run_id = ? AND robot_id = ?",
        (run_id, robot_id),
    ).fetchone()
    if row is None:
        raise KeyError((run_id, robot_id))
    return row


def generation_fitness(connection: sqlite3.Connection) -> list[tuple[int, int, str, float, float]]:
    """``(run_id, generation, terrain, mean, max)`` of the fitness after learning of every
    committed generation, in run and generation order (for progress plots)."""
    return [
        tuple(r)
        for r in connection.execute(
            "SELECT run_id, generation, terrain, AVG(fitness_after), MAX(fitness_after) FROM population "
            "GROUP BY run_id, generation ORDER BY run_id, generation"
        )
    ]


def learning_curve_count(connection: sqlite3.Connection, run_id: int) -> int:
    """How many learning curves (one per learner: births and re-learning) a run has committed."""
    return int(connection.execute("SELECT COUNT(*) FROM learning_curves WHERE run_id = ?", (run_id,)).fetchone()[0])


def latest_robot_json(
    connection: sqlite3.Connection, run_id: int, robot_id: int, *, before_generation: int | None = None
) -> dict[str, Any]:
    """A robot's ``robot.json`` document with its latest learned brain: from its last
    re-evaluation (before ``before_generation``, if given) if it had one, else from its birth."""
    sql = "SELECT robot_json FROM reevaluations WHERE run_id = ? AND robot_id = ?"
    args: tuple = (run_id, robot_id)
    if before_generation is not None:
        sql += " AND generation < ?"
        args += (before_generation,)
    row = connection.execute(sql + " ORDER BY generation DESC LIMIT 1", args).fetchone()
    if row is None:
        row = connection.execute(
            "SELECT robot_json FROM robots WHERE run_id = ? AND robot_id = ?", (run_id, robot_id)
        ).fetchone()
    if row is None:
        raise KeyError((run_id, robot_id))
    return json.loads(row[0])


def may_hold_results(path: str | Path) -> bool:
    """False only for a database known to hold no committed generation (no population row, or
    no schema at all); an unreadable file counts as holding results, so nobody deletes it."""
    try:
        connection = sqlite3.connect(path, timeout=5.0)
        try:
            committed = connection.execute("SELECT COUNT(*) FROM population").fetchone()[0]
        finally:
            connection.close()
    except sqlite3.OperationalError as error:
        committed = 0 if "no such table" in str(error) else 1  # a schema never written: empty
    except sqlite3.Error:
        committed = 1  # unreadable now: keep it, the next command says what is wrong
    return committed != 0


def last_generation(connection: sqlite3.Connection, run_id: int) -> int:
    """The last fully committed generation of a run; -1 if none (or no such run)."""
    row = connection.execute("SELECT last_generation FROM runs WHERE run_id = ?", (run_id,)).fetchone()
    return -1 if row is None else int(row[0])


_ROBOT_SCALARS = (
    "run_id, robot_id, generation, parent1_id, parent2_id, fitter_parent_id, terrain, n_modules, n_hinges, "
    "brain_size, evaluations, fitness_before, fitness_after, targets_reached, path_length, "
    + ", ".join(DESCRIPTOR_COLUMNS)
)


def _select(connection: sqlite3.Connection, select: str, order: str, run_id: int | None) -> sqlite3.Cursor:
    """``select`` over all runs, or one run, in ``order``."""
    if run_id is None:
        return connection.execute(f"{select} ORDER BY {order}")
    return connection.execute(f"{select} WHERE run_id = ? ORDER BY {order}", (run_id,))


def robots(connection: sqlite3.Connection, run_id: int | None = None) -> list[dict[str, Any]]:
    """Scalar columns of every robot (no blobs); add ``learning_delta`` = after - before."""
    out = []
    for r in _select(connection, f"SELECT {_ROBOT_SCALARS} FROM robots", "run_id, robot_id", run_id):
        row = dict(r)
        row["learning_delta"] = row["fitness_after"] - row["fitness_before"]
        out.append(row)
    return out


def robot_jsons(connection: sqlite3.Connection, run_id: int) -> dict[int, dict[str, Any]]:
    """The stored ``robot.json`` document of every robot of a run, by robot id."""
    rows = connection.execute("SELECT robot_id, robot_json FROM robots WHERE run_id = ?", (run_id,)).fetchall()
    return {int(robot_id): json.loads(text) for robot_id, text in rows}


def robot(connection: sqlite3.Connection, run_id: int, robot_id: int) -> dict[str, Any]:
    """Every column of one robot, blobs decoded: ``brain_inherited``/``brain_learned`` (440x14),
    ``trajectory`` (k x 3), ``body_genotype`` and ``robot_json`` parsed from JSON."""
    r = connection.execute("SELECT * FROM robots WHERE run_id = ? AND robot_id = ?", (run_id, robot_id)).fetchone()
    if r is None:
        raise KeyError((run_id, robot_id))
    row = dict(r)
    row["brain_inherited"] = decode_array(row["brain_inherited"], GENOTYPE_SHAPE)
    row["brain_learned"] = decode_array(row["brain_learned"], GENOTYPE_SHAPE)
    row["trajectory"] = decode_array(row["trajectory"], (-1, 3))
    row["body_genotype"] = json.loads(row["body_genotype"])
    row["robot_json"] = json.loads(row["robot_json"])
    return row


def population(connection: sqlite3.Connection, run_id: int, generation: int | None = None) -> list[dict[str, Any]]:
    """Population membership rows (the fitnesses each member carries in each generation)."""
    sql = "SELECT * FROM population WHERE run_id = ?"
    args: tuple = (run_id,)
    if generation is not None:
        sql += " AND generation = ?"
        args += (generation,)
    return [dict(r) for r in connection.execute(sql + " ORDER BY generation, robot_id", args)]


def reevaluations(
    connection: sqlite3.Connection, run_id: int | None = None, *, arrays: bool = False
) -> list[dict[str, Any]]:
    """Survivor re-evaluations at terrain changes; ``arrays`` decodes the blobs too."""
    out = []
    for r in _select(connection, "SELECT * FROM reevaluations", "run_id, generation, robot_id", run_id):
        row = dict(r)
        if arrays:
            row["brain_start"] = decode_array(row["brain_start"], GENOTYPE_SHAPE)
            row["brain_learned"] = decode_array(row["brain_learned"], GENOTYPE_SHAPE)
            row["trajectory"] = decode_array(row["trajectory"], (-1, 3))
            row["robot_json"] = json.loads(row["robot_json"])
        else:
            for key in ("brain_start", "brain_learned", "trajectory", "robot_json"):
                row.pop(key)
        out.append(row)
    return out


def learning_curve(
    connection: sqlite3.Connection, run_id: int, robot_id: int, generation: int | None = None
) -> np.ndarray:
    """The rewards of one learning run (the birth's unless ``generation`` names a re-evaluation)."""
    if generation is None:
        sql, args = (
            "SELECT rewards FROM learning_curves WHERE run_id = ? AND robot_id = ? AND kind = 'birth'",
            (run_id, robot_id),
        )
    else:
        sql = "SELECT rewards FROM learning_curves WHERE run_id = ? AND robot_id = ? AND generation = ?"
        args = (run_id, robot_id, generation)
    r = connection.execute(sql, args).fetchone()
    if r is None:
        raise KeyError((run_id, robot_id, generation))
    return decode_array(r[0])


def learned_brain(
    connection: sqlite3.Connection, run_id: int, robot_id: int, *, before_generation: int | None = None
) -> np.ndarray:
    """The robot's latest learned brain array (440 x 14): from its birth or, if it was
    re-evaluated, from the last re-evaluation before ``before_generation`` (all if None)."""
    sql = "SELECT brain_learned FROM reevaluations WHERE run_id = ? AND robot_id = ?"
    args: tuple = (run_id, robot_id)
    if before_generation is not None:
        sql += " AND generation < ?"
        args += (before_generation,)
    r = connection.execute(sql + " ORDER BY generation DESC LIMIT 1", args).fetchone()
    if r is None:
        r = connection.execute(
            "SELECT brain_learned FROM robots WHERE run_id = ? AND robot_id = ?", (run_id, robot_id)
        ).fetchone()
        if r is None:
            raise KeyError((run_id, robot_id))
    return decode_array(r[0], GENOTYPE_SHAPE)


def trajectory(connection: sqlite3.Connection, run_id: int, robot_id: int) -> np.ndarray:
    """(k, 3) samples (t, x, y) of the robot's learned brain at birth."""
    r = connection.execute(
        "SELECT trajectory FROM robots WHERE run_id = ? AND robot_id = ?", (run_id, robot_id)
    ).fetchone()
    if r is None:
        raise KeyError((run_id, robot_id))
    return decode_array(r[0], (-1, 3))
