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
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from shared_cpg import Robot, RobotFileError, load_robot
from shared_cpg.cli import OneLineParser, integer, number, seed, workers
from sim.physics.robot_physics import (
    DEFAULT,
    NAMES,
    PhysicalParameters,
    PhysicsFile,
    PhysicsFileError,
    load_physics,
    save_physics,
    settings_with,
)
from sim.reality.gap import TERRAINS, GapInputError, RealRun, find_real_runs
from sim.reality.trajectory_error import aligned_position_error, windowed_position_error

#: Where the fit searches (log scale for the continuous parameters): a factor 3-5 either side of
#: the SPEC 1 defaults, inside the physics file's accepted ranges.
SEARCH: dict[str, tuple[float, float]] = {
    "sliding_friction": (0.2, 2.0),
    "servo_kp": (1.0, 25.0),
    "servo_kd": (0.005, 0.5),
    "servo_effort_nm": (0.2, 3.0),
    "servo_speed_rad_s": (1.5, 20.0),
}
LATENCY = "control_latency_ticks"
#: Start offsets tried between a tracked run and its simulation (s; see
#: :func:`sim.reality.trajectory_error.aligned_position_error`): the tracker's motion start is late,
#: never much early. The simulation runs this much longer than the protocol to cover them.
SHIFTS_S = tuple(np.round(np.arange(-0.2, 1.2001, 0.05), 6))
EXTRA_S = 1.2
ALIGNMENTS = {"motion": SHIFTS_S, "none": (0.0,)}
#: Window of the objective (s; None: the whole run). One second is about one gait cycle of the
#: example robots; docs/physics.md compares it with the whole run and other lengths.
WINDOW_S = 1.0
#: Identifiability (the criterion of docs/decisions.md, :func:`judge`). The probes move a
#: continuous parameter alone from the optimum by this factor, up and down (the latency: one tick
#: either way); they give the curvature estimate and the sensitivity check below.
PROBE_FACTOR = 1.25
#: A 25 % move must raise the objective by at least this fraction: a parameter the objective
#: barely sees can be moved by any small error of the model's structure, which no run-to-run
#: noise estimate measures.
MIN_SENSITIVITY = 0.02
#: The profile probe (practical identifiability, Raue et al. 2009): at each 25 % move of a
#: continuous parameter the other continuous parameters are refitted by this many rounds of the
#: coordinate polish, so a parameter that trades off against others is judged by how far the
#: runs let it move when they follow it, not only with them held fixed.
PROFILE_ROUNDS = 4
#: Confidence of the interval that must lie inside :data:`SEARCH` (two-sided, Student t with the
#: Welch-Satterthwaite degrees of freedom of the runs' noise), and of the latency's test against
#: its neighbouring ticks.
CONFIDENCE = 0.95
#: The latency: its bootstrap estimates spread by at most this many ticks.
MAX_LATENCY_STD_TICKS = 0.5
#: Step of a bootstrap refit, relative to each parameter's value: a local search from the
#: optimum (a short CMA-ES, or a grid of this spacing for a single parameter). A spread below
#: it is not resolved and is reported as a bound, "< step x value".
BOOTSTRAP_STEP = 0.03
#: A CMA-ES run whose best error improved by less than this fraction in this many generations
#: has stalled (in a local minimum of the rough objective): it is restarted with twice the
#: population (IPOP), if the budget leaves at least two stall periods for the new run.
STALL_GENERATIONS = 8
STALL_IMPROVEMENT = 0.01
#: The latency profile (:func:`latency_profile`): after the joint fit, the continuous parameters
#: are fitted again from the start at every other tick, each with this share of ``budget``
#: (``--latency-budget``). The latency trades off against the servo damping (one tick less and a
#: much stiffer, more damped servo follow nearly the same path), and a joint CMA-ES that settles
#: on a tick early cannot leave its basin: the sweep over ticks at its optimum holds the damping
#: that suits its tick (docs/physics.md, "The seed-7 replicate").
LATENCY_PROFILE_SHARE = 0.5

#: The refinement after the latency profile (:func:`refine`): CMA-ES started again from the best
#: point with this step (the search coordinates span 0-10; the first fit starts with 2.5), in
#: rounds of :data:`REFINE_ROUND` parameter sets, :data:`REFINE_SHARE` x ``--budget`` in all by
#: default, until a round improves the error by less than :data:`STALL_IMPROVEMENT`. The fits
#: above stop in the objective's valleys (friction against torque, gain against damping) short
#: of their floor; a fresh, narrower run from the point they reached goes on down the valley
#: (docs/physics.md: three fits of the success-rate study and seed 7's no-video fit).
REFINE_SIGMA = 1.0
REFINE_ROUND = 200
REFINE_SHARE = 2.0


#: First-line format of an :class:`Objective`'s evaluation store.
STORE_FORMAT = "calibrate-evaluations"
#: Version 2: parameter sets rounded to :data:`SIGNIFICANT_DIGITS` before they are simulated and
#: stored. Version 1 stores (unrounded sets) are still read and replayed (:class:`Objective`).
STORE_VERSION = 2

#: Significant digits of every continuous parameter the fit simulates (:func:`snapped`). CMA-ES's
#: proposals go through BLAS and LAPACK, whose kernels differ by CPU in the last bits; rounded to
#: 6 digits, two machines' proposals name the same parameter set unless a value falls within
#: about 1e-14 of a rounding boundary (odds of about 1e-8 a value, 1e-4 a 2,000-set fit), so
#: they simulate the same sets and the fit takes the same path (docs/decisions.md,
#: docs/reliability.md). A millionth of a value is far below anything the runs resolve.
SIGNIFICANT_DIGITS = 6


def snapped(p: PhysicalParameters) -> PhysicalParameters:
    """``p`` with every float rounded to :data:`SIGNIFICANT_DIGITS` significant digits (decimal,
    correctly rounded: the same on every machine)."""
    changes = {
        f.name: float(f"{getattr(p, f.name):.{SIGNIFICANT_DIGITS}g}")
        for f in fields(p)
        if isinstance(getattr(p, f.name), float)
    }
    return replace(p, **changes)


class CalibrationError(ValueError):
    """Input that cannot be calibrated; the message is one line."""


@dataclass(frozen=True)
class RunGroup:
    """One robot on one terrain with its tracked runs, all under one protocol."""

    robot: Robot
    terrain: str
    runs: tuple[RealRun, ...]

    @property
    def protocol(self):
        from sim.physics.evaluator import Protocol

        return Protocol(self.runs[0].duration_s, self.runs[0].targets)


def run_groups(
    robots: Sequence[Robot],
    roots: Sequence[Path],
    terrains: tuple[str, ...] | None,
    *,
    robot_paths: Sequence[str] | None = None,
) -> list[RunGroup]:
    """Every robot's runs by terrain, gathered from one or more run folders (each run is tied to
    its robot by the id and robot-file hash it records, as in ``sim.gap``)."""
    groups = []
    for k, robot in enumerate(robots):
        found: dict[str, list[RealRun]] = {}
        path = robot_paths[k] if robot_paths is not None else "--robot"
        for root in roots:
            for terrain, runs in find_real_runs(root, robot, terrains, robot_path=path).items():
                found.setdefault(terrain, []).extend(runs)
        for terrain, runs in found.items():
            protocols = {(r.duration_s, r.targets) for r in runs}
            if len(protocols) != 1:
                raise GapInputError(
                    f"{runs[0].path.parent}: protocol: expected all runs of {robot.id} on {terrain} to share one "
                    f"duration and target list, found {len(protocols)}"
                )
            groups.append(RunGroup(robot, terrain, tuple(runs)))
    return groups


def _extended(protocol):
    from dataclasses import replace as _replace

    return _replace(protocol, duration_s=protocol.duration_s + EXTRA_S)


class Objective:
    """Trajectory error of a parameter set over every group's runs (deterministic, cached).

    Each run is compared with the simulation at its best start offset among ``shifts_s``
    (default :data:`SHIFTS_S`; ``(0.0,)`` when the runs' t = 0 is the controller's start),
    chosen again for every parameter set.

    Args:
        groups: robots and their runs.
        seed: rugged terrain seed.
        executor: where simulations run (None: here).
        store: a JSON-lines file that keeps every simulated parameter set's run errors, appended
            after each batch (a line whole or, after a crash, dropped): a fit started again with
            the same store and seed replays its earlier steps from it instead of simulating them
            (CMA-ES is deterministic given its seed and the errors). Its first line records the
            objective (window, shifts, runs); a store of another objective is refused.

    Every parameter set is simulated, stored and looked up as :func:`snapped` gives it, so a
    proposal that differs from another machine's in the last bits is the same set. A version-1
    store (written before the rounding) keeps its unrounded sets: a proposal is looked up
    exactly first, then by its rounded value, and :meth:`points` names the set that was
    simulated, so such a store replays as it was made on the machine that made it and, to the
    stored set, on any other.
    """

    def __init__(
        self,
        groups: Sequence[RunGroup],
        *,
        seed: int = 0,
        executor: Executor | None = None,
        shifts_s: Sequence[float] = SHIFTS_S,
        window_s: float | None = None,
        store: Path | None = None,
    ):
        self.groups = list(groups)
        self.window_s = window_s
        self.seed = seed
        self.executor = executor
        self.shifts_s = tuple(shifts_s)
        self.evaluations = 0
        self._cache: dict[PhysicalParameters, list[np.ndarray]] = {}
        self._by_rounded: dict[PhysicalParameters, PhysicalParameters] = {}  # version-1 sets only
        self.store = None if store is None else Path(store)
        if self.store is not None:
            self._load_store()

    def _header(self, version: int = STORE_VERSION) -> dict:
        return {
            "format": STORE_FORMAT,
            "version": version,
            **({"significant_digits": SIGNIFICANT_DIGITS} if version >= 2 else {}),
            "window_s": self.window_s,
            "shifts_s": list(self.shifts_s),
            "terrain_seed": self.seed,
            "groups": [
                {
                    "robot_id": g.robot.id,
                    "terrain": g.terrain,
                    "runs": ["/".join(Path(r.path).parts[-3:]) for r in g.runs],
                }
                for g in self.groups
            ],
        }

    def _load_store(self) -> None:
        import json

        from shared_cpg.files import write_text_atomic

        header = json.dumps(self._header())
        if not self.store.exists():
            write_text_atomic(self.store, header + "\n")
            return
        text = self.store.read_text(encoding="utf-8")
        lines = text.split("\n")
        if lines[0] not in (header, json.dumps(self._header(version=1))):
            raise CalibrationError(f"{self.store}: expected the evaluations of this objective (first line {header})")
        whole = lines[:-1]  # the text after the last newline is a line cut short by a crash
        for line in whole[1:]:
            doc = json.loads(line)
            p = PhysicalParameters(**doc["parameters"])
            self._cache[p] = [np.array(e, dtype=float) for e in doc["run_errors_m"]]
            if snapped(p) != p:  # version 1: found again by its rounded value (the first such set)
                self._by_rounded.setdefault(snapped(p), p)
        if lines[-1]:
            write_text_atomic(self.store, "\n".join(whole) + "\n")

    def _append_store(self, todo: Sequence[PhysicalParameters]) -> None:
        import json
        import os
        from dataclasses import asdict

        lines = [
            json.dumps({"parameters": asdict(p), "run_errors_m": [e.tolist() for e in self._cache[p]]}) + "\n"
            for p in todo
        ]
        with open(self.store, "a", encoding="utf-8") as f:
            f.write("".join(lines))
            f.flush()
            os.fsync(f.fileno())

    def error(self, simulated, real) -> float:
        """One run's error (m): whole-path, or by windows of ``window_s``."""
        if self.window_s is None:
            return aligned_position_error(simulated, real, self.shifts_s)[0]
        return windowed_position_error(simulated, real, self.shifts_s, self.window_s)[0]

    def points(self, candidates: Sequence[PhysicalParameters]) -> list[PhysicalParameters]:
        """The parameter set each candidate stands for: the one simulated (or to be simulated) in
        its place (:func:`snapped`, or a version-1 store's set)."""
        out = []
        for p in candidates:
            if p not in self._cache:
                p = snapped(p)
                p = self._by_rounded.get(p, p)
            out.append(p)
        return out

    def run_errors(self, candidates: Sequence[PhysicalParameters]) -> list[list[np.ndarray]]:
        """Per candidate, per group: the error against each run (m), of the set :meth:`points`
        names."""
        from sim.physics.parallel import Job, evaluate_jobs
        from sim.physics.terrain import Terrain

        candidates = self.points(candidates)
        todo = [p for p in dict.fromkeys(candidates) if p not in self._cache]
        jobs = [
            Job(g.robot, Terrain(g.terrain, self.seed), _extended(g.protocol), settings_with(p))
            for p in todo
            for g in self.groups
        ]
        results = evaluate_jobs(jobs, executor=self.executor)
        self.evaluations += len(todo)
        for k, p in enumerate(todo):
            mine = results[k * len(self.groups) : (k + 1) * len(self.groups)]
            self._cache[p] = [
                np.array([self.error(r.trajectory, run.trajectory) for run in g.runs])
                for g, r in zip(self.groups, mine, strict=True)
            ]
        if todo and self.store is not None:
            self._append_store(todo)
        return [self._cache[p] for p in candidates]

    def __call__(
        self, candidates: Sequence[PhysicalParameters], weights: Sequence[np.ndarray] | None = None
    ) -> list[float]:
        """Mean over groups of the (weighted) mean error over the group's runs."""
        out = []
        for errors in self.run_errors(candidates):
            per_group = [
                float(np.average(e, weights=None if weights is None else weights[i])) for i, e in enumerate(errors)
            ]
            out.append(float(np.mean(per_group)))
        return out


def _canonical(objective: Callable[..., list[float]], candidates: Sequence[PhysicalParameters]) -> list:
    """The sets an objective simulates for ``candidates`` (:meth:`Objective.points`; a plain
    function of candidates, as in tests, simulates them as they are)."""
    points = getattr(objective, "points", None)
    return list(candidates) if points is None else points(candidates)


@dataclass(frozen=True)
class Space:
    """The search coordinates: one per fitted parameter, each in [0, 10]."""

    names: tuple[str, ...]
    base: PhysicalParameters
    max_latency: int

    def decode(self, z: Sequence[float]) -> PhysicalParameters:
        values: dict[str, Any] = {}
        for name, zi in zip(self.names, z, strict=True):
            u = min(max(float(zi) / 10.0, 0.0), 1.0)
            if name == LATENCY:
                values[name] = int(round(u * self.max_latency))
            else:
                lo, hi = SEARCH[name]
                values[name] = float(math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo))))
        return replace(self.base, **values)

    def encode(self, p: PhysicalParameters) -> np.ndarray:
        z = []
        for name in self.names:
            value = getattr(p, name)
            if name == LATENCY:
                z.append(10.0 * value / self.max_latency if self.max_latency else 0.0)
            else:
                lo, hi = SEARCH[name]
                value = min(max(value, lo), hi)
                z.append(10.0 * (math.log(value) - math.log(lo)) / (math.log(hi) - math.log(lo)))
        return np.array(z)


class Progress:
    """One line per CMA-ES iteration on stderr: what, evaluations, rate, ETA, best so far."""

    def __init__(self, what: str, budget: int, *, stream=None, quiet: bool = False):
        self.what, self.budget, self.stream, self.quiet = what, budget, stream or sys.stderr, quiet
        self.started = time.monotonic()

    def __call__(self, done: int, best_error: float, best: PhysicalParameters, names: Sequence[str]) -> None:
        if self.quiet:
            return
        elapsed = time.monotonic() - self.started
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.budget - done) / rate if rate > 0 else float("nan")
        values = ", ".join(f"{n} {_fmt(getattr(best, n))}" for n in names)
        self.stream.write(
            f"sim.calibrate: {self.what}: {done}/{self.budget} parameter sets, {rate:.2f}/s, "
            f"ETA {_duration(eta)}, best error {best_error * 1000:.1f} mm ({values})\n"
        )
        self.stream.flush()


def _fmt(value: float | int) -> str:
    return str(value) if isinstance(value, int) else f"{value:.4g}"


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(max(seconds, 0))
    return f"{seconds // 60}m{seconds % 60:02d}s"


def cma_fit(
    objective: Objective,
    space: Space,
    *,
    start: PhysicalParameters,
    budget: int,
    sigma: float,
    seed: int,
    weights: Sequence[np.ndarray] | None = None,
    progress: Callable[..., None] | None = None,
    restarts: bool = True,
) -> tuple[PhysicalParameters, float]:
    """Minimise the objective with CMA-ES from ``start`` (restarted with a doubled population
    when a run stalls, see :data:`STALL_GENERATIONS`); then try every latency at the optimum."""
    import cma

    options = {
        "bounds": [0.0, 10.0],
        "maxfevals": budget,
        "seed": seed + 1,  # cma takes 0 as "seed from the clock"
        "verbose": -9,
        "verb_log": 0,
        "verb_disp": 0,
        "tolfun": 1e-6,
        "tolx": 1e-4,
    }
    if len(space.names) == 1:  # one coordinate: a coarse grid, then a fine one around its best
        coarse = max(budget // 2, 2)
        zs = list(np.linspace(0, 10, coarse))
        errors = objective([space.decode([z]) for z in zs], weights)
        step = 10.0 / (coarse - 1)
        best_z = zs[int(np.argmin(errors))]
        fine = list(np.linspace(max(best_z - step, 0.0), min(best_z + step, 10.0), max(budget - coarse, 3)))
        grid = _canonical(objective, [space.decode([z]) for z in zs + fine])
        errors = objective(grid, weights)
        if progress is not None:
            progress(len(grid), min(errors), grid[int(np.argmin(errors))], space.names)
        return _best_latency(objective, space, grid[int(np.argmin(errors))], weights)
    start = _canonical(objective, [start])[0]
    best, best_error, done = start, objective([start], weights)[0], 1
    popsize, run = 4 + int(3 * math.log(len(space.names))), 0  # cma's default population

    def restart_affordable(popsize: int) -> bool:  # the next run gets two stall periods
        return restarts and budget - done >= 2 * (2 * popsize) * STALL_GENERATIONS

    while done < budget:
        # IPOP-CMA-ES (Auger and Hansen 2005): a run that stalls is restarted from the start with
        # twice the population, while the budget lasts; the best point of all runs is kept
        es = cma.CMAEvolutionStrategy(
            space.encode(start).tolist(),
            sigma,
            {**options, "popsize": popsize, "maxfevals": budget - done, "seed": seed + 1 + 7919 * run},
        )
        history: list[float] = []
        while not es.stop() and done < budget:
            zs = es.ask()
            candidates = _canonical(objective, [space.decode(z) for z in zs])
            errors = objective(candidates, weights)
            es.tell(zs, errors)
            done += len(zs)
            k = int(np.argmin(errors))
            if errors[k] < best_error:
                best, best_error = candidates[k], errors[k]
            history.append(min(min(errors), history[-1]) if history else min(errors))
            if progress is not None:
                progress(done, best_error, best, space.names)
            if restart_affordable(popsize) and _stalled(history):
                break
        if not restart_affordable(popsize):
            break  # converged or out of budget, with too little left for another run
        popsize, run = 2 * popsize, run + 1
    return _best_latency(objective, space, best, weights)


def _stalled(history: Sequence[float]) -> bool:
    """A run's best error improved by less than :data:`STALL_IMPROVEMENT` over its last
    :data:`STALL_GENERATIONS` generations."""
    if len(history) <= STALL_GENERATIONS:
        return False
    before, now = history[-1 - STALL_GENERATIONS], history[-1]
    return before - now < STALL_IMPROVEMENT * before


def _best_latency(
    objective: Objective, space: Space, best: PhysicalParameters, weights: Sequence[np.ndarray] | None
) -> tuple[PhysicalParameters, float]:
    candidates = [best]
    if LATENCY in space.names:
        candidates = [replace(best, control_latency_ticks=k) for k in range(space.max_latency + 1)]
    candidates = _canonical(objective, candidates)
    errors = objective(candidates, weights)
    k = int(np.argmin(errors))
    return candidates[k], errors[k]


def latency_profile(
    objective: Objective,
    names: Sequence[str],
    start: PhysicalParameters,
    fitted: PhysicalParameters,
    error: float,
    *,
    budget: int,
    max_latency: int,
    seed: int,
    progress: Callable[[int], Callable[..., None] | None] = lambda tick: None,
) -> tuple[PhysicalParameters, float, dict[int, float]]:
    """Fit the continuous parameters of ``names`` from ``start`` at every tick of latency but
    ``fitted``'s (CMA-ES, ``budget`` parameter sets each); returns the best of those fits and
    ``fitted`` (error ``error``), its error, and the best error found at each tick. A profile
    over the discrete parameter: each tick is judged with the others fitted to it, not held at
    another tick's optimum. Nothing to do (the fit returned as it is) when the latency is not
    fitted, is fitted alone, or ``budget`` is 0."""
    continuous = tuple(n for n in names if n != LATENCY)
    per_tick = {fitted.control_latency_ticks: error}
    if LATENCY not in names or not continuous or budget < 1:
        return fitted, error, per_tick
    best, best_error = fitted, error
    for tick in range(max_latency + 1):
        if tick == fitted.control_latency_ticks:
            continue
        base = replace(start, control_latency_ticks=tick)
        found, found_error = cma_fit(
            objective,
            Space(continuous, base, max_latency),
            start=base,
            budget=budget,
            sigma=2.5,
            seed=seed + 101 + tick,
            progress=progress(tick),
        )
        per_tick[tick] = found_error
        if found_error < best_error:
            best, best_error = found, found_error
    return best, best_error, dict(sorted(per_tick.items()))


def resolved_refine_budget(budget: int, refine_budget: int | None) -> int:
    """The refinement's parameter sets: ``refine_budget``, or :data:`REFINE_SHARE` x ``budget``
    when it is None."""
    return int(REFINE_SHARE * budget) if refine_budget is None else refine_budget


def refine(
    objective: Objective,
    names: Sequence[str],
    best: PhysicalParameters,
    error: float,
    *,
    budget: int,
    max_latency: int,
    seed: int,
    round_budget: int = REFINE_ROUND,
    progress: Callable[[int], Callable[..., None] | None] = lambda k: None,
) -> tuple[PhysicalParameters, float, tuple[float, ...]]:
    """CMA-ES over the continuous parameters of ``names`` (the latency held), started again from
    ``best`` with step :data:`REFINE_SIGMA`, round after round of ``round_budget`` parameter sets
    while ``budget`` lasts, until a round improves the error by less than
    :data:`STALL_IMPROVEMENT`; returns the best point, its error and the error after each round
    (empty: nothing to refine, fewer than two continuous parameters or ``budget`` 0; one such
    parameter is fitted on a grid over its whole range already)."""
    continuous = tuple(n for n in names if n != LATENCY)
    rounds: list[float] = []
    spent = 0
    while len(continuous) > 1 and spent < budget:
        size = min(round_budget, budget - spent)
        found, found_error = cma_fit(
            objective,
            Space(continuous, best, max_latency),
            start=best,
            budget=size,
            sigma=REFINE_SIGMA,
            seed=seed + 211 + 7919 * len(rounds),
            restarts=False,
            progress=progress(len(rounds) + 1),
        )
        spent += size
        previous, best, error = error, found, found_error  # cma_fit keeps its start if nothing beats it
        rounds.append(error)
        if previous - error < STALL_IMPROVEMENT * previous:
            break
    return best, error, tuple(rounds)


def polish(
    objective: Objective,
    best: PhysicalParameters,
    names: Sequence[str],
    *,
    max_latency: int,
    rounds: int = 12,
    factor: float = 1.08,
    weights: Sequence[np.ndarray] | None = None,
) -> tuple[PhysicalParameters, float]:
    """Coordinate search after CMA-ES: each parameter times and divided by ``factor`` (the latency
    one tick either way), the best move taken, until none helps or ``rounds`` are spent. The
    objective has kinks (a foot that starts to slip), where CMA-ES's last steps can stop short."""
    best = _canonical(objective, [best])[0]
    error = objective([best], weights)[0]
    for _ in range(rounds):
        moves = []
        for name in names:
            value = getattr(best, name)
            if name == LATENCY:
                moves += [replace(best, **{name: v}) for v in (value - 1, value + 1) if 0 <= v <= max_latency]
            else:
                lo, hi = SEARCH[name]
                moves += [replace(best, **{name: min(max(v, lo), hi)}) for v in (value * factor, value / factor)]
        moves = _canonical(objective, moves)
        errors = objective(moves, weights)
        k = int(np.argmin(errors))
        if errors[k] >= error:
            break
        best, error = moves[k], errors[k]
    return best, error


def local_refit(
    objective: Objective,
    space: Space,
    *,
    start: PhysicalParameters,
    budget: int,
    seed: int,
    weights: Sequence[np.ndarray] | None = None,
    progress: Callable[..., None] | None = None,
) -> PhysicalParameters:
    """A bootstrap refit: the minimum of the (resampled) objective near ``start``, resolved to
    about :data:`BOOTSTRAP_STEP` of each value. One continuous parameter: a grid of that spacing
    centred on ``start`` and the vertex of the parabola through its best point and neighbours;
    several: CMA-ES from ``start`` with that step per coordinate, the estimate being its final
    mean (not its best sample, which in a short run is mostly ``start`` itself). Then every
    latency is tried at the estimate."""
    import cma

    continuous = [n for n in space.names if n != LATENCY]
    if not continuous:
        return _best_latency(objective, space, start, weights)[0]
    steps = np.array(
        [
            10.0 * math.log1p(BOOTSTRAP_STEP) / math.log(SEARCH[n][1] / SEARCH[n][0]) if n != LATENCY else 1e-6
            for n in space.names
        ]
    )
    z0 = space.encode(start)
    if len(continuous) == 1:
        i = space.names.index(continuous[0])
        half = max((budget - 1) // 2, 1)
        ks = np.arange(-half, half + 1)
        zs = [z0 + np.eye(len(z0))[i] * k * steps[i] for k in ks]
        errors = np.array(objective([space.decode(z) for z in zs], weights))
        j = int(np.argmin(errors))
        offset = 0.0
        if 0 < j < len(ks) - 1:  # the parabola's vertex, within one step of the best point
            left, mid, right = errors[j - 1 : j + 2]
            curvature = left + right - 2 * mid
            if curvature > 0:
                offset = float(np.clip(0.5 * (left - right) / curvature, -1.0, 1.0))
        z = zs[j] + np.eye(len(z0))[i] * offset * steps[i]
        if progress is not None:
            progress(len(zs), float(errors[j]), space.decode(zs[j]), space.names)
    else:
        es = cma.CMAEvolutionStrategy(
            z0.tolist(),
            1.0,
            {
                "bounds": [0.0, 10.0],
                "CMA_stds": steps.tolist(),
                "maxfevals": budget,
                "seed": seed + 1,
                "verbose": -9,
                "verb_log": 0,
                "verb_disp": 0,
            },
        )
        done = 0
        while not es.stop() and (done == 0 or done + es.popsize <= budget):  # whole generations
            zs = es.ask()
            errors = objective([space.decode(z) for z in zs], weights)
            es.tell(zs, errors)
            done += len(zs)
            if progress is not None:
                k = int(np.argmin(errors))
                progress(done, errors[k], space.decode(zs[k]), space.names)
        z = np.asarray(es.result.xfavorite)
    return _best_latency(objective, space, space.decode(z), weights)[0]


@dataclass(frozen=True)
class Probe:
    """What moving one parameter alone from the optimum does to the objective.

    ``rise``: the smallest relative rise of the objective over the moves (x and / by
    :data:`PROBE_FACTOR`; the latency one tick either way). ``rise_sigmas``: the smallest rise
    in units of its run-to-run standard error (nan: a robot with a single run, so no noise
    estimate), with ``rise_dof`` degrees of freedom. ``curvature_sigma``: a one-standard-deviation
    uncertainty relative to the value (log scale, ``expm1`` of the deviation) from the sandwich
    over the continuous parameters (:func:`probe`; inf: no upward curvature; nan: the latency),
    with ``curvature_dof`` degrees of freedom (Welch-Satterthwaite over the robots' runs).
    ``profile_sigmas``: the same paired rise, in standard errors, when the other continuous
    parameters are refitted at each move (a profile, :data:`PROFILE_ROUNDS`; nan: not measured,
    or nothing else fitted), with ``profile_dof`` degrees of freedom."""

    rise: float
    rise_sigmas: float
    curvature_sigma: float
    rise_dof: float = math.nan
    curvature_dof: float = math.nan
    profile_sigmas: float = math.nan
    profile_dof: float = math.nan


def _welch_dof(terms: Sequence[float], counts: Sequence[int]) -> float:
    """Degrees of freedom of a sum of variance estimates, ``terms[g]`` from ``counts[g]`` runs
    (Welch-Satterthwaite); nan with a single run anywhere."""
    if any(n < 2 for n in counts):
        return math.nan
    total = sum(terms)
    spread = sum(v * v / (n - 1) for v, n in zip(terms, counts, strict=True))
    return total * total / spread if spread > 0 else float(sum(n - 1 for n in counts))


def _combined(per_group: Sequence[np.ndarray]) -> tuple[float, float, float]:
    """A per-run quantity combined as the objective combines errors (mean over a robot's runs,
    then over robots), the standard error of that combination over runs and its degrees of
    freedom (both nan when a robot has a single run)."""
    mean = float(np.mean([d.mean() for d in per_group]))
    if any(len(d) < 2 for d in per_group):
        return mean, math.nan, math.nan
    terms = [float(d.var(ddof=1)) / len(d) / len(per_group) ** 2 for d in per_group]
    return mean, math.sqrt(sum(terms)), _welch_dof(terms, [len(d) for d in per_group])


def _sigmas(mean: float, se: float) -> float:
    if not math.isfinite(se):
        return math.nan
    if se == 0:
        return math.inf if mean > 0 else (0.0 if mean == 0 else -math.inf)
    return mean / se


def t_quantile(dof: float, confidence: float = CONFIDENCE) -> float:
    """The two-sided Student t quantile (nan for unknown degrees of freedom)."""
    from scipy.stats import t

    if not dof > 0:
        return math.nan
    return float(t.ppf(0.5 + confidence / 2, dof))


def _weakest_rise(
    errors: Sequence[Sequence[np.ndarray]], e0: Sequence[np.ndarray], f0: float
) -> tuple[float, tuple[float, float]]:
    """Over moves (each move's per-robot run errors, against ``e0`` at the optimum, whose
    objective is ``f0``): the smallest relative rise of the objective, and the smallest rise in
    run-to-run standard errors with its degrees of freedom (a robot with a single run: nan, which
    counts as the smallest)."""
    rises, sigmas = [], []
    for e in errors:
        mean, se, dof = _combined([a - b for a, b in zip(e, e0, strict=True)])
        rises.append(mean / f0 if f0 > 0 else math.inf)
        sigmas.append((_sigmas(mean, se), dof))
    return min(rises), min(sigmas, key=lambda sd: sd[0] if not math.isnan(sd[0]) else -math.inf)


def probe(
    objective: Objective, best: PhysicalParameters, names: Sequence[str], *, max_latency: int
) -> dict[str, Probe]:
    """Per parameter, the objective around ``best`` (:class:`Probe`). The curvature estimate is a
    sandwich over the continuous parameters together: the Hessian H of the objective in log
    scale (finite differences of :data:`PROBE_FACTOR`, one extra simulation per pair) and the
    run-to-run covariance S of its gradient give the covariance H^-1 S H^-1 of the optimum, so a
    parameter that trades off against another gets the wider, marginal deviation. A parameter
    on a direction where the objective does not curve up gets inf."""
    e0 = objective.run_errors([best])[0]
    f0 = _combined(e0)[0]
    x = math.log(PROBE_FACTOR)
    out, slopes, up = {}, {}, {}
    for name in names:
        value = getattr(best, name)
        if name == LATENCY:
            moves = [replace(best, **{name: v}) for v in (value - 1, value + 1) if 0 <= v <= max_latency]
        else:
            moves = [replace(best, **{name: value * PROBE_FACTOR}), replace(best, **{name: value / PROBE_FACTOR})]
        if not moves:
            out[name] = Probe(0.0, math.nan, math.nan)
            continue
        errors = objective.run_errors(moves)
        rise, (z, dof) = _weakest_rise(errors, e0, f0)
        out[name] = Probe(rise, z, math.nan, dof)
        others = [o for o in names if o not in (name, LATENCY)]
        if name != LATENCY and others:
            refitted = [polish(objective, m, others, max_latency=max_latency, rounds=PROFILE_ROUNDS)[0] for m in moves]
            _, (z, dof) = _weakest_rise(objective.run_errors(refitted), e0, f0)
            out[name] = replace(out[name], profile_sigmas=z, profile_dof=dof)
        if name != LATENCY:
            slopes[name] = [(u - d) / (2 * x) for u, d in zip(errors[0], errors[1], strict=True)]
            up[name] = (moves[0], _combined(errors[0])[0], _combined(errors[1])[0])
    continuous = list(slopes)
    if not continuous:
        return out
    n = len(continuous)
    hessian = np.zeros((n, n))
    for i, a in enumerate(continuous):
        hessian[i, i] = (up[a][1] + up[a][2] - 2 * f0) / x**2
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    both = [
        replace(up[continuous[i]][0], **{continuous[j]: getattr(up[continuous[j]][0], continuous[j])}) for i, j in pairs
    ]
    for (i, j), f in zip(pairs, objective(both), strict=True):
        hessian[i, j] = hessian[j, i] = (f - up[continuous[i]][1] - up[continuous[j]][1] + f0) / x**2
    # the gradient's covariance over runs, combined as the objective combines errors, per robot
    groups = len(e0)
    if any(len(e) < 2 for e in e0):
        return out
    counts = [len(e) for e in e0]
    covs = [
        np.atleast_2d(np.cov(np.stack([slopes[a][g] for a in continuous]), ddof=1)) / counts[g] / groups**2
        for g in range(groups)
    ]
    values, vectors = np.linalg.eigh(hessian)
    flat = values <= 1e-12 * max(abs(values).max(), 1e-300)
    # The cross terms come from one-sided moves (both up), which on this objective can make H
    # look flat or saddle-shaped where it is not (docs/physics.md: the 24 s benchmark's
    # friction-kp-kd direction, -4.7 mm predicted, +38 mm measured). Before calling a direction
    # flat, measure the curvature along it, centrally (two simulations each).
    ridges = [k for k in range(n) if flat[k]]
    if ridges:
        scale = [getattr(best, a) for a in continuous]
        moves = [
            replace(best, **{a: scale[i] * math.exp(sign * x * vectors[i, k]) for i, a in enumerate(continuous)})
            for k in ridges
            for sign in (1.0, -1.0)
        ]
        measured = objective(moves)
        for m, k in enumerate(ridges):
            values[k] = (measured[2 * m] + measured[2 * m + 1] - 2 * f0) / x**2
        flat = values <= 1e-12 * max(abs(values).max(), 1e-300)
    keep = vectors[:, ~flat]
    inverse = keep @ np.diag(1.0 / values[~flat]) @ keep.T
    for i, a in enumerate(continuous):
        free = bool(flat.any()) and float(np.max(np.abs(vectors[i, flat]))) >= 0.3
        terms = [float(inverse[i] @ c @ inverse[i]) for c in covs]  # this parameter's share, per robot
        variance = max(sum(terms), 0.0)
        sigma = math.inf if free else math.expm1(math.sqrt(variance))
        out[a] = replace(out[a], curvature_sigma=sigma, curvature_dof=_welch_dof(terms, counts))
    return out


def sensitivity(objective: Objective, best: PhysicalParameters, names: Sequence[str], *, max_latency: int) -> dict:
    """Per parameter: the smallest relative rise of the error when it is moved by
    :data:`PROBE_FACTOR` either way (the latency: one tick); :func:`probe`'s ``rise``."""
    return {n: p.rise for n, p in probe(objective, best, names, max_latency=max_latency).items()}


def interval(name: str, value: float, p: Probe, bootstrap_std: float) -> tuple[float, float]:
    """The :data:`CONFIDENCE` interval of a continuous parameter: ``value`` times and divided by
    exp(h), h in log scale the larger of

    * the marginal (Wald) half-width t s, s the larger of the curvature (sandwich) deviation,
      the bootstrap deviation (relative) and the refits' resolution, t the Student quantile of
      the curvature's degrees of freedom; it widens a parameter that trades off against others;
    * the paired test's half-width: how far the parameter can move before the runs tell it from
      the fit, each run's error difference tested at the t quantile of its degrees of freedom,
      with the others held (``rise_sigmas``) and with the others refitted (``profile_sigmas``),
      the wider of the two. Near a minimum the rise grows with the square of the move and its run-to-run
      standard error with the move, so their ratio z grows in proportion to the move: the
      boundary is the probe's move times t / z. No curvature model is needed, so it also holds
      where the objective is rough at scales the curvature does not see (docs/decisions.md).

    (nan, nan) without a noise estimate; (0, inf) along a flat direction, or where a probe lowers
    the objective (not a minimum along it)."""
    if name == LATENCY:
        raise ValueError("interval: the latency is a whole number of ticks; judge it by its neighbours")
    if math.isinf(p.curvature_sigma):
        return 0.0, math.inf
    t = t_quantile(p.curvature_dof)
    if math.isnan(t) or math.isnan(p.curvature_sigma) or not value > 0:
        return math.nan, math.nan
    parts = [math.log1p(p.curvature_sigma), math.log1p(BOOTSTRAP_STEP)]
    if math.isfinite(bootstrap_std):
        parts.append(bootstrap_std / value)
    half = t * max(parts)
    for z, dof in ((p.rise_sigmas, p.rise_dof), (p.profile_sigmas, p.profile_dof)):
        t_paired = t_quantile(dof)
        if not (math.isnan(z) or math.isnan(t_paired)):
            if z <= 0:
                return 0.0, math.inf
            half = max(half, math.log(PROBE_FACTOR) * t_paired / z)
    return value * math.exp(-half), value * math.exp(half)


def judge(name: str, value: float, p: Probe, bootstrap_std: float) -> tuple[bool, str]:
    """The identifiability criterion (module docstring, docs/decisions.md): identified, and if
    not why."""
    move = "one tick" if name == LATENCY else f"{100 * (PROBE_FACTOR - 1):.0f} %"
    reasons = []
    if p.rise < MIN_SENSITIVITY:
        reasons.append(
            f"moving it by {move} changes the trajectory error by {100 * p.rise:.1f} % (< {100 * MIN_SENSITIVITY:.0f} %)"
        )
    if name == LATENCY:
        t = t_quantile(p.rise_dof)
        if math.isnan(p.rise_sigmas) or math.isnan(t):
            reasons.append("a robot has a single run: no run-to-run noise to judge it by")
        elif p.rise_sigmas < t:
            reasons.append(
                f"{move} either way raises the trajectory error by {p.rise_sigmas:.1f} run-to-run standard errors "
                f"(< {t:.2f}, the {100 * CONFIDENCE:.0f} % t quantile): the runs do not rule out the next tick"
            )
        if math.isfinite(bootstrap_std) and bootstrap_std > MAX_LATENCY_STD_TICKS:
            reasons.append(f"its bootstrap estimates spread by {bootstrap_std:.2g} ticks (> {MAX_LATENCY_STD_TICKS})")
    else:
        lo, hi = interval(name, value, p, bootstrap_std)
        box = SEARCH[name]
        if p.rise_sigmas <= 0:
            reasons.append(
                f"moving it alone by {move} lowers the trajectory error: the fit is not at a minimum along it"
            )
        elif p.profile_sigmas <= 0:
            reasons.append(
                f"moved by {move} with the other parameters refitted, the trajectory error does not rise: "
                "the runs do not bound it"
            )
        elif math.isnan(lo):
            reasons.append("a robot has a single run: no run-to-run noise to judge it by")
        elif math.isinf(hi):
            reasons.append("the objective does not curve up along it (it trades off against another parameter)")
        elif lo < box[0] or hi > box[1]:
            reasons.append(
                f"its {100 * CONFIDENCE:.0f} % interval {lo:.3g}-{hi:.3g} reaches past the range searched "
                f"({box[0]:g}-{box[1]:g}): the runs do not bound it"
            )
    return not reasons, ("not identified: " + "; ".join(reasons)) if reasons else ""


def interval_text(lo: float, hi: float) -> str:
    if math.isnan(lo):
        return "n/a"
    return f"{lo:.3g}-{hi:.3g}" if math.isfinite(hi) else "unbounded"


def uncertainty_text(name: str, value: float, std: float) -> str:
    """A bootstrap deviation as printed: a bound "<x" where it is below the refits' resolution."""
    if not math.isfinite(std):
        return "n/a"
    if name == LATENCY:
        return f"{std:.2g}"
    resolution = BOOTSTRAP_STEP * abs(value)
    return f"<{resolution:.2g}" if std < resolution else f"{std:.3g}"


def curvature_text(value: float, relative: float) -> str:
    if math.isnan(relative):
        return "n/a"
    return "inf" if math.isinf(relative) else f"{relative * abs(value):.3g}"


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
    fitted, error_after = cma_fit(
        objective,
        space,
        start=start,
        budget=budget,
        sigma=2.5,
        seed=seed,
        restarts=restarts,
        progress=Progress("fit", budget, stream=stream, quiet=quiet),
    )
    if latency_budget is None:
        latency_budget = int(LATENCY_PROFILE_SHARE * budget)
    fitted, error_after, latency_errors = latency_profile(
        objective,
        names,
        start,
        fitted,
        error_after,
        budget=latency_budget,
        max_latency=max_latency,
        seed=seed,
        progress=lambda tick: Progress(f"latency {tick}", latency_budget, stream=stream, quiet=quiet),
    )
    refine_budget = resolved_refine_budget(budget, refine_budget)
    profiled_error = error_after
    fitted, error_after, refined = refine(
        objective,
        names,
        fitted,
        error_after,
        budget=refine_budget,
        max_latency=max_latency,
        seed=seed,
        progress=lambda k: Progress(f"refine {k}", min(REFINE_ROUND, refine_budget), stream=stream, quiet=quiet),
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
                progress=Progress(f"bootstrap {b + 1}/{bootstrap}", bootstrap_budget, stream=stream, quiet=quiet),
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
