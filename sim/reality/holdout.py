"""Leave-one-robot-out: does the fitted physics help a robot it was not fitted on?

A fit explains the runs it saw; whether it explains a robot it did not see is the question a lab
has before it evolves new robots in the calibrated simulator. For each robot in turn the fit is
repeated on the other robots alone (the same settings), and that robot's runs are simulated
under the starting physics and under the physics fitted without it: its trajectory error and its
fitness gap (``sim.gap``'s: simulated fitness minus the mean of its runs). A robot whose
trajectory error rises, or whose fitness gap grows, is *made worse*: the difference between the simulator and reality that the fit
absorbed for the other robots is not the one this robot meets, so the file should not be trusted
for robots like it (``sim.calibrate`` warns, or with ``--if-worse keep-start`` writes the
starting physics instead).

The check needs two robots or more; it costs one fit per robot on top of the fit on all of them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from sim.physics.robot_physics import PhysicalParameters
from sim.reality.objective import CalibrationError, Objective, RunGroup


@dataclass(frozen=True)
class HeldOut:
    """One robot's check: its trajectory error (mean over its terrains' runs, m) and its fitness
    gap (summed in absolute value over its terrains) under the starting physics and under the
    physics fitted on the other robots."""

    robot_id: str
    fitted_on: tuple[str, ...]
    parameters: PhysicalParameters
    error_start_m: float
    error_fitted_m: float
    gap_start: float = 0.0
    gap_fitted: float = 0.0

    @property
    def change(self) -> float:
        """Relative change of the error (negative: better)."""
        return self.error_fitted_m / self.error_start_m - 1.0 if self.error_start_m > 0 else 0.0

    @property
    def worse(self) -> bool:
        """The trajectory or the fitness gap got worse."""
        return self.error_fitted_m > self.error_start_m or self.gap_fitted > self.gap_start


def robots_of(groups: Sequence[RunGroup]) -> list[str]:
    """The robot ids in the groups, in order of first appearance."""
    return list(dict.fromkeys(g.robot.id for g in groups))


def leave_one_robot_out(
    groups: Sequence[RunGroup],
    fit: Callable[[Sequence[RunGroup], str], PhysicalParameters],
    *,
    start: PhysicalParameters,
    objective: Callable[[Sequence[RunGroup]], Objective],
    terrain_seed: int = 0,
) -> list[HeldOut]:
    """For each robot: ``fit(the other robots' groups, the robot's id)``, then its own groups'
    error under ``start`` and under that fit (``objective(groups)`` makes the objective of the
    fit, with its alignment and window).

    Raises:
        CalibrationError: fewer than two robots.
    """
    robots = robots_of(groups)
    if len(robots) < 2:
        raise CalibrationError(
            f"--holdout: expected runs of two robots or more (one is held out while the others are fitted), "
            f"got {len(robots)}"
        )
    checks = []
    for robot in robots:
        held = [g for g in groups if g.robot.id == robot]
        rest = [g for g in groups if g.robot.id != robot]
        fitted = fit(rest, robot)
        before, after = objective(held).run_errors([start, fitted])
        checks.append(
            HeldOut(
                robot,
                tuple(robots_of(rest)),
                fitted,
                float(np.mean([e.mean() for e in before])),
                float(np.mean([e.mean() for e in after])),
                _abs_gap(held, start, terrain_seed),
                _abs_gap(held, fitted, terrain_seed),
            )
        )
    return checks


def _abs_gap(groups: Sequence[RunGroup], parameters: PhysicalParameters, terrain_seed: int) -> float:
    """The groups' fitness gaps under ``parameters``, summed in absolute value (``sim.gap``)."""
    from sim.physics.robot_physics import settings_with
    from sim.reality.gap import compare

    settings = settings_with(parameters)
    return float(
        sum(abs(compare(g.robot, g.terrain, list(g.runs), seed=terrain_seed, physics=settings).gap) for g in groups)
    )


def holdout_lines(checks: Sequence[HeldOut]) -> list[str]:
    """The table ``sim.calibrate --holdout`` prints: each held-out robot's error before and after."""
    lines = [
        f"{'held-out robot':<18}{'fitted on':<28}{'error start':>12}{'fitted':>10}{'change':>9}"
        f"{'|gap| start':>13}{'fitted':>8}"
    ]
    for c in checks:
        mark = "  WORSE" if c.worse else ""
        lines.append(
            f"{c.robot_id:<18}{', '.join(c.fitted_on):<28}{1000 * c.error_start_m:>10.1f}mm"
            f"{1000 * c.error_fitted_m:>8.1f}mm{100 * c.change:>+8.1f}%{c.gap_start:>13.3f}{c.gap_fitted:>8.3f}{mark}"
        )
    worse = [c for c in checks if c.worse]
    better = len(checks) - len(worse)
    lines.append(
        f"held-out check: {better} of {len(checks)} robots closer to their runs with physics fitted without them"
    )
    return lines


def worse_warning(checks: Sequence[HeldOut]) -> str | None:
    """One line naming the robots the physics fitted without them made worse (None: none)."""
    worse = [c for c in checks if c.worse]
    if not worse:
        return None
    named = ", ".join(
        f"{c.robot_id} (trajectory error {1000 * c.error_start_m:.1f} -> {1000 * c.error_fitted_m:.1f} mm, "
        f"|fitness gap| {c.gap_start:.3f} -> {c.gap_fitted:.3f})"
        for c in worse
    )
    return (
        f"the physics fitted without them makes {len(worse)} held-out robot(s) worse: {named}; reality differs "
        "from the model in a way these parameters cannot express, so the file may mislead for robots like them "
        "(docs/calibration.md#held-out-robots)"
    )


def as_record(checks: Sequence[HeldOut]) -> list[dict]:
    """The check as the physics file's ``fit.holdout``."""
    return [
        {
            "robot_id": c.robot_id,
            "fitted_on": list(c.fitted_on),
            "trajectory_error_start_m": c.error_start_m,
            "trajectory_error_fitted_m": c.error_fitted_m,
            "fitness_gap_start": c.gap_start,
            "fitness_gap_fitted": c.gap_fitted,
            "worse": c.worse,
            "parameters": {
                "sliding_friction": c.parameters.sliding_friction,
                "servo_kp": c.parameters.servo_kp,
                "servo_kd": c.parameters.servo_kd,
                "servo_effort_nm": c.parameters.servo_effort_nm,
                "servo_speed_rad_s": c.parameters.servo_speed_rad_s,
                "control_latency_s": c.parameters.control_latency_s,
                "module_mass_scale": c.parameters.module_mass_scale,
            },
        }
        for c in checks
    ]
