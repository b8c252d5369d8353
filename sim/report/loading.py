"""Reading experiment databases into :class:`Experiment` records (the report's only input)."""

from __future__ import annotations

import sqlite3
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shared_cpg import SIM_TARGETS, Body, RobotFileError, robot_from_dict
from sim.evolution import storage
from sim.report import analysis
from sim.report.lineage import NO_PARENT, TreeDistances, similarity_to_parent

DATABASE_SUFFIXES = (".sqlite", ".sqlite3", ".db")


class ReportInputError(ValueError):
    """Input the report cannot use; ``str()`` is one line ``<path>: <what is wrong>``."""

    def __init__(self, path: str | Path, message: str):
        super().__init__(f"{path}: {message}")
        self.path = str(path)
        self.message = message

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.path, self.message))


@dataclass(frozen=True)
class FinalRobot:
    """A member of a run's last generation, with what the figures of the best robots need."""

    run: str
    robot_id: int
    generation: int
    terrain: str
    fitness: float
    trajectory: np.ndarray  # (k, 3): t, x, y
    robot_json: dict


@dataclass(frozen=True)
class Experiment:
    """One database: one system in one environment, all its runs.

    ``robots`` holds one dict per robot born (the scalar columns of ``sim.evolution.storage.robots`` plus
    ``run`` (a label unique across databases), ``controller_similarity``, ``descriptor_distance``
    and ``tree_distance`` to its fitter parent; NaN distances in generation 0). ``population``
    and ``reevaluations`` are the rows of those tables with ``run`` added. ``final`` is the last
    generation of every run, best first.
    """

    path: Path
    system: str
    env: str
    metadata: dict
    runs: tuple[dict, ...]
    robots: tuple[dict, ...]
    population: tuple[dict, ...]
    reevaluations: tuple[dict, ...]
    final: tuple[FinalRobot, ...]
    schedule: tuple[str, ...]
    targets: tuple[tuple[float, float], ...] = field(default=SIM_TARGETS)

    @property
    def label(self) -> str:
        return f"{self.env} {self.system}"


def find_databases(results_dir: Path) -> list[Path]:
    """Every database file under ``results_dir`` (recursively), sorted.

    Raises:
        ReportInputError: the folder does not exist or holds no database.
    """
    if not results_dir.is_dir():
        raise ReportInputError(results_dir, "expected a folder of experiment databases, found no such folder")
    found = sorted(p for p in results_dir.rglob("*") if p.suffix in DATABASE_SUFFIXES and p.is_file())
    if not found:
        raise ReportInputError(
            results_dir, f"expected experiment databases ({', '.join('*' + s for s in DATABASE_SUFFIXES)}), found none"
        )
    return found


def has_a_generation(path: Path) -> bool:
    """Whether a database holds a committed generation. False for one a running ``sim.evolve``
    has created but not yet committed a generation to (the report leaves it out and says so);
    a file that is not a readable database of this toolkit (no tables, not SQLite) is left to
    :func:`load_experiment` to refuse."""
    if storage.is_unstarted(path):
        return True
    try:
        connection = storage.connect(path)
    except storage.StorageError:
        return True
    try:
        return any(r["last_generation"] >= 0 for r in storage.runs(connection))
    except sqlite3.DatabaseError:
        return True
    finally:
        connection.close()


def started_databases(paths: Sequence[Path], where: str, *, say, required: bool = True) -> list[Path]:
    """The databases of ``paths`` with a committed generation; one line through ``say`` names
    each one left out.

    Raises:
        ReportInputError: none has a committed generation and ``required`` (``where``: the
            folders searched).
    """
    started = [p for p in paths if has_a_generation(p)]
    if required and paths and not started:
        raise ReportInputError(where, "expected a database with a committed generation, found none")
    for p in paths:
        if p not in started:
            say(f"{p}: no committed generation yet (still being written?), left out")
    return started


def robot_body(robot_json: dict, where: str) -> Body:
    try:
        return robot_from_dict(robot_json, source=where).body
    except RobotFileError as error:
        raise ReportInputError(
            where, f"stored robot_json is not a valid robot ({error.field}: {error.message})"
        ) from None


def _targets_from_config(config: dict) -> tuple[tuple[float, float], ...]:
    """The targets the run navigated to, wherever the config keeps them (SPEC 5 default)."""
    for key in ("targets", "protocol_targets"):
        value = config.get(key)
        if value:
            return tuple((float(t[0]), float(t[1])) for t in value)
    protocol = config.get("protocol")
    if isinstance(protocol, dict) and protocol.get("targets"):
        return tuple((float(t[0]), float(t[1])) for t in protocol["targets"])
    if protocol == "physical":
        from shared_cpg import PHYSICAL_TARGETS

        return PHYSICAL_TARGETS
    return SIM_TARGETS


def load_experiment(path: Path, *, progress=None) -> Experiment:
    """Read one experiment database and compute the parent-child similarities.

    Raises:
        ReportInputError: the file is not an experiment database of this toolkit, is corrupt,
            or holds no committed generation.
    """
    try:
        connection = storage.connect(path)
    except storage.StorageError as error:
        raise ReportInputError(path, str(error).removeprefix(f"{path}: ")) from None
    try:
        return _load(connection, path, progress)
    except (sqlite3.DatabaseError, zlib.error) as error:
        raise ReportInputError(path, f"unreadable database ({error})") from None
    except (KeyError, ValueError, TypeError) as error:
        if isinstance(error, ReportInputError):
            raise
        raise ReportInputError(path, f"inconsistent database ({error.__class__.__name__}: {error})") from None
    finally:
        connection.close()


def load_experiments(paths: Sequence[Path], *, workers: int = 1, progress=None) -> list[Experiment]:
    """:func:`load_experiment` for every path, in order; ``workers`` > 1 spreads the databases
    over that many processes (the first error found, in path order, is raised)."""
    say = progress or (lambda _line: None)
    if workers <= 1 or len(paths) <= 1:
        loaded = []
        for path in paths:
            say(f"loading {path}")
            loaded.append(load_experiment(path, progress=say))
        return loaded
    from sim.physics.parallel import process_pool

    say(f"loading {len(paths)} databases with {min(workers, len(paths))} processes")
    with process_pool(min(workers, len(paths))) as pool:
        futures = [pool.submit(load_experiment, path) for path in paths]
        loaded = []
        for path, future in zip(paths, futures, strict=True):
            loaded.append(future.result())
            say(f"loaded {path}")
        return loaded


def _load(connection: sqlite3.Connection, path: Path, progress) -> Experiment:
    """The experiment in an open database (:func:`load_experiment` turns database errors into one line)."""
    meta = storage.metadata(connection)
    runs = storage.runs(connection)
    system, env = _system_and_env(runs, path)
    tag = path.stem
    robots: list[dict] = []
    population: list[dict] = []
    reevaluations: list[dict] = []
    final: list[FinalRobot] = []
    trees = TreeDistances()
    for run in runs:
        run_id = run["run_id"]
        label = f"{tag}#{run_id}"
        rows = storage.robots(connection, run_id)
        if not rows:
            continue
        if progress:
            progress(f"  {path.name} run {run_id}: {len(rows)} robots")
        robot_json = storage.robot_jsons(connection, run_id)
        robots += _with_similarities(connection, path, run_id, label, rows, robot_json, trees)
        members = storage.population(connection, run_id)
        for m in members:
            population.append({**m, "run": label})
        reevals = storage.reevaluations(connection, run_id, arrays=True)
        for r in reevals:
            reevaluations.append(
                {k: v for k, v in r.items() if k not in ("brain_start", "brain_learned", "trajectory", "robot_json")}
                | {"run": label}
            )
        if members:
            final += _final_robots(connection, run_id, label, members, reevals, robot_json)
    if not robots:
        raise ReportInputError(path, "expected at least one committed generation, found no robots")
    final.sort(key=lambda f: -f.fitness)
    first = runs[0]
    return Experiment(
        path=path,
        system=system,
        env=env,
        metadata=meta,
        runs=tuple(runs),
        robots=tuple(robots),
        population=tuple(population),
        reevaluations=tuple(reevaluations),
        final=tuple(final),
        schedule=tuple(first["schedule"]),
        targets=_targets_from_config(first["config"]),
    )


def _system_and_env(runs: list[dict], path: Path) -> tuple[str, str]:
    """The one system and environment of a database's runs, whose schedules hold known terrains.

    Raises:
        ReportInputError: no runs, several systems or environments, or an unknown terrain.
    """
    if not runs:
        raise ReportInputError(path, "expected at least one run, the runs table is empty")
    systems = {r["system"] for r in runs}
    envs = {r["env"] for r in runs}
    if len(systems) != 1 or len(envs) != 1:
        raise ReportInputError(
            path, f"expected one system and one environment per database, found {sorted(systems)} x {sorted(envs)}"
        )
    for run in runs:
        unknown = sorted(set(run["schedule"]) - {analysis.FLAT, analysis.RUGGED})
        if unknown:
            raise ReportInputError(
                path, f"runs.schedule of run {run['run_id']}: expected flat or rugged terrains, got {unknown[0]!r}"
            )
    return systems.pop(), envs.pop()


def _with_similarities(
    connection: sqlite3.Connection,
    path: Path,
    run_id: int,
    label: str,
    rows: list,
    robot_json: dict[int, dict],
    trees: TreeDistances,
) -> list[dict]:
    """A run's robots as dicts labelled ``label``, each with its similarities to its fitter parent."""
    by_id = {r["robot_id"]: r for r in rows}
    bodies = {rid: robot_body(data, f"{path} run {run_id} robot {rid}") for rid, data in robot_json.items()}
    robots = []
    for row in rows:
        row = dict(row)
        row["run"] = label
        parent = row.get("fitter_parent_id")
        if parent is None or parent not in by_id:
            row.update(NO_PARENT)  # initial population (paper: similarity 0)
        else:
            row.update(
                similarity_to_parent(
                    connection, run_id, row, by_id[parent], bodies[row["robot_id"]], bodies[parent], trees
                )
            )
        robots.append(row)
    return robots


def _final_robots(
    connection: sqlite3.Connection, run_id: int, label: str, members: list, reevals: list, robot_json: dict[int, dict]
) -> list[FinalRobot]:
    """The members of a run's last generation, each with its latest trajectory and robot (a survivor's
    latest re-evaluation up to that generation, else its birth)."""
    last = max(m["generation"] for m in members)
    latest_reeval = {}
    for r in reevals:
        if r["generation"] <= last:
            latest_reeval[r["robot_id"]] = r
    final = []
    for m in members:
        if m["generation"] != last:
            continue
        if m["robot_id"] in latest_reeval:
            source = latest_reeval[m["robot_id"]]
            traj, rj = source["trajectory"], source["robot_json"]
        else:
            traj, rj = storage.trajectory(connection, run_id, m["robot_id"]), robot_json[m["robot_id"]]
        final.append(
            FinalRobot(label, m["robot_id"], last, m["terrain"], float(m["fitness_after"]), np.asarray(traj), rj)
        )
    return final
