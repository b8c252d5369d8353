"""Speed against Revolve2 1.2.4, the framework the paper used (``python -m sim.studies.bench_revolve2``).

The same two bodies are built in both tools, each with its own module models:

* ``plus``: the core with a hinge and a brick on each of its four faces (9 modules, 4 hinges);
* ``snake``: 10 modules in a line from the core's front, hinge and brick alternating, the second
  and fourth hinges turned 90 degrees (5 hinges).

Each evaluation simulates 60 s at 20 Hz control, from building the model to the last step, on
flat ground and on this toolkit's rugged height field (seed 0, handed to Revolve2 as its own
heightmap geometry with the same samples, size and height). Brains are random CPG weights (the
same number of brains, drawn from the same seeds, in each tool; gaits differ, since the tools'
modules differ). Revolve2 runs with its standard batch parameters (``make_standard_batch_parameters``:
1 ms steps, 20 Hz control) as a new user gets them; this toolkit with its default physics and with
the legacy settings (``sim.physics.model.LEGACY_PHYSICS``: implicitfast at 1 ms on both terrains).
CPU seconds (the process and its children) per evaluation, the median over the brains, timed one
evaluation after another in one run, and the ratios of Revolve2's to ours.

Revolve2 pins its own MuJoCo, so it runs in a separate virtual environment, by the interpreter
``--revolve2-python`` (``--setup`` creates ``.venv-revolve2`` with pip). Its side of the
benchmark is ``sim/studies/_revolve2_side.py``, which imports only Revolve2 and NumPy.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from shared_cpg import BRICK, HINGE, BrainParameters, Connection, ModuleSpec, build_body, neighbour_pairs
from shared_cpg.body import Body
from shared_cpg.cli import OneLineParser, integer
from sim.physics.evaluator import BodyEvaluator
from sim.physics.model import LEGACY_PHYSICS, PhysicsSettings
from sim.physics.terrain import FIELD_SIZE_M, MAX_HEIGHT_M, Terrain, heights

ROOT = Path(__file__).resolve().parents[2]
VENV = ROOT / ".venv-revolve2"
REVOLVE2_SIDE = Path(__file__).resolve().with_name("_revolve2_side.py")
#: What ``--setup`` installs (the release the issue measured; its packages pin their own MuJoCo).
REVOLVE2_PACKAGES = (
    "revolve2-modular-robot-simulation==1.2.4",
    "revolve2-mujoco-simulator==1.2.4",
    "revolve2-standards==1.2.4",
    "revolve2-experimentation==1.2.4",
)
BODIES = ("plus", "snake")
TERRAINS = ("flat", "rugged")
DURATION_S = 60.0


def plus_body() -> Body:
    """The core with a hinge and a brick foot on each face (9 modules)."""
    specs = [ModuleSpec(0, "core")]
    for face in ("front", "back", "left", "right"):
        hinge = len(specs)
        specs += [ModuleSpec(hinge, HINGE, 0, face, 0), ModuleSpec(hinge + 1, BRICK, hinge, "front", 0)]
    return build_body(specs)


def snake_body() -> Body:
    """10 modules in a line: hinge, brick, hinge (90), brick, hinge, brick, hinge (90), brick, hinge."""
    specs = [ModuleSpec(0, "core")]
    for i in range(9):
        module_type = HINGE if i % 2 == 0 else BRICK
        rotation = 90 if i in (2, 6) else 0
        specs.append(ModuleSpec(i + 1, module_type, i, "front", rotation))
    return build_body(specs)


def random_brain(body: Body, seed: int) -> BrainParameters:
    """CPG weights uniform in [-1, 1] (as generation 0 draws them), from ``seed``."""
    rng = np.random.default_rng(seed)
    return BrainParameters(
        tuple(float(w) for w in rng.uniform(-1.0, 1.0, len(body.hinges))),
        tuple(Connection(a, b, float(rng.uniform(-1.0, 1.0))) for a, b in neighbour_pairs(body)),
    )


def _cpu_s() -> float:
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def ours(body_name: str, terrain_name: str, physics: PhysicsSettings, seeds: Sequence[int]) -> list[dict]:
    """One evaluation per seed, model building included: CPU and wall seconds, fitness."""
    body = plus_body() if body_name == "plus" else snake_body()
    rows = []
    for seed in seeds:
        brain = random_brain(body, seed)
        cpu, wall = _cpu_s(), time.perf_counter()
        evaluator = BodyEvaluator(body, terrain=Terrain(terrain_name), physics=physics)
        result = evaluator.evaluate(brain)
        rows.append({"cpu_s": _cpu_s() - cpu, "wall_s": time.perf_counter() - wall, "fitness": result.fitness})
    return rows


def revolve2_job(body_name: str, terrain_name: str, seeds: Sequence[int]) -> dict:
    """What the Revolve2 side is told: the body, the brain seeds, the duration and, on rugged
    ground, this toolkit's height samples (m), the field's size and its maximum height."""
    job = {"body": body_name, "terrain": terrain_name, "seeds": list(seeds), "duration_s": DURATION_S}
    if terrain_name == "rugged":
        field = heights(Terrain("rugged"))
        job |= {"heights": field.tolist(), "size_m": FIELD_SIZE_M, "max_height_m": MAX_HEIGHT_M}
    return job


def revolve2(python: Path, body_name: str, terrain_name: str, seeds: Sequence[int]) -> list[dict]:
    """The same evaluations in Revolve2, in its own interpreter; one JSON line per seed back."""
    done = subprocess.run(
        [str(python), str(REVOLVE2_SIDE)],
        input=json.dumps(revolve2_job(body_name, terrain_name, seeds)),
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-1:] or ["no message"]
        raise RuntimeError(f"revolve2 side ({python}): exit {done.returncode}: {tail[0]}")
    rows = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    if len(rows) != len(seeds):
        raise RuntimeError(f"revolve2 side ({python}): {len(rows)} results for {len(seeds)} brains")
    return rows


def setup(venv: Path = VENV) -> Path:
    """Create the Revolve2 environment with pip (the only thing this command installs)."""
    if not (venv / "bin" / "python").exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    done = subprocess.run([str(python), "-m", "pip", "install", "-q", *REVOLVE2_PACKAGES], check=False)
    if done.returncode != 0:
        raise RuntimeError(
            f"--setup: pip install {' '.join(REVOLVE2_PACKAGES)} into {venv} failed (exit {done.returncode})"
        )
    return python


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m sim.studies.bench_revolve2", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--revolve2-python",
        type=Path,
        default=VENV / "bin" / "python",
        help="interpreter with Revolve2 1.2.4 installed (default: .venv-revolve2/bin/python)",
    )
    parser.add_argument("--setup", action="store_true", help="first create .venv-revolve2 with pip")
    parser.add_argument("--brains", type=integer(1, 50), default=3, help="random brains per body (default 3)")
    parser.add_argument("--body", choices=BODIES, action="append", help="only this body (repeatable)")
    parser.add_argument("--terrain", choices=TERRAINS, action="append", help="only this terrain (repeatable)")
    args = parser.parse_args(argv)
    try:
        return _compare(parser, args)
    except RuntimeError as error:  # Revolve2's side or its installation failed: one line, no traceback
        parser.exit(1, f"{parser.prog}: {error}\n")


def _compare(parser: OneLineParser, args) -> int:
    python = setup() if args.setup else args.revolve2_python
    if not python.exists():
        parser.error(f"--revolve2-python: {python}: no such interpreter (run with --setup to create it)")
    seeds = range(args.brains)
    settings = (("default", PhysicsSettings()), ("legacy", LEGACY_PHYSICS))
    print(
        f"CPU s per 60 s evaluation (model building included), median of {args.brains} random brains; "
        f"this machine: {os.cpu_count()} cores"
    )
    print(
        "| body | terrain | Revolve2 1.2.4 | ours, default | ours, legacy | "
        "ratio (Revolve2 / default) | ratio (Revolve2 / legacy) |"
    )
    print("|---|---|---|---|---|---|---|")
    for body_name in args.body or BODIES:
        for terrain_name in args.terrain or TERRAINS:
            theirs = statistics.median(r["cpu_s"] for r in revolve2(python, body_name, terrain_name, seeds))
            mine = {
                label: statistics.median(r["cpu_s"] for r in ours(body_name, terrain_name, physics, seeds))
                for label, physics in settings
            }
            print(
                f"| {body_name} | {terrain_name} | {theirs:.3f} | {mine['default']:.3f} | "
                f"{mine['legacy']:.3f} | {theirs / mine['default']:.2f}x | "
                f"{theirs / mine['legacy']:.2f}x |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
