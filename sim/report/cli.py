"""``python -m sim.report``: build the report in a temporary folder and move it into place."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

from shared_cpg.cli import OneLineParser, integer, output_folder, workers
from shared_cpg.outputs import OutputError, check_new_folder, staging_folder
from sim.report.claims import paper_claims
from sim.report.common import Section, Setups
from sim.report.figures import (
    figure_fitness,
    figure_learning_delta,
    figure_pca,
    figure_similarity,
    figure_trajectories,
    figure_transferability,
    summary,
)
from sim.report.loading import Experiment, ReportInputError, find_databases, load_experiments, started_databases
from sim.report.page import what_was_run, write_html
from sim.report.rendering import WORKER_FLAG, figure_best_robots, render_worker
from sim.report.robustness import ROBUSTNESS_DRAWS, figure_robustness

TOOL = "sim.report"


def build_report(
    experiments: Sequence[Experiment],
    out_dir: Path,
    *,
    render: str = "auto",
    progress=None,
    robustness_draws: int = ROBUSTNESS_DRAWS,
) -> Path:
    """Write the whole report into ``out_dir`` (built in a temporary folder, then moved in).

    Raises:
        OutputError: ``out_dir`` is not a folder the report may fill, or the disk refused.

    Args:
        experiments: loaded databases (:func:`load_experiment`).
        out_dir: the report folder: new, empty, or an earlier report (replaced); a folder
            holding anything else is refused (:mod:`shared_cpg.outputs`).
        render: ``"auto"`` (MuJoCo render where GL works, else drawings) or ``"drawing"``.
        progress: optional callable taking one line of progress text.

    Returns:
        The path of ``report.html``.
    """
    import matplotlib

    matplotlib.use("Agg")
    say = progress or (lambda _line: None)
    setups = Setups(experiments)
    out_dir = Path(out_dir)
    with staging_folder(out_dir, tool=TOOL) as tmp:
        steps = [
            ("paper's claims", lambda: [paper_claims(experiments, tmp)]),
            ("fitness", lambda: [figure_fitness(setups, tmp)]),
            ("learning delta", lambda: [figure_learning_delta(setups, tmp)]),
            ("transferability", lambda: [figure_transferability(setups, tmp)[0]]),
            ("similarity", lambda: figure_similarity(setups, tmp)),
            ("PCA", lambda: [figure_pca(setups, tmp)]),
            ("best robots", lambda: [figure_best_robots(setups, tmp, render=render)]),
            ("trajectories", lambda: [figure_trajectories(setups, tmp)]),
            (
                "robustness",
                lambda: [figure_robustness(setups, tmp, draws=robustness_draws)] if robustness_draws > 0 else [],
            ),
            ("summary", lambda: [summary(setups, tmp)]),
            ("reproduction", lambda: [what_was_run(experiments, tmp)]),
        ]
        sections: list[Section] = []
        for k, (name, step) in enumerate(steps, 1):
            started = time.perf_counter()
            sections += step()
            say(f"[{k}/{len(steps)}] {name} ({time.perf_counter() - started:.1f} s)")
        envs = ", ".join(setups.envs)
        systems = " and ".join(setups.systems)
        sections = [sections[-2], *sections[:-2], sections[-1]]  # the summary first, reproduction last
        write_html(
            sections,
            tmp,
            title="Lamarckian vs Darwinian robot evolution: report",
            intro=f"{len(experiments)} experiment database(s): {systems} in {envs}. Every figure has its CSV data beside it.",
        )
    return out_dir / "report.html"


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(
        prog="python -m sim.report",
        description=(
            "Build report.html (offline) with the paper's analyses from the experiment databases under "
            "RESULTS_DIR: fitness and learning delta per generation with 95 %% bands, transferability at "
            "terrain changes with a test between the systems, parent-offspring similarity and its "
            "correlation with fitness, PCA of the morphological traits, the best robots and their "
            "trajectories, and a summary table. Every figure is a PNG with its CSV data beside it."
        ),
    )
    parser.add_argument(
        "results_dir",
        metavar="RESULTS_DIR",
        type=Path,
        help="folder with *.sqlite / *.db experiment databases (searched recursively)",
    )
    parser.add_argument(
        "--out",
        type=output_folder,
        default=None,
        help="report folder (default: RESULTS_DIR/report): new, empty or an earlier report (replaced); "
        "a folder holding anything else is refused",
    )
    parser.add_argument(
        "--render",
        choices=("auto", "drawing"),
        default="auto",
        help="best-robot pictures: 'auto' renders with MuJoCo where an offscreen GL backend works "
        "(MUJOCO_GL, else EGL, then OSMesa) and draws the module boxes otherwise; 'drawing' always draws",
    )
    parser.add_argument(
        "--workers",
        type=workers(),
        default=1,
        help="processes that load databases in parallel (one database each at a time)",
    )
    parser.add_argument(
        "--robustness-draws",
        type=integer(0, 1000),
        default=ROBUSTNESS_DRAWS,
        help="perturbed-physics evaluations of each setup's best robot (0: leave the section out)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == [WORKER_FLAG]:  # the child process of render_robots
        return render_worker(argv[1])
    args = parser.parse_args(argv)

    def say(line: str) -> None:
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    def warn(line: str) -> None:  # what the report leaves out is said even with --quiet
        print(line, file=sys.stderr, flush=True)

    out = args.out if args.out is not None else args.results_dir / "report"
    try:
        check_new_folder(out, tool=TOOL)
        paths = started_databases(find_databases(args.results_dir), str(args.results_dir), say=warn)
        experiments = load_experiments(paths, workers=args.workers, progress=say)
        report = build_report(
            experiments, out, render=args.render, progress=say, robustness_draws=args.robustness_draws
        )
    except (ReportInputError, OutputError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(report)
    return 0
