"""The calibration's objective: the trajectory error of a parameter set over tracked runs.

:class:`Objective` simulates each robot under each parameter set and compares the paths with
the tracked ones (windowed, at the best start offset); it keeps every result in a store so a fit
started again replays what it simulated. Every set is rounded to :data:`SIGNIFICANT_DIGITS`
before it is simulated (:func:`snapped`): the fit takes the same path on any machine.
:class:`Space` maps the search coordinates to parameters. Part of :mod:`sim.reality.calibrate`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from shared_cpg import Robot
from sim.physics.robot_physics import PhysicalParameters, settings_with
from sim.reality.gap import GapInputError, RealRun, find_real_runs
from sim.reality.trajectory_error import aligned_position_error, windowed_position_error

#: Where the fit searches (log scale for the continuous parameters): a factor 3-5 either side of
#: the SPEC 1 defaults, inside the physics file's accepted ranges.
SEARCH: dict[str, tuple[float, float]] = {
    "sliding_friction": (0.2, 2.0),
    "servo_kp": (1.0, 25.0),
    "servo_kd": (0.005, 0.5),
    "servo_effort_nm": (0.2, 3.0),
    "servo_speed_rad_s": (1.5, 20.0),
    "module_mass_scale": (0.5, 2.0),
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
#: A 25 % move must raise the objective by at least this fraction: a parameter the objective
#: barely sees can be moved by any small error of the model's structure, which no run-to-run
#: The profile probe (practical identifiability, Raue et al. 2009): at each 25 % move of a
#: continuous parameter the other continuous parameters are refitted by this many rounds of the
#: coordinate polish, so a parameter that trades off against others is judged by how far the
#: Confidence of the interval that must lie inside :data:`SEARCH` (two-sided, Student t with the
#: Welch-Satterthwaite degrees of freedom of the runs' noise), and of the latency's test against
#: Step of a bootstrap refit, relative to each parameter's value: a local search from the
#: optimum (a short CMA-ES, or a grid of this spacing for a single parameter). A spread below
#: A CMA-ES run whose best error improved by less than this fraction in this many generations
#: has stalled (in a local minimum of the rough objective): it is restarted with twice the
#: The latency profile (:func:`latency_profile`): after the joint fit, the continuous parameters
#: are fitted again from the start at every other tick, each with this share of ``budget``
#: (``--latency-budget``). The latency trades off against the servo damping (one tick less and a
#: much stiffer, more damped servo follow nearly the same path), and a joint CMA-ES that settles
#: on a tick early cannot leave its basin: the sweep over ticks at its optimum holds the damping
#: The refinement after the latency profile (:func:`refine`): CMA-ES started again from the best
#: point with this step (the search coordinates span 0-10; the first fit starts with 2.5), in
#: rounds of :data:`REFINE_ROUND` parameter sets, :data:`REFINE_SHARE` x ``--budget`` in all by
#: default, until a round improves the error by less than :data:`STALL_IMPROVEMENT`. The fits
#: above stop in the objective's valleys (friction against torque, gain against damping) short
#: of their floor; a fresh, narrower run from the point they reached goes on down the valley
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
