"""``python -m sim.report RESULTS_DIR [--out DIR]``: the paper's analyses as an offline HTML report.

Reads every experiment database (``*.sqlite``, ``*.sqlite3``, ``*.db``; one per environment and
system, see ``docs/database.md``) found under ``RESULTS_DIR`` and writes, into ``--out``
(default ``RESULTS_DIR/report``):

* ``report.html``, which opens offline (relative links only, no scripts, no network);
* one PNG per figure and the CSV table behind each figure;
* ``best_<env>_<system>.robot.json``, the best robot of each setup, ready for the Pi.

What each figure shows, and the choices behind it (which robots, which test), is written in the
report itself and in ``docs/report.md``. The statistics are the pure functions of
:mod:`sim.report.analysis`; this module only loads, aggregates and draws.

The report is built in a temporary folder beside ``--out`` and moved into place at the end, so
a failure never leaves a half-written report. ``--out`` must be new, empty, or an earlier
report (which is replaced); a folder holding anything else (the results themselves, say) is
refused before any work (:mod:`shared_cpg.outputs`: nothing the report did not write is ever
removed). A missing, unreadable or foreign database gives
one line ``error: <path>: <what is wrong>`` and exit code 2.

Best-robot pictures are MuJoCo offscreen renders when a GL backend works (``MUJOCO_GL`` if set,
otherwise EGL then OSMesa are tried, each in a child process so a failing backend cannot take
the report down); otherwise a drawing of the module boxes on the body grid, so the report
always builds.

The package, one job per module: :mod:`~sim.report.loading` reads the databases,
:mod:`~sim.report.lineage` measures how like its parent each robot is, :mod:`~sim.report.figures`
draws the figures and tables, :mod:`~sim.report.rendering` pictures the best robots,
:mod:`~sim.report.page` writes the HTML, :mod:`~sim.report.cli` is the command.
"""

from sim.report.cli import build_report, main
from sim.report.common import ENV_ORDER, SYSTEM_COLOURS, Section, Setups, terrain_changes
from sim.report.figures import _ellipse as _ellipse
from sim.report.figures import (
    figure_fitness,
    figure_learning_delta,
    figure_pca,
    figure_similarity,
    figure_trajectories,
    figure_transferability,
    summary,
)
from sim.report.lineage import repr_tree
from sim.report.loading import (
    DATABASE_SUFFIXES,
    Experiment,
    FinalRobot,
    ReportInputError,
    find_databases,
    load_experiment,
    load_experiments,
)
from sim.report.page import what_was_run, write_html
from sim.report.rendering import RENDER_SIZE_PX, draw_body, figure_best_robots, render_robots
from sim.report.rendering import _gl_candidates as _gl_candidates

# _ellipse and _gl_candidates are re-exported for the tests, which check them directly.
__all__ = [
    "DATABASE_SUFFIXES",
    "ENV_ORDER",
    "RENDER_SIZE_PX",
    "SYSTEM_COLOURS",
    "Experiment",
    "FinalRobot",
    "ReportInputError",
    "Section",
    "Setups",
    "build_report",
    "draw_body",
    "figure_best_robots",
    "figure_fitness",
    "figure_learning_delta",
    "figure_pca",
    "figure_similarity",
    "figure_trajectories",
    "figure_transferability",
    "find_databases",
    "load_experiment",
    "load_experiments",
    "main",
    "render_robots",
    "repr_tree",
    "summary",
    "terrain_changes",
    "what_was_run",
    "write_html",
]
