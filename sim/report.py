"""``python -m sim.report RESULTS_DIR [--out DIR]``: the paper's analyses as an offline HTML report.

Reads every experiment database (``*.sqlite``, ``*.sqlite3``, ``*.db``; one per environment and
system, see ``docs/database.md``) found under ``RESULTS_DIR`` and writes, into ``--out``
(default ``RESULTS_DIR/report``):

* ``report.html``, which opens offline (relative links only, no scripts, no network);
* one PNG per figure and the CSV table behind each figure;
* ``best_<env>_<system>.robot.json``, the best robot of each setup, ready for the Pi.

What each figure shows, and the choices behind it (which robots, which test), is written in the
report itself and in ``docs/report.md``. The statistics are the pure functions of
:mod:`sim.analysis`; this module only loads, aggregates and draws.

The report is built in a temporary folder beside ``--out`` and moved into place at the end, so
a failure never leaves a half-written report. ``--out`` must be new, empty, or an earlier
report (which is replaced); a folder holding anything else (the results themselves, say) is
refused before any work (:mod:`shared_cpg.outputs`: nothing the report did not write is ever
removed). A missing, unreadable or foreign database gives
one line ``error: <path>: <what is wrong>`` and exit code 2.

Best-robot pictures are MuJoCo offscreen renders when a GL backend works (``MUJOCO_GL`` if set,
otherwise EGL then OSMesa are tried, each in a child process so a failing backend cannot take
the report down); otherwise a drawing of the module boxes on the body grid, so the report
always builds.
"""

from __future__ import annotations

import argparse
import csv
import html
import json
import math
import os
import platform
import sqlite3
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from shared_cpg import SIM_TARGETS, Body, RobotFileError, robot_from_dict
from shared_cpg.outputs import OutputError, check_new_folder, staging_folder

from . import analysis, morphology, storage
from .brain_genotype import gene_slots
from .environments import ENVIRONMENTS
from .evolution import SYSTEMS

DATABASE_SUFFIXES = (".sqlite", ".sqlite3", ".db")
SYSTEM_COLOURS = {"lamarckian": "#e6761e", "darwinian": "#1f6fb4"}
ENV_ORDER = ENVIRONMENTS
CHANGE_COLOURS = {analysis.EASY_TO_COMPLEX: "#d62728", analysis.COMPLEX_TO_EASY: "#222222"}
N_TRAJECTORIES = 10
RENDER_SIZE_PX = (360, 480)
_WORKER_FLAG = "--render-worker"
TOOL = "sim.report"


class ReportInputError(ValueError):
    """Input the report cannot use; ``str()`` is one line ``<path>: <what is wrong>``."""

    def __init__(self, path: str | Path, message: str):
        super().__init__(f"{path}: {message}")
        self.path = str(path)
        self.message = message

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.path, self.message))


# --- loading ---------------------------------------------------------------------------------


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

    ``robots`` holds one dict per robot born (the scalar columns of ``sim.storage.robots`` plus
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


def _body(robot_json: dict, where: str) -> Body:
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
    from .parallel import process_pool

    say(f"loading {len(paths)} databases with {min(workers, len(paths))} processes")
    with process_pool(min(workers, len(paths))) as pool:
        futures = [pool.submit(load_experiment, path) for path in paths]
        loaded = []
        for path, future in zip(paths, futures, strict=True):
            loaded.append(future.result())
            say(f"loaded {path}")
        return loaded


def _load(connection: sqlite3.Connection, path: Path, progress) -> Experiment:
    meta = storage.metadata(connection)
    runs = storage.runs(connection)
    if not runs:
        raise ReportInputError(path, "expected at least one run, the runs table is empty")
    systems = {r["system"] for r in runs}
    envs = {r["env"] for r in runs}
    if len(systems) != 1 or len(envs) != 1:
        raise ReportInputError(
            path, f"expected one system and one environment per database, found {sorted(systems)} x {sorted(envs)}"
        )
    system, env = systems.pop(), envs.pop()
    for run in runs:
        unknown = sorted(set(run["schedule"]) - {analysis.FLAT, analysis.RUGGED})
        if unknown:
            raise ReportInputError(
                path, f"runs.schedule of run {run['run_id']}: expected flat or rugged terrains, got {unknown[0]!r}"
            )
    tag = path.stem
    robots: list[dict] = []
    population: list[dict] = []
    reevaluations: list[dict] = []
    final: list[FinalRobot] = []
    tree_cache: dict[tuple[str, str], float] = {}
    for run in runs:
        run_id = run["run_id"]
        label = f"{tag}#{run_id}"
        rows = storage.robots(connection, run_id)
        if not rows:
            continue
        if progress:
            progress(f"  {path.name} run {run_id}: {len(rows)} robots")
        by_id = {r["robot_id"]: r for r in rows}
        json_rows = connection.execute("SELECT robot_id, robot_json FROM robots WHERE run_id = ?", (run_id,)).fetchall()
        robot_json = {rid: json.loads(text) for rid, text in json_rows}
        bodies = {rid: _body(data, f"{path} run {run_id} robot {rid}") for rid, data in robot_json.items()}
        trees = {rid: repr_tree(b) for rid, b in bodies.items()}
        for row in rows:
            row = dict(row)
            row["run"] = label
            parent = row.get("fitter_parent_id")
            if parent is None or parent not in by_id:
                row["controller_similarity"] = 0.0  # initial population (paper: 0)
                row["expressed_similarity"] = 0.0
                row["descriptor_distance"] = math.nan
                row["tree_distance"] = math.nan
            else:
                child_brain = storage.learned_brain(
                    connection, run_id, row["robot_id"], before_generation=row["generation"] + 1
                )
                parent_brain = storage.learned_brain(connection, run_id, parent, before_generation=row["generation"])
                row["controller_similarity"] = analysis.cosine_similarity(child_brain, parent_brain)
                genes = gene_slots(bodies[row["robot_id"]]).rows_cols()
                row["expressed_similarity"] = (
                    analysis.cosine_similarity(child_brain[genes], parent_brain[genes]) if genes[0].size else math.nan
                )
                row["descriptor_distance"] = morphology.descriptor_distance(
                    [row[n] for n in morphology.DESCRIPTOR_NAMES],
                    [by_id[parent][n] for n in morphology.DESCRIPTOR_NAMES],
                )
                key = (trees[row["robot_id"]], trees[parent])
                if key not in tree_cache:
                    tree_cache[key] = morphology.tree_edit_distance(bodies[row["robot_id"]], bodies[parent])
                row["tree_distance"] = tree_cache[key]
            robots.append(row)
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
            last = max(m["generation"] for m in members)
            latest_reeval = {}
            for r in reevals:
                if r["generation"] <= last:
                    latest_reeval[r["robot_id"]] = r
            for m in members:
                if m["generation"] != last:
                    continue
                if m["robot_id"] in latest_reeval:
                    source = latest_reeval[m["robot_id"]]
                    traj, rj = source["trajectory"], source["robot_json"]
                else:
                    traj, rj = storage.trajectory(connection, run_id, m["robot_id"]), robot_json[m["robot_id"]]
                final.append(
                    FinalRobot(
                        label, m["robot_id"], last, m["terrain"], float(m["fitness_after"]), np.asarray(traj), rj
                    )
                )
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


def repr_tree(body: Body) -> str:
    """A canonical bracket string of the labelled module tree (a cache key for APTED)."""

    def text(node) -> str:
        return "{" + node.label + "".join(text(c) for c in node.children) + "}"

    return text(morphology.module_tree(body))


# --- small helpers ---------------------------------------------------------------------------


def _env_key(env: str) -> tuple:
    return (ENV_ORDER.index(env), env) if env in ENV_ORDER else (len(ENV_ORDER), env)


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in rows:
            writer.writerow([_csv_value(v) for v in row])
    return path


def _csv_value(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return "" if not math.isfinite(float(v)) else repr(float(v))
    if isinstance(v, np.integer):
        return int(v)
    return v


def _fmt(v: float, digits: int = 3) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _fmt_p(p: float) -> str:
    if p is None or not math.isfinite(p):
        return "n/a"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def terrain_changes(schedule: Sequence[str]) -> list[tuple[int, str]]:
    """(generation, direction) of every change in a terrain schedule."""
    out = []
    for g in range(1, len(schedule)):
        if schedule[g] != schedule[g - 1]:
            out.append((g, analysis.change_direction(schedule[g - 1], schedule[g])))
    return out


class _Setups:
    """The experiments grouped by environment, then by system (several databases merge)."""

    def __init__(self, experiments: Sequence[Experiment]):
        self.by_env: dict[str, dict[str, list[Experiment]]] = {}
        for e in experiments:
            self.by_env.setdefault(e.env, {}).setdefault(e.system, []).append(e)
        self.envs = sorted(self.by_env, key=_env_key)
        self.systems = [s for s in SYSTEMS if any(s in v for v in self.by_env.values())] + sorted(
            {s for v in self.by_env.values() for s in v} - set(SYSTEMS)
        )

    def get(self, env: str, system: str) -> list[Experiment]:
        return self.by_env.get(env, {}).get(system, [])

    def rows(self, env: str, system: str, attr: str) -> list[dict]:
        return [r for e in self.get(env, system) for r in getattr(e, attr)]

    def schedule(self, env: str) -> tuple[str, ...]:
        for exps in self.by_env[env].values():
            return exps[0].schedule
        return ()

    def colour(self, system: str) -> str:
        return SYSTEM_COLOURS.get(system, "#555555")


def _grid(n: int, *, width: float = 4.2, height: float = 3.2, cols: int = 3):
    import matplotlib.pyplot as plt

    cols = min(cols, max(n, 1))
    rows = max(1, math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _mark_changes(ax, schedule: Sequence[str]) -> None:
    """Dotted verticals at terrain changes (red: easy to complex, black: complex to easy);
    also makes the generation axis integer-valued."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    for g, direction in terrain_changes(schedule):
        ax.axvline(g - 0.5, color=CHANGE_COLOURS[direction], linestyle=":", linewidth=1.2)


def _band_rows(band: analysis.Band, *keys: str) -> list[tuple]:
    """CSV rows ``(*keys, generation, mean, ci95_low, ci95_high, runs)`` of a band."""
    return [
        (*keys, int(g), m, lo, hi, int(n))
        for g, m, lo, hi, n in zip(band.generations, band.mean, band.lower, band.upper, band.n, strict=True)
    ]


def _band_plot(ax, band: analysis.Band, colour: str, label: str, *, dots: bool = False, alpha: float = 0.2) -> None:
    if dots:
        ax.plot(band.generations, band.mean, "o", color=colour, markersize=3, label=label)
    else:
        ax.plot(band.generations, band.mean, "-", color=colour, label=label)
    ax.fill_between(band.generations, band.lower, band.upper, color=colour, alpha=alpha, linewidth=0)


@dataclass(frozen=True)
class Section:
    """One block of the report: a heading, an explanation, figures, tables, CSV links."""

    title: str
    text: str
    figures: list[str] = field(default_factory=list)
    csvs: list[str] = field(default_factory=list)
    tables: list[str] = field(default_factory=list)


# --- figures ---------------------------------------------------------------------------------


def figure_fitness(setups: _Setups, out: Path) -> Section:
    """Figure 1: mean and max population fitness per generation with 95 % bands."""
    fig, axes = _grid(len(setups.envs))
    rows = []
    for ax, env in zip(axes, setups.envs, strict=True):
        for system in setups.systems:
            pop = setups.rows(env, system, "population")
            if not pop:
                continue
            args = ([p["run"] for p in pop], [p["generation"] for p in pop], [p["fitness_after"] for p in pop])
            mean = analysis.generation_band(*args, reducer="mean")
            top = analysis.generation_band(*args, reducer="max")
            _band_plot(ax, mean, setups.colour(system), f"{system} mean")
            _band_plot(ax, top, setups.colour(system), f"{system} max", dots=True, alpha=0.1)
            for stat, band in (("mean", mean), ("max", top)):
                rows += _band_rows(band, env, system, stat)
        _mark_changes(ax, setups.schedule(env))
        ax.set_title(env)
        ax.set_xlabel("generation")
        ax.set_ylabel("fitness")
    if axes:
        axes[0].legend(fontsize=7)
    _save(fig, out / "fitness.png")
    _write_csv(
        out / "fitness.csv", ["env", "system", "statistic", "generation", "mean", "ci95_low", "ci95_high", "runs"], rows
    )
    return Section(
        "Fitness per generation",
        "Lines: mean over runs of each run's mean population fitness (after learning); dots: mean "
        "over runs of each run's best. Bands: 95 % confidence (t x standard error over runs). Dotted "
        "verticals mark terrain changes: red from flat to rugged (easy to complex), black from rugged "
        "to flat.",
        ["fitness.png"],
        ["fitness.csv"],
    )


def figure_learning_delta(setups: _Setups, out: Path) -> Section:
    """Figure 2: learning delta of the newborns per generation with 95 % bands."""
    fig, axes = _grid(len(setups.envs))
    rows = []
    for ax, env in zip(axes, setups.envs, strict=True):
        for system in setups.systems:
            robots = setups.rows(env, system, "robots")
            if not robots:
                continue
            band = analysis.generation_band(
                [r["run"] for r in robots],
                [r["generation"] for r in robots],
                analysis.learning_delta([r["fitness_before"] for r in robots], [r["fitness_after"] for r in robots]),
            )
            _band_plot(ax, band, setups.colour(system), system)
            rows += _band_rows(band, env, system)
        _mark_changes(ax, setups.schedule(env))
        ax.set_title(env)
        ax.set_xlabel("generation")
        ax.set_ylabel("learning delta")
    if axes:
        axes[0].legend(fontsize=7)
    _save(fig, out / "learning_delta.png")
    _write_csv(
        out / "learning_delta.csv", ["env", "system", "generation", "mean", "ci95_low", "ci95_high", "runs"], rows
    )
    return Section(
        "Learning delta",
        "Fitness after learning minus fitness before learning of the robots born in each generation "
        "(mean per run, then mean over runs with the 95 % t band).",
        ["learning_delta.png"],
        ["learning_delta.csv"],
    )


def figure_transferability(setups: _Setups, out: Path) -> tuple[Section, dict]:
    """Figure 3: transferability per direction, with the test between the systems.

    Returns:
        The section and the ratios keyed by (env, system, direction).
    """
    import matplotlib.pyplot as plt

    per_run = []
    values: dict[tuple[str, str, str], np.ndarray] = {}
    for env in setups.envs:
        for system in setups.systems:
            reevals = setups.rows(env, system, "reevaluations")
            survivors = [
                dict(
                    run=r["run"],
                    generation=r["generation"],
                    terrain_before=r["terrain_old"],
                    terrain_after=r["terrain_new"],
                    fitness_before=r["fitness_old"],
                    fitness_after=r["fitness_after"],
                )
                for r in reevals
            ]
            transfers = analysis.transferability(survivors)
            per_run += [
                (env, system, t.run, t.generation, t.direction, t.mean_before, t.mean_after, t.ratio, t.survivors)
                for t in transfers
            ]
            for direction, ratios in analysis.transfer_by_direction(transfers).items():
                values[(env, system, direction)] = ratios
    dynamic = [
        env
        for env in setups.envs
        if any(values.get((env, s, analysis.ALL_CHANGES), np.array([])).size for s in setups.systems)
    ]
    tests = []
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), squeeze=False)
    titles = {
        analysis.EASY_TO_COMPLEX: "easy to complex",
        analysis.COMPLEX_TO_EASY: "complex to easy",
        analysis.ALL_CHANGES: "all changes",
    }
    width = 0.8 / max(len(setups.systems), 1)
    for ax, direction in zip(axes[0], analysis.DIRECTIONS, strict=True):
        for e, env in enumerate(dynamic):
            for s, system in enumerate(setups.systems):
                v = values.get((env, system, direction), np.array([]))
                x = e + (s - (len(setups.systems) - 1) / 2) * width
                if v.size:
                    ax.bar(
                        x,
                        v.mean(),
                        width * 0.9,
                        color=setups.colour(system),
                        alpha=0.6,
                        label=system if e == 0 else None,
                    )
                    ax.plot(np.full(v.size, x), v, ".", color="k", markersize=3)
            if len(setups.systems) >= 2:
                a = values.get((env, setups.systems[0], direction), np.array([]))
                b = values.get((env, setups.systems[1], direction), np.array([]))
                result = analysis.compare_systems(a, b)
                tests.append(
                    (
                        env,
                        direction,
                        setups.systems[0],
                        setups.systems[1],
                        result.n_a,
                        result.n_b,
                        float(np.mean(a)) if a.size else math.nan,
                        float(np.mean(b)) if b.size else math.nan,
                        result.test,
                        result.statistic,
                        result.p_value,
                    )
                )
        ax.axhline(1.0, color="grey", linewidth=0.8)
        p_values = {t[0]: t[-1] for t in tests if t[1] == direction}
        ax.set_xticks(range(len(dynamic)), [f"{env}\np={_fmt_p(p_values.get(env, math.nan))}" for env in dynamic])
        ax.set_title(titles[direction])
        ax.set_ylabel("transferability (after / before)")
        if not any(values.get((env, s, direction), np.array([])).size for env in dynamic for s in setups.systems):
            ax.text(
                0.5, 0.5, "no change with a ratio\nin this direction", ha="center", va="center", transform=ax.transAxes
            )
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        axes[0][0].legend(fontsize=7)
    _save(fig, out / "transferability.png")
    _write_csv(
        out / "transferability.csv",
        ["env", "system", "run", "generation", "direction", "mean_before", "mean_after", "ratio", "survivors"],
        per_run,
    )
    _write_csv(
        out / "transferability_tests.csv",
        ["env", "direction", "system_a", "system_b", "n_a", "n_b", "mean_a", "mean_b", "test", "statistic", "p_value"],
        tests,
    )
    table = _html_table(
        ["environment", "direction", "n (runs x changes)", "mean ratio", "test", "p-value"],
        [
            (env, titles[d], f"{na} / {nb}", f"{_fmt(ma)} / {_fmt(mb)}", test, _fmt_p(p))
            for env, d, _, _, na, nb, ma, mb, test, _, p in tests
        ],
    )
    section = Section(
        "Transferability at terrain changes",
        "At each change every survivor is evaluated again in the new terrain (learning included). "
        "Transferability = mean survivor fitness in the new terrain / mean fitness they had in the "
        "old one, one value per run and change (changes whose old mean is not positive have no "
        "meaningful ratio and are left out). Bars: mean; dots: single values. The systems are "
        f"compared with the {analysis.MANN_WHITNEY} test on these values: a rank test, because ten "
        "runs are too few to trust normality and ratios of means are skewed. "
        + (f"Columns in the table: {setups.systems[0]} / {setups.systems[1]}." if len(setups.systems) >= 2 else ""),
        ["transferability.png"],
        ["transferability.csv", "transferability_tests.csv"],
        [table] if tests else [],
    )
    return section, values


def _similarity_rows(setups: _Setups, env: str) -> dict[str, list[dict]]:
    """Children of every system in ``env`` with the max-normalised morphological similarities
    (normalised over both systems together, so their curves share one scale)."""
    per_system = {s: [dict(r) for r in setups.rows(env, s, "robots")] for s in setups.systems}
    everyone = [r for rows in per_system.values() for r in rows]
    for key, name in (("descriptor_distance", "descriptor_similarity"), ("tree_distance", "tree_similarity")):
        sims = morphology.max_normalised_similarity([r[key] for r in everyone])
        for r, s in zip(everyone, sims, strict=True):
            r[name] = float(s)
    return per_system


def figure_similarity(setups: _Setups, out: Path) -> list[Section]:
    """Figure 4: parent-offspring similarities per generation, and fitness against them."""
    import matplotlib.pyplot as plt

    kinds = (
        ("controller_similarity", "controller (cosine)"),
        ("expressed_similarity", "controller (expressed genes)"),
        ("descriptor_similarity", "morphology (descriptors)"),
        ("tree_similarity", "morphology (tree edit)"),
    )
    n = len(setups.envs)
    fig, axes = plt.subplots(n, len(kinds), figsize=(4.3 * len(kinds), 3.0 * n), squeeze=False)
    sfig, saxes = plt.subplots(n, len(kinds), figsize=(4.3 * len(kinds), 3.0 * n), squeeze=False)
    band_rows, point_rows, corr_rows = [], [], []
    for i, env in enumerate(setups.envs):
        per_system = _similarity_rows(setups, env)
        for j, (key, title) in enumerate(kinds):
            ax, sax = axes[i][j], saxes[i][j]
            for system, rows in per_system.items():
                # controller similarities count generation 0 as 0 (no parent), as in the paper;
                # morphological ones have no value there
                used = [r for r in rows if math.isfinite(r[key])]
                if not used:
                    continue
                band = analysis.generation_band(
                    [r["run"] for r in used], [r["generation"] for r in used], [r[key] for r in used]
                )
                _band_plot(ax, band, setups.colour(system), system)
                band_rows += _band_rows(band, env, system, key)
                children = [r for r in rows if r.get("fitter_parent_id") is not None and math.isfinite(r[key])]
                x = [r[key] for r in children]
                y = [r["fitness_after"] for r in children]
                c = analysis.correlation(x, y)
                corr_rows.append((env, system, key, c.n, c.pearson_r, c.pearson_p, c.spearman_rho, c.spearman_p))
                sax.plot(
                    x,
                    y,
                    ".",
                    color=setups.colour(system),
                    alpha=0.35,
                    markersize=3,
                    label=f"{system}: r={_fmt(c.pearson_r, 2)}, rho={_fmt(c.spearman_rho, 2)}",
                )
                point_rows += [
                    (env, system, r["run"], r["robot_id"], r["generation"], key, r[key], r["fitness_after"])
                    for r in children
                ]
            _mark_changes(ax, setups.schedule(env))
            ax.set_title(f"{env}: {title}", fontsize=9)
            ax.set_xlabel("generation")
            ax.set_ylabel("similarity to fitter parent")
            sax.set_title(f"{env}: fitness vs {title}", fontsize=9)
            sax.set_xlabel("similarity to fitter parent")
            sax.set_ylabel("fitness")
            if sax.get_legend_handles_labels()[0]:
                sax.legend(fontsize=6)
        axes[i][0].legend(fontsize=7)
    _save(fig, out / "similarity.png")
    _save(sfig, out / "similarity_scatter.png")
    _write_csv(
        out / "similarity.csv",
        ["env", "system", "similarity", "generation", "mean", "ci95_low", "ci95_high", "runs"],
        band_rows,
    )
    _write_csv(
        out / "similarity_scatter.csv",
        ["env", "system", "run", "robot_id", "generation", "similarity", "value", "fitness"],
        point_rows,
    )
    _write_csv(
        out / "correlations.csv",
        ["env", "system", "similarity", "n", "pearson_r", "pearson_p", "spearman_rho", "spearman_p"],
        corr_rows,
    )
    table = _html_table(
        ["environment", "system", "similarity", "n", "Pearson r (p)", "Spearman rho (p)"],
        [
            (e, s, k.replace("_similarity", ""), n, f"{_fmt(r, 2)} ({_fmt_p(rp)})", f"{_fmt(rho, 2)} ({_fmt_p(sp)})")
            for e, s, k, n, r, rp, rho, sp in corr_rows
        ],
    )
    return [
        Section(
            "Parent-offspring similarity",
            "Controller similarity: cosine of the fitter parent's and the child's brain arrays after "
            "learning (440 x 14, flattened; for a parent re-learned at a terrain change, its latest "
            "learned array before the child's birth); 0 for the initial population. The paper's "
            "cosine runs over the whole array, most of which no body reads and which mutation alone "
            "moves; the second column restricts it to the genes the child's body expresses (its brain "
            "parameter vector), where inheritance of learned weights shows. Morphological "
            "similarity: Euclidean distance of the 8 descriptors (see docs/report.md) and the APTED "
            "tree edit distance between child and fitter parent, turned into similarities by "
            "1 - d / max(d), the maximum taken over all children of both systems in the environment.",
            ["similarity.png"],
            ["similarity.csv"],
        ),
        Section(
            "Fitness against similarity",
            "Every child with a parent (generation 1 on), fitness after learning against its "
            "similarity to its fitter parent, with Pearson's r and Spearman's rho.",
            ["similarity_scatter.png"],
            ["similarity_scatter.csv", "correlations.csv"],
            [table],
        ),
    ]


def _ellipse(points: np.ndarray, *, chi2_95: float = 5.991) -> np.ndarray | None:
    """Outline of the 95 % normal confidence ellipse of 2D points (None when degenerate)."""
    if len(points) < 3:
        return None
    cov = np.cov(points.T)
    if not np.all(np.isfinite(cov)):
        return None
    values, vectors = np.linalg.eigh(cov)
    values = np.clip(values, 0.0, None)
    t = np.linspace(0, 2 * np.pi, 90)
    circle = np.stack([np.cos(t), np.sin(t)])
    return (vectors @ (np.sqrt(chi2_95 * values)[:, None] * circle)).T + points.mean(axis=0)


def figure_pca(setups: _Setups, out: Path) -> Section:
    """Figure 5: PCA biplot of the 8 traits of the last generations, per environment."""
    fig, axes = _grid(len(setups.envs), width=4.6, height=4.2)
    score_rows, loading_rows = [], []
    for ax, env in zip(axes, setups.envs, strict=True):
        samples, systems = [], []
        for system in setups.systems:
            for f in (f for e in setups.get(env, system) for f in e.final):
                body = _body(f.robot_json, f"{env} {system} robot {f.robot_id}")
                samples.append(morphology.descriptor_vector(body))
                systems.append(system)
        if len(samples) < 2:
            ax.text(0.5, 0.5, "too few robots", ha="center", transform=ax.transAxes)
            ax.set_title(env)
            continue
        result = analysis.pca(np.array(samples))
        scores = (
            result.scores if result.scores.shape[1] == 2 else np.column_stack([result.scores, np.zeros(len(samples))])
        )
        for system in setups.systems:
            mask = np.array([s == system for s in systems])
            if not mask.any():
                continue
            pts = scores[mask]
            ax.plot(pts[:, 0], pts[:, 1], ".", color=setups.colour(system), alpha=0.5, label=system)
            outline = _ellipse(pts)
            if outline is not None:
                ax.plot(outline[:, 0], outline[:, 1], "-", color=setups.colour(system), linewidth=1)
        loadings = result.loadings if result.loadings.shape[1] == 2 else np.column_stack([result.loadings, np.zeros(8)])
        reach = float(np.max(np.abs(scores))) if np.max(np.abs(scores)) > 0 else 1.0
        arrow_scale = 0.8 * reach / max(float(np.max(np.abs(loadings))), 1e-9)
        for name, (lx, ly) in zip(morphology.DESCRIPTOR_NAMES, loadings, strict=True):
            ax.annotate(
                "",
                xy=(lx * arrow_scale, ly * arrow_scale),
                xytext=(0, 0),
                arrowprops=dict(arrowstyle="->", color="#444444"),
            )
            ax.text(
                lx * arrow_scale * 1.1,
                ly * arrow_scale * 1.1,
                name,
                fontsize=7,
                color="#444444",
                ha="center",
                va="center",
            )
            loading_rows.append((env, name, lx, ly))
        ax.set_xlim(min(ax.get_xlim()[0], -1.2 * reach), max(ax.get_xlim()[1], 1.2 * reach))
        ax.set_ylim(min(ax.get_ylim()[0], -1.2 * reach), max(ax.get_ylim()[1], 1.2 * reach))
        ratio = list(result.explained_variance_ratio) + [0.0]
        ax.set_xlabel(f"Dim1 ({100 * ratio[0]:.0f} %)")
        ax.set_ylabel(f"Dim2 ({100 * ratio[1]:.0f} %)")
        ax.set_title(env)
        ax.legend(fontsize=7)
        score_rows += [(env, s, float(p[0]), float(p[1]), *v) for s, p, v in zip(systems, scores, samples, strict=True)]
    _save(fig, out / "pca.png")
    _write_csv(out / "pca_scores.csv", ["env", "system", "dim1", "dim2", *morphology.DESCRIPTOR_NAMES], score_rows)
    _write_csv(out / "pca_loadings.csv", ["env", "trait", "dim1", "dim2"], loading_rows)
    return Section(
        "Morphological traits (PCA)",
        "Principal components of the 8 standardised traits of the robots in the last generation of "
        "every run, both systems together per environment (points), with each system's 95 % "
        "confidence ellipse and the traits' loadings as arrows (scaled to the plot).",
        ["pca.png"],
        ["pca_scores.csv", "pca_loadings.csv"],
    )


# --- best robots: render or draw -------------------------------------------------------------


def _gl_candidates() -> list[str | None]:
    if os.environ.get("MUJOCO_GL"):
        return [os.environ["MUJOCO_GL"]]
    if sys.platform.startswith("linux"):
        return ["egl", "osmesa"]
    return [None]


def render_robots(jobs: list[dict], *, timeout_s: float = 120.0) -> str | None:
    """Render ``jobs`` ([{"robot_json", "png"}]) offscreen in a child process.

    Returns:
        The GL backend that worked, or None when none did (the caller then draws the boxes).
    """
    if not jobs:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        job_file = Path(tmp) / "jobs.json"
        job_file.write_text(json.dumps(jobs), encoding="utf-8")
        for backend in _gl_candidates():
            env = dict(os.environ)
            if backend:
                env["MUJOCO_GL"] = backend
            if backend == "osmesa":
                env.setdefault("PYOPENGL_PLATFORM", "osmesa")
            try:
                done = subprocess.run(
                    [sys.executable, "-m", "sim.report", _WORKER_FLAG, str(job_file)],
                    env=env,
                    capture_output=True,
                    timeout=timeout_s,
                    cwd=str(Path(__file__).resolve().parents[1]),
                )
            except (subprocess.TimeoutExpired, OSError):
                continue
            if done.returncode == 0 and all(Path(j["png"]).is_file() for j in jobs):
                return backend or "default"
    return None


def _render_worker(job_file: str) -> int:
    """Child process: render each job's robot on its terrain with MuJoCo (exit 0 on success)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import mujoco

    from .model import build_model
    from .terrain import Terrain

    jobs = json.loads(Path(job_file).read_text(encoding="utf-8"))
    renderer = None
    try:
        for job in jobs:
            body = robot_from_dict(job["robot_json"]).body
            model = build_model(body, terrain=Terrain(job.get("terrain", "flat"), seed=job.get("terrain_seed", 0)))
            data = mujoco.MjData(model)
            mujoco.mj_forward(model, data)
            if renderer is not None:
                renderer.close()
            renderer = mujoco.Renderer(model, *RENDER_SIZE_PX)
            camera = mujoco.MjvCamera()
            centres = data.xpos[1:]  # every body but the world
            middle = (centres.min(axis=0) + centres.max(axis=0)) / 2
            camera.lookat[:] = middle
            camera.distance = 0.5 + 2.0 * float(np.max(np.linalg.norm(centres - middle, axis=1)))
            camera.azimuth = 135.0
            camera.elevation = -35.0
            renderer.update_scene(data, camera=camera)
            mpimg.imsave(job["png"], renderer.render())
    finally:
        if renderer is not None:
            renderer.close()
    return 0


_MODULE_COLOURS = {"core": "#f2c80f", "brick": "#4a78c2", "hinge": "#d9462b"}
_MODULE_SIDE = {"core": 0.9, "brick": 0.7, "hinge": 0.55}


def draw_body(ax_top, ax_side, body: Body) -> None:
    """Top view (x, y) and side view (x, z) of the module boxes on the body grid."""
    from matplotlib.patches import Rectangle

    for m in body.modules:
        side = _MODULE_SIDE[m.type]
        x, y, z = m.position
        for ax, (u, v) in ((ax_top, (x, y)), (ax_side, (x, z))):
            ax.add_patch(
                Rectangle(
                    (u - side / 2, v - side / 2),
                    side,
                    side,
                    facecolor=_MODULE_COLOURS[m.type],
                    edgecolor="k",
                    linewidth=0.8,
                )
            )
        if m.parent is not None:
            p = body.module(m.parent).position
            ax_top.plot([p[0], x], [p[1], y], "-", color="#333333", linewidth=0.8, zorder=0)
            ax_side.plot([p[0], x], [p[2], z], "-", color="#333333", linewidth=0.8, zorder=0)
        if m.type == "hinge":
            a = m.axis_y  # the joint axis
            ax_top.plot(
                [x - 0.3 * a[0], x + 0.3 * a[0]], [y - 0.3 * a[1], y + 0.3 * a[1]], "-", color="k", linewidth=1.5
            )
    for ax, label in ((ax_top, "y (left)"), (ax_side, "z (up)")):
        cells = [m.position for m in body.modules]
        ax.set_xlim(min(c[0] for c in cells) - 1, max(c[0] for c in cells) + 1)
        vs = [c[1] for c in cells] if ax is ax_top else [c[2] for c in cells]
        ax.set_ylim(min(vs) - 1, max(vs) + 1)
        ax.set_aspect("equal")
        ax.set_xlabel("x (forward)")
        ax.set_ylabel(label)
    ax_top.set_title("top view", fontsize=8)
    ax_side.set_title("side view", fontsize=8)


def figure_best_robots(setups: _Setups, out: Path, *, render: str = "auto") -> Section:
    """Figure 6: a picture of the best robot of each setup, and its robot.json."""
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    best, exp_of = [], []
    for env in setups.envs:
        for system in setups.systems:
            finals = sorted(((f, e) for e in setups.get(env, system) for f in e.final), key=lambda fe: -fe[0].fitness)
            if finals:
                best.append((env, system, finals[0][0]))
                exp_of.append(finals[0][1])
    jobs = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (_env, _system, f) in enumerate(best):
            terrain_seed = int(exp_of[k].runs[0]["config"].get("terrain_seed", 0))
            jobs.append(
                {
                    "robot_json": f.robot_json,
                    "png": str(Path(tmp) / f"render_{k}.png"),
                    "terrain": f.terrain,
                    "terrain_seed": terrain_seed,
                }
            )
        backend = render_robots(jobs) if render == "auto" else None
        method = f"MuJoCo offscreen render ({backend})" if backend else "drawing of the module boxes (no GL backend)"
        rows, figures = [], []
        for (env, system, f), job in zip(best, jobs, strict=True):
            name = f"best_{env}_{system}"
            if backend:
                fig, ax = plt.subplots(figsize=(4.8, 3.9))
                ax.imshow(mpimg.imread(job["png"]))
                ax.axis("off")
            else:
                fig, (ax_top, ax_side) = plt.subplots(1, 2, figsize=(7, 3.4))
                draw_body(ax_top, ax_side, _body(f.robot_json, name))
            fig.suptitle(f"{env} {system}: fitness {f.fitness:.3f} ({f.terrain})", fontsize=10)
            _save(fig, out / f"{name}.png")
            (out / f"{name}.robot.json").write_text(json.dumps(f.robot_json, indent=2) + "\n", encoding="utf-8")
            figures.append(f"{name}.png")
            body = _body(f.robot_json, name)
            picture = f"render ({backend})" if backend else "drawing"
            rows.append(
                (
                    env,
                    system,
                    f.run,
                    f.robot_id,
                    f.generation,
                    f.terrain,
                    f.fitness,
                    len(body.modules),
                    len(body.hinges),
                    picture,
                    f"{name}.robot.json",
                )
            )
    header = [
        "env",
        "system",
        "run",
        "robot_id",
        "generation",
        "terrain",
        "fitness",
        "modules",
        "hinges",
        "picture",
        "robot_json",
    ]
    _write_csv(out / "best_robots.csv", header, rows)
    return Section(
        "Best robot of each setup",
        f"The fittest robot of the last generation over all runs of each setup ({method}), with its "
        "fitness after learning in the last generation's terrain. Its robot.json sits beside the "
        "picture, ready for firmware_pi.",
        figures,
        ["best_robots.csv"] + [r[-1] for r in rows],
    )


def figure_trajectories(setups: _Setups, out: Path) -> Section:
    """Figure 7: trajectories of the 10 best robots of the last generation per setup."""
    pairs = [(env, system) for env in setups.envs for system in setups.systems if setups.get(env, system)]
    fig, axes = _grid(len(pairs), width=3.8, height=3.8, cols=4)
    rows = []
    for ax, (env, system) in zip(axes, pairs, strict=True):
        exps = setups.get(env, system)
        finals = sorted((f for e in exps for f in e.final), key=lambda f: -f.fitness)[:N_TRAJECTORIES]
        targets = exps[0].targets
        cmap = __import__("matplotlib").colormaps["viridis"]
        for k, f in enumerate(finals):
            traj = f.trajectory
            if traj.size == 0:
                continue
            ax.plot(
                traj[:, 1],
                traj[:, 2],
                "-",
                color=cmap(k / max(len(finals) - 1, 1)),
                linewidth=1,
                label=f"{f.fitness:.2f}" if k < 3 else None,
            )
            rows += [
                (env, system, k + 1, f.run, f.robot_id, f.fitness, float(t), float(x), float(y)) for t, x, y in traj
            ]
        ax.plot([0], [0], "ks", markersize=6, label="start")
        tx = [t[0] for t in targets]
        ty = [t[1] for t in targets]
        ax.plot(tx, ty, "s", color="#d62728", markersize=7, label="targets")
        for i, (x, y) in enumerate(targets):
            ax.text(x + 0.05, y + 0.05, f"P{i + 1}", fontsize=7)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{env} {system}", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(fontsize=6, loc="best")
    _save(fig, out / "trajectories.png")
    _write_csv(
        out / "trajectories.csv", ["env", "system", "rank", "run", "robot_id", "fitness", "t_s", "x_m", "y_m"], rows
    )
    return Section(
        "Trajectories of the best robots",
        f"The core's path of the {N_TRAJECTORIES} fittest robots of the last generation (all runs "
        "together), as stored by the evolution (learned brain; a survivor's latest re-evaluation), "
        "with the start and the targets in order.",
        ["trajectories.png"],
        ["trajectories.csv"],
    )


def _final_per_run(population: Sequence[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Per run, the mean and the max fitness of its last generation's population."""
    by_run: dict[str, list[dict]] = {}
    for p in population:
        by_run.setdefault(p["run"], []).append(p)
    means, maxes = [], []
    for members in by_run.values():
        last = max(m["generation"] for m in members)
        f = [m["fitness_after"] for m in members if m["generation"] == last]
        means.append(float(np.mean(f)))
        maxes.append(float(np.max(f)))
    return np.array(means), np.array(maxes)


def summary(setups: _Setups, out: Path) -> Section:
    """Table 8: final mean/max fitness, the ratio between the systems and its significance."""
    rows, html_rows = [], []
    pair = setups.systems[:2] if len(setups.systems) >= 2 else []
    for env in setups.envs:
        finals = {s: _final_per_run(setups.rows(env, s, "population")) for s in setups.systems}
        finals = {s: v for s, v in finals.items() if v[0].size}
        ratio = ratio_max = p_mean = p_max = math.nan
        if pair and all(s in finals for s in pair):
            (a_mean, a_max), (b_mean, b_max) = finals[pair[0]], finals[pair[1]]
            ratio, ratio_max = analysis.ratio_of_means(a_mean, b_mean), analysis.ratio_of_means(a_max, b_max)
            p_mean = analysis.compare_systems(a_mean, b_mean).p_value
            p_max = analysis.compare_systems(a_max, b_max).p_value
        for system, (means, maxes) in finals.items():
            m, lo, hi, n = (float(v[0]) for v in analysis.confidence_band(means[:, None]))
            mx, mx_lo, mx_hi, _ = (float(v[0]) for v in analysis.confidence_band(maxes[:, None]))
            first = bool(pair) and system == pair[0]
            extra = (ratio, ratio_max, p_mean, p_max) if first else (math.nan,) * 4
            rows.append((env, system, int(n), m, lo, hi, mx, mx_lo, mx_hi, float(maxes.max()), *extra))
            html_rows.append(
                (
                    env,
                    system,
                    int(n),
                    f"{_fmt(m)} [{_fmt(lo)}, {_fmt(hi)}]",
                    f"{_fmt(mx)} [{_fmt(mx_lo)}, {_fmt(mx_hi)}]",
                    _fmt(float(maxes.max())),
                    f"{_fmt(ratio)} / {_fmt(ratio_max)}" if first else "",
                    f"{_fmt_p(p_mean)} / {_fmt_p(p_max)}" if first else "",
                )
            )
    header = [
        "env", "system", "runs", "final_mean", "final_mean_ci95_low", "final_mean_ci95_high", "final_max",
        "final_max_ci95_low", "final_max_ci95_high", "best", "ratio_mean", "ratio_max", "p_mean", "p_max",
    ]  # fmt: skip
    _write_csv(out / "summary.csv", header, rows)
    names = f"{pair[0]} / {pair[1]}" if pair else "n/a"
    table = _html_table(
        [
            "environment",
            "system",
            "runs",
            "final mean [95 % CI]",
            "final max [95 % CI]",
            "best",
            f"ratio {names} (mean / max)",
            "p (mean / max)",
        ],
        html_rows,
    )
    return Section(
        "Summary",
        "Per run, the mean and the maximum fitness of the last generation's population; then the "
        "mean over runs with its 95 % t interval, and the best robot overall. The ratio divides the "
        f"first system's mean by the second's ({names}; ratio and p sit on the first system's row); "
        f"p is the {analysis.MANN_WHITNEY} test between the two systems' per-run values.",
        [],
        ["summary.csv"],
        [table],
    )


# --- reproduction and HTML -------------------------------------------------------------------


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in ("lamarck-robots", "numpy", "scipy", "matplotlib", "mujoco", "apted"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    return out


def what_was_run(experiments: Sequence[Experiment], out: Path) -> Section:
    """What was run: databases, runs, seeds, budget, configuration, versions."""
    rows, blocks = [], []
    for e in experiments:
        births = len(e.robots)
        evaluations = sum(int(r.get("evaluations", 0)) for r in e.robots) + sum(
            int(r.get("evaluations", 0)) for r in e.reevaluations
        )
        seeds = sorted({int(r["seed"]) for r in e.runs})
        finished = sum(1 for r in e.runs if r.get("finished"))
        generations = max((r["last_generation"] for r in e.runs), default=-1) + 1
        recorded_command = e.metadata.get("command")
        argv = recorded_command.get("argv") if isinstance(recorded_command, dict) else None
        command = "python -m sim.evolve " + " ".join(str(a) for a in argv[1:]) if argv else "not recorded"
        recorded_versions = e.metadata.get("versions")
        toolkit = (
            recorded_versions.get("git", "not recorded") if isinstance(recorded_versions, dict) else "not recorded"
        )
        rows.append(
            (str(e.path), e.env, e.system, len(e.runs), finished, generations, births, len(e.reevaluations), evaluations,
             " ".join(map(str, seeds)), toolkit, command)
        )  # fmt: skip
        configs = {json.dumps(r["config"], sort_keys=True) for r in e.runs}
        config_text = "\n".join(json.dumps(json.loads(c), indent=2, sort_keys=True) for c in sorted(configs))
        blocks.append(
            f"<details><summary>{html.escape(e.path.name)}: configuration and metadata</summary>"
            f"<pre>{html.escape(config_text)}</pre><pre>{html.escape(json.dumps(e.metadata, indent=2, sort_keys=True, default=str))}</pre></details>"
        )
    header = [
        "database", "env", "system", "runs", "finished", "generations", "robots born", "re-evaluations", "evaluations",
        "seeds", "git version", "command",
    ]  # fmt: skip
    _write_csv(out / "experiments.csv", header, rows)
    versions = _versions()
    (out / "report_info.json").write_text(
        json.dumps(
            {"command": sys.argv, "created_utc": datetime.now(UTC).isoformat(timespec="seconds"), "versions": versions},
            indent=2,
        )
        + "\n",
        encoding="utf-8",
    )
    text = (
        "Each database's runs, seeds and budget (evaluations = simulations run for learning at birth "
        "and at re-evaluations). The configuration of every run and the metadata the evolution "
        "stored (versions, host, command) follow; the same seed and configuration reproduce a run "
        "exactly. Report made with: " + ", ".join(f"{k} {v}" for k, v in versions.items()) + "."
    )
    return Section(
        "What was run", text, [], ["experiments.csv", "report_info.json"], [_html_table(header, rows)] + blocks
    )


def _html_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(_csv_value(v)))}</td>" for v in row) + "</tr>" for row in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_CSS = """
body { font-family: sans-serif; max-width: 1250px; margin: 2em auto; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; margin-top: 2em; }
img { max-width: 100%; border: 1px solid #eee; margin: 0.5em 0; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.8em 0; }
td, th { border: 1px solid #ccc; padding: 3px 7px; text-align: left; }
th { background: #f3f3f3; } pre { background: #f7f7f7; padding: 0.6em; overflow-x: auto; font-size: 0.8em; }
.csv { font-size: 0.85em; color: #555; }
"""


def write_html(sections: Sequence[Section], out: Path, *, title: str, intro: str) -> Path:
    """Write ``report.html`` (relative links to the PNG and CSV files beside it)."""
    parts = [
        f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
    ]
    parts.append(f"<h1>{html.escape(title)}</h1><p>{html.escape(intro)}</p><ul>")
    parts += [f"<li><a href='#s{i}'>{html.escape(s.title)}</a></li>" for i, s in enumerate(sections)]
    parts.append("</ul>")
    for i, s in enumerate(sections):
        parts.append(f"<h2 id='s{i}'>{html.escape(s.title)}</h2><p>{html.escape(s.text)}</p>")
        parts += [f"<img src='{html.escape(f)}' alt='{html.escape(s.title)}'>" for f in s.figures]
        parts += s.tables
        if s.csvs:
            parts.append(
                "<p class='csv'>Data: "
                + ", ".join(f"<a href='{html.escape(c)}'>{html.escape(c)}</a>" for c in s.csvs)
                + "</p>"
            )
    parts.append("</body></html>\n")
    path = out / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path


def build_report(experiments: Sequence[Experiment], out_dir: Path, *, render: str = "auto", progress=None) -> Path:
    """Write the whole report into ``out_dir`` (built in a temporary folder, then moved in).

    Raises:
        OutputError: ``out_dir`` is not a folder the report may fill, or the disk refused.

    Args:
        experiments: loaded databases (:func:`load_experiment`).
        out_dir: the report folder: new, empty, or an earlier report (replaced); a folder
            holding anything else is refused (:mod:`shared_cpg.outputs`).
        render: ``"auto"`` (MuJoCo render where GL works, else drawings) or ``"drawing"``.
        progress: optional callable taking one line of progress text.

    Returns:
        The path of ``report.html``.
    """
    import matplotlib

    matplotlib.use("Agg")
    say = progress or (lambda _line: None)
    setups = _Setups(experiments)
    out_dir = Path(out_dir)
    with staging_folder(out_dir, tool=TOOL) as tmp:
        steps = [
            ("fitness", lambda: [figure_fitness(setups, tmp)]),
            ("learning delta", lambda: [figure_learning_delta(setups, tmp)]),
            ("transferability", lambda: [figure_transferability(setups, tmp)[0]]),
            ("similarity", lambda: figure_similarity(setups, tmp)),
            ("PCA", lambda: [figure_pca(setups, tmp)]),
            ("best robots", lambda: [figure_best_robots(setups, tmp, render=render)]),
            ("trajectories", lambda: [figure_trajectories(setups, tmp)]),
            ("summary", lambda: [summary(setups, tmp)]),
            ("reproduction", lambda: [what_was_run(experiments, tmp)]),
        ]
        sections: list[Section] = []
        for k, (name, step) in enumerate(steps, 1):
            started = time.perf_counter()
            sections += step()
            say(f"[{k}/{len(steps)}] {name} ({time.perf_counter() - started:.1f} s)")
        envs = ", ".join(setups.envs)
        systems = " and ".join(setups.systems)
        sections = [sections[-2], *sections[:-2], sections[-1]]  # the summary first, reproduction last
        write_html(
            sections,
            tmp,
            title="Lamarckian vs Darwinian robot evolution: report",
            intro=f"{len(experiments)} experiment database(s): {systems} in {envs}. Every figure has its CSV data beside it.",
        )
    return out_dir / "report.html"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sim.report",
        description=(
            "Build report.html (offline) with the paper's analyses from the experiment databases under "
            "RESULTS_DIR: fitness and learning delta per generation with 95 %% bands, transferability at "
            "terrain changes with a test between the systems, parent-offspring similarity and its "
            "correlation with fitness, PCA of the morphological traits, the best robots and their "
            "trajectories, and a summary table. Every figure is a PNG with its CSV data beside it."
        ),
    )
    parser.add_argument(
        "results_dir",
        metavar="RESULTS_DIR",
        type=Path,
        help="folder with *.sqlite / *.db experiment databases (searched recursively)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="report folder (default: RESULTS_DIR/report): new, empty or an earlier report (replaced); "
        "a folder holding anything else is refused",
    )
    parser.add_argument(
        "--render",
        choices=("auto", "drawing"),
        default="auto",
        help="best-robot pictures: 'auto' renders with MuJoCo where an offscreen GL backend works "
        "(MUJOCO_GL, else EGL, then OSMesa) and draws the module boxes otherwise; 'drawing' always draws",
    )
    parser.add_argument(
        "--workers", type=int, default=1, help="processes that load databases in parallel (one database each at a time)"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == [_WORKER_FLAG]:  # the child process of render_robots
        return _render_worker(argv[1])
    args = parser.parse_args(argv)

    def say(line: str) -> None:
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    if args.workers < 1:
        parser.error(f"--workers: expected at least 1, got {args.workers}")
    out = args.out if args.out is not None else args.results_dir / "report"
    try:
        check_new_folder(out, tool=TOOL)
        paths = find_databases(args.results_dir)
        experiments = load_experiments(paths, workers=args.workers, progress=say)
        report = build_report(experiments, out, render=args.render, progress=say)
    except (ReportInputError, OutputError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
