"""Does it reproduce the paper? The paper's claims tested on a results folder (``docs/reproduction.md``).

``python -m sim.report.reproduction RESULTS_DIR... [--cells DIR...] --out DIR`` reads every
experiment database under each ``RESULTS_DIR`` (as :mod:`sim.report` does) and the cells an
earlier run of this command wrote into each ``--cells`` folder, and writes:

* ``summary.csv``: one row per (env, system, run, generation) with the population's mean and
  best fitness (after learning), and the mean fitness before learning and mean learning delta of
  the robots born in that generation. Floats are written exactly (``repr``), rows sorted, so a
  cell rerun from the same command gives the same rows byte for byte;
* ``cells.csv`` (one row per (env, system, run): finished, terrain schedule, mean similarities
  to the fitter parent, targets and scale) and ``transfers.csv`` (one row per terrain change of a
  run): with ``summary.csv`` they hold every field of every :class:`Cell`, exactly, so a folder of
  these outputs is itself an input (``--cells``): a study spread over several sittings, whose
  databases are not kept, carries its finished cells in the committed outputs. A cell found both
  in a database and in a ``--cells`` folder is taken from the database (one line says so);
* ``claims.csv`` and ``claims.md``: for every environment and claim, the statistics behind it
  and the verdict by the rule below;
* small PNG figures (``fitness.png``, ``before_delta.png``, ``transfer.png``).

The claims (the paper's results section) and how each is measured, per environment, with the
runs as the unit (the Lamarckian system first: A > 0.5 means Lamarckian values are larger):

1. Lamarckian beats Darwinian: final population mean and final best, per run; Mann-Whitney U
   (two-sided) and Vargha-Delaney A.
2. Lamarckian converges faster: per run, the first generation whose population mean reaches the
   Darwinian runs' final mean (averaged over them); a run that never does counts the number of
   generations (censored).
3. The learning delta grows: per run, the least-squares slope over generations of the newborns'
   mean learning delta; a 95 % t interval of the slopes per system.
4. Easy-to-complex switch: the step of the population mean from the first generation in the new
   (rugged) terrain to the next one, when that is still rugged ("recovers in the next generation"
   is a positive step; "keeps declining" a negative one), per run and switch.
5. Complex-to-easy transferability (mean survivor fitness after / before the change), per run;
   the same for easy-to-complex and all changes, reported beside it.
6. Similarity to the fitter parent: controller (cosine of the learned brain arrays) and body
   (APTED tree edit distance: smaller = more similar), mean over each run's children.

M. The mechanism: per run, the slope over generations of the newborns' mean fitness before
   learning (the inherited brain's own score); Lamarckian should rise, Darwinian should not.

Verdict rule (written before any result): *reproduced* when the paper's direction holds with
p < 0.05 (for trends: the 95 % interval of the slope excludes 0 on the paper's side; for M also
Lamarckian slopes above Darwinian ones with p < 0.05); *not reproduced* when the opposite
direction holds with p < 0.05 (or the interval excludes 0 on the other side); *inconclusive*
otherwise. Only finished runs count for final values; generation curves use every committed
generation.

Fitness is reported as measured and, where compared with the paper's numbers, divided by the
protocol's scale: the length of the target path relative to SPEC 5's (a study protocol whose
targets are SPEC 5's scaled by duration / 60 s has the same required speed, so a gait scores
the scale times its paper-protocol fitness).
"""

from __future__ import annotations

import math
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shared_cpg.cli import OneLineParser, output_folder
from shared_cpg.files import publish
from sim.evolution import storage
from sim.evolution.environments import ENVIRONMENTS
from sim.report import analysis
from sim.report.cells import (  # noqa: F401  (re-exported: the study's tools use these names)
    ALPHA,
    CELLS_HEADER,
    CLAIMS_HEADER,
    INCONCLUSIVE,
    NOT_REPRODUCED,
    REPRODUCED,
    SUMMARY_HEADER,
    SYSTEM_ORDER,
    TRANSFERS_HEADER,
    Cell,
    CellsInputError,
    _cell_key,
    _extent,
    _mean,
    _path_length,
    _rows_of,
    _value,
    cell_rows,
    cells,
    csv_text,
    fitness_scale,
    json_config,
    merge_cells,
    read_cells,
    summary_rows,
    transfer_rows,
    write_csv,
)

# --- claims ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Finding:
    """One claim in one environment: the numbers and the verdict by the module's rule."""

    claim: str
    env: str
    measure: str
    lamarckian: str
    darwinian: str
    n: str
    p_value: float
    effect_a: float
    verdict: str
    note: str = ""


def _interval(values: Sequence[float]) -> tuple[float, float, float, int]:
    x = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan, math.nan, 0
    mean, lo, hi, n = (float(v[0]) for v in analysis.confidence_band(x[:, None]))
    return mean, lo, hi, int(n)


def _fmt(v: float, digits: int = 3) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _fmt_p(p: float) -> str:
    if p is None or not math.isfinite(p):
        return "n/a"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def _fmt_interval(values: Sequence[float], digits: int = 3) -> str:
    mean, lo, hi, n = _interval(values)
    if n == 0:
        return "n/a"
    if n == 1:
        return f"{_fmt(mean, digits)} (1 run)"
    return f"{_fmt(mean, digits)} [{_fmt(lo, digits)}, {_fmt(hi, digits)}]"


def compare_verdict(
    a: Sequence[float], b: Sequence[float], *, larger_is_paper: bool = True
) -> tuple[float, float, str]:
    """(p, A, verdict) of the paper's direction "a > b" (or "a < b")."""
    test = analysis.compare_systems(a, b)
    effect = analysis.vargha_delaney_a(a, b)
    if not math.isfinite(test.p_value) or test.n_a < 2 or test.n_b < 2:
        return test.p_value, effect, INCONCLUSIVE
    paper_side = effect > 0.5 if larger_is_paper else effect < 0.5
    if test.p_value < ALPHA:
        return test.p_value, effect, REPRODUCED if paper_side else NOT_REPRODUCED
    return test.p_value, effect, INCONCLUSIVE


def trend_verdict(slopes: Sequence[float], *, rising: bool = True) -> str:
    mean, lo, hi, n = _interval(slopes)
    if n < 2 or not math.isfinite(lo):
        return INCONCLUSIVE
    if (lo > 0) if rising else (hi < 0):
        return REPRODUCED
    if (hi < 0) if rising else (lo > 0):
        return NOT_REPRODUCED
    return INCONCLUSIVE


def _worst(verdicts: Sequence[str]) -> str:
    if NOT_REPRODUCED in verdicts:
        return NOT_REPRODUCED
    if verdicts and all(v == REPRODUCED for v in verdicts):
        return REPRODUCED
    return INCONCLUSIVE


def _by(all_cells: Sequence[Cell], env: str, system: str, *, finished: bool = False) -> list[Cell]:
    return [c for c in all_cells if c.env == env and c.system == system and (c.finished or not finished)]


def _slope(cell: Cell, values: list[float]) -> float:
    return analysis.linear_trend(cell.generations, values)


def _recovery_steps(cell: Cell) -> list[float]:
    """Population mean step from the first rugged generation after a flat one to the next
    generation, when that one is rugged too."""
    out = []
    index = {g: k for k, g in enumerate(cell.generations)}
    s = cell.schedule
    for g in range(1, len(s) - 1):
        if s[g - 1] == analysis.FLAT and s[g] == analysis.RUGGED and s[g + 1] == analysis.RUGGED:
            if g in index and g + 1 in index:
                out.append(cell.mean[index[g + 1]] - cell.mean[index[g]])
    return out


def _transfer(cell: Cell, direction: str) -> float:
    ratios = analysis.transfer_by_direction(cell.transfers)[direction]
    return float(np.mean(ratios)) if ratios.size else math.nan


def findings(all_cells: Sequence[Cell]) -> list[Finding]:
    """Every claim in every environment present (see the module docstring)."""
    out: list[Finding] = []
    envs = sorted({c.env for c in all_cells}, key=lambda e: (ENVIRONMENTS.index(e) if e in ENVIRONMENTS else 99, e))
    for env in envs:
        lam_all, dar_all = _by(all_cells, env, "lamarckian"), _by(all_cells, env, "darwinian")
        lam, dar = _by(all_cells, env, "lamarckian", finished=True), _by(all_cells, env, "darwinian", finished=True)
        n_final = f"{len(lam)} / {len(dar)}"

        def add(claim, measure, a, b, *, larger=True, digits=3, note="", n=n_final, env=env):
            p, effect, verdict = compare_verdict(a, b, larger_is_paper=larger)
            out.append(Finding(claim, env, measure, _fmt_interval(a, digits), _fmt_interval(b, digits), n, p, effect,
                               verdict, note))  # fmt: skip

        add("1", "final population mean fitness", [c.mean[-1] for c in lam], [c.mean[-1] for c in dar])
        add("1", "final best fitness", [c.best[-1] for c in lam], [c.best[-1] for c in dar])
        target = _mean([c.mean[-1] for c in dar])
        if math.isfinite(target):
            add(
                "2", "generations to reach the Darwinian final mean",
                [analysis.generations_to_reach(c.mean, target) for c in lam],
                [analysis.generations_to_reach(c.mean, target) for c in dar],
                larger=False, digits=1, note=f"threshold {target:.3f}; never reached = {len(lam[0].schedule) if lam else 0}",
            )  # fmt: skip
        for system, group in (("lamarckian", lam), ("darwinian", dar)):
            slopes = [_slope(c, c.delta) for c in group]
            verdict = trend_verdict(slopes)
            text = _fmt_interval(slopes, 4)
            out.append(Finding("3", env, f"learning delta slope per generation ({system})",
                               text if system == "lamarckian" else "", text if system == "darwinian" else "",
                               str(len(group)), math.nan, math.nan, verdict))  # fmt: skip
        lam_slopes = [_slope(c, c.before) for c in lam]
        dar_slopes = [_slope(c, c.before) for c in dar]
        p, effect, versus = compare_verdict(lam_slopes, dar_slopes)
        rise = trend_verdict(lam_slopes)
        mech = REPRODUCED if (rise == REPRODUCED and versus == REPRODUCED) else (
            NOT_REPRODUCED if NOT_REPRODUCED in (rise, versus) else INCONCLUSIVE)  # fmt: skip
        out.append(Finding("M", env, "slope of the newborns' fitness before learning per generation",
                           _fmt_interval(lam_slopes, 4), _fmt_interval(dar_slopes, 4), n_final, p, effect, mech,
                           f"Lamarckian slope {rise}; Lamarckian > Darwinian {versus}"))  # fmt: skip
        lam_steps = [s for c in lam_all for s in _recovery_steps(c)]
        dar_steps = [s for c in dar_all for s in _recovery_steps(c)]
        if lam_steps or dar_steps:
            p, effect, versus = compare_verdict(lam_steps, dar_steps)
            positive = trend_verdict(lam_steps)
            verdict = REPRODUCED if (positive == REPRODUCED and versus == REPRODUCED) else (
                NOT_REPRODUCED if NOT_REPRODUCED in (positive, versus) else INCONCLUSIVE)  # fmt: skip
            out.append(Finding("4", env, "mean fitness step into the 2nd rugged generation after flat",
                               _fmt_interval(lam_steps), _fmt_interval(dar_steps),
                               f"{len(lam_steps)} / {len(dar_steps)} (runs x switches)", p, effect, verdict,
                               f"Lamarckian step > 0 {positive}; Lamarckian > Darwinian {versus}"))  # fmt: skip
        for direction, claim in ((analysis.COMPLEX_TO_EASY, "5"), (analysis.EASY_TO_COMPLEX, "5 (e->c)"),
                                 (analysis.ALL_CHANGES, "5 (all)")):  # fmt: skip
            a = [_transfer(c, direction) for c in lam_all]
            b = [_transfer(c, direction) for c in dar_all]
            if any(math.isfinite(v) for v in a + b):
                larger = direction != analysis.EASY_TO_COMPLEX  # the paper: Lamarckian lower there
                add(claim, f"transferability, {direction.replace('_', ' ')}", a, b, larger=larger,
                    n=f"{sum(map(math.isfinite, a))} / {sum(map(math.isfinite, b))}")  # fmt: skip
        add("6", "controller similarity to the fitter parent", [c.controller_similarity for c in lam_all],
            [c.controller_similarity for c in dar_all], n=f"{len(lam_all)} / {len(dar_all)}")  # fmt: skip
        add("6", "tree edit distance to the fitter parent (lower = more similar)", [c.tree_distance for c in lam_all],
            [c.tree_distance for c in dar_all], larger=False, digits=2, n=f"{len(lam_all)} / {len(dar_all)}")  # fmt: skip
    return out


CLAIM_TEXT = {
    "1": "Lamarckian beats Darwinian (mean and best)",
    "2": "Lamarckian converges faster",
    "3": "learning delta grows over generations",
    "M": "inherited brain's fitness before learning rises (Lamarckian only)",
    "4": "after an easy-to-complex switch Lamarckian recovers, Darwinian keeps declining",
    "5": "complex-to-easy transferability higher for Lamarckian",
    "6": "offspring more similar to the fitter parent under Lamarckian",
}


def overall(found: Sequence[Finding]) -> dict[str, str]:
    """The verdict of each claim over all environments (any "not reproduced" wins, then
    "inconclusive"; "reproduced" only when every environment's measure is)."""
    out = {}
    for claim in CLAIM_TEXT:
        verdicts = [f.verdict for f in found if f.claim == claim]
        out[claim] = _worst(verdicts) if verdicts else "no data"
    return out


def claims_markdown(found: Sequence[Finding], all_cells: Sequence[Cell], *, scale: float) -> str:
    lines = ["| claim | env | measure | Lamarckian [95 % CI] | Darwinian [95 % CI] | n (L / D) | p (MWU) | A (L vs D) | verdict |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for f in found:
        lines.append(
            f"| {f.claim} | {f.env} | {f.measure} | {f.lamarckian} | {f.darwinian} | {f.n} | {_fmt_p(f.p_value)} | "
            f"{_fmt(f.effect_a, 2)} | {f.verdict}{(' (' + f.note + ')') if f.note else ''} |"
        )
    lines += ["", "| claim | what | verdict over the environments |", "|---|---|---|"]
    for claim, verdict in overall(found).items():
        lines.append(f"| {claim} | {CLAIM_TEXT[claim]} | {verdict} |")
    lines += ["", f"Fitness scale of this protocol against the paper's: {scale:.3f} (divide by it to compare).", ""]
    lines += ["| env | system | runs committed | finished | generations committed (min-max) |", "|---|---|---|---|---|"]
    keys = sorted({(c.env, c.system) for c in all_cells}, key=lambda k: _cell_key(Cell(k[0], k[1], 0, (), False)))
    for env, system in keys:
        group = [c for c in all_cells if (c.env, c.system) == (env, system)]
        gens = [len(c.generations) for c in group]
        lines.append(
            f"| {env} | {system} | {len(group)} | {sum(c.finished for c in group)} | {min(gens)}-{max(gens)} |"
        )
    return "\n".join(lines) + "\n"


# --- figures -----------------------------------------------------------------------------------

COLOURS = {"lamarckian": "#d95f02", "darwinian": "#1b9e77"}


def _shade(ax, schedule: Sequence[str]) -> None:
    for g, kind in enumerate(schedule):
        if kind == analysis.RUGGED:
            ax.axvspan(g - 0.5, g + 0.5, color="0.92", lw=0)


def _band(ax, group: Sequence[Cell], attr: str, colour: str, label: str, style: str = "-") -> None:
    if not group:
        return
    length = max(len(c.generations) for c in group)
    matrix = np.full((len(group), length), math.nan)
    for i, c in enumerate(group):
        matrix[i, : len(c.generations)] = getattr(c, attr)
    mean, lo, hi, _ = analysis.confidence_band(matrix)
    x = np.arange(length)
    ax.plot(x, mean, style, color=colour, label=label, lw=1.4, ms=3)
    ax.fill_between(x, lo, hi, color=colour, alpha=0.15, lw=0)


def figures(all_cells: Sequence[Cell], out: Path, *, scale: float) -> list[str]:
    """fitness.png, before_delta.png, transfer.png (small: 80 dpi)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = sorted({c.env for c in all_cells}, key=lambda e: (ENVIRONMENTS.index(e) if e in ENVIRONMENTS else 99, e))
    if not envs:
        return []
    names = []
    fig, axes = plt.subplots(1, len(envs), figsize=(3.3 * len(envs), 2.9), squeeze=False, sharey=True)
    for ax, env in zip(axes[0], envs, strict=True):
        schedule = next(c.schedule for c in all_cells if c.env == env)
        _shade(ax, schedule)
        for system in SYSTEM_ORDER:
            group = _by(all_cells, env, system)
            _band(ax, group, "mean", COLOURS[system], f"{system[:3]}. mean")
            _band(ax, group, "best", COLOURS[system], f"{system[:3]}. best", ":o")
        if env == "rugged_5":
            ax.axhline(2.5 * scale, color="k", lw=0.8, ls="--", label="paper: best 2.5 (scaled)")
        ax.set_title(f"{env} (grey: rugged)", fontsize=9)
        ax.set_xlabel("generation", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel(f"fitness (x{1 / scale:.2f} = paper scale)", fontsize=8)
    axes[0][-1].legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "fitness.png", dpi=80)
    plt.close(fig)
    names.append("fitness.png")

    fig, axes = plt.subplots(2, len(envs), figsize=(3.3 * len(envs), 4.6), squeeze=False, sharex=True)
    for k, env in enumerate(envs):
        schedule = next(c.schedule for c in all_cells if c.env == env)
        for row, (attr, label) in enumerate((("before", "fitness before learning"), ("delta", "learning delta"))):
            ax = axes[row][k]
            _shade(ax, schedule)
            for system in SYSTEM_ORDER:
                _band(ax, _by(all_cells, env, system), attr, COLOURS[system], system)
            ax.set_ylabel(label if k == 0 else "", fontsize=8)
            ax.tick_params(labelsize=7)
        axes[0][k].set_title(f"{env}: newborns", fontsize=9)
        axes[1][k].set_xlabel("generation", fontsize=8)
    axes[0][-1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "before_delta.png", dpi=80)
    plt.close(fig)
    names.append("before_delta.png")

    dynamic = [e for e in envs if any(c.transfers for c in all_cells if c.env == e)]
    if dynamic:
        fig, axes = plt.subplots(1, 2, figsize=(7, 2.8), squeeze=False, sharey=True)
        for ax, direction in zip(axes[0], (analysis.EASY_TO_COMPLEX, analysis.COMPLEX_TO_EASY), strict=True):
            for e, env in enumerate(dynamic):
                for s, system in enumerate(SYSTEM_ORDER):
                    v = [x for x in (_transfer(c, direction) for c in _by(all_cells, env, system)) if math.isfinite(x)]
                    if v:
                        x = e + (s - 0.5) * 0.38
                        ax.bar(x, np.mean(v), 0.34, color=COLOURS[system], alpha=0.6, label=system if e == 0 else None)
                        ax.plot([x] * len(v), v, "k.", ms=3)
            ax.axhline(1.0, color="grey", lw=0.8)
            ax.set_xticks(range(len(dynamic)), dynamic, fontsize=7)
            ax.set_title(direction.replace("_", " "), fontsize=9)
            ax.tick_params(labelsize=7)
        axes[0][0].set_ylabel("transferability (after / before)", fontsize=8)
        axes[0][0].legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(out / "transfer.png", dpi=80)
        plt.close(fig)
        names.append("transfer.png")
    return names


# --- the report's section and the CLI ------------------------------------------------------------


def _scale_of(all_cells: Sequence[Cell]) -> float:
    scales = {round(fitness_scale(c.targets), 9) for c in all_cells}
    return scales.pop() if len(scales) == 1 else math.nan


def write_all(experiments: Sequence[Any], out: Path) -> dict[str, Any]:
    """:func:`write_cells` of the experiments' cells."""
    return write_cells(cells(experiments), out)


def write_cells(all_cells: Sequence[Cell], out: Path) -> dict[str, Any]:
    """summary.csv, cells.csv, transfers.csv, claims.csv, claims.md and the figures into ``out``
    (created; other files there are left alone).

    Everything is built in a temporary folder inside ``out`` first and then moved in, file by
    file (``os.replace``): a kill leaves each file whole, old or new, never half written.
    """
    out.mkdir(parents=True, exist_ok=True)
    all_cells = list(all_cells)
    scale = _scale_of(all_cells)
    found = findings(all_cells)
    staging = Path(tempfile.mkdtemp(prefix=".sim.reproduction-", dir=out))
    try:
        write_csv(staging / "summary.csv", SUMMARY_HEADER, summary_rows(all_cells))
        write_csv(staging / "cells.csv", CELLS_HEADER, cell_rows(all_cells))
        write_csv(staging / "transfers.csv", TRANSFERS_HEADER, transfer_rows(all_cells))
        write_csv(
            staging / "claims.csv", CLAIMS_HEADER,
            [(f.claim, f.env, f.measure, f.lamarckian, f.darwinian, f.n, f.p_value, f.effect_a, f.verdict, f.note)
             for f in found],
        )  # fmt: skip
        (staging / "claims.md").write_text(claims_markdown(found, all_cells, scale=scale), encoding="utf-8")
        pictures = figures(all_cells, staging, scale=scale if math.isfinite(scale) else 1.0)
        for name in ("summary.csv", "cells.csv", "transfers.csv", "claims.csv", "claims.md", *pictures):
            publish(staging / name, out / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return {"cells": all_cells, "findings": found, "figures": pictures, "scale": scale}


PAPER_SCALE = (
    "paper: mu 50, lambda 25, 30 generations, RevDE 10 x 10 = 280 assessments of 60 s, targets (1, -1), (0, -2), "
    "10 runs per system and environment"
)


def report_section(experiments: Sequence[Any], out: Path) -> tuple[str, str, list[str], list[str], list[str]]:
    """The report's "Reproduction of the paper's claims" section: (title, text, figures, csvs,
    HTML tables), files written into ``out``."""
    import html

    result = write_all(experiments, out)
    configs = {json_config(e) for e in experiments}
    ours = "; ".join(sorted(configs))
    found = result["findings"]
    head = ["claim", "env", "measure", "Lamarckian [95 % CI]", "Darwinian [95 % CI]", "n (L / D)", "p (MWU)",
            "A (L vs D)", "verdict"]  # fmt: skip
    rows = [
        (f.claim, f.env, f.measure, f.lamarckian, f.darwinian, f.n, _fmt_p(f.p_value), _fmt(f.effect_a, 2),
         f.verdict + (f" ({f.note})" if f.note else ""))
        for f in found
    ]  # fmt: skip
    table = "<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr></thead><tbody>"
    table += "".join("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in r) + "</tr>" for r in rows)
    table += "</tbody></table>"
    verdicts = "<table><thead><tr><th>claim</th><th>what the paper says</th><th>verdict here</th></tr></thead><tbody>"
    verdicts += "".join(
        f"<tr><td>{c}</td><td>{html.escape(CLAIM_TEXT[c])}</td><td>{html.escape(v)}</td></tr>"
        for c, v in overall(found).items()
    )
    verdicts += "</tbody></table>"
    scale = result["scale"]
    text = (
        "Each claim of the paper's results section tested per environment, with the runs as the unit: "
        "Mann-Whitney U (two-sided) and Vargha-Delaney A (Lamarckian vs Darwinian; 0.5 = no effect), "
        "95 % t intervals over runs; reproduced = the paper's direction with p < 0.05 (trends: the slope's "
        "interval excludes 0), not reproduced = the opposite direction with p < 0.05, else inconclusive. "
        f"Scale of the paper: {PAPER_SCALE}. Scale here: {ours}. Fitness scale against the paper's protocol: "
        f"{_fmt(scale)} (divide by it to compare with the paper's numbers, e.g. Rugged_5's best 2.5). "
        "The paper's figures are not reproduced as images (its source has none); its numbers are quoted in "
        "the table and drawn as reference lines."
    )
    return ("Does it reproduce the paper? The claims of its results section", text, result["figures"],
            ["summary.csv", "claims.csv", "cells.csv", "transfers.csv"], [verdicts, table])  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(
        prog="python -m sim.report.reproduction",
        description=(
            "Test the paper's claims on results folders: summary.csv, cells.csv, transfers.csv, claims.md/csv and "
            "small figures.\n\nA study spread over several sittings keeps its finished cells in these outputs:\n"
            "  python -m sim.report.reproduction RESULTS_DIR --cells data/pilot --out data/pilot\n"
            "adds the cells of this sitting's databases to those written before (a cell in both: the database's)."
        ),
    )
    parser.add_argument(
        "results_dirs", metavar="RESULTS_DIR", type=Path, nargs="*",
        help="folder with the experiment databases (searched recursively; none: only --cells)",
    )  # fmt: skip
    parser.add_argument(
        "--cells", metavar="DIR", type=Path, action="append", default=[],
        help="a folder this command wrote before (summary.csv, cells.csv, transfers.csv): its cells are added; "
        "may be the --out folder, and may be given more than once",
    )  # fmt: skip
    parser.add_argument("--out", type=output_folder, required=True, help="output folder (e.g. data/pilot)")
    args = parser.parse_args(argv)
    if not args.results_dirs and not args.cells:
        parser.error("expected RESULTS_DIR or --cells DIR (or both)")
    from sim.report.loading import (
        ReportInputError,
        find_databases,
        load_experiments,
        started_databases,
    )

    say = lambda line: print(line, file=sys.stderr)  # noqa: E731
    try:
        paths = [p for folder in args.results_dirs for p in find_databases(folder)]
        where = ", ".join(map(str, args.results_dirs))
        started = started_databases(paths, where, say=say, required=not args.cells)  # cells alone are enough
        sources = [("the databases", cells(load_experiments(started)) if started else [])]
        sources += [(str(folder), read_cells(folder)) for folder in args.cells]
    except (ReportInputError, storage.StorageError, CellsInputError) as error:
        print(f"python -m sim.report.reproduction: error: {error}", file=sys.stderr)
        return 2
    all_cells = merge_cells(sources, say=say)  # everything is read before anything is written
    if not all_cells:
        print(
            "python -m sim.report.reproduction: error: expected at least one cell in the inputs, found none",
            file=sys.stderr,
        )
        return 2
    result = write_cells(all_cells, args.out)
    print(claims_markdown(result["findings"], result["cells"], scale=result["scale"]))
    names = ", ".join(["summary.csv", "cells.csv", "transfers.csv", "claims.md", "claims.csv", *result["figures"]])
    say(f"wrote {args.out}/: {names} ({len(all_cells)} cells)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
