"""Pictures of the best robots: MuJoCo offscreen renders in a child process, or a drawing of the module boxes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from shared_cpg import Body, robot_from_dict
from sim.report.common import Section, Setups, save_figure, write_csv
from sim.report.loading import robot_body

RENDER_SIZE_PX = (360, 480)
WORKER_FLAG = "--render-worker"


def _gl_candidates() -> list[str | None]:
    if os.environ.get("MUJOCO_GL"):
        return [os.environ["MUJOCO_GL"]]
    if sys.platform.startswith("linux"):
        return ["egl", "osmesa"]
    return [None]


def render_robots(jobs: list[dict], *, timeout_s: float = 120.0) -> str | None:
    """Render ``jobs`` ([{"robot_json", "png"}]) offscreen in a child process.

    Returns:
        The GL backend that worked, or None when none did (the caller then draws the boxes).
    """
    if not jobs:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        job_file = Path(tmp) / "jobs.json"
        job_file.write_text(json.dumps(jobs), encoding="utf-8")
        for backend in _gl_candidates():
            env = dict(os.environ)
            if backend:
                env["MUJOCO_GL"] = backend
            if backend == "osmesa":
                env.setdefault("PYOPENGL_PLATFORM", "osmesa")
            try:
                done = subprocess.run(
                    [sys.executable, "-m", "sim.report", WORKER_FLAG, str(job_file)],
                    env=env,
                    capture_output=True,
                    timeout=timeout_s,
                    cwd=str(Path(__file__).resolve().parents[1]),
                )
            except (subprocess.TimeoutExpired, OSError):
                continue
            if done.returncode == 0 and all(Path(j["png"]).is_file() for j in jobs):
                return backend or "default"
    return None


def render_worker(job_file: str) -> int:
    """Child process: render each job's robot on its terrain with MuJoCo (exit 0 on success)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import mujoco

    from sim.physics.model import build_model
    from sim.physics.terrain import Terrain

    jobs = json.loads(Path(job_file).read_text(encoding="utf-8"))
    renderer = None
    try:
        for job in jobs:
            body = robot_from_dict(job["robot_json"]).body
            model = build_model(body, terrain=Terrain(job.get("terrain", "flat"), seed=job.get("terrain_seed", 0)))
            data = mujoco.MjData(model)
            mujoco.mj_forward(model, data)
            if renderer is not None:
                renderer.close()
            renderer = mujoco.Renderer(model, *RENDER_SIZE_PX)
            camera = mujoco.MjvCamera()
            centres = data.xpos[1:]  # every body but the world
            middle = (centres.min(axis=0) + centres.max(axis=0)) / 2
            camera.lookat[:] = middle
            camera.distance = 0.5 + 2.0 * float(np.max(np.linalg.norm(centres - middle, axis=1)))
            camera.azimuth = 135.0
            camera.elevation = -35.0
            renderer.update_scene(data, camera=camera)
            mpimg.imsave(job["png"], renderer.render())
    finally:
        if renderer is not None:
            renderer.close()
    return 0


_MODULE_COLOURS = {"core": "#f2c80f", "brick": "#4a78c2", "hinge": "#d9462b"}
_MODULE_SIDE = {"core": 0.9, "brick": 0.7, "hinge": 0.55}


def draw_body(ax_top, ax_side, body: Body) -> None:
    """Top view (x, y) and side view (x, z) of the module boxes on the body grid."""
    from matplotlib.patches import Rectangle

    for m in body.modules:
        side = _MODULE_SIDE[m.type]
        x, y, z = m.position
        for ax, (u, v) in ((ax_top, (x, y)), (ax_side, (x, z))):
            ax.add_patch(
                Rectangle(
                    (u - side / 2, v - side / 2),
                    side,
                    side,
                    facecolor=_MODULE_COLOURS[m.type],
                    edgecolor="k",
                    linewidth=0.8,
                )
            )
        if m.parent is not None:
            p = body.module(m.parent).position
            ax_top.plot([p[0], x], [p[1], y], "-", color="#333333", linewidth=0.8, zorder=0)
            ax_side.plot([p[0], x], [p[2], z], "-", color="#333333", linewidth=0.8, zorder=0)
        if m.type == "hinge":
            a = m.axis_y  # the joint axis
            ax_top.plot(
                [x - 0.3 * a[0], x + 0.3 * a[0]], [y - 0.3 * a[1], y + 0.3 * a[1]], "-", color="k", linewidth=1.5
            )
    for ax, label in ((ax_top, "y (left)"), (ax_side, "z (up)")):
        cells = [m.position for m in body.modules]
        ax.set_xlim(min(c[0] for c in cells) - 1, max(c[0] for c in cells) + 1)
        vs = [c[1] for c in cells] if ax is ax_top else [c[2] for c in cells]
        ax.set_ylim(min(vs) - 1, max(vs) + 1)
        ax.set_aspect("equal")
        ax.set_xlabel("x (forward)")
        ax.set_ylabel(label)
    ax_top.set_title("top view", fontsize=8)
    ax_side.set_title("side view", fontsize=8)


def figure_best_robots(setups: Setups, out: Path, *, render: str = "auto") -> Section:
    """Figure 6: a picture of the best robot of each setup, and its robot.json."""
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    best, exp_of = [], []
    for env in setups.envs:
        for system in setups.systems:
            finals = sorted(((f, e) for e in setups.get(env, system) for f in e.final), key=lambda fe: -fe[0].fitness)
            if finals:
                best.append((env, system, finals[0][0]))
                exp_of.append(finals[0][1])
    jobs = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (_env, _system, f) in enumerate(best):
            terrain_seed = int(exp_of[k].runs[0]["config"].get("terrain_seed", 0))
            jobs.append(
                {
                    "robot_json": f.robot_json,
                    "png": str(Path(tmp) / f"render_{k}.png"),
                    "terrain": f.terrain,
                    "terrain_seed": terrain_seed,
                }
            )
        backend = render_robots(jobs) if render == "auto" else None
        method = f"MuJoCo offscreen render ({backend})" if backend else "drawing of the module boxes (no GL backend)"
        rows, figures = [], []
        for (env, system, f), job in zip(best, jobs, strict=True):
            name = f"best_{env}_{system}"
            if backend:
                fig, ax = plt.subplots(figsize=(4.8, 3.9))
                ax.imshow(mpimg.imread(job["png"]))
                ax.axis("off")
            else:
                fig, (ax_top, ax_side) = plt.subplots(1, 2, figsize=(7, 3.4))
                draw_body(ax_top, ax_side, robot_body(f.robot_json, name))
            fig.suptitle(f"{env} {system}: fitness {f.fitness:.3f} ({f.terrain})", fontsize=10)
            save_figure(fig, out / f"{name}.png")
            (out / f"{name}.robot.json").write_text(json.dumps(f.robot_json, indent=2) + "\n", encoding="utf-8")
            figures.append(f"{name}.png")
            body = robot_body(f.robot_json, name)
            picture = f"render ({backend})" if backend else "drawing"
            rows.append(
                (
                    env,
                    system,
                    f.run,
                    f.robot_id,
                    f.generation,
                    f.terrain,
                    f.fitness,
                    len(body.modules),
                    len(body.hinges),
                    picture,
                    f"{name}.robot.json",
                )
            )
    header = [
        "env",
        "system",
        "run",
        "robot_id",
        "generation",
        "terrain",
        "fitness",
        "modules",
        "hinges",
        "picture",
        "robot_json",
    ]
    write_csv(out / "best_robots.csv", header, rows)
    return Section(
        "Best robot of each setup",
        f"The fittest robot of the last generation over all runs of each setup ({method}), with its "
        "fitness after learning in the last generation's terrain. Its robot.json sits beside the "
        "picture, ready for firmware_pi.",
        figures,
        ["best_robots.csv"] + [r[-1] for r in rows],
    )
