"""The reality benchmark's held-out check: each robot judged by physics fitted without it.

With a reality outside the model (``reality_bench --reality outside``: every robot a build of
its own, :func:`tracking.twin.reality_runs.draw_builds`), a fit on all robots can only find a
compromise, and whether that compromise helps a robot it never saw is what a lab needs to know.
For each robot the fit is repeated on the others (the benchmark's settings), and that robot's
trajectory error and fitness gap are taken under the physics fitted without it
(:mod:`sim.reality.holdout`): the *held-out* gap cut, and which robots it makes worse (each
named by ``sim.calibrate --holdout``'s warning). Part of :mod:`tracking.twin.reality_bench`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from sim.physics.robot_physics import PhysicalParameters, settings_with


@dataclass(frozen=True)
class HeldOutCheck:
    """Per robot: the leave-one-robot-out check and the fitness gap under its fold's physics."""

    checks: tuple  # sim.reality.holdout.HeldOut per robot
    after: tuple  # sim.reality.gap.GapEntry per robot group, under the physics fitted without its robot
    gap_cut: float | None  # 1 - sum|gap after| / sum|gap before| over the held-out robots


def held_out(
    groups: Sequence,
    before: Sequence,
    fold_fit: dict,
    *,
    align: str,
    window_s: float | None,
    executor=None,
    say: Callable[[str], None] | None = None,
    store: Path | None = None,
) -> HeldOutCheck:
    """Run :func:`sim.reality.holdout.leave_one_robot_out`, each fold a
    :func:`sim.reality.calibrate.calibrate` with ``fold_fit`` (its keyword arguments) from the
    default physics, and compare each group's fitness gap under its fold's physics with
    ``before`` (its gap under the default). With ``store`` (the main fit's evaluation store),
    each fold keeps its evaluations beside it (``...-without-<robot>.jsonl``), so an interrupted
    check replays them."""
    from sim.reality.calibrate import ALIGNMENTS, Objective, calibrate
    from sim.reality.gap import compare, gap_cut
    from sim.reality.holdout import leave_one_robot_out

    def fit(rest: Sequence, robot: str) -> PhysicalParameters:
        if say is not None:
            say(f"tracking.twin.reality_bench: held-out check: fitting without {robot}")
        fold_store = None if store is None else store.with_name(f"{store.stem}-without-{robot}.jsonl")
        return calibrate(
            rest, align=align, window_s=window_s, executor=executor, quiet=True, store=fold_store, **fold_fit
        ).fitted

    def objective(held: Sequence):
        return Objective(held, shifts_s=ALIGNMENTS[align], window_s=window_s, executor=executor)

    checks = leave_one_robot_out(groups, fit, start=PhysicalParameters(), objective=objective)
    fold = {c.robot_id: c.parameters for c in checks}
    after = tuple(compare(g.robot, g.terrain, list(g.runs), physics=settings_with(fold[g.robot.id])) for g in groups)
    return HeldOutCheck(tuple(checks), after, gap_cut(list(before), list(after)))


def held_out_lines(check: HeldOutCheck, before: Sequence) -> list[str]:
    """The report's held-out section: the errors, the gaps, the held-out gap cut and the warning."""
    from sim.reality.holdout import holdout_lines, worse_warning

    lines = ["held-out check (each robot under the physics fitted on the other robots):"]
    lines += holdout_lines(check.checks)
    lines.append(f"{'robot':<10}{'real mean':>10}{'gap before':>11}{'gap held-out':>13}")
    for b, a in zip(before, check.after, strict=True):
        lines.append(f"{b.robot_id:<10}{b.real_mean:>10.3f}{b.gap:>+11.3f}{a.gap:>+13.3f}")
    cut = "n/a" if check.gap_cut is None else f"{100 * check.gap_cut:.0f} %"
    lines.append(f"fitness gap removed on held-out robots (1 - sum|gap held-out| / sum|gap before|): {cut}")
    warning = worse_warning(check.checks)
    lines.append(f"warning: {warning}" if warning else "no held-out robot made worse")
    return lines
