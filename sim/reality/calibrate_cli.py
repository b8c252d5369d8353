"""``python -m sim.calibrate``'s command line: options, inputs, the fit, the held-out check
(``--holdout``, :mod:`sim.reality.holdout`) and the physics file (docs/calibration.md)."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from shared_cpg import RobotFileError, load_robot
from shared_cpg.cli import OneLineParser, integer, number, seed, workers
from sim.physics.robot_physics import FITTED, NAMES, PhysicalParameters, PhysicsFileError, load_physics, save_physics
from sim.reality.calibrate import Calibration, calibrate
from sim.reality.fit_report import physics_file, report_lines
from sim.reality.gap import TERRAINS, GapInputError
from sim.reality.objective import ALIGNMENTS, WINDOW_S, CalibrationError, Objective, RunGroup, run_groups
from sim.reality.search import LATENCY_PROFILE_SHARE, REFINE_ROUND, REFINE_SHARE, STALL_IMPROVEMENT


def _parser() -> OneLineParser:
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
        default=",".join(FITTED),
        help=f"comma-separated parameters to fit (default: {','.join(FITTED)}; also module_mass_scale, better "
        "weighed than fitted); the others keep --start's values",
    )
    parser.add_argument(
        "--budget", type=integer(0, 100000), default=240, help="parameter sets the fit may simulate (default 240)"
    )
    _add_budget_options(parser)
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
    parser.add_argument(
        "--holdout",
        action="store_true",
        help="leave-one-robot-out check: fit again without each robot and report whether its runs get closer "
        "(costs one fit per robot; needs two robots or more)",
    )
    parser.add_argument(
        "--if-worse",
        choices=("warn", "keep-start"),
        default="warn",
        help="with --holdout, when the physics fitted without a robot makes that robot worse: warn (default), or "
        "write the starting physics instead of the fit (keep-start)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def _add_budget_options(parser: OneLineParser) -> None:
    """The stages' budgets beside ``--budget``: the latency profile, the refinement, the bootstrap."""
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


def _inputs(args) -> tuple[tuple[str, ...], PhysicalParameters, list[RunGroup]]:
    """The parameters to fit, the starting physics and the run groups (raises the one-line errors)."""
    names = tuple(n.strip() for n in args.fit.split(",") if n.strip())
    unknown = [n for n in names if n not in NAMES]
    out = Path(args.out)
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
    if args.holdout:
        robots_with_runs = len({g.robot.id for g in groups})
        if robots_with_runs < 2:
            raise CalibrationError(
                f"--holdout: expected runs of two robots or more (one is held out while the others are fitted), "
                f"got {robots_with_runs}"
            )
    return names, start, groups


def _settings(args) -> dict[str, Any]:
    """The fit's settings as the physics file records them."""
    return {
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


def _fit(args, groups, names, start, executor, *, quiet: bool) -> Calibration:
    """:func:`calibrate` with the command's options."""
    return calibrate(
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
        quiet=quiet,
    )


def _holdout(args, groups, names, start, executor) -> list:
    """The leave-one-robot-out check (:mod:`sim.reality.holdout`) with the same settings, less the
    bootstrap (a fold's uncertainty is not used: only where its fit lands)."""
    from argparse import Namespace

    from sim.reality.holdout import leave_one_robot_out, robots_of

    fold_args = Namespace(**{**vars(args), "bootstrap": 0})

    total = len(robots_of(groups))
    done: list[str] = []

    def fit(rest, robot: str) -> PhysicalParameters:
        done.append(robot)
        if not args.quiet:
            print(
                f"sim.calibrate: held-out check {len(done)}/{total}: fitting on {', '.join(robots_of(rest))} "
                f"without {robot}",
                file=sys.stderr,
                flush=True,
            )
        return _fit(fold_args, rest, names, start, executor, quiet=args.quiet).fitted

    def objective(held) -> Objective:
        return Objective(
            held, seed=args.seed, executor=executor, shifts_s=ALIGNMENTS[args.align], window_s=args.window or None
        )

    return leave_one_robot_out(groups, fit, start=start, objective=objective, terrain_seed=args.seed)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        names, start, groups = _inputs(args)
    except (RobotFileError, GapInputError, PhysicsFileError, CalibrationError) as error:
        print(f"sim.calibrate: {error}", file=sys.stderr)
        return 2
    from contextlib import ExitStack

    from sim.physics.parallel import process_pool
    from sim.reality.holdout import as_record, holdout_lines, worse_warning

    with ExitStack() as stack:
        executor = stack.enter_context(process_pool(args.workers)) if args.workers > 1 else None
        result = _fit(args, groups, names, start, executor, quiet=args.quiet)
        checks = _holdout(args, groups, names, start, executor) if args.holdout else []
    physics = physics_file(result, groups, settings=_settings(args))
    warning = worse_warning(checks)
    if checks:
        kept = warning is not None and args.if_worse == "keep-start"
        physics = replace(physics, fit={**physics.fit, "holdout": as_record(checks), "kept_start": kept})
        if kept:
            physics = replace(physics, parameters=start, uncertainty=None, identified=dict.fromkeys(names, False))
    save_physics(physics, args.out)
    for line in report_lines(result) + (holdout_lines(checks) if checks else []):
        print(line)
    if warning is not None:
        print(f"sim.calibrate: warning: {warning}", file=sys.stderr)
        if args.if_worse == "keep-start":
            print("sim.calibrate: --if-worse keep-start: wrote the starting physics, not the fit", file=sys.stderr)
    print(f"sim.calibrate: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
