"""The calibration's search: CMA-ES with restarts, the latency profile, the refinement, the
coordinate polish and the bootstrap's local refits, on an :class:`~sim.reality.objective.Objective`.
Part of :mod:`sim.reality.calibrate`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from sim.physics.robot_physics import PhysicalParameters
from sim.reality.objective import LATENCY, SEARCH, Objective, Space, _canonical

#: it is not resolved and is reported as a bound, "< step x value".
BOOTSTRAP_STEP = 0.03
#: population (IPOP), if the budget leaves at least two stall periods for the new run.
STALL_GENERATIONS = 8
STALL_IMPROVEMENT = 0.01
#: that suits its tick (docs/physics.md, "The seed-7 replicate").
LATENCY_PROFILE_SHARE = 0.5

#: (docs/physics.md: three fits of the success-rate study and seed 7's no-video fit).
REFINE_SIGMA = 1.0
REFINE_ROUND = 200
REFINE_SHARE = 2.0


class WholeFit:
    """The whole fit's clock: the parameter sets planned over every stage, the ones simulated so
    far (``simulated()``), and the ETA of what is left at the rate so far."""

    def __init__(self, planned: int, simulated: Callable[[], int]):
        self.planned, self.simulated, self.started = planned, simulated, time.monotonic()

    def text(self) -> str:
        done = self.simulated()
        planned = max(self.planned, done)  # an estimate: the probes' and polish's share varies
        elapsed = time.monotonic() - self.started
        rate = done / elapsed if elapsed > 0 and done else 0.0
        eta = (planned - done) / rate if rate > 0 else float("nan")
        return f"; whole fit {done}/~{planned} sets, ETA {_duration(eta)}"


class Progress:
    """One line per CMA-ES iteration on stderr: what, evaluations, rate, ETA, best so far (and
    the whole fit's ETA, given a :class:`WholeFit`)."""

    def __init__(self, what: str, budget: int, *, stream=None, quiet: bool = False, whole: WholeFit | None = None):
        self.what, self.budget, self.stream, self.quiet = what, budget, stream or sys.stderr, quiet
        self.started = time.monotonic()
        self.whole = whole

    def __call__(self, done: int, best_error: float, best: PhysicalParameters, names: Sequence[str]) -> None:
        if self.quiet:
            return
        elapsed = time.monotonic() - self.started
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.budget - done) / rate if rate > 0 else float("nan")
        values = ", ".join(f"{n} {_fmt(getattr(best, n))}" for n in names)
        self.stream.write(
            f"sim.calibrate: {self.what}: {done}/{self.budget} parameter sets, {rate:.2f}/s, "
            f"ETA {_duration(eta)}, best error {best_error * 1000:.1f} mm ({values})"
            f"{self.whole.text() if self.whole is not None else ''}\n"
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
