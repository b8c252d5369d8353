"""The reality gap (SPEC 9): tracked real runs against the same robot simulated.

    python -m sim.gap --robot best_flat.robot.json --robot best_rugged.robot.json --real runs/ --out gap_report

Real runs are the output folders of ``python -m tracking.track`` (``fitness.json`` +
``trajectory.csv``) anywhere under ``--real``, tied to a robot and a terrain by what each run
records: the robot's id, the SHA-256 of its robot file (``shared_cpg.robot_sha256``) and the
terrain. The usual filing is::

    runs/<robot id>/<terrain>/<run name>/fitness.json      (terrain: flat or rugged)

A run of a robot's id made with another robot file (another brain or body), a run without the
record, or a run filed under another robot's or terrain's folder than it records, is refused
with one line.

For each robot and terrain, the robot is simulated once (MuJoCo is deterministic) under the
physical protocol: the runs' duration and targets (24 s, (0.4, 0), (0, -0.4) by default), on
``Terrain(terrain, seed)``. The gap is reported as the paper does: the difference
``simulated - mean real`` and the relative loss ``(simulated - mean real) / |simulated|``.

Written into ``--out``: ``gap.json`` (all figures), ``fitness_boxplot.png`` (real fitness per
robot and terrain, the simulated value marked), ``trajectories.png`` (each robot and terrain:
the simulated path over the real ones, in the robot's start frame) and ``report.html`` that
shows them offline. A malformed run or robot file is one line and exit code 2.
"""

from __future__ import annotations

import html
import io
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

from shared_cpg import Robot, RobotFileError, load_robot, robot_sha256
from shared_cpg.cli import OneLineParser, output_folder, seed
from shared_cpg.outputs import OutputError, OutputFolder
from shared_cpg.terrains import TERRAIN_KINDS
from shared_cpg.tracked_run import RealRun, TrackedRunError, load_tracked_run

TERRAINS = TERRAIN_KINDS
#: Real runs per robot and terrain in the paper's validation (SPEC 9).
RUNS_PER_ROBOT = 10


class GapInputError(ValueError):
    """A real-runs folder that cannot be used; the message is one line."""


@dataclass(frozen=True)
class GapEntry:
    """One robot on one terrain: its real runs and its simulated evaluation."""

    robot_id: str
    terrain: str
    runs: tuple[RealRun, ...]
    sim_fitness: float
    sim_targets_reached: int
    sim_trajectory: tuple[tuple[float, float, float], ...]
    sim_unstable: bool
    #: Per real run: mean, final-position and DTW distance (m) of the simulated path from it.
    trajectory_errors: tuple[dict[str, float], ...] = ()

    @property
    def trajectory_error(self) -> dict[str, float]:
        """The per-run trajectory errors averaged over the runs."""
        if not self.trajectory_errors:
            return {}
        return {k: statistics.fmean(e[k] for e in self.trajectory_errors) for k in self.trajectory_errors[0]}

    @property
    def real_fitnesses(self) -> list[float]:
        return [r.fitness for r in self.runs]

    @property
    def real_mean(self) -> float:
        return statistics.fmean(self.real_fitnesses)

    @property
    def gap(self) -> float:
        """Simulated minus mean real fitness (the paper's reality gap)."""
        return self.sim_fitness - self.real_mean

    @property
    def relative_loss(self) -> float | None:
        """The gap as a fraction of the simulated fitness (None when that is 0)."""
        return self.gap / abs(self.sim_fitness) if self.sim_fitness != 0 else None

    def to_dict(self) -> dict:
        real = self.real_fitnesses
        return {
            "robot_id": self.robot_id,
            "terrain": self.terrain,
            "runs": len(real),
            "real_fitness": real,
            "real_mean": self.real_mean,
            "real_median": statistics.median(real),
            "real_std": statistics.stdev(real) if len(real) > 1 else 0.0,
            "real_targets_reached": [r.targets_reached for r in self.runs],
            "sim_fitness": self.sim_fitness,
            "sim_targets_reached": self.sim_targets_reached,
            "sim_unstable": self.sim_unstable,
            "gap": self.gap,
            "relative_loss": self.relative_loss,
            "trajectory_error": self.trajectory_error,
            "run_folders": [str(r.path) for r in self.runs],
        }


def load_real_run(folder: Path) -> RealRun:
    """Read one ``tracking.track`` output folder (format: :mod:`shared_cpg.tracked_run`)."""
    try:
        return load_tracked_run(folder)
    except TrackedRunError as error:
        raise GapInputError(str(error)) from None


def find_real_runs(
    root: Path, robot: Robot, terrains: tuple[str, ...] | None, *, robot_path: str = "--robot"
) -> dict[str, list[RealRun]]:
    """The runs of one robot by terrain: every ``fitness.json`` under ``root`` whose recorded robot
    id is the robot's. A run of that id tracked with another robot file (another hash), one
    without the record, or one filed under another terrain's or robot's folder than it records,
    is refused (:class:`GapInputError`, one line)."""
    if not root.is_dir():
        raise GapInputError(f"{root}: --real: expected a folder of tracked runs (runs/<robot id>/<terrain>/<run>/)")
    digest = robot_sha256(robot)
    found: dict[str, list[RealRun]] = {}
    for doc in sorted(root.rglob("fitness.json")):
        run = load_real_run(doc.parent)
        missing = next((k for k in ("robot_id", "robot_sha256", "terrain") if getattr(run, k) is None), None)
        if missing is not None:
            raise GapInputError(
                f"{doc}: {missing}: expected the run's robot id, robot file hash and terrain (python -m tracking.track "
                "--robot ROBOT.json --terrain T records them); this run has none, so it cannot be tied to a robot"
            )
        folder_terrain, folder_robot = doc.parent.parent.name, doc.parent.parent.parent.name
        filed = folder_terrain in TERRAINS
        if run.robot_id != robot.id:
            if filed and folder_robot == robot.id:
                raise GapInputError(
                    f"{doc}: robot_id: expected a run of {robot.id} in {doc.parent.parent.parent}, "
                    f"got a run of {run.robot_id}"
                )
            continue
        if run.robot_sha256 != digest:
            raise GapInputError(
                f"{doc}: robot_sha256: expected a run of {robot_path} (sha256 {digest[:12]}...), got one tracked with "
                f"another robot file of id {robot.id} (sha256 {run.robot_sha256[:12]}...): another body or brain"
            )
        if filed and folder_terrain != run.terrain:
            raise GapInputError(
                f"{doc}: terrain: expected a run on {folder_terrain} (it lies in a {folder_terrain}/ folder), "
                f"got one tracked on {run.terrain}"
            )
        if run.terrain not in TERRAINS:
            raise GapInputError(f"{doc}: terrain: expected one of {', '.join(TERRAINS)}, got {run.terrain!r}")
        if terrains is None or run.terrain in terrains:
            found.setdefault(run.terrain, []).append(run)
    for terrain in terrains or ():
        if terrain not in found:
            raise GapInputError(
                f"{root}: runs: expected tracked runs of {robot.id} on {terrain} (fitness.json with robot_id "
                f"{robot.id!r}, terrain {terrain!r}), found none"
            )
    if not found:
        raise GapInputError(
            f"{root}: runs: expected tracked runs of {robot.id} (fitness.json with robot_id {robot.id!r}), found none"
        )
    return {t: found[t] for t in TERRAINS if t in found}


def compare(robot: Robot, terrain: str, runs: list[RealRun], *, seed: int = 0, physics=None) -> GapEntry:
    """Simulate ``robot`` under the runs' protocol on the terrain (with ``physics``, a
    :class:`sim.physics.model.PhysicsSettings`; None = defaults) and pair it with the runs."""
    from sim.physics.evaluator import Protocol, evaluate
    from sim.physics.terrain import Terrain
    from sim.reality.trajectory_error import trajectory_errors

    protocols = {(r.duration_s, r.targets) for r in runs}
    if len(protocols) != 1:
        raise GapInputError(
            f"{runs[0].path.parent}: protocol: expected all runs of {robot.id} on {terrain} to share one duration and "
            f"target list, found {len(protocols)}"
        )
    duration_s, targets = protocols.pop()
    result = evaluate(robot, terrain=Terrain(terrain, seed), protocol=Protocol(duration_s, targets), physics=physics)
    errors = tuple(trajectory_errors(result.trajectory, r.trajectory) for r in runs)
    return GapEntry(
        robot.id,
        terrain,
        tuple(runs),
        result.fitness,
        result.targets_reached,
        result.trajectory,
        result.unstable,
        errors,
    )


def gap_cut(before: list[GapEntry], after: list[GapEntry]) -> float | None:
    """The fraction of the fitness gap calibration removed: 1 - sum |gap after| / sum |gap before|."""
    total = sum(abs(e.gap) for e in before)
    return 1.0 - sum(abs(e.gap) for e in after) / total if total > 0 else None


def summary(entries: list[GapEntry]) -> dict[str, float]:
    """Means over robots and terrains: |gap|, relative loss, trajectory errors."""
    losses = [e.relative_loss for e in entries if e.relative_loss is not None]
    out = {
        "mean_abs_gap": statistics.fmean(abs(e.gap) for e in entries),
        "mean_relative_loss": statistics.fmean(losses) if losses else float("nan"),
    }
    for key in ("mean_m", "final_m", "dtw_m"):
        out[f"trajectory_{key}"] = statistics.fmean(e.trajectory_error[key] for e in entries)
    return out


# ------------------------------------------------------------------------------------------ report


def figure_png(fig) -> bytes:
    """A matplotlib figure as PNG bytes (for an atomic write), the figure closed."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", bbox_inches="tight", dpi=110)
    plt.close(fig)
    return buffer.getvalue()


def boxplot_png(entries: list[GapEntry]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(4.0, 1.6 * len(entries) + 1.5), 4.5))
    data = [e.real_fitnesses for e in entries]
    ax.boxplot(
        data, showmeans=True, meanprops={"marker": "o", "markerfacecolor": "tab:red", "markeredgecolor": "tab:red"}
    )
    xs = range(1, len(entries) + 1)
    for x, e in zip(xs, entries, strict=True):
        ax.scatter([x] * len(e.real_fitnesses), e.real_fitnesses, s=12, color="tab:blue", alpha=0.6, zorder=3)
    ax.scatter(
        list(xs), [e.sim_fitness for e in entries], marker="D", s=60, color="tab:orange", zorder=4, label="simulated"
    )
    ax.set_xticks(list(xs), [f"{e.robot_id}\n{e.terrain}" for e in entries])
    ax.set_ylabel("fitness (physical protocol)")
    ax.set_title("Real fitness per robot and terrain (red dot: mean), simulated marked")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return figure_png(fig)


def trajectories_png(entries: list[GapEntry], calibrated: list[GapEntry] | None = None) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(len(entries), 3)
    rows = math.ceil(len(entries) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
    for ax, e in zip(axes.ravel(), entries, strict=False):
        for k, run in enumerate(e.runs):
            ax.plot(
                [p[1] for p in run.trajectory],
                [p[2] for p in run.trajectory],
                color="tab:blue",
                alpha=0.45,
                lw=1,
                label="real" if k == 0 else None,
            )
        ax.plot(
            [p[1] for p in e.sim_trajectory],
            [p[2] for p in e.sim_trajectory],
            color="tab:orange",
            lw=2.2,
            ls="--" if calibrated else "-",
            label="simulated" + (" (default physics)" if calibrated else ""),
        )
        after = next((c for c in calibrated or () if (c.robot_id, c.terrain) == (e.robot_id, e.terrain)), None)
        if after is not None:
            ax.plot(
                [p[1] for p in after.sim_trajectory],
                [p[2] for p in after.sim_trajectory],
                color="tab:green",
                lw=2.2,
                label="simulated (calibrated)",
            )
        ax.plot(0, 0, "o", color="grey", ms=8)
        for tx, ty in e.runs[0].targets:
            ax.add_patch(plt.Circle((tx, ty), 0.1, color="tab:red", alpha=0.2))
            ax.plot(tx, ty, "s", color="tab:red", ms=6)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        title = f"{e.robot_id} on {e.terrain}: gap {e.gap:+.3f}"
        if after is not None:
            title += f" -> {after.gap:+.3f}"
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(loc="best", fontsize=7)
    for ax in axes.ravel()[len(entries) :]:
        ax.axis("off")
    return figure_png(fig)


def _loss(e: GapEntry) -> str:
    return "n/a" if e.relative_loss is None else f"{100 * e.relative_loss:.1f} %"


def _cells(e: GapEntry) -> str:
    err = e.trajectory_error
    return (
        f"<td>{e.sim_fitness:.3f}{' (unstable)' if e.sim_unstable else ''}</td><td>{e.gap:+.3f}</td><td>{_loss(e)}</td>"
        f"<td>{err['final_m']:.3f}</td><td>{err['dtw_m']:.3f}</td>"
    )


def report_html(entries: list[GapEntry], calibrated: list[GapEntry] | None = None, physics_name: str = "") -> str:
    rows = []
    for i, e in enumerate(entries):
        after = _cells(calibrated[i]) if calibrated else ""
        rows.append(
            f"<tr><td>{html.escape(e.robot_id)}</td><td>{e.terrain}</td><td>{len(e.runs)}</td>"
            f"<td>{e.real_mean:.3f}</td><td>{statistics.median(e.real_fitnesses):.3f}</td>{_cells(e)}{after}</tr>"
        )
    columns = "<th>simulated</th><th>gap</th><th>relative loss</th><th>final-position error (m)</th><th>DTW (m)</th>"
    head = (
        "<tr><th colspan=5></th><th colspan=5>default physics</th>"
        + (f"<th colspan=5>calibrated ({html.escape(physics_name)})</th>" if calibrated else "")
        + "</tr>"
    )
    cut = ""
    if calibrated:
        value = gap_cut(entries, calibrated)
        cut = f"<p>Calibration removes {'n/a' if value is None else f'{100 * value:.0f} %'} of the fitness gap (sum of |gap| over robots and terrains).</p>"
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>Reality gap</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:1400px}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 10px;text-align:right}}td:first-child,td:nth-child(2){{text-align:left}}</style></head>
<body><h1>Reality gap</h1>
<p>Real runs tracked by the overhead camera against the same robot simulated under the same protocol and terrain.
Gap = simulated &minus; mean real fitness; relative loss = gap / |simulated|. Trajectory errors are means over the
real runs: distance between the final positions, and the dynamic-time-warping distance per matched point.</p>
{cut}
<table>{head}<tr><th>robot</th><th>terrain</th><th>runs</th><th>real mean</th><th>real median</th>{columns}{columns if calibrated else ""}</tr>
{"".join(rows)}
</table>
<h2>Real fitness per robot and terrain</h2><img src="fitness_boxplot.png" alt="box plots">
<h2>Trajectories, simulated over real</h2><img src="trajectories.png" alt="trajectories">
</body></html>
"""


GAP_FILES = ("fitness_boxplot.png", "trajectories.png", "gap.json", "report.html")


def write_report(
    entries: list[GapEntry], out: Path, *, calibrated: list[GapEntry] | None = None, physics: dict | None = None
) -> None:
    """Write gap.json, the two PNGs and report.html into ``out`` (each file atomically).

    With ``calibrated`` (the same robots and terrains simulated with the fitted ``physics``
    document), both are shown side by side.

    Raises:
        OutputError: ``out`` cannot be written, or holds a file of that name that sim.gap did not write.
    """
    from shared_cpg.files import write_bytes_atomic, write_json_atomic

    boxes, paths = boxplot_png(entries), trajectories_png(entries, calibrated)
    folder = OutputFolder(out, tool="sim.gap")
    folder.create()
    folder.check_writable(GAP_FILES)
    write_bytes_atomic(out / "fitness_boxplot.png", boxes)
    write_bytes_atomic(out / "trajectories.png", paths)
    doc: dict = {
        "format": "reality-gap",
        "version": 1,
        "entries": [e.to_dict() for e in entries],
        "summary": summary(entries),
    }
    if calibrated is not None:
        doc["calibrated"] = {
            "physics": physics,
            "entries": [e.to_dict() for e in calibrated],
            "summary": summary(calibrated),
            "gap_cut": gap_cut(entries, calibrated),
        }
    write_json_atomic(out / "gap.json", doc)
    name = (physics or {}).get("source", "physics.json")
    write_bytes_atomic(out / "report.html", report_html(entries, calibrated, name).encode("utf-8"))
    folder.record(GAP_FILES)


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(
        prog="python -m sim.gap",
        description="Compare tracked real runs with the same robots simulated under the physical protocol "
        "(with --physics: before and after calibration, side by side).",
    )
    parser.add_argument("--robot", action="append", required=True, help="robot.json (repeat for several robots)")
    parser.add_argument(
        "--real", required=True, help="folder of tracked runs: <real>/<robot id>/<terrain>/<run>/fitness.json"
    )
    parser.add_argument(
        "--terrain", action="append", choices=TERRAINS, help="terrain(s) to compare (default: every one with runs)"
    )
    parser.add_argument("--seed", type=seed(), default=0, help="seed of the simulated rugged terrain (default 0)")
    parser.add_argument(
        "--physics",
        metavar="FILE",
        help="physics.json from python -m sim.calibrate: also simulate with it and show the gap before and after",
    )
    parser.add_argument("--out", type=output_folder, default="gap_report", help="report folder (default gap_report)")
    args = parser.parse_args(argv)
    from sim.physics.robot_physics import PhysicsFileError, load_physics, physics_to_dict, settings_with

    terrains = tuple(dict.fromkeys(args.terrain)) if args.terrain else None
    entries: list[GapEntry] = []
    calibrated: list[GapEntry] | None = None
    try:
        OutputFolder(args.out, tool="sim.gap").check_writable(GAP_FILES)  # before the simulations
        physics_file = load_physics(args.physics) if args.physics else None
        robots = [(load_robot(p), p) for p in args.robot]
        runs = [
            (robot, terrain, found)
            for robot, path in robots
            for terrain, found in find_real_runs(Path(args.real), robot, terrains, robot_path=path).items()
        ]
        for robot, terrain, found in runs:
            entries.append(compare(robot, terrain, found, seed=args.seed))
        if physics_file is not None:
            settings = settings_with(physics_file.parameters)
            calibrated = [
                compare(robot, terrain, found, seed=args.seed, physics=settings) for robot, terrain, found in runs
            ]
    except (RobotFileError, GapInputError, OutputError, PhysicsFileError) as error:
        print(error, file=sys.stderr)
        return 2
    physics_doc = None
    if physics_file is not None:
        physics_doc = {"source": str(args.physics), "parameters": physics_to_dict(physics_file)["parameters"]}
    try:
        write_report(entries, Path(args.out), calibrated=calibrated, physics=physics_doc)
    except OutputError as error:
        print(error, file=sys.stderr)
        return 2
    for i, e in enumerate(entries):
        note = "" if len(e.runs) == RUNS_PER_ROBOT else f" (SPEC 9 asks for {RUNS_PER_ROBOT} runs)"
        err = e.trajectory_error
        print(
            f"sim.gap: {e.robot_id} on {e.terrain}: {len(e.runs)} real runs{note}, mean {e.real_mean:.3f}; "
            f"simulated {e.sim_fitness:.3f}; gap {e.gap:+.3f} ({_loss(e)} loss); "
            f"final-position error {err['final_m']:.3f} m, DTW {err['dtw_m']:.3f} m"
        )
        if calibrated:
            c, cerr = calibrated[i], calibrated[i].trajectory_error
            print(
                f"sim.gap:   calibrated: simulated {c.sim_fitness:.3f}; gap {c.gap:+.3f} ({_loss(c)} loss); "
                f"final-position error {cerr['final_m']:.3f} m, DTW {cerr['dtw_m']:.3f} m"
            )
    if calibrated:
        cut = gap_cut(entries, calibrated)
        print(f"sim.gap: calibration removes {'n/a' if cut is None else f'{100 * cut:.0f} %'} of the fitness gap")
    print(f"sim.gap: wrote {Path(args.out) / 'report.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
