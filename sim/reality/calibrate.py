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

import numpy as np

from sim.physics.robot_physics import (
    DEFAULT,
    FITTED,
    NAMES,
    PhysicalParameters,
)
from sim.reality.fit_report import (  # noqa: F401  (re-exported)
    Calibration,
    bounded,
    latency_profile_text,
    physics_file,
    refine_text,
    report_lines,
    search_lines,
)
from sim.reality.intervals import (  # noqa: F401  (re-exported: sim.reality.calibrate is the fit's public face)
    CONFIDENCE,
    MAX_INTERVAL_SHARE,
    MAX_LATENCY_STD_TICKS,
    MIN_RUNS_IDENTIFIED,
    MIN_SENSITIVITY,
    PROBE_FACTOR,
    PROFILE_ROUNDS,
    Probe,
    curvature_text,
    interval,
    interval_share,
    interval_text,
    judge,
    probe,
    sensitivity,
    t_quantile,
    too_few_runs,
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


# Its keyword arguments are sim.calibrate's options one for one (the stages resolve them into
# _Stages at once); the body is about 60 lines.
def calibrate(
    groups: Sequence[RunGroup],
    *,
    names: Sequence[str] = FITTED,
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
        stream.write(_header(groups, names, error_before))
    plan = _Stages(
        budget=budget,
        latency_budget=int(LATENCY_PROFILE_SHARE * budget) if latency_budget is None else latency_budget,
        refine_budget=resolved_refine_budget(budget, refine_budget),
        bootstrap=bootstrap,
        bootstrap_budget=bootstrap_budget,
        max_latency=max_latency,
        polish_rounds=polish_rounds,
        restarts=restarts,
        seed=seed,
    )
    whole = WholeFit(plan.planned(names), lambda: objective.evaluations)

    def progress(label: str, sets: int) -> Progress:
        return Progress(label, sets, stream=stream, quiet=quiet, whole=whole)

    found = _search(objective, space, names, start, plan, progress)
    estimates = _bootstrap(objective, space, groups, found.fitted, plan, progress)
    probes = probe(objective, found.fitted, names, max_latency=max_latency)
    sens = {n: pr.rise for n, pr in probes.items()}
    if align == "motion" and LATENCY in names and sens[LATENCY] < MIN_SENSITIVITY and not quiet:
        stream.write(LATENCY_HINT)
    uncertainty, bootstrap_std, bound, notes, intervals = _verdicts(names, found.fitted, estimates, probes)
    runs_per_robot = min(len(g.runs) for g in groups)
    identified = _enough_runs(bound, notes, runs_per_robot, stream=None if quiet else stream)
    after = objective.run_errors([found.fitted])[0]
    return Calibration(
        start,
        found.fitted,
        names,
        error_before,
        float(found.error),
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
        found.latency_errors if len(found.latency_errors) > 1 else None,
        (float(found.profiled_error), *found.refined) if found.refined else None,
        bound,
        runs_per_robot,
    )


def _enough_runs(bound: dict[str, bool], notes: dict[str, str], runs_per_robot: int, *, stream) -> dict[str, bool]:
    """The declared rule of the identifiability study: with fewer than :data:`MIN_RUNS_IDENTIFIED`
    runs of some robot nothing is identified (the values are still fitted and written), and the
    fit says so; ``notes`` gains the reason for each parameter the runs bound."""
    reason = too_few_runs(runs_per_robot)
    if not reason:
        return dict(bound)
    for name, ok in bound.items():
        if ok:
            notes[name] = f"not identified: {reason}; the runs bound it otherwise"
    if stream is not None:
        stream.write(
            f"sim.calibrate: warning: {reason}: this fit calls nothing identified; the values are still the best fit\n"
        )
    return dict.fromkeys(bound, False)


#: Said when the latency barely shows in motion-started runs.
LATENCY_HINT = (
    "sim.calibrate: with runs started at the first motion, latency only shows in the steering; "
    "a synchronised start (--align none) also shows it in the start\n"
)


def _header(groups: Sequence[RunGroup], names: tuple[str, ...], error_before: float) -> str:
    """The fit's first line: what it fits, on how many runs, and the error it starts from."""
    runs = sum(len(g.runs) for g in groups)
    return (
        f"sim.calibrate: {len(groups)} robot(s) x terrain, {runs} runs; fitting {', '.join(names)}; "
        f"error with the starting physics {error_before * 1000:.1f} mm\n"
    )


@dataclass(frozen=True)
class _Stages:
    """The fit's stages and their budgets (:func:`calibrate`'s arguments, resolved)."""

    budget: int
    latency_budget: int
    refine_budget: int
    bootstrap: int
    bootstrap_budget: int
    max_latency: int
    polish_rounds: int
    restarts: bool
    seed: int

    def planned(self, names: tuple[str, ...]) -> int:
        """About how many parameter sets the whole fit simulates (for its ETA)."""
        profiled = self.latency_budget * self.max_latency if LATENCY in names and len(names) > 1 else 0
        n = len(names)  # the polish, probes and profiles: about this many sets besides the stages' budgets
        extras = 2 * n * (self.polish_rounds // 3 + 1 + PROFILE_ROUNDS) + n * (n + 1) // 2
        return self.budget + profiled + self.refine_budget + self.bootstrap * self.bootstrap_budget + extras


@dataclass(frozen=True)
class _Found:
    """Where the search ended: the optimum, its error, and what the latency profile and the
    refinement saw on the way."""

    fitted: PhysicalParameters
    error: float
    latency_errors: dict[int, float]
    profiled_error: float
    refined: tuple[float, ...]


def _search(objective, space: Space, names, start: PhysicalParameters, plan: _Stages, progress) -> _Found:
    """CMA-ES, the latency profile, the refinement and the polish, in that order."""
    fitted, error = cma_fit(
        objective,
        space,
        start=start,
        budget=plan.budget,
        sigma=2.5,
        seed=plan.seed,
        restarts=plan.restarts,
        progress=progress("fit", plan.budget),
    )
    fitted, error, latency_errors = latency_profile(
        objective,
        names,
        start,
        fitted,
        error,
        budget=plan.latency_budget,
        max_latency=plan.max_latency,
        seed=plan.seed,
        progress=lambda tick: progress(f"latency {tick}", plan.latency_budget),
    )
    profiled_error = error
    fitted, error, refined = refine(
        objective,
        names,
        fitted,
        error,
        budget=plan.refine_budget,
        max_latency=plan.max_latency,
        seed=plan.seed,
        progress=lambda k: progress(f"refine {k}", min(REFINE_ROUND, plan.refine_budget)),
    )
    fitted, error = polish(objective, fitted, names, max_latency=plan.max_latency, rounds=plan.polish_rounds)
    return _Found(fitted, error, latency_errors, profiled_error, tuple(refined))


def _bootstrap(objective, space: Space, groups, fitted: PhysicalParameters, plan: _Stages, progress) -> list:
    """Refits from the optimum on the runs resampled with replacement within each robot."""
    rng = np.random.default_rng(plan.seed)
    estimates = []
    for b in range(plan.bootstrap):
        weights = [np.bincount(rng.integers(len(g.runs), size=len(g.runs)), minlength=len(g.runs)) for g in groups]
        estimates.append(
            local_refit(
                objective,
                space,
                start=fitted,
                budget=plan.bootstrap_budget,
                seed=plan.seed + 1 + b,
                weights=[w.astype(float) for w in weights],
                progress=progress(f"bootstrap {b + 1}/{plan.bootstrap}", plan.bootstrap_budget),
            )
        )
    return estimates


def _verdicts(names, fitted: PhysicalParameters, estimates, probes: dict[str, Probe]) -> tuple[dict, ...]:
    """Per parameter: the uncertainty, the bootstrap deviation, identified or not (and why), and
    the interval of a continuous one."""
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
    return uncertainty, bootstrap_std, identified, notes, intervals
