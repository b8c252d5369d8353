"""What a fit found (:class:`Calibration`) and how it is said: the table ``sim.calibrate``
prints and the physics file it writes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sim.physics.robot_physics import DEFAULT, FITTED, NAMES, PhysicalParameters, PhysicsFile
from sim.reality.intervals import (
    CONFIDENCE,
    MIN_RUNS_IDENTIFIED,
    MIN_SENSITIVITY,
    PROBE_FACTOR,
    curvature_text,
    interval_text,
    uncertainty_text,
)
from sim.reality.objective import WINDOW_S, RunGroup
from sim.reality.search import BOOTSTRAP_STEP, REFINE_ROUND, _fmt


@dataclass(frozen=True)
class Calibration:
    """What a fit found."""

    start: PhysicalParameters
    fitted: PhysicalParameters
    names: tuple[str, ...]
    error_before_m: float
    error_after_m: float
    group_errors_before_m: tuple[float, ...]
    group_errors_after_m: tuple[float, ...]
    uncertainty: dict[str, float]  # the larger of bootstrap_std, the curvature's and the resolution
    bootstrap: tuple[PhysicalParameters, ...]
    sensitivity: dict[str, float]
    identified: dict[str, bool]
    notes: dict[str, str]
    evaluations: int
    window_s: float | None = WINDOW_S
    bootstrap_std: dict[str, float] | None = None  # standard deviation of the bootstrap estimates
    curvature: dict[str, float] | None = None  # curvature estimate, relative to the value
    rise_sigmas: dict[str, float] | None = None  # Probe.rise_sigmas
    interval: dict[str, tuple[float, float]] | None = None  # CONFIDENCE interval, continuous parameters
    latency_errors: dict[int, float] | None = None  # latency_profile: the best error at each tick
    refine_errors: tuple[float, ...] | None = None  # refine: the error before it, then after each round
    bounded: dict[str, bool] | None = None  # the runs bound it (judge); identified also needs enough runs
    runs_per_robot: int | None = None  # the fewest runs of any robot


def bounded(c: Calibration) -> dict[str, bool]:
    """Per parameter, whether the runs bound it (:func:`sim.reality.intervals.judge`): the verdict
    before the rule of :data:`MIN_RUNS_IDENTIFIED`, which the twin's benchmarks measure."""
    return dict(c.identified if c.bounded is None else c.bounded)


def physics_file(c: Calibration, groups: Sequence[RunGroup], *, settings: dict[str, Any]) -> PhysicsFile:
    """The file ``--out`` receives: fitted values, bootstrap deviations, identifiability, provenance."""
    import cma

    return PhysicsFile(
        c.fitted,
        uncertainty={n: v for n, v in c.uncertainty.items() if math.isfinite(v)},
        identified=dict(c.identified),
        fit={
            "tool": "python -m sim.calibrate",
            "optimizer": f"CMA-ES (cma {cma.__version__})",
            "fitted": list(c.names),
            "objective": "mean distance between simulated and tracked core positions at the 5 Hz samples (m)"
            + ("" if c.window_s is None else f", displacements within windows of {c.window_s:g} s, median per run"),
            "window_s": c.window_s,
            "trajectory_error_before_m": c.error_before_m,
            "trajectory_error_after_m": c.error_after_m,
            "groups": [
                {
                    "robot_id": g.robot.id,
                    "terrain": g.terrain,
                    "runs": [str(r.path) for r in g.runs],
                    "trajectory_error_before_m": b,
                    "trajectory_error_after_m": a,
                }
                for g, b, a in zip(groups, c.group_errors_before_m, c.group_errors_after_m, strict=True)
            ],
            "uncertainty": "the larger of the bootstrap deviation, the curvature estimate and the bootstrap "
            f"refits' resolution ({100 * BOOTSTRAP_STEP:g} % of the value); the latency: the bootstrap deviation",
            "bootstrap_std": _finite(c.bootstrap_std),
            "curvature_sigma_relative": _finite(c.curvature),
            "sensitivity": _finite(c.sensitivity),
            "rise_sigmas": _finite(c.rise_sigmas),
            "identifiability": f"{100 * CONFIDENCE:g} % interval (uncertainty in log scale x Student t) inside the "
            f"range searched, and a rise of at least {100 * MIN_SENSITIVITY:g} % for a "
            f"{100 * (PROBE_FACTOR - 1):g} % move; the latency: its neighbouring ticks rejected at {100 * CONFIDENCE:g} %"
            f"; and at least {MIN_RUNS_IDENTIFIED} runs of every robot (below that nothing is identified)",
            "bounded": None if c.bounded is None else dict(c.bounded),
            "runs_per_robot": c.runs_per_robot,
            "interval_95": {
                n: [lo, hi] if math.isfinite(lo) and math.isfinite(hi) else None
                for n, (lo, hi) in (c.interval or {}).items()
            },
            "notes": c.notes,
            "latency_profile_m": None if c.latency_errors is None else {str(k): v for k, v in c.latency_errors.items()},
            "refine_m": None if c.refine_errors is None else list(c.refine_errors),
            "bootstrap": [{n: getattr(e, n) for n in c.names} for e in c.bootstrap],
            "evaluations": c.evaluations,
            "settings": settings,
        },
    )


def _finite(values: dict[str, float] | None) -> dict[str, float | None]:
    return {n: v if math.isfinite(v) else None for n, v in (values or {}).items()}


def report_lines(c: Calibration) -> list[str]:
    """The table the command prints: each parameter, start, fit, uncertainty, identified."""
    lines = [
        f"{'parameter':<24}{'start':>10}{'fitted':>12}{'+- bootstrap':>14}{'+- curvature':>14}"
        f"{f'{100 * CONFIDENCE:.0f} % interval':>18}  identified"
    ]
    for name in NAMES:
        start, value = getattr(c.start, name), getattr(c.fitted, name)
        if name not in FITTED and name not in c.names and start == getattr(DEFAULT, name):
            continue  # a parameter fitted only on request, left at its default: not worth a line
        if name not in c.names:
            lines.append(f"{name:<24}{_fmt(start):>10}{_fmt(value):>12}{'(not fitted)':>14}")
            continue
        boot = uncertainty_text(name, value, (c.bootstrap_std or {}).get(name, math.nan))
        curv = curvature_text(value, (c.curvature or {}).get(name, math.nan))
        ident = "yes" if c.identified[name] else c.notes.get(name, "no")
        span = interval_text(*(c.interval or {}).get(name, (math.nan, math.nan)))
        lines.append(f"{name:<24}{_fmt(start):>10}{_fmt(value):>12}{boot:>14}{curv:>14} {span:>17}  {ident}")
    what = "whole runs" if c.window_s is None else f"{c.window_s:g} s windows"
    lines.append(
        f"trajectory error ({what}, mean over robots and runs): {c.error_before_m * 1000:.1f} mm before, "
        f"{c.error_after_m * 1000:.1f} mm after ({c.evaluations} parameter sets simulated)"
    )
    return lines + search_lines(c)


def search_lines(c: Calibration) -> list[str]:
    """What the search did after its first fit: the latency profile's line and the refinement's,
    each where it ran."""
    return ([latency_profile_text(c)] if c.latency_errors else []) + ([refine_text(c)] if c.refine_errors else [])


def latency_profile_text(c: Calibration) -> str:
    """One line: the best error found at each tick of latency, the others fitted to it."""
    ticks = ", ".join(
        f"{k}: {1000 * e:.2f} mm" + (" (kept)" if k == c.fitted.control_latency_ticks else "")
        for k, e in c.latency_errors.items()
    )
    return f"latency profile (the continuous parameters fitted at each tick, before the polish): {ticks}"


def refine_text(c: Calibration) -> str:
    """One line: the error before the refinement and after each of its rounds."""
    steps = " -> ".join(f"{1000 * e:.2f}" for e in c.refine_errors)
    return (
        f"refinement (CMA-ES again from the best point, rounds of up to {REFINE_ROUND}, before the polish): {steps} mm"
    )
