"""``reality_bench --slice``: the fit's objective along one parameter, the others at the hidden
values, as a table and a plot. Part of :mod:`tracking.twin.reality_bench`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from shared_cpg import Robot
from sim.physics.robot_physics import NAMES, PhysicalParameters
from sim.reality.calibrate import (
    LATENCY,
    WINDOW_S,
)
from tracking.twin.reality_runs import HIDDEN, ROBOTS, robot_file  # noqa: F401


def parse_slice(text: str) -> tuple[str, tuple[float, ...]] | str:
    """``NAME=V1,V2,...`` as (name, values), or a one-line problem."""
    from sim.physics.robot_physics import RANGES

    name, sep, values = text.partition("=")
    if not sep or name not in NAMES:
        return f"expected NAME=V1,V2,... with NAME one of {', '.join(NAMES)}, got {text!r}"
    try:
        numbers = tuple(float(v) for v in values.split(","))
    except ValueError:
        return f"expected comma-separated numbers after {name}=, got {values!r}"
    lo, hi = RANGES[name]
    bad = [v for v in numbers if not lo <= v <= hi or (name == LATENCY and v != int(v))]
    if bad:
        whole = " whole" if name == LATENCY else ""
        return f"{name}: expected{whole} values in [{lo:g}, {hi:g}], got {bad[0]:g}"
    return name, tuple(int(v) if name == LATENCY else v for v in numbers)


def slice_objective(
    robots: Sequence[Robot],
    runs_dir: Path,
    name: str,
    values: Sequence[float],
    *,
    hidden: PhysicalParameters = HIDDEN,
    align: str = "none",
    window_s: float | None = WINDOW_S,
    executor=None,
    out: Path | None = None,
) -> list[str]:
    """The fit's objective (:class:`sim.reality.calibrate.Objective`) on the runs in ``runs_dir`` at each
    of ``values`` of ``name``, the other parameters at the hidden ones: how sharply, and where, the
    runs hold that parameter. With ``out``: ``out.txt`` (the table), ``out.png`` (the curve, the
    hidden value marked) and ``out.jsonl`` (the evaluations, replayed when run again)."""
    from sim.reality.calibrate import ALIGNMENTS, Objective, run_groups

    groups = run_groups(robots, [runs_dir], ("flat",))
    store = None if out is None else out.with_suffix(".jsonl")
    objective = Objective(groups, shifts_s=ALIGNMENTS[align], window_s=window_s, executor=executor, store=store)
    sets = [replace(hidden, **{name: v}) for v in values]
    errors = objective(sets)
    per_group = objective.run_errors(sets)
    best = int(np.argmin(errors))
    runs = ", ".join(f"{g.robot.id} {len(g.runs)}" for g in groups)
    lines = [
        f"the objective along {name} on the runs in {runs_dir} ({runs} runs), the others at the hidden values; "
        f"hidden {name} {getattr(hidden, name):g}",
        f"{name:>24}{'objective (mm)':>16}" + "".join(f"{g.robot.id:>10}" for g in groups),
    ]
    for v, e, pg in zip(values, errors, per_group, strict=True):
        mark = "  <- lowest" if v == values[best] else ""
        lines.append(f"{v:>24g}{1000 * e:>16.4f}" + "".join(f"{1000 * float(np.mean(x)):>10.4f}" for x in pg) + mark)
    if out is not None:
        from shared_cpg.files import write_text_atomic

        write_text_atomic(out.with_suffix(".txt"), "\n".join(lines) + "\n")
        _slice_plot(out.with_suffix(".png"), name, values, errors, per_group, groups, getattr(hidden, name))
    return lines


def _slice_plot(path: Path, name, values, errors, per_group, groups, hidden_value) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from shared_cpg.files import write_bytes_atomic
    from sim.reality.gap import figure_png

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for k, g in enumerate(groups):
        ax.plot(values, [1000 * float(np.mean(pg[k])) for pg in per_group], "o-", lw=1, ms=3, alpha=0.6,
                label=g.robot.id)  # fmt: skip
    ax.plot(values, [1000 * e for e in errors], "ko-", lw=2, ms=4, label="objective (mean of the robots)")
    ax.axvline(hidden_value, color="tab:red", ls="--", label=f"hidden {hidden_value:g}")
    ax.set_xlabel(name)
    ax.set_ylabel("trajectory error (mm)")
    ax.set_title(f"the fit's objective along {name}, the others at the hidden values", fontsize=9)
    ax.legend(fontsize=8)
    write_bytes_atomic(path, figure_png(fig))


#: The settings that decide which runs are recorded: a resumed ``--out`` must have been started with them.
