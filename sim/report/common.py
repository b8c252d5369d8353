"""What the report's parts share: setups grouped by environment and system, colours, CSV and figure helpers."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.evolution import SYSTEMS
from sim.evolution.environments import ENVIRONMENTS
from sim.report import analysis
from sim.report.loading import Experiment

SYSTEM_COLOURS = {"lamarckian": "#e6761e", "darwinian": "#1f6fb4"}
ENV_ORDER = ENVIRONMENTS
CHANGE_COLOURS = {analysis.EASY_TO_COMPLEX: "#d62728", analysis.COMPLEX_TO_EASY: "#222222"}
N_TRAJECTORIES = 10


def env_key(env: str) -> tuple:
    return (ENV_ORDER.index(env), env) if env in ENV_ORDER else (len(ENV_ORDER), env)


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in rows:
            writer.writerow([csv_value(v) for v in row])
    return path


def csv_value(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return "" if not math.isfinite(float(v)) else repr(float(v))
    if isinstance(v, np.integer):
        return int(v)
    return v


def fmt(v: float, digits: int = 3) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def fmt_p(p: float) -> str:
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


class Setups:
    """The experiments grouped by environment, then by system (several databases merge)."""

    def __init__(self, experiments: Sequence[Experiment]):
        self.by_env: dict[str, dict[str, list[Experiment]]] = {}
        for e in experiments:
            self.by_env.setdefault(e.env, {}).setdefault(e.system, []).append(e)
        self.envs = sorted(self.by_env, key=env_key)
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


def grid(n: int, *, width: float = 4.2, height: float = 3.2, cols: int = 3):
    import matplotlib.pyplot as plt

    cols = min(cols, max(n, 1))
    rows = max(1, math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def save_figure(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def mark_changes(ax, schedule: Sequence[str]) -> None:
    """Dotted verticals at terrain changes (red: easy to complex, black: complex to easy);
    also makes the generation axis integer-valued."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    for g, direction in terrain_changes(schedule):
        ax.axvline(g - 0.5, color=CHANGE_COLOURS[direction], linestyle=":", linewidth=1.2)


def band_csv_rows(band: analysis.Band, *keys: str) -> list[tuple]:
    """CSV rows ``(*keys, generation, mean, ci95_low, ci95_high, runs)`` of a band."""
    return [
        (*keys, int(g), m, lo, hi, int(n))
        for g, m, lo, hi, n in zip(band.generations, band.mean, band.lower, band.upper, band.n, strict=True)
    ]


def band_plot(ax, band: analysis.Band, colour: str, label: str, *, dots: bool = False, alpha: float = 0.2) -> None:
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
