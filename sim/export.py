"""Export the best robot of each run as a ``robot.json`` ready for ``python -m firmware_pi.run``.

"Best" is the member of the run's **final population** with the highest fitness after
learning (ties: the older robot). The final population is what evolution ends with in the last
generation's terrain, which is what the paper shows and what a dynamic environment is meant to
produce; a whole-run best could come from a terrain the run has since left. Its brain is its
latest learned one: from its birth, or from its last re-evaluation if it survived a terrain
change.

The exported file carries, in ``meta``:

* ``provenance``: experiment (env, system), run, generation born, robot id, seed, the preset,
  the database file and the toolkit's git version;
* ``fitness``: ``{flat: {sim, physical}, rugged: {sim, physical}}``, the robot evaluated again
  with :mod:`sim.physics.evaluator` on both terrains under both protocols (SPEC 5: 60 s, targets
  (1, -1), (0, -2); SPEC 9: 24 s, targets (0.4, 0), (0, -0.4)) with the physics the database
  recorded (``sim.evolution.recorded_physics``); each entry holds fitness, targets reached and
  path length;
* ``evolution``: its fitness before/after learning in the database.

Files are written atomically (temp + rename) as ``<env>-<system>-run<k>.robot.json``.
"""

from __future__ import annotations

import sys
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from shared_cpg import Robot, robot_from_dict, save_robot
from shared_cpg.cli import OneLineParser, output_folder
from shared_cpg.outputs import OutputError, OutputFolder
from shared_cpg.provenance import git_version
from shared_cpg.terrains import TERRAIN_KINDS
from sim.evolution import recorded_physics, storage
from sim.physics.evaluator import PHYSICAL_PROTOCOL, SIM_PROTOCOL
from sim.physics.parallel import evaluate_robots
from sim.physics.terrain import Terrain

TOOL = "sim.export"

PROTOCOLS = {"sim": SIM_PROTOCOL, "physical": PHYSICAL_PROTOCOL}


def best_of_run(connection, run_id: int) -> dict[str, Any]:
    """The best member of the run's final population: ``robot_id``, ``generation`` (born),
    ``fitness_before``/``fitness_after`` (as carried in the final generation) and
    ``robot_json`` (the document with its latest learned brain)."""
    last = storage.last_generation(connection, run_id)
    if last < 0:
        raise storage.StorageError(f"run {run_id}: no committed generation to export")
    members = storage.population(connection, run_id, last)
    best = min(members, key=lambda m: (-m["fitness_after"], m["robot_id"]))
    robot_json = storage.latest_robot_json(connection, run_id, best["robot_id"])
    born = storage.robot_genotypes(connection, run_id, best["robot_id"])["generation"]
    return {
        "robot_id": best["robot_id"],
        "generation": born,
        "final_generation": last,
        "fitness_before": best["fitness_before"],
        "fitness_after": best["fitness_after"],
        "robot_json": robot_json,
    }


def export_best(
    database: str | Path,
    out_dir: str | Path,
    *,
    executor: Executor | None = None,
    terrain_seed: int | None = None,
) -> list[Path]:
    """Write the best robot of every run in ``database`` to ``out_dir``; returns the paths.

    Only new files, or files this exporter wrote before, are written (:mod:`shared_cpg.outputs`).

    Raises:
        StorageError: the database cannot be read or holds no committed generation.
        OutputError: ``out_dir`` cannot be written, or a file there has an exported robot's
            name and was not written by the exporter.
    """
    database = Path(database)
    connection = storage.connect(database)
    try:
        meta = storage.metadata(connection)
        chosen = [(run, best_of_run(connection, run["run_id"])) for run in storage.runs(connection)]
    finally:
        connection.close()
    names = [f"{run['env']}-{run['system']}-run{run['run_id']}" for run, _ in chosen]
    folder = OutputFolder(out_dir, tool=TOOL, option=None)
    folder.create()
    folder.check_writable([f"{name}.robot.json" for name in names])  # before the evaluations
    seed = terrain_seed if terrain_seed is not None else int(meta.get("config", {}).get("terrain_seed", 0))
    robots: list[Robot] = [robot_from_dict(best["robot_json"], source=str(database)) for _, best in chosen]
    fitness: list[dict[str, dict[str, Any]]] = [{} for _ in chosen]
    # Each run with the physics it recorded (none recorded: the legacy settings).
    by_physics: dict[Any, list[int]] = {}
    for i, (run, _) in enumerate(chosen):
        by_physics.setdefault(recorded_physics(run["config"]), []).append(i)
    for kind in TERRAIN_KINDS:
        terrain = Terrain(kind, seed=seed)
        for name, protocol in PROTOCOLS.items():
            results = [None] * len(robots)
            for physics, members in by_physics.items():
                done = evaluate_robots(
                    [robots[i] for i in members], terrain=terrain, protocol=protocol, physics=physics, executor=executor
                )
                for i, result in zip(members, done, strict=True):
                    results[i] = result
            for entry, result in zip(fitness, results, strict=True):
                entry.setdefault(kind, {})[name] = {
                    "fitness": result.fitness,
                    "targets_reached": result.targets_reached,
                    "path_length": result.path_length,
                    "unstable": result.unstable,
                }
    version = git_version()
    out_dir = Path(out_dir)
    paths = []
    for (run, best), robot, entry, name in zip(chosen, robots, fitness, names, strict=True):
        robot_meta = {
            "provenance": {
                "experiment": {"env": run["env"], "system": run["system"]},
                "env": run["env"],
                "system": run["system"],
                "run": run["run_id"],
                "generation": best["generation"],
                "final_generation": best["final_generation"],
                "robot_id": best["robot_id"],
                "seed": run["seed"],
                "preset": run["config"].get("preset"),
                "database": database.name,
                "git_version": version,
            },
            "fitness": entry,
            "evolution": {"fitness_before": best["fitness_before"], "fitness_after": best["fitness_after"]},
        }
        exported = Robot(id=name, body=robot.body, brain=robot.brain, control_hz=robot.control_hz, meta=robot_meta)
        path = out_dir / f"{name}.robot.json"
        save_robot(exported, path)
        folder.record([path.name])
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(
        prog="python -m sim.export",
        description="Export the best robot of every run in experiment databases as robot.json files, "
        "with their simulated fitness on flat and rugged terrain under the sim and physical protocols.",
    )
    parser.add_argument("databases", nargs="+", type=Path, help="experiment databases (OUT/<env>-<system>.sqlite)")
    parser.add_argument(
        "--out", type=output_folder, default=Path("best"), help="folder for the robot.json files (default: best)"
    )
    args = parser.parse_args(argv)
    try:
        for database in args.databases:
            for path in export_best(database, args.out):
                print(path)
    except (storage.StorageError, OutputError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
