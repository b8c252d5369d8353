"""The reproduction study's cells: one (environment, system, run) each, as the paper's claims need them.

A :class:`Cell` holds a run's curves per generation, its transfers at terrain changes and its
mean similarities; :func:`cells` makes them from loaded experiments, and ``summary.csv``,
``cells.csv`` and ``transfers.csv`` hold every field exactly (floats as ``repr``), so a folder of
them is itself an input (:func:`read_cells`, :func:`merge_cells`). Part of
:mod:`sim.report.reproduction`.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared_cpg import SIM_TARGETS
from sim.evolution.environments import ENVIRONMENTS
from sim.report import analysis

SYSTEM_ORDER = ("lamarckian", "darwinian")
SUMMARY_HEADER = (
    "env", "system", "run", "generation", "terrain", "mean_fitness", "best_fitness",
    "mean_fitness_before", "mean_learning_delta", "newborns",
)  # fmt: skip
CELLS_HEADER = (
    "env", "system", "run", "finished", "schedule", "controller_similarity", "tree_distance", "targets",
    "scale_description",
)  # fmt: skip
TRANSFERS_HEADER = (
    "env", "system", "run", "generation", "direction", "mean_before", "mean_after", "ratio", "survivors",
)  # fmt: skip
CLAIMS_HEADER = (
    "claim", "env", "measure", "lamarckian", "darwinian", "n", "p_value", "vargha_delaney_a", "verdict", "note",
)  # fmt: skip
REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE = "reproduced", "not reproduced", "inconclusive"
ALPHA = 0.05


def _path_length(targets: Sequence[Sequence[float]]) -> float:
    points = [(0.0, 0.0), *[(float(x), float(y)) for x, y in targets]]
    return sum(math.dist(a, b) for a, b in zip(points, points[1:], strict=False))


def fitness_scale(targets: Sequence[Sequence[float]]) -> float:
    """Target path length relative to SPEC 5's (1 for the paper's protocol, 0.4 for the study's)."""
    return _path_length(targets) / _path_length(SIM_TARGETS)


# --- per (env, system, run, generation) -------------------------------------------------------


@dataclass
class Cell:
    """One (env, system, run): its curves per generation, from the databases (:func:`cells`) or
    from the CSVs this module writes (:func:`read_cells`). ``targets`` and ``scale_description``
    are the run's protocol (:func:`fitness_scale`, :func:`json_config`)."""

    env: str
    system: str
    run_id: int
    schedule: tuple[str, ...]
    finished: bool
    generations: list[int] = field(default_factory=list)
    mean: list[float] = field(default_factory=list)
    best: list[float] = field(default_factory=list)
    before: list[float] = field(default_factory=list)
    delta: list[float] = field(default_factory=list)
    newborns: list[int] = field(default_factory=list)
    transfers: list[analysis.Transfer] = field(default_factory=list)
    controller_similarity: float = math.nan
    tree_distance: float = math.nan
    targets: tuple[tuple[float, float], ...] = SIM_TARGETS
    scale_description: str = ""


def _mean(values: Sequence[float]) -> float:
    return math.fsum(values) / len(values) if values else math.nan


def cells(experiments: Sequence[Any]) -> list[Cell]:
    """One :class:`Cell` per run of every experiment (:class:`sim.report.Experiment`), sorted."""
    out = []
    for e in experiments:
        for run in e.runs:
            run_id = int(run["run_id"])
            members = [p for p in e.population if int(p["run_id"]) == run_id]
            born = [r for r in e.robots if int(r["run_id"]) == run_id]
            if not members:
                continue
            cell = Cell(e.env, e.system, run_id, tuple(run["schedule"]), bool(run.get("finished")),
                        targets=tuple((float(x), float(y)) for x, y in e.targets),
                        scale_description=json_config(e))  # fmt: skip
            for g in sorted({int(p["generation"]) for p in members}):
                pop = sorted((p for p in members if int(p["generation"]) == g), key=lambda p: p["robot_id"])
                kids = sorted((r for r in born if int(r["generation"]) == g), key=lambda r: r["robot_id"])
                cell.generations.append(g)
                cell.mean.append(_mean([p["fitness_after"] for p in pop]))
                cell.best.append(max(p["fitness_after"] for p in pop))
                cell.before.append(_mean([r["fitness_before"] for r in kids]))
                cell.delta.append(_mean([r["fitness_after"] - r["fitness_before"] for r in kids]))
                cell.newborns.append(len(kids))
            survivors = [
                dict(run=run_id, generation=r["generation"], terrain_before=r["terrain_old"],
                     terrain_after=r["terrain_new"], fitness_before=r["fitness_old"], fitness_after=r["fitness_after"])
                for r in e.reevaluations if int(r["run_id"]) == run_id
            ]  # fmt: skip
            cell.transfers = analysis.transferability(survivors)
            children = [r for r in born if r.get("fitter_parent_id") is not None]
            if children:
                cell.controller_similarity = _mean([r["controller_similarity"] for r in children])
                distances = [r["tree_distance"] for r in children if math.isfinite(r["tree_distance"])]
                cell.tree_distance = _mean(distances)
            out.append(cell)
    return sorted(out, key=_cell_key)


def _cell_key(c: Cell) -> tuple:
    env = ENVIRONMENTS.index(c.env) if c.env in ENVIRONMENTS else len(ENVIRONMENTS)
    system = SYSTEM_ORDER.index(c.system) if c.system in SYSTEM_ORDER else len(SYSTEM_ORDER)
    return (env, c.env, system, c.system, c.run_id)


def _value(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return "" if not math.isfinite(float(v)) else repr(float(v))
    return v


def summary_rows(all_cells: Sequence[Cell]) -> list[tuple]:
    rows = []
    for c in all_cells:
        for k, g in enumerate(c.generations):
            rows.append(
                (c.env, c.system, c.run_id, g, c.schedule[g], c.mean[k], c.best[k], c.before[k], c.delta[k],
                 c.newborns[k])
            )  # fmt: skip
    return rows


def cell_rows(all_cells: Sequence[Cell]) -> list[tuple]:
    """The rows of ``cells.csv`` (:data:`CELLS_HEADER`)."""
    return [
        (c.env, c.system, c.run_id, int(c.finished), " ".join(c.schedule), c.controller_similarity, c.tree_distance,
         json.dumps([[float(x), float(y)] for x, y in c.targets]), c.scale_description)
        for c in all_cells
    ]  # fmt: skip


def transfer_rows(all_cells: Sequence[Cell]) -> list[tuple]:
    """The rows of ``transfers.csv`` (:data:`TRANSFERS_HEADER`): the :class:`analysis.Transfer`
    of each cell, in its order."""
    return [
        (c.env, c.system, c.run_id, t.generation, t.direction, t.mean_before, t.mean_after, t.ratio, t.survivors)
        for c in all_cells
        for t in c.transfers
    ]


def csv_text(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A CSV document, floats written exactly (``repr``; a non-finite one as an empty field)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([_value(v) for v in row])
    return buffer.getvalue()


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    path.write_text(csv_text(header, rows), encoding="utf-8")
    return path


# --- reading cells back from the CSVs ----------------------------------------------------------


class CellsInputError(ValueError):
    """A ``--cells`` folder that cannot be read back; ``str()`` is one line naming the file, the
    line and field, and what was expected."""


def _parse_float(text: str) -> float:
    if text == "":
        return math.nan  # written for a non-finite value
    value = float(text)
    if repr(value) != text:  # only an exact float reads back to the same bytes
        raise ValueError(text)
    return value


def _parse_int(text: str) -> int:
    if not text.isdigit():
        raise ValueError(text)
    return int(text)


def _parse_finished(text: str) -> bool:
    if text not in ("0", "1"):
        raise ValueError(text)
    return text == "1"


def _parse_schedule(text: str) -> tuple[str, ...]:
    schedule = tuple(text.split(" "))
    if not text or any(t not in (analysis.FLAT, analysis.RUGGED) for t in schedule):
        raise ValueError(text)
    return schedule


def _parse_targets(text: str) -> tuple[tuple[float, float], ...]:
    data = json.loads(text)
    if not isinstance(data, list) or not data:
        raise ValueError(text)
    targets = []
    for point in data:
        if not (isinstance(point, list) and len(point) == 2 and all(type(v) in (int, float) for v in point)):
            raise ValueError(text)
        targets.append((float(point[0]), float(point[1])))
    return tuple(targets)


class _OneOf:
    """A parser of a field that must be one of ``values``; ``expected`` says so in an error."""

    def __init__(self, values: Sequence[str], expected: str) -> None:
        self.values, self.expected = tuple(values), expected

    def __call__(self, text: str) -> str:
        if text not in self.values:
            raise ValueError(text)
        return text


_parse_terrain = _OneOf((analysis.FLAT, analysis.RUGGED), f"{analysis.FLAT} or {analysis.RUGGED}")
_parse_direction = _OneOf(
    (analysis.EASY_TO_COMPLEX, analysis.COMPLEX_TO_EASY), f"{analysis.EASY_TO_COMPLEX} or {analysis.COMPLEX_TO_EASY}"
)
_parse_env = _OneOf(tuple(ENVIRONMENTS), f"one of {', '.join(ENVIRONMENTS)}")
_parse_system = _OneOf(SYSTEM_ORDER, f"one of {', '.join(SYSTEM_ORDER)}")


_EXPECTED = {
    _parse_float: "a number written exactly (repr, e.g. 0.25) or empty (not finite)",
    _parse_int: "a whole number >= 0",
    _parse_finished: "1 or 0",
    _parse_schedule: f"terrains ({analysis.FLAT} or {analysis.RUGGED}) separated by single spaces",
    _parse_targets: "a JSON list of [x, y] points",
    str: "text",
}


def _expected(parse: Any) -> str:
    return parse.expected if isinstance(parse, _OneOf) else _EXPECTED[parse]


def _read_table(path: Path, header: Sequence[str], types: Sequence[Any]) -> list[tuple[int, tuple]]:
    """(line number, parsed row) for every row of one CSV of this module."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CellsInputError(
            f"{path}: expected the file (python -m sim.report.reproduction writes summary.csv, cells.csv and "
            "transfers.csv together), found none"
        ) from None
    except (OSError, UnicodeDecodeError) as error:
        raise CellsInputError(f"{path}: cannot be read ({error})") from None
    reader = csv.reader(io.StringIO(text))
    head = next(reader, None) or []
    missing = [h for h in header if h not in head]
    if missing:
        raise CellsInputError(f"{path}: line 1: expected the column '{missing[0]}' in the header, found none")
    index = [head.index(h) for h in header]
    rows = []
    for row in reader:
        line = reader.line_num
        if len(row) != len(head):
            raise CellsInputError(f"{path}: line {line}: expected {len(head)} fields, found {len(row)}")
        values = []
        for name, k, parse in zip(header, index, types, strict=True):
            try:
                values.append(parse(row[k]))
            except ValueError:
                raise CellsInputError(
                    f"{path}: line {line}, field {name}: expected {_expected(parse)}, found {row[k]!r}"
                ) from None
        rows.append((line, tuple(values)))
    return rows


def read_cells(folder: Path) -> list[Cell]:
    """The cells in ``folder``'s ``summary.csv``, ``cells.csv`` and ``transfers.csv`` (written by
    :func:`write_cells`), sorted.

    Raises:
        CellsInputError: a file is missing, or a row or field is not what this module writes.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise CellsInputError(f"{folder}: expected a folder with summary.csv, cells.csv and transfers.csv, found none")
    f, i, env, system = _parse_float, _parse_int, _parse_env, _parse_system
    cell_path, summary_path, transfer_path = folder / "cells.csv", folder / "summary.csv", folder / "transfers.csv"
    by_key: dict[tuple, Cell] = {}
    for line, (e, s, run, finished, schedule, similarity, distance, targets, scale) in _read_table(
        cell_path, CELLS_HEADER, (env, system, i, _parse_finished, _parse_schedule, f, f, _parse_targets, str)
    ):
        if (e, s, run) in by_key:
            raise CellsInputError(f"{cell_path}: line {line}: {e} {s} run {run} appears a second time")
        by_key[e, s, run] = Cell(e, s, run, schedule, finished, controller_similarity=similarity,
                                 tree_distance=distance, targets=targets, scale_description=scale)  # fmt: skip

    def cell_of(path: Path, line: int, key: tuple) -> Cell:
        if key not in by_key:
            raise CellsInputError(f"{path}: line {line}: expected a row for {' '.join(map(str, key[:2]))} run {key[2]} "
                                  f"in {cell_path.name}, found none")  # fmt: skip
        return by_key[key]

    for line, (e, s, run, g, terrain, mean, best, before, delta, newborns) in _read_table(
        summary_path, SUMMARY_HEADER, (env, system, i, i, _parse_terrain, f, f, f, f, i)
    ):
        cell = cell_of(summary_path, line, (e, s, run))
        if g >= len(cell.schedule) or terrain != cell.schedule[g]:
            expected = f"{cell.schedule[g]!r}" if g < len(cell.schedule) else f"a generation below {len(cell.schedule)}"
            raise CellsInputError(f"{summary_path}: line {line}, field terrain: expected generation {g} of the "
                                  f"schedule in {cell_path.name} ({expected}), found {terrain!r}")  # fmt: skip
        if cell.generations and g <= cell.generations[-1]:
            raise CellsInputError(f"{summary_path}: line {line}, field generation: expected a generation after "
                                  f"{cell.generations[-1]} (rows sorted, each once), found {g}")  # fmt: skip
        cell.generations.append(g)
        cell.mean.append(mean)
        cell.best.append(best)
        cell.before.append(before)
        cell.delta.append(delta)
        cell.newborns.append(newborns)
    for line, (e, s, run, g, direction, mean_before, mean_after, ratio, survivors) in _read_table(
        transfer_path, TRANSFERS_HEADER, (env, system, i, i, _parse_direction, f, f, f, i)
    ):
        cell = cell_of(transfer_path, line, (e, s, run))
        cell.transfers.append(analysis.Transfer(run, g, direction, mean_before, mean_after, ratio, survivors))
    for key, cell in by_key.items():
        if not cell.generations:
            raise CellsInputError(f"{cell_path}: {key[0]} {key[1]} run {key[2]}: expected its generations in "
                                  f"{summary_path.name}, found none")  # fmt: skip
    return sorted(by_key.values(), key=_cell_key)


def _rows_of(cell: Cell) -> tuple[str, str, str]:
    """What the CSVs hold of one cell, as written."""
    return (
        csv_text(CELLS_HEADER, cell_rows([cell])),
        csv_text(SUMMARY_HEADER, summary_rows([cell])),
        csv_text(TRANSFERS_HEADER, transfer_rows([cell])),
    )


def _extent(cell: Cell) -> str:
    return f"{len(cell.generations)} generations, {'finished' if cell.finished else 'not finished'}"


def merge_cells(sources: Sequence[tuple[str, Sequence[Cell]]], *, say=None) -> list[Cell]:
    """The union of the cells of ``sources`` ((name, cells), the databases first): a cell found in
    more than one keeps the first source's, and one line (through ``say``) says so."""
    say = say or (lambda _line: None)
    chosen: dict[tuple, tuple[str, Cell]] = {}
    for name, found in sources:
        for cell in found:
            key = (cell.env, cell.system, cell.run_id)
            if key not in chosen:
                chosen[key] = (name, cell)
                continue
            first, kept = chosen[key]
            same = "their rows are identical" if _rows_of(kept) == _rows_of(cell) else (
                f"their rows differ: {_extent(kept)} against {_extent(cell)}")  # fmt: skip
            say(f"{cell.env} {cell.system} run {cell.run_id}: in {first} and in {name}; the cell from {first} is used "
                f"({same})")  # fmt: skip
    return sorted((cell for _, cell in chosen.values()), key=_cell_key)


def json_config(e: Any) -> str:
    """A one-line description of an experiment's scale (from its first run's config)."""
    c = e.runs[0]["config"]
    learning = c.get("learning", {})
    p, it = learning.get("population_size", 10), learning.get("iterations", 10)
    budget = p + (it - 1) * 3 * p
    return (
        f"preset {c.get('preset')}: mu {c.get('population_size')}, lambda {c.get('offspring_size')}, "
        f"{c.get('generations')} generations, learner {c.get('learner', 'revde')} {p} x {it} = {budget} assessments "
        f"of {c.get('evaluation_duration_s'):g} s, targets {c.get('targets')}"
    )
