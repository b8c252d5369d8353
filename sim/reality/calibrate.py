"""``python -m sim.calibrate``: fit the simulator's least-known parameters to tracked runs.

    python -m sim.calibrate --robot best.robot.json [--robot other.robot.json] --real runs/ --out physics.json

System identification: find the sliding friction, servo gains, servo torque and speed and the
control latency (:mod:`sim.physics.robot_physics`) under which the robots, simulated under the runs'
physical protocol, walk the paths the overhead camera tracked. The objective is the mean
distance between the simulated and the tracked core displacements at the 5 Hz instants, within
windows of ``--window`` seconds (default :data:`WINDOW_S`; each window compared from its first
sample, :func:`sim.reality.trajectory_error.windowed_position_error`; ``--window 0``: the whole run from
its start, :func:`sim.reality.trajectory_error.aligned_position_error`); with ``--align motion``, the
default, at each run's best start offset, since ``tracking.track --start motion`` starts a run
a little after the controller did. It is averaged over each robot's runs, then over the robots:
a trajectory, not a fitness, so a parameter that changes where a robot goes is seen even when it
leaves the score alone. All robots and runs are fitted jointly: one parameter set must explain
them all.

Why windows: a legged robot's real runs differ (a foot slips in one run and not in the next),
and after such an event a run's path stays a few centimetres away from any simulation's. The
error over the whole run then depends on whether, and when, the simulation has that event: it
jumps as the parameters change, its minimum over a few runs is not at the physics that made
them, and CMA-ES stalls on it (docs/physics.md measures both). Compared window by window, an
event costs one window, and a run's error is the median of its windows' errors, which ignores
it; what is left measures how fast and which way the robot moves, which changes smoothly with
the physics.

The optimizer is CMA-ES (``cma``, N. Hansen's reference implementation: docs/dependencies.md
says why) in a box: every continuous parameter in log scale between the bounds of
:data:`SEARCH`, the latency as a continuous coordinate rounded to whole ticks; at the end every
latency in 0..``--max-latency`` is tried at the optimum (the objective is flat in between; a
CMA-ES run that stalls is first restarted with twice the population while the budget lasts).
Then the latency profile (:func:`latency_profile`): at every other tick the continuous
parameters are fitted again from the start (``--latency-budget`` sets each, default half of
``--budget``), and the best tick wins; the latency trades off against the servo damping, and a
joint fit that settles on a wrong tick early does not leave it. Then the refinement
(:func:`refine`): CMA-ES again from the best point with a narrower step, in rounds, while a round
gains at least 1 % (``--refine-budget`` sets in all, default twice ``--budget``): the fits before
it stop in the objective's long valleys short of their floor. Last, a coordinate search polishes
the optimum (the objective has kinks where CMA-ES's last steps can stop short).

Uncertainty, two estimates side by side. Bootstrap: ``--bootstrap B`` refits B times on the runs
resampled with replacement within each robot, each refit a local search from the optimum that
resolves :data:`BOOTSTRAP_STEP` (3 %) of each value (:func:`local_refit`: a short CMA-ES whose
final mean is the estimate, or a fine grid for a single parameter; ``--bootstrap-budget``
evaluations each); the standard deviation of the B estimates, printed as a bound "< 3 % of the
value" where it is smaller than that. Curvature (:func:`probe`): the Hessian of the objective in
log scale at the optimum (finite differences of 25 %: the identifiability probes plus one
simulation per pair of parameters) and the run-to-run covariance of its gradient give the
covariance of the optimum when the runs are redrawn (a sandwich estimate; each parameter's
marginal deviation; inf along a direction where the objective does not curve up). The file's
``uncertainty`` is the larger of the two and the 3 %.

Identifiability (:func:`judge`, docs/decisions.md): a parameter is *identified* when the data
bound it, in the sense of practical identifiability (Raue et al. 2009, Bioinformatics 25:1923):
its 95 % confidence interval (:func:`interval`: the file's uncertainty in log scale times the
Student t quantile of the runs' degrees of freedom, widened to what paired tests of 25 % moves
allow, with the other parameters held and with them refitted: the profile) lies inside the range searched,
:data:`SEARCH`, the a-priori range the default stands for; and moving it alone by 25 % raises
the trajectory error by at least 2 % (a guard against model error, which the runs' noise does
not measure). The latency: one tick either way must raise the error by more than that t quantile
of its run-to-run standard errors (the confidence set is one tick) and the bootstrap estimates
spread by at most half a tick. How *precisely* an identified parameter is known is its interval,
printed beside it: compare that with the precision a use needs (the reality benchmark compares
it with its tolerances). A robot with a single run gives no noise estimate: nothing is
identified. A value not identified is written but is no better than the default, and
``identified`` in the file says so.

Runs are the folders of ``python -m tracking.track`` in ``sim.gap``'s layout:
``<real>/<robot id>/<terrain>/<run>/fitness.json``. The simulated terrain is
``Terrain(terrain, --seed)``; calibrate on flat ground (a real rugged floor is not the seeded
height field). Progress (evaluations, rate, ETA, best error so far) goes to stderr.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shared_cpg import RobotFileError, load_robot
from shared_cpg.cli import OneLineParser, integer, number, seed, workers
from sim.physics.robot_physics import (
    DEFAULT,
    NAMES,
    PhysicalParameters,
    PhysicsFile,
    PhysicsFileError,
    load_physics,
    save_physics,
)
from sim.reality.gap import TERRAINS, GapInputError
from sim.reality.intervals import (  # noqa: F401  (re-exported: sim.reality.calibrate is the fit's public face)
    CONFIDENCE,
    MAX_LATENCY_STD_TICKS,
    MIN_SENSITIVITY,
    PROBE_FACTOR,
    PROFILE_ROUNDS,
    Probe,
    curvature_text,
    interval,
    interval_text,
    judge,
    probe,
    sensitivity,
    t_quantile,
    uncertainty_text,
)
from sim.reality.objective import (  # noqa: F401
    ALIGNMENTS,
    EXTRA_S,
    LATENCY,
    SEARCH,
    SHIFTS_S,
    SIGNIFICANT_DIGITS,
    STORE_FORMAT,
    STORE_VERSION,
    WINDOW_S,
    CalibrationError,
    Objective,
    RunGroup,
    Space,
    run_groups,
    snapped,
)
from sim.reality.search import (  # noqa: F401
    BOOTSTRAP_STEP,
    LATENCY_PROFILE_SHARE,
    REFINE_ROUND,
    REFINE_SHARE,
    REFINE_SIGMA,
    STALL_GENERATIONS,
    STALL_IMPROVEMENT,
    Progress,
    WholeFit,
    _best_latency,
    _fmt,
    cma_fit,
    latency_profile,
    local_refit,
    polish,
    refine,
    resolved_refine_budget,
)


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


def calibrate(
    groups: Sequence[RunGroup],
    *,
    names: Sequence[str] = NAMES,
    start: PhysicalParameters = DEFAULT,
    budget: int = 240,
    bootstrap: int = 8,
    bootstrap_budget: int = 60,
    max_latency: int = 4,
    seed: int = 0,
    terrain_seed: int = 0,
    executor: Executor | None = None,
    align: str = "motion",
    window_s: float | None = WINDOW_S,
    restarts: bool = True,
    polish_rounds: int = 12,
    latency_budget: int | None = None,
    refine_budget: int | None = None,
    quiet: bool = False,
    stream=None,
    store: Path | None = None,
) -> Calibration:
    """Fit ``names`` jointly over all groups; bootstrap the runs for uncertainties.

    ``align``: ``"motion"`` (the runs were started at the robot's first motion, ``tracking.track
    --start motion``: each run's start offset is fitted) or ``"none"`` (t = 0 of a run is the
    instant its controller started: a synchronised start). ``window_s``: the objective's window
    (None: the whole run). ``store``: the objective's evaluation store (:class:`Objective`), so
    that an interrupted fit started again replays what it had simulated. ``latency_budget``:
    parameter sets per tick of :func:`latency_profile` (None: :data:`LATENCY_PROFILE_SHARE` of
    ``budget``; 0: no profile). ``refine_budget``: parameter sets of :func:`refine` (None:
    :data:`REFINE_SHARE` of ``budget``; 0: no refinement).
    """
    stream = stream or sys.stderr
    if align not in ALIGNMENTS:
        raise CalibrationError(f"align: expected one of {', '.join(ALIGNMENTS)}, got {align!r}")
    names = tuple(n for n in NAMES if n in names)
    if window_s is not None and not window_s > 0:
        raise CalibrationError(f"window: expected a positive number of seconds or none, got {window_s!r}")
    objective = Objective(
        groups, seed=terrain_seed, executor=executor, shifts_s=ALIGNMENTS[align], window_s=window_s, store=store
    )
    space = Space(names, start, max_latency)
    before = objective.run_errors([start])[0]
    error_before = float(np.mean([e.mean() for e in before]))
    if not quiet:
        runs = sum(len(g.runs) for g in groups)
        stream.write(
            f"sim.calibrate: {len(groups)} robot(s) x terrain, {runs} runs; fitting {', '.join(names)}; "
            f"error with the starting physics {error_before * 1000:.1f} mm\n"
        )
    if latency_budget is None:
        latency_budget = int(LATENCY_PROFILE_SHARE * budget)
    refine_budget = resolved_refine_budget(budget, refine_budget)
    profiled = latency_budget * max_latency if LATENCY in names and len(names) > 1 else 0
    n = len(names)  # the polish, probes and profiles: about this many sets besides the stages' budgets
    extras = 2 * n * (polish_rounds // 3 + 1 + PROFILE_ROUNDS) + n * (n + 1) // 2
    planned = budget + profiled + refine_budget + bootstrap * bootstrap_budget + extras
    whole = WholeFit(planned, lambda: objective.evaluations)
    fitted, error_after = cma_fit(
        objective,
        space,
        start=start,
        budget=budget,
        sigma=2.5,
        seed=seed,
        restarts=restarts,
        progress=Progress("fit", budget, stream=stream, quiet=quiet, whole=whole),
    )
    fitted, error_after, latency_errors = latency_profile(
        objective,
        names,
        start,
        fitted,
        error_after,
        budget=latency_budget,
        max_latency=max_latency,
        seed=seed,
        progress=lambda tick: Progress(f"latency {tick}", latency_budget, stream=stream, quiet=quiet, whole=whole),
    )
    profiled_error = error_after
    fitted, error_after, refined = refine(
        objective,
        names,
        fitted,
        error_after,
        budget=refine_budget,
        max_latency=max_latency,
        seed=seed,
        progress=lambda k: Progress(
            f"refine {k}", min(REFINE_ROUND, refine_budget), stream=stream, quiet=quiet, whole=whole
        ),
    )
    fitted, error_after = polish(objective, fitted, names, max_latency=max_latency, rounds=polish_rounds)
    rng = np.random.default_rng(seed)
    estimates = []
    for b in range(bootstrap):
        weights = [np.bincount(rng.integers(len(g.runs), size=len(g.runs)), minlength=len(g.runs)) for g in groups]
        estimates.append(
            local_refit(
                objective,
                space,
                start=fitted,
                budget=bootstrap_budget,
                seed=seed + 1 + b,
                weights=[w.astype(float) for w in weights],
                progress=Progress(
                    f"bootstrap {b + 1}/{bootstrap}", bootstrap_budget, stream=stream, quiet=quiet, whole=whole
                ),
            )
        )
    probes = probe(objective, fitted, names, max_latency=max_latency)
    sens = {n: pr.rise for n, pr in probes.items()}
    if align == "motion" and LATENCY in names and sens[LATENCY] < MIN_SENSITIVITY and not quiet:
        stream.write(
            "sim.calibrate: with runs started at the first motion, latency only shows in the steering; "
            "a synchronised start (--align none) also shows it in the start\n"
        )
    uncertainty, bootstrap_std, identified, notes, intervals = {}, {}, {}, {}, {}
    for name in names:
        values = np.array([getattr(e, name) for e in estimates], dtype=float)
        std = float(values.std(ddof=1)) if len(values) > 1 else math.nan
        value = float(getattr(fitted, name))
        bootstrap_std[name] = std
        if name == LATENCY:
            uncertainty[name] = std
        else:
            parts = [std, probes[name].curvature_sigma * abs(value), BOOTSTRAP_STEP * abs(value)]
            uncertainty[name] = max(u for u in parts if not math.isnan(u))
            intervals[name] = interval(name, value, probes[name], std)
        identified[name], note = judge(name, value, probes[name], std)
        if note:
            notes[name] = note
    after = objective.run_errors([fitted])[0]
    return Calibration(
        start,
        fitted,
        names,
        error_before,
        float(error_after),
        tuple(float(e.mean()) for e in before),
        tuple(float(e.mean()) for e in after),
        uncertainty,
        tuple(estimates),
        sens,
        identified,
        notes,
        objective.evaluations,
        window_s,
        bootstrap_std,
        {n: pr.curvature_sigma for n, pr in probes.items()},
        {n: pr.rise_sigmas for n, pr in probes.items()},
        intervals,
        latency_errors if len(latency_errors) > 1 else None,
        (float(profiled_error), *refined) if refined else None,
    )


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
            f"{100 * (PROBE_FACTOR - 1):g} % move; the latency: its neighbouring ticks rejected at {100 * CONFIDENCE:g} %",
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


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(
        prog="python -m sim.calibrate",
        description="Fit friction, servo gains, torque and speed and control latency so that simulated "
        "physical-protocol runs follow the tracked ones; writes a physics.json for --physics.",
    )
    parser.add_argument("--robot", action="append", required=True, help="robot.json (repeat for several robots)")
    parser.add_argument(
        "--real",
        nargs="+",
        required=True,
        metavar="RUNS",
        help="folder(s) of tracked runs: RUNS/<robot id>/<terrain>/<run>/",
    )
    parser.add_argument(
        "--out", required=True, help="the physics.json to write (refused if it exists, see --overwrite)"
    )
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    parser.add_argument(
        "--terrain", action="append", choices=TERRAINS, help="terrain(s) to fit (default: every one with runs)"
    )
    parser.add_argument("--seed", type=seed(), default=0, help="seed of the simulated rugged terrain (default 0)")
    parser.add_argument("--start", metavar="FILE", help="physics.json to start from (default: the SPEC 1 values)")
    parser.add_argument(
        "--fit",
        default=",".join(NAMES),
        help=f"comma-separated parameters to fit (default: all: {','.join(NAMES)}); the others keep --start's values",
    )
    parser.add_argument(
        "--budget", type=integer(0, 100000), default=240, help="parameter sets the fit may simulate (default 240)"
    )
    parser.add_argument(
        "--latency-budget",
        type=integer(0, 100000),
        help=f"parameter sets of the latency profile per tick: the continuous parameters fitted again at every "
        f"other tick (default {LATENCY_PROFILE_SHARE:g} x --budget; 0: none)",
    )
    parser.add_argument(
        "--refine-budget",
        type=integer(0, 100000),
        help=f"parameter sets of the refinement: CMA-ES again from the best point, in rounds of {REFINE_ROUND}, "
        f"until a round gains less than {100 * STALL_IMPROVEMENT:g} %% (default {REFINE_SHARE:g} x --budget; 0: none)",
    )
    parser.add_argument(
        "--bootstrap", type=integer(0, 100000), default=8, help="bootstrap refits over resampled runs (default 8)"
    )
    parser.add_argument(
        "--bootstrap-budget",
        type=integer(0, 100000),
        default=60,
        help="parameter sets per bootstrap refit (default 60)",
    )
    parser.add_argument(
        "--align",
        choices=tuple(ALIGNMENTS),
        default="motion",
        help="motion: the runs were tracked with --start motion, so each run's start offset is fitted (default); "
        "none: a run's t = 0 is the instant its controller started (synchronised start)",
    )
    parser.add_argument(
        "--window",
        type=number(0.0, 600.0),
        default=WINDOW_S,
        help=f"seconds per window of the objective; 0: the whole run from its start (default {WINDOW_S:g})",
    )
    parser.add_argument(
        "--max-latency", type=integer(0, 20), default=4, help="largest latency tried, in ticks (default 4)"
    )
    parser.add_argument("--rng-seed", type=seed(), default=0, help="seed of CMA-ES and the bootstrap (default 0)")
    parser.add_argument("--workers", type=workers(), default=1, help="processes that simulate (default 1)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)
    names = tuple(n.strip() for n in args.fit.split(",") if n.strip())
    unknown = [n for n in names if n not in NAMES]
    out = Path(args.out)
    try:
        if unknown or not names:
            raise CalibrationError(f"--fit: expected names from {', '.join(NAMES)}, got {args.fit!r}")
        if args.workers < 1:
            raise CalibrationError(f"--workers: expected at least 1, got {args.workers}")
        if out.exists() and not args.overwrite:
            raise CalibrationError(f"--out {out}: exists; choose another file or pass --overwrite")
        if not out.resolve().parent.is_dir():
            raise CalibrationError(f"--out {out}: expected a file in an existing folder")
        start = load_physics(args.start).parameters if args.start else PhysicalParameters()
        robots = [load_robot(p) for p in args.robot]
        terrains = tuple(dict.fromkeys(args.terrain)) if args.terrain else None
        groups = run_groups(robots, [Path(p) for p in args.real], terrains, robot_paths=args.robot)
    except (RobotFileError, GapInputError, PhysicsFileError, CalibrationError) as error:
        print(f"sim.calibrate: {error}", file=sys.stderr)
        return 2
    from contextlib import ExitStack

    from sim.physics.parallel import process_pool

    with ExitStack() as stack:
        executor = stack.enter_context(process_pool(args.workers)) if args.workers > 1 else None
        result = calibrate(
            groups,
            names=names,
            start=start,
            budget=args.budget,
            bootstrap=args.bootstrap,
            bootstrap_budget=args.bootstrap_budget,
            max_latency=args.max_latency,
            latency_budget=args.latency_budget,
            refine_budget=args.refine_budget,
            seed=args.rng_seed,
            terrain_seed=args.seed,
            executor=executor,
            align=args.align,
            window_s=args.window or None,
            quiet=args.quiet,
        )
    settings = {
        "align": args.align,
        "window_s": args.window or None,
        "budget": args.budget,
        "latency_budget": args.latency_budget,
        "refine_budget": args.refine_budget,
        "bootstrap": args.bootstrap,
        "bootstrap_budget": args.bootstrap_budget,
        "max_latency": args.max_latency,
        "rng_seed": args.rng_seed,
        "terrain_seed": args.seed,
        "start": args.start,
    }
    save_physics(physics_file(result, groups, settings=settings), out)
    for line in report_lines(result):
        print(line)
    print(f"sim.calibrate: wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
