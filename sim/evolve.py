"""``python -m sim.evolve``: run Lamarckian and/or Darwinian evolution experiments.

With no arguments it runs the embedded default: both systems on ``flat_2`` (a dynamic
environment: flat, rugged, flat) with the ``quick`` preset (a smoke-scale run of a few minutes
on 2 cores, not a scientific one), writes ``results/flat_2-lamarckian.sqlite`` and
``results/flat_2-darwinian.sqlite`` and exports each run's best robot to ``results/best/``.

Each experiment (one environment x one system) is one SQLite database holding all its runs
(``docs/database.md``). Every generation is committed in one transaction, so an interrupted
command (Ctrl-C, ``kill -9``, a lost node) continues with ``--resume`` and ends with the same
database an uninterrupted run would have written. Progress goes to stderr, one line per
generation: generation, terrain, evaluations per second, ETA, best and mean fitness.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import platform
import signal
import sqlite3
import sys
import threading
import time
import tomllib
from concurrent.futures import Executor
from contextlib import ExitStack
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np

from shared_cpg.cli import OneLineParser, existing_file, integer, max_workers, number, output_folder, seed, workers
from shared_cpg.files import atomic_path
from shared_cpg.outputs import OutputError, OutputFolder, describe_os_error, writer_lock
from shared_cpg.provenance import git_version
from sim.evolution import (
    PRESETS,
    SYSTEMS,
    ConfigError,
    EvolutionConfig,
    GenerationReport,
    Run,
    check_resumable,
    config_from_dict,
    config_to_dict,
    database_path,
    planned_evaluations,
    storage,
)
from sim.evolution.environments import ENVIRONMENTS
from sim.evolution.resume import resumed_config, resumed_learner, resumed_randomization  # noqa: F401
from sim.export import export_best
from sim.learning.learners import LEARNERS
from sim.physics.parallel import process_pool
from sim.physics.robot_physics import PhysicsFileError, Randomization, load_physics, settings_with

TOOL = "sim.evolve"
#: Repetitions one command may run (the paper: 10 per experiment).
MAX_RUNS = 10_000
PROGRESS_PNG = "progress.png"


def build_parser() -> argparse.ArgumentParser:
    """The command line: what to evolve here, the rest in :func:`_add_run_options` (in ``--help`` order)."""
    parser = OneLineParser(
        prog="python -m sim.evolve",
        description=(
            "Evolve modular robots (CPPN body + CPG brain) with RevDE lifetime learning, Lamarckian "
            "and/or Darwinian, in static or changing terrains. One SQLite database per environment and "
            "system under --out; the best robot of each run is exported as robot.json under OUT/best/. "
            "With no arguments: both systems on flat_2 with the quick (smoke-scale) preset."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--system", choices=(*SYSTEMS, "both"), default="both",
        help="inheritance: lamarckian writes learned weights back into the genotype, darwinian does not",
    )  # fmt: skip
    parser.add_argument(
        "--env", type=_environments, default="flat_2", metavar="ENV[,ENV...]",
        help=f"environment(s): start terrain and number of terrain changes (flat_2 = flat, rugged, flat), one of "
        f"{', '.join(ENVIRONMENTS)}, several comma-separated (run k of each before run k + 1 of any), "
        "or all = the six of the paper",
    )  # fmt: skip
    parser.add_argument(
        "--runs", type=integer(1, MAX_RUNS), default=1, help="repetitions per environment and system (the paper: 10)"
    )
    parser.add_argument(
        "--first-run", type=integer(0, MAX_RUNS), default=0, metavar="K",
        help="number the runs K..K+runs-1 (to split one experiment's repetitions over several commands; "
        "run K gives the same result whichever command runs it)",
    )  # fmt: skip
    parser.add_argument("--seed", type=seed(), default=0, help="experiment seed; every random choice derives from it")
    parser.add_argument(
        "--preset", choices=tuple(PRESETS), default="quick",
        help="paper = the numbers of docs/spec.md (mu 50, lambda 25, 30 generations, 280 x 60 s assessments per robot); "
        "quick = smoke scale (minutes); micro = seconds, for tests",
    )  # fmt: skip
    parser.add_argument(
        "--config", type=existing_file, metavar="FILE",
        help='JSON (or .toml) object overriding preset fields, e.g. {"generations": 10, "learning": {"iterations": 5}}',
    )  # fmt: skip
    _add_run_options(parser)
    return parser


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    """The options of where and how the experiments run, what they learn with, and what they write."""
    parser.add_argument(
        "--workers", type=workers(), default=min(os.cpu_count() or 1, max_workers()),
        help="local worker processes (1 = evaluate in this process); with --executor dask and no --scheduler, LocalCluster workers",
    )  # fmt: skip
    parser.add_argument(
        "--executor", choices=("local", "dask"), default="local",
        help="local = a process pool on this machine; dask = a dask.distributed cluster (see docs/cluster.md)",
    )  # fmt: skip
    parser.add_argument(
        "--scheduler", metavar="ADDRESS",
        help="dask scheduler address, e.g. tcp://10.0.0.1:8786 (workers started with `dask worker ADDRESS`); "
        "without it --executor dask starts a LocalCluster",
    )  # fmt: skip
    parser.add_argument(
        "--out", type=output_folder, default=Path("results"), help="output folder for databases and best robots"
    )
    parser.add_argument(
        "--resume", action="store_true",
        help="continue the experiments in --out after their last committed generation (same options needed)",
    )  # fmt: skip
    parser.add_argument(
        "--learner", choices=LEARNERS, default=None,
        help="lifetime learner: revde (the paper's, default), random (random search, the control) or cma (CMA-ES); "
        "all spend the same assessments. Recorded in the database; --resume uses the recorded one",
    )  # fmt: skip
    parser.add_argument(
        "--physics", type=existing_file, metavar="FILE",
        help="physics.json of fitted friction, servo gains, torque, speed and control latency (python -m sim.calibrate); "
        "recorded with the config, and a --resume uses the recorded physics (default: SPEC 1 values)",
    )  # fmt: skip
    parser.add_argument(
        "--randomize", type=number(0.0, 2.0), default=0.0, metavar="SPREAD",
        help="domain randomization: every assessment draws friction, servo gains, torque and speed log-uniformly "
        "within a factor 1+SPREAD of the --physics values, and the latency within +-1 tick (0 = off; e.g. 0.2); "
        "recorded in the database, the draws follow from --seed",
    )  # fmt: skip
    parser.add_argument("--no-export", action="store_true", help="do not export the best robots at the end")
    parser.add_argument(
        "--no-plot", action="store_true",
        help="do not redraw OUT/progress.png (mean and best fitness per generation) after every generation",
    )  # fmt: skip


def _environments(text: str) -> tuple[str, ...]:
    """``all`` or a comma-separated list of the paper's environments, in the order given."""
    if text == "all":
        return ENVIRONMENTS
    names = tuple(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
    unknown = [n for n in names if n not in ENVIRONMENTS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(
            f"{unknown[0] if unknown else text!r}: expected one of {', '.join(ENVIRONMENTS)} or all (comma-separated)"
        )
    return names


class Progress:
    """Prints a line per generation (and a refreshing counter on a TTY) to stderr."""

    def __init__(self, total_evaluations: int, *, stream=None):
        self.total = total_evaluations
        self.done = 0
        self.started = time.monotonic()
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()

    def rate(self) -> float:
        elapsed = time.monotonic() - self.started
        return self.done / elapsed if elapsed > 0 else 0.0

    def eta(self) -> str:
        rate = self.rate()
        if rate <= 0:
            return "?"
        seconds = int(max(self.total - self.done, 0) / rate)
        return (
            f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"
            if seconds >= 3600
            else f"{seconds // 60}m{seconds % 60:02d}s"
        )

    def evaluations(self, count: int) -> None:
        self.done += count
        if self.tty:
            self.stream.write(f"\r  {self.done}/{self.total} evaluations  {self.rate():.1f}/s  ETA {self.eta()}   ")
            self.stream.flush()

    def generation(self, r: GenerationReport) -> None:
        line = (
            f"{r.env} {r.system} run {r.run_id}: generation {r.generation + 1}/{r.generations} {r.terrain:<6} "
            f"{self.rate():7.1f} eval/s  ETA {self.eta():>7}  best {r.best_fitness:8.4f}  mean {r.mean_fitness:8.4f}"
        )
        self.stream.write(("\r" if self.tty else "") + line + "\n")
        self.stream.flush()

    def skip(self, count: int) -> None:
        """Evaluations already in the database (resume) leave the ETA's total."""
        self.total -= count


def plot_progress(databases: list[Path], path: Path) -> None:
    """Mean and best fitness per generation of every run so far, one panel per experiment,
    generations in rugged terrain shaded; written atomically to ``path`` (a PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(databases), figsize=(5 * len(databases), 3.6), squeeze=False, sharey=True)
    for ax, database in zip(axes[0], databases, strict=True):
        connection = storage.connect(database)
        try:
            rows = storage.generation_fitness(connection)
            schedule = (storage.runs(connection) or [{"schedule": []}])[0]["schedule"]
        finally:
            connection.close()
        for g, kind in enumerate(schedule):
            if kind == "rugged":
                ax.axvspan(g - 0.5, g + 0.5, color="0.9", lw=0)
        for run_id in sorted({r[0] for r in rows}):
            mine = [r for r in rows if r[0] == run_id]
            line = ax.plot([r[1] for r in mine], [r[4] for r in mine], marker="o", ms=3, label=f"run {run_id} best")[0]
            ax.plot(
                [r[1] for r in mine], [r[3] for r in mine], ls="--", color=line.get_color(), label=f"run {run_id} mean"
            )
        ax.set_title(database.stem + " (grey: rugged)")
        ax.set_xlabel("generation")
        ax.set_xlim(-0.5, max(len(schedule), 1) - 0.5)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("fitness after learning")
    drawn = [ax for ax in axes[0] if ax.get_legend_handles_labels()[0]]
    if drawn:  # a database with no generation yet has no lines to name
        drawn[-1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def load_config(preset: str, path: Path | None) -> EvolutionConfig:
    base = PRESETS[preset]
    if path is None:
        return base
    return config_from_dict(_config_document(path), base=base, source=str(path))


def _config_document(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        reason = error.strerror if isinstance(error, OSError) else "not UTF-8 text"
        raise ConfigError(f"{path}: expected a readable JSON or TOML file ({reason})") from None
    if path.suffix.lower() == ".toml":
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as error:
            raise ConfigError(f"{path}: expected valid TOML ({error})") from None
        except RecursionError:
            raise ConfigError(f"{path}: expected a configuration, got nesting too deep to read") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        where = f"line {error.lineno} column {error.colno}"
        raise ConfigError(f"{path}: {where}: expected valid JSON ({error.msg})") from None
    except (RecursionError, ValueError) as error:  # nesting too deep; an integer of 5000 digits
        what = "nesting too deep to read" if isinstance(error, RecursionError) else str(error)[:80]
        raise ConfigError(f"{path}: expected a configuration, got {what}") from None


class SchedulerError(RuntimeError):
    """The dask scheduler named on the command line cannot be used."""


def _warm(executor: Executor, workers: int) -> None:
    # Start the workers now, from the main thread, before any dispatch thread exists.
    for future in [executor.submit(abs, -k) for k in range(workers)]:
        future.result()


def make_executor(stack: ExitStack, *, kind: str, workers: int, scheduler: str | None) -> Executor | None:
    """The executor evaluations go through; None = this process, serially."""
    if kind == "local":
        if workers <= 1:
            return None
        executor = process_pool(workers)
        # On an interruption, drop the queued evaluations instead of running them all first.
        stack.callback(executor.shutdown, wait=True, cancel_futures=True)
        _warm(executor, workers)
        return executor
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = stack.enter_context(Client(scheduler, timeout="20s"))
        except (OSError, TimeoutError, ValueError) as error:
            raise SchedulerError(f"--scheduler {scheduler}: cannot reach a dask scheduler there ({error})") from None
    else:
        cluster = stack.enter_context(
            LocalCluster(n_workers=max(workers, 1), threads_per_worker=1, processes=True, dashboard_address=None)
        )
        client = stack.enter_context(Client(cluster))
    return client.get_executor()


def experiment_metadata(
    *,
    env: str,
    system: str,
    config: EvolutionConfig,
    seed: int,
    args: argparse.Namespace,
    randomization: Randomization | None = None,
) -> dict[str, Any]:
    return {
        "schema_version": storage.SCHEMA_VERSION,
        "experiment": {"env": env, "system": system},
        "config": config_to_dict(config),
        "seed": seed,
        "physics_file": str(args.physics) if getattr(args, "physics", None) is not None else None,
        "randomization": randomization.to_dict() if randomization else None,
        "versions": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "mujoco": mujoco.__version__,
            "toolkit": _toolkit_version(),
            "git": git_version(),
        },
        "host": {"name": platform.node(), "platform": platform.platform(), "cpus": os.cpu_count()},
        "command": {
            "argv": sys.argv,
            "executor": args.executor,
            "workers": args.workers,
            "scheduler": args.scheduler,
        },
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def _toolkit_version() -> str:
    import shared_cpg

    return shared_cpg.__version__


def _committed_evaluations(connection, run_id: int) -> int:
    return storage.learning_curve_count(connection, run_id)


def _terminate(signum, frame) -> None:
    raise KeyboardInterrupt  # SIGTERM (a batch system's time limit): stop like Ctrl-C


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    if args.scheduler and args.executor != "dask":
        return _fail("--scheduler: only used with --executor dask")
    try:
        config = load_config(args.preset, args.config)
        if args.physics is not None:
            config = dataclasses.replace(
                config, physics=settings_with(load_physics(args.physics).parameters, config.physics)
            )
        randomization = Randomization(spread=args.randomize) if args.randomize else None
    except (ConfigError, PhysicsFileError) as error:
        return _fail(str(error))
    except ValueError as error:
        return _fail(f"--randomize {args.randomize}: {error}")
    args.randomization = randomization
    if args.learner is not None:
        config = dataclasses.replace(config, learner=args.learner)
    envs = args.env
    systems = SYSTEMS if args.system == "both" else (args.system,)
    experiments = [(env, system) for env in envs for system in systems]
    folder = OutputFolder(args.out, tool=TOOL)
    created: list[Path] = []
    try:
        folder.create()
        with writer_lock(args.out, tool=TOOL):  # a second sim.evolve on this --out is refused here
            try:
                return _evolve(args, config, experiments, folder, created)
            finally:
                _remove_empty_databases(created)
    except OutputError as error:
        return _fail(str(error))


class _Experiment(NamedTuple):
    """One environment x system: its database and the settings its runs use (on a resume, the recorded ones)."""

    env: str
    system: str
    path: Path
    config: EvolutionConfig
    randomization: Randomization | None


def _evolve(
    args: argparse.Namespace,
    config: EvolutionConfig,
    experiments: list[tuple[str, str]],
    folder: OutputFolder,
    created: list[Path],
) -> int:
    """The run itself, with the writer lock held; appends every database it creates to ``created``."""
    paths = [database_path(args.out, env, system) for env, system in experiments]
    explicit_physics = args.physics is not None or (
        args.config is not None and "physics" in _config_document(args.config)
    )
    planned: list[_Experiment] = []
    for (env, system), path in zip(experiments, paths, strict=True):
        if path.exists() and not args.resume:
            return _fail(f"{path}: exists; pass --resume to continue it or choose another --out")
        experiment = _Experiment(env, system, path, config, args.randomization)
        if path.exists() and not storage.is_unstarted(path):  # an unstarted one is created below
            try:
                experiment = _resumed_experiment(experiment, args, explicit_physics=explicit_physics)
            except (storage.StorageError, ConfigError) as error:
                return _fail(str(error))
        planned.append(experiment)
    if not args.no_plot:
        folder.check_writable([PROGRESS_PNG])

    progress = Progress(sum(planned_evaluations(config, env) for env, _ in experiments) * args.runs)

    def on_generation(report: GenerationReport) -> None:
        progress.generation(report)
        if not args.no_plot:
            plot_progress([p for p in paths if p.exists()], args.out / PROGRESS_PNG)
            folder.record([PROGRESS_PNG])

    try:
        with ExitStack() as stack:
            executor = make_executor(stack, kind=args.executor, workers=args.workers, scheduler=args.scheduler)
            print(_banner(args, config, len(experiments), progress.total), file=sys.stderr)
            progress.started = time.monotonic()  # the rate counts evaluations, not worker start-up
            connections = []
            for experiment in planned:
                connection = _open_database(stack, experiment, args, folder, created)
                connections.append(connection)
                for run_id in range(args.first_run, args.first_run + args.runs):
                    progress.skip(_committed_evaluations(connection, run_id) * config.learning.budget)
            # Run k of every experiment before run k + 1 of any: whole (environment, system)
            # comparisons finish early; a run's result does not depend on the order.
            for run_id in range(args.first_run, args.first_run + args.runs):
                for e, connection in zip(planned, connections, strict=True):
                    Run(
                        connection, system=e.system, env=e.env, run_id=run_id, seed=args.seed,
                        config=e.config, executor=executor, progress=on_generation,
                        on_evaluations=progress.evaluations, randomization=e.randomization,
                    ).run()  # fmt: skip
            _finish(args, folder, paths, executor)
    except KeyboardInterrupt:
        print("\nsim.evolve: interrupted; continue with the same command and --resume", file=sys.stderr)
        return 130
    except (storage.DiskError, sqlite3.OperationalError, OSError) as error:
        if isinstance(error, sqlite3.OperationalError) and not storage.is_disk_error(error):
            raise
        # A full or failing disk: every committed generation is intact (one transaction each).
        print(
            f"python -m sim.evolve: error: {args.out}: cannot write ({_reason(error)}); the databases hold every "
            "finished generation: free space, then continue with the same command and --resume",
            file=sys.stderr,
        )
        return 1
    except (storage.StorageError, SchedulerError, OutputError) as error:
        return _fail(str(error))
    return 0


def _resumed_experiment(experiment: _Experiment, args: argparse.Namespace, *, explicit_physics: bool) -> _Experiment:
    """The experiment with its database's recorded settings, refused unless every run to do can continue it."""
    connection = storage.connect(experiment.path)
    try:
        meta = storage.metadata(connection)
    finally:
        connection.close()
    recorded, path = meta.get("config"), experiment.path
    if recorded is not None:
        config = resumed_learner(
            resumed_config(experiment.config, recorded, explicit_physics=explicit_physics, path=path),
            recorded, explicit=args.learner is not None, path=path,
        )  # fmt: skip
        randomization = resumed_randomization(args.randomization, meta, explicit=bool(args.randomize), path=path)
        experiment = experiment._replace(config=config, randomization=randomization)
    connection = storage.connect(path)
    try:  # every refusal before the banner: a resume with other settings starts nothing
        for run_id in range(args.first_run, args.first_run + args.runs):
            check_resumable(
                connection,
                run_id,
                system=experiment.system,
                env=experiment.env,
                seed=args.seed,
                config=experiment.config,
            )
    finally:
        connection.close()
    return experiment


def _banner(args: argparse.Namespace, config: EvolutionConfig, experiments: int, planned: int) -> str:
    """The run's first line: what it runs, where, and how many assessments."""
    return (
        f"sim.evolve: preset {config.preset}, learner {config.learner}, {experiments} experiment(s) x {args.runs} run(s), seed {args.seed}, "
        f"{args.executor} executor, {args.workers} worker(s), {planned} assessments planned -> {args.out}"
        + (f"; physics {args.physics}" if args.physics else "")
        + (f"; domain randomization, spread {args.randomize:g}" if args.randomize else "")
    )


def _open_database(
    stack: ExitStack, experiment: _Experiment, args: argparse.Namespace, folder: OutputFolder, created: list[Path]
) -> sqlite3.Connection:
    """The experiment's database, open until ``stack`` closes; created, with its metadata, if new."""
    path = experiment.path
    if not path.exists():
        created.append(path)
    connection = storage.connect(path, create=True)
    stack.callback(connection.close)
    folder.record([path.name])
    if not storage.metadata(connection):
        metadata = experiment_metadata(
            env=experiment.env, system=experiment.system, config=experiment.config, seed=args.seed,
            args=args, randomization=experiment.randomization,
        )  # fmt: skip
        storage.write_metadata(connection, metadata)
    return connection


def _finish(args: argparse.Namespace, folder: OutputFolder, databases: list[Path], executor: Executor | None) -> None:
    """After the last run: the final progress plot, the best robots' export, and where the results are."""
    if not args.no_plot and databases:
        plot_progress(databases, args.out / PROGRESS_PNG)
        folder.record([PROGRESS_PNG])
    if not args.no_export:
        for path in databases:
            for exported in export_best(path, args.out / "best", executor=executor):
                print(exported)
    print(_where_results_are(args, databases), file=sys.stderr)


def _where_results_are(args: argparse.Namespace, databases: list[Path]) -> str:
    """The run's last line: where its results are and the commands that show them."""
    parts = [f"{len(databases)} database(s)"]
    if not args.no_plot:
        parts.append(PROGRESS_PNG)
    if not args.no_export:
        parts.append("best/*.robot.json")
    return (
        f"sim.evolve: done; results in {args.out}/ ({', '.join(parts)}). See them with: "
        f"python -m sim.report {args.out}  (report.html); a best robot: python -m sim.evaluate {args.out}/best/<name>.robot.json"
    )


def _reason(error: BaseException) -> str:
    if isinstance(error, OSError):
        return describe_os_error(error)
    text = str(error).splitlines()[0] if str(error) else type(error).__name__
    return text.rsplit("(", 1)[-1].rstrip(")") if isinstance(error, storage.DiskError) else text


def _remove_empty_databases(created: list[Path]) -> None:
    """A database this command created but never committed a generation to is removed, so that
    a failed start does not block the next command with 'exists; pass --resume'."""
    for path in created:
        if not storage.may_hold_results(path):
            for suffix in ("", "-wal", "-shm", "-journal"):
                with contextlib.suppress(OSError):
                    Path(f"{path}{suffix}").unlink()


def _fail(message: str) -> int:
    print(f"python -m sim.evolve: error: {message}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
