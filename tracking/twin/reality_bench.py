"""``python -m tracking.twin.reality_bench``: calibration validated without hardware.

A *reality* whose physics differs from the simulator's defaults in ways only this module knows
(:data:`HIDDEN`: a more slippery floor, weaker and slower servos, two ticks of control latency;
each run varies a little more, :data:`RUN_VARIATION`, as batteries and floors do) produces
tracked runs through the real tracking code: every run is simulated with the hidden physics,
rendered as the overhead camera's video by the digital twin (:mod:`tracking.twin`: lens
distortion, noise, blur, uneven light, the robot started at a random place and heading), its
floor calibrated from the video (:mod:`tracking.floor_calibration`) and tracked by
:func:`tracking.track.track_source` into ``tracking.track``'s files. Then
:func:`sim.reality.calibrate.calibrate` fits the parameters from those files alone, and
:mod:`sim.gap` compares the fitness gap before and after.

It prints the hidden against the recovered parameters with the tolerances of
:data:`TOLERANCES`, the trajectory errors and the fitness gap per robot, and the share of the
gap calibration removes (the issue asks for at least 70 %), and the verdict of the criterion of
docs/physics.md (:func:`criterion`). ``--seed`` draws another reality of the same hidden physics
(every run's variation, start and camera noise): an independent replicate. The full run (three example robots,
ten 24 s runs each, 1280 x 720 at 30 fps) costs over an hour of CPU (docs/physics.md, "What the
video benchmark costs"): run it niced in the background with ``--out`` in a folder you can
commit, and ``--resume`` where it stopped (finished runs are kept as small files, without the
videos; each fit's evaluations are stored as they are made and replayed). ``--quick`` is the
small version the tests use. ``--no-video`` writes the same runs straight from the simulation
(no video, no tracker) and fits those: a diagnostic of the fit alone, minutes instead of hours.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from shared_cpg import Robot, load_robot
from shared_cpg.cli import OneLineParser, integer, number, output_folder, seed, workers
from shared_cpg.protocol import PHYSICAL_PROTOCOL
from sim.physics.robot_physics import FITTED, NAMES, PhysicalParameters, settings_with
from sim.reality.calibrate import (
    CONFIDENCE,
    WINDOW_S,
    bounded,
    curvature_text,
    interval_text,
    resolved_refine_budget,
    search_lines,
    too_few_runs,
    uncertainty_text,
)
from tracking.twin.reality_runs import (  # noqa: F401  (re-exported: the benchmark's public names)
    HIDDEN,
    LEAD_IN_S,
    MIN_GAP_CUT,
    OUTSIDE_MASS_SCALE,
    OUTSIDE_SERVO_STRENGTH,
    ROBOTS,
    ROOT,
    RUN_VARIATION,
    STAGES,
    TOLERANCES,
    Build,
    draw_builds,
    reality_settings,
    record_runs,
    robot_file,
    simulate_runs,
)
from tracking.twin.reality_slice import parse_slice, slice_objective  # noqa: F401


@dataclass(frozen=True)
class Validation:
    """What the benchmark measured."""

    calibration: object  # sim.reality.calibrate.Calibration
    within: dict[str, bool | None]  # None: not held to a tolerance (not identified)
    before: list  # sim.reality.gap.GapEntry per robot, default physics
    after: list  # the same with the fitted physics
    gap_cut: float | None
    hidden_error_m: float = float("nan")  # the objective at the hidden physics
    hidden: list = ()  # sim.reality.gap.GapEntry per robot with the hidden physics (no run variation)
    hidden_gap_cut: float | None = None  # what the hidden physics itself would remove
    covered: dict = None  # per identified parameter: the hidden value inside its 95 % interval
    resolved: dict = None  # per identified parameter: its 95 % interval within the tolerance
    held_out: object = None  # tracking.twin.reality_holdout.HeldOutCheck (--reality outside)


def validate(
    robots: Sequence[Robot],
    runs_dir: Path,
    *,
    hidden: PhysicalParameters = HIDDEN,
    names: Sequence[str] = FITTED,
    budget: int = 240,
    bootstrap: int = 8,
    bootstrap_budget: int = 60,
    max_latency: int = 4,
    refine_budget: int | None = None,
    executor=None,
    align: str = "motion",
    window_s: float | None = WINDOW_S,
    quiet: bool = False,
    store: Path | None = None,
    builds: dict | None = None,
) -> Validation:
    """Calibrate from the tracked runs in ``runs_dir`` and compare with the hidden physics.
    ``store``: the fit's evaluation store (:class:`sim.reality.calibrate.Objective`): a fit interrupted
    and started again replays what it had simulated. ``builds`` (a reality outside the model,
    :func:`tracking.twin.reality_runs.draw_builds`): each robot's build, which the hidden physics
    alone does not express; the held-out check runs too (:mod:`tracking.twin.reality_holdout`)."""
    from sim.reality.calibrate import ALIGNMENTS, Objective, calibrate, run_groups
    from sim.reality.gap import compare, gap_cut

    groups = run_groups(robots, [runs_dir], ("flat",))
    c = calibrate(
        groups,
        names=names,
        budget=budget,
        bootstrap=bootstrap,
        bootstrap_budget=bootstrap_budget,
        max_latency=max_latency,
        refine_budget=refine_budget,
        executor=executor,
        align=align,
        window_s=window_s,
        quiet=quiet,
        store=store,
    )
    # what the hidden physics itself scores on the same objective: a fit that stops above it has
    # not found the optimum; one below it fits these runs' scatter
    hidden_error = (
        Objective(groups, shifts_s=ALIGNMENTS[align], window_s=window_s, executor=executor, store=store)([hidden])[0]
        if builds is None
        else math.nan  # the truth is each robot's build: no parameter set of the fit is it
    )
    within: dict[str, bool | None] = {}
    bound = bounded(c)
    for name in c.names:
        true, got = getattr(hidden, name), getattr(c.fitted, name)
        if not bound[name]:
            within[name] = None
        elif name == "control_latency_ticks":
            within[name] = abs(got - true) <= TOLERANCES[name]
        else:
            within[name] = abs(got - true) <= TOLERANCES[name] * abs(true)
    covered, resolved = coverage(c, hidden)
    before = [compare(g.robot, g.terrain, list(g.runs)) for g in groups]
    fitted = settings_with(c.fitted)
    after = [compare(g.robot, g.terrain, list(g.runs), physics=fitted) for g in groups]
    # the gap left with the true physics: the part of the gap the run-to-run variation makes
    # (the mean of runs that vary is not the run of the mean physics), which no fit can remove
    truth = [compare(g.robot, g.terrain, list(g.runs), physics=reality_settings(hidden, builds, g.robot.id))
             for g in groups]  # fmt: skip
    check = None
    if builds is not None:
        from tracking.twin.reality_holdout import held_out

        fold_fit = dict(names=names, budget=budget, bootstrap=0, max_latency=max_latency, refine_budget=refine_budget)
        check = held_out(groups, before, fold_fit, align=align, window_s=window_s, executor=executor,
                         say=None if quiet else _say, store=store)  # fmt: skip
    return Validation(
        c, within, before, after, gap_cut(before, after), hidden_error, truth, gap_cut(before, truth), covered, resolved,
        check,
    )  # fmt: skip


def coverage(c, hidden: PhysicalParameters = HIDDEN) -> tuple[dict[str, bool | None], dict[str, bool | None]]:
    """Per fitted parameter the fit reports identified: whether its :data:`sim.reality.calibrate.CONFIDENCE`
    interval covers the hidden value (the latency: whether the single tick it pins is the hidden
    one), and whether that interval lies within :data:`TOLERANCES` of the fitted value; None
    where not identified."""
    covered: dict[str, bool | None] = {}
    resolved: dict[str, bool | None] = {}
    bound = bounded(c)
    for name in c.names:
        true, got = getattr(hidden, name), getattr(c.fitted, name)
        if not bound[name]:
            covered[name] = resolved[name] = None
        elif name == "control_latency_ticks":
            covered[name], resolved[name] = got == true, True
        else:
            lo, hi = (c.interval or {})[name]
            covered[name] = bool(lo <= true <= hi)
            resolved[name] = bool(max(hi / got - 1.0, 1.0 - lo / got) <= TOLERANCES[name])
    return covered, resolved


#: The parameters the criterion holds to their tolerances only where the fit reports them identified.
CONDITIONAL = ("servo_kp", "servo_kd")


def criterion(v: Validation) -> tuple[bool, list[str]]:
    """The benchmark's verdict by the criterion of docs/physics.md (amended for kp and kd on
    23 December 2026, before the seed-7 replicate): (met, what fails, one phrase each).

    Every fitted parameter but kp and kd must be reported identified, within :data:`TOLERANCES`,
    with a 95 % interval that covers the hidden value. kp and kd, where reported identified: the
    interval covers the hidden value, and the estimate is within the tolerance or the interval is
    wider than it (the tool says itself that the runs do not hold the value that tightly); not
    identified, they are a finding, not a failure. The fitness gap is cut by :data:`MIN_GAP_CUT`."""
    failures = []
    bound = bounded(v.calibration)
    for name in v.calibration.names:
        identified, within = bound[name], v.within[name]
        covered = (v.covered or {}).get(name)
        resolved = (v.resolved or {}).get(name)
        if not identified:
            if name not in CONDITIONAL:
                failures.append(f"{name} not identified")
            continue
        if not covered:
            failures.append(f"{name}'s interval misses the hidden value")
        if not within and (name not in CONDITIONAL or resolved):
            failures.append(f"{name} outside its tolerance")
    if v.gap_cut is None or v.gap_cut < MIN_GAP_CUT:
        cut = "n/a" if v.gap_cut is None else f"{100 * v.gap_cut:.0f} %"
        failures.append(f"gap cut {cut} < {100 * MIN_GAP_CUT:.0f} %")
    return not failures, failures


def report(v: Validation, hidden: PhysicalParameters = HIDDEN) -> list[str]:
    c = v.calibration
    lines = [
        f"{'parameter':<24}{'default':>9}{'hidden':>9}{'recovered':>11}{'+- boot':>9}{'+- curv':>9}"
        f"{f'{100 * CONFIDENCE:.0f} % interval':>16}{'tolerance':>11}  verdict",
    ]
    default = PhysicalParameters()
    for name in (n for n in NAMES if n in FITTED or n in c.names):
        d, h, got = getattr(default, name), getattr(hidden, name), getattr(c.fitted, name)
        if name not in c.names:
            lines.append(f"{name:<24}{d:>9.4g}{h:>9.4g}{'not fitted':>11}")
            continue
        tol = f"{TOLERANCES[name]} tick" if name == "control_latency_ticks" else f"{100 * TOLERANCES[name]:.0f} %"
        verdict = {
            True: "within",
            False: "OUTSIDE",
            None: "not identified (" + c.notes.get(name, "").removeprefix("not identified: ") + ")",
        }[v.within[name]]
        if v.covered and v.covered.get(name) is not None:
            verdict += ", interval " + ("covers" if v.covered[name] else "MISSES") + " the hidden value"
            verdict += "" if v.resolved[name] else ", wider than the tolerance"
        boot = uncertainty_text(name, got, (c.bootstrap_std or {}).get(name, math.nan))
        curv = curvature_text(got, (c.curvature or {}).get(name, math.nan))
        span = "" if name == "control_latency_ticks" else interval_text(*(c.interval or {}).get(name, (math.nan,) * 2))
        lines.append(f"{name:<24}{d:>9.4g}{h:>9.4g}{got:>11.4g}{boot:>9}{curv:>9} {span:>15}{tol:>11}  {verdict}")
    what = "whole runs" if c.window_s is None else f"displacements in {c.window_s:g} s windows"
    lines.append(
        f"trajectory error (mean distance at the 5 Hz samples, {what}): {1000 * c.error_before_m:.1f} mm with the "
        f"default physics, {1000 * c.error_after_m:.1f} mm calibrated, {1000 * v.hidden_error_m:.1f} mm with the "
        "hidden physics"
    )
    lines += search_lines(c)
    if c.runs_per_robot is not None and (why := too_few_runs(c.runs_per_robot)):
        lines.append(
            f"the verdicts judge whether the runs bound each parameter; sim.calibrate calls nothing identified: {why}"
        )
    lines.append(
        f"{'robot':<10}{'real mean':>10}{'sim before':>11}{'gap before':>11}{'sim after':>10}{'gap after':>10}"
        f"{'final err before/after (m)':>28}{'DTW before/after (m)':>24}"
    )
    for b, a in zip(v.before, v.after, strict=True):
        eb, ea = b.trajectory_error, a.trajectory_error
        lines.append(
            f"{b.robot_id:<10}{b.real_mean:>10.3f}{b.sim_fitness:>11.3f}{b.gap:>+11.3f}{a.sim_fitness:>10.3f}{a.gap:>+10.3f}"
            f"{eb['final_m']:>17.3f} / {ea['final_m']:.3f}{eb['dtw_m']:>15.3f} / {ea['dtw_m']:.3f}"
        )
    cut = "n/a" if v.gap_cut is None else f"{100 * v.gap_cut:.0f} %"
    lines.append(
        f"fitness gap removed by calibration (1 - sum|gap after| / sum|gap before|): {cut} (target {100 * MIN_GAP_CUT:.0f} %)"
    )
    if v.hidden:
        truth = "n/a" if v.hidden_gap_cut is None else f"{100 * v.hidden_gap_cut:.0f} %"
        gaps = ", ".join(f"{e.robot_id} {e.gap:+.3f}" for e in v.hidden)
        lines.append(f"the hidden physics itself would remove {truth} (its gap: {gaps})")
    if v.held_out is not None:
        from tracking.twin.reality_holdout import held_out_lines

        lines += held_out_lines(v.held_out, v.before)
    met, failures = criterion(v)
    lines.append(
        "criterion (docs/physics.md, kp and kd as amended on 23 December 2026): "
        + ("met" if met else "NOT met: " + "; ".join(failures))
    )
    return lines


RECORDING = ("robots", "runs", "duration", "fps", "size", "no_video", "align", "seed")
MANIFEST = "reality.json"


def _manifest(args) -> dict:
    doc = {name: getattr(args, name) for name in RECORDING}
    doc["motion"] = not args.no_video and args.align != "none"
    doc["hidden"] = {n: getattr(HIDDEN, n) for n in FITTED}
    doc["run_variation"] = RUN_VARIATION
    if args.reality == "outside":  # recorded only then: older benchmarks' manifests stay as they were
        robots = [load_robot(robot_file(name)) for name in args.robots]
        doc["reality"] = "outside"
        doc["builds"] = {k: {"mass_scale": b.mass_scale, "servo_strength": list(b.servo_strength)}
                         for k, b in draw_builds(robots, args.seed).items()}  # fmt: skip
    return {"format": "reality-bench", "version": 1, **doc}


def _say(line: str) -> None:
    """Tell one progress line on stderr at once."""
    print(line, file=sys.stderr, flush=True)


def _parser() -> OneLineParser:
    """The command line: what to record, how to fit, where to keep it, and the reality's options."""
    parser = OneLineParser(prog="python -m tracking.twin.reality_bench", description=__doc__.split("\n\n")[1])
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS), help="example robots (default: %(default)s)")
    parser.add_argument("--runs", type=integer(1, 1000), default=10, help="tracked runs per robot (default 10)")
    parser.add_argument(
        "--duration",
        type=number(1.0, 600.0),
        default=PHYSICAL_PROTOCOL.duration_s,
        help=f"seconds per run (default {PHYSICAL_PROTOCOL.duration_s:g}, SPEC 9)",
    )
    parser.add_argument("--fps", type=number(1.0, 120.0), default=15.0, help="video frame rate (default 15)")
    parser.add_argument(
        "--budget", type=integer(1, 100000), default=240, help="parameter sets the fit may simulate (default 240)"
    )
    parser.add_argument("--bootstrap", type=integer(0, 1000), default=6, help="bootstrap refits (default 6)")
    parser.add_argument(
        "--bootstrap-budget", type=integer(1, 100000), default=50, help="parameter sets per refit (default 50)"
    )
    parser.add_argument(
        "--refine-budget",
        type=integer(0, 100000),
        help="parameter sets of the fit's refinement (sim.calibrate --refine-budget; default twice --budget; 0: "
        "none, as in the benchmarks committed before it, 23 December 2026)",
    )
    parser.add_argument("--workers", type=workers(), default=2, help="processes that film and simulate (default 2)")
    parser.add_argument(
        "--out",
        type=output_folder,
        help="keep everything here: the tracked runs (small files, no video), each fit's evaluations, physics "
        "file and report (default: a temp folder, removed at the end)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the benchmark in --out where it stopped: finished runs are kept, a fit replays the "
        "evaluations it stored (the settings that decide the runs must be the same)",
    )
    _add_reality_options(parser)
    return parser


def _add_reality_options(parser: OneLineParser) -> None:
    """Add the options of the videos, the fits' variants, the reality's seed, --slice and --quick."""
    parser.add_argument("--size", default="1280x720", help="video size WxH (default 1280x720)")
    parser.add_argument(
        "--align",
        choices=("both", "none", "motion"),
        default="both",
        help="which fits: the synchronised runs (none), the motion-started ones (motion), or both (default); "
        "with none, the motion-started runs are not tracked at all",
    )
    parser.add_argument(
        "--window",
        type=number(0.0, 600.0),
        default=WINDOW_S,
        help=f"seconds per window of the fit's objective; 0: whole runs (default {WINDOW_S:g})",
    )
    parser.add_argument(
        "--no-video",
        action="store_true",
        help="write the runs straight from the simulation (no video, no tracker) and fit them with --align none: "
        "a diagnostic of the fit alone",
    )
    parser.add_argument(
        "--seed",
        type=seed(),
        default=0,
        help="the reality's draws: each run's physics, start place and heading, and the camera's noise (default 0; "
        "another seed is an independent replicate of the benchmark)",
    )
    parser.add_argument(
        "--slice",
        metavar="NAME=V1,V2,...",
        help="instead of fitting: the fit's objective on the runs at each value of one parameter, the others at the "
        "hidden values (a diagnostic of how sharply the runs hold it); a table and a plot go to --out",
    )
    parser.add_argument(
        "--reality",
        choices=("model", "outside"),
        default="model",
        help="model: every robot's reality is the hidden physics (default); outside: each robot also a build of its "
        "own (module mass 1.0-1.4 x, each servo's torque 0.8-1.2 x), which one physics file cannot express, and the "
        "held-out check",
    )
    parser.add_argument("--quick", action="store_true", help="small: 2 robots, 3 runs of 8 s, small budget")


def _parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, tuple[int, ...], tuple | None]:
    """Parse the options and apply --quick and --no-video: (options, video size, the --slice asked for or None)."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        size = tuple(int(v) for v in args.size.lower().split("x"))
        if len(size) != 2:
            raise ValueError
    except ValueError:
        parser.error(f"--size: expected WxH like 1280x720, got {args.size!r}")
    if args.quick:
        args.robots, args.runs, args.duration, args.fps = ["spider", "gecko"], 3, 8.0, 15.0
        args.budget, args.bootstrap, args.bootstrap_budget = 160, 2, 24
    if args.no_video:
        args.align = "none"
    cut = None
    if args.slice is not None:
        cut = parse_slice(args.slice)
        if isinstance(cut, str):
            parser.error(f"--slice: {cut}")
    return args, size, cut


def _out_refusal(args: argparse.Namespace, manifest: dict) -> str | None:
    """Why --out cannot take this benchmark (one line), or None where it can."""
    import json

    if args.out is None:
        return None
    found = args.out / MANIFEST
    if found.exists():
        if not args.resume:
            return f"tracking.twin.reality_bench: --out {args.out}: holds a benchmark; pass --resume to continue it"
        if json.loads(found.read_text(encoding="utf-8")) != manifest:
            return (
                f"tracking.twin.reality_bench: {found}: recorded with other settings than these "
                f"({', '.join(RECORDING)}); resume with the same ones or choose another --out"
            )
    elif args.out.exists() and any(args.out.iterdir()):
        return f"tracking.twin.reality_bench: --out {args.out}: expected a new or empty folder, or a benchmark"
    return None


def _record_and_fit(
    args: argparse.Namespace,
    robots: list[Robot],
    out: Path,
    *,
    size: tuple[int, ...],
    cut: tuple | None,
    motion: bool,
    refine_budget: int,
) -> tuple[float, dict[str, Validation]]:
    """Record the runs, then slice or fit each wanted set: (the time recording ended, the fits by alignment)."""
    from sim.physics.parallel import process_pool

    validations = {}
    window = args.window or None
    with process_pool(args.workers) as pool:
        executor = pool if args.workers > 1 else None
        builds = draw_builds(robots, args.seed) if args.reality == "outside" else None
        if args.no_video:
            simulate_runs(
                robots, out / "simulated", runs=args.runs, duration_s=args.duration, seed=args.seed, builds=builds
            )
        else:
            record_runs(
                robots, out / "runs", runs=args.runs, duration_s=args.duration, fps=args.fps, executor=executor,
                image_size=size, synchronized=out / "synchronized", motion=motion, progress=_say,
                seed=args.seed, builds=builds,
            )  # fmt: skip
        recorded = time.perf_counter()
        fits = [("none", "simulated")] if args.no_video else [("none", "synchronized"), ("motion", "runs")]
        for align, folder in [f for f in fits if args.align in ("both", f[0])]:
            tag = f"{folder}-window{window or 0:g}"
            if cut is not None:
                _say(f"tracking.twin.reality_bench: the objective along {cut[0]} on the runs in {out / folder}")
                lines = slice_objective(robots, out / folder, *cut, align=align, window_s=window,
                                        executor=executor, out=out / f"slice-{tag}-{cut[0]}")  # fmt: skip
                print("\n".join(lines))
                continue
            validations[align] = _fit(
                args, robots, out, folder, align=align, window=window, tag=tag, executor=executor,
                refine_budget=refine_budget, builds=builds,
            )  # fmt: skip
    return recorded, validations


def _fit(
    args: argparse.Namespace,
    robots: list[Robot],
    out: Path,
    folder: str,
    *,
    align: str,
    window: float | None,
    tag: str,
    executor,
    refine_budget: int,
    builds: dict | None = None,
) -> Validation:
    """Fit the runs in ``out / folder`` and write the fitted physics file and the report beside them."""
    from shared_cpg.files import write_text_atomic
    from sim.physics.robot_physics import PhysicsFile, save_physics

    _say(f"tracking.twin.reality_bench: fitting the runs in {out / folder} (--align {align})")
    v = validate(
        robots, out / folder, budget=args.budget, bootstrap=args.bootstrap,
        bootstrap_budget=args.bootstrap_budget, refine_budget=refine_budget, executor=executor,
        align=align, window_s=window,
        store=out / f"evaluations-{tag}.jsonl", builds=builds,
    )  # fmt: skip
    c = v.calibration
    save_physics(
        PhysicsFile(
            c.fitted,
            {n: u for n, u in c.uncertainty.items() if math.isfinite(u)},
            dict(c.identified),
        ),
        out / f"physics-{folder}.json",
    )
    settings = (
        f"budget {args.budget}, refine budget {refine_budget}, {args.bootstrap} bootstrap refits of "
        f"{args.bootstrap_budget}"
    )
    write_text_atomic(out / f"report-{tag}.txt", f"--align {align}, {settings}\n" + "\n".join(report(v)) + "\n")
    return v


def _print_reports(
    args: argparse.Namespace,
    robots: list[Robot],
    validations: dict[str, Validation],
    *,
    refine_budget: int,
    record_s: float,
    fit_s: float,
) -> None:
    """Print what was recorded and fitted in how long, then each fit's report under its title."""
    print(
        f"tracking.twin.reality_bench: {len(robots)} robots x {args.runs} tracked runs of {args.duration:g} s "
        f"({'simulated, no video' if args.no_video else f'{args.fps:g} fps {args.size} twin videos'}) recorded in {record_s:.0f} s; fits (budget {args.budget}, "
        f"refine budget {refine_budget}, {args.bootstrap} bootstrap refits of {args.bootstrap_budget}) in {fit_s:.0f} s "
        f"on {args.workers} worker(s)"
    )
    titles = {
        "motion": "runs tracked from the first motion (tracking.track --start motion; sim.calibrate --align motion)",
        "none": "the same runs tracked from the controller's first tick (synchronised start; --align none)",
    }
    if args.no_video:
        titles["none"] = (
            "the runs written straight from the simulation (--no-video: no video, no tracker; --align none)"
        )
    for align, v in validations.items():
        print(f"\n== {titles[align]}: {v.calibration.evaluations} parameter sets simulated")
        for line in report(v):
            print(line)


def main(argv: list[str] | None = None) -> int:
    args, size, cut = _parse_args(argv)
    from shared_cpg.files import write_json_atomic

    manifest = _manifest(args)
    refine_budget = resolved_refine_budget(args.budget, args.refine_budget)
    refusal = _out_refusal(args, manifest)
    if refusal is not None:
        _say(refusal)
        return 2
    robots = [load_robot(robot_file(name)) for name in args.robots]
    out = args.out or Path(tempfile.mkdtemp(prefix="calibrate-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / MANIFEST, manifest)
    started = time.perf_counter()
    try:
        recorded, validations = _record_and_fit(
            args, robots, out, size=size, cut=cut, motion=manifest["motion"], refine_budget=refine_budget
        )
    finally:
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)
    if cut is not None:
        if args.out is not None:
            print(f"\ntables, plots and evaluations in {out}")
        return 0
    _print_reports(
        args, robots, validations, refine_budget=refine_budget, record_s=recorded - started,
        fit_s=time.perf_counter() - recorded,
    )  # fmt: skip
    if args.out is not None:
        print(f"\nruns, evaluations, physics files and reports in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
