"""The robustness section: each setup's best robot under perturbed physics (domain randomization's
question: does the robot still walk when the floor and servos are not what it evolved with?)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared_cpg import robot_from_dict
from sim.report.common import Section, Setups, save_figure, write_csv

#: Perturbed physics draws per best robot in the robustness section.
ROBUSTNESS_DRAWS = 10


def figure_robustness(setups: Setups, out: Path, *, draws: int = ROBUSTNESS_DRAWS) -> Section:
    """Each setup's best robot re-evaluated under perturbed physics: its fitness spread."""
    import matplotlib.pyplot as plt

    from sim.evolution import recorded_physics
    from sim.physics.evaluator import Protocol
    from sim.physics.parallel import Job, evaluate_jobs
    from sim.physics.robot_physics import PhysicalParameters, Randomization, parameters_of, settings_with
    from sim.physics.terrain import Terrain

    rows, boxes, labels, nominal = [], [], [], []
    for env in setups.envs:
        for system in setups.systems:
            exps = setups.get(env, system)
            finals = sorted(((f, e) for e in exps for f in e.final), key=lambda fe: -fe[0].fitness)
            if not finals:
                continue
            f, e = finals[0]
            config = e.runs[0]["config"]
            base = recorded_physics(config)
            around = parameters_of(base)
            record = e.metadata.get("randomization")
            randomization = Randomization(**record) if record else Randomization()
            protocol = Protocol(
                config["evaluation_duration_s"], tuple(map(tuple, config["targets"])), config["sample_hz"]
            )
            terrain = Terrain(f.terrain, int(config.get("terrain_seed", 0)))
            robot = robot_from_dict(f.robot_json, source=f"{e.path} robot {f.robot_id}")
            rng = np.random.default_rng([int(e.metadata.get("seed", 0)), len(boxes)])
            drawn = [randomization.draw(around, rng) for _ in range(draws)]
            results = evaluate_jobs(
                [Job(robot, terrain, protocol, settings_with(p, base)) for p in [around, *drawn]], executor=None
            )
            nominal.append(results[0].fitness)
            boxes.append([r.fitness for r in results[1:]])
            labels.append(f"{env}\n{system}")
            for k, (p, r) in enumerate(zip([around, *drawn], results, strict=True)):
                rows.append(
                    (
                        env,
                        system,
                        f.run,
                        f.robot_id,
                        f.terrain,
                        k,
                        r.fitness,
                        *(getattr(p, n) for n in p.__dataclass_fields__),
                    )
                )
    fig, ax = plt.subplots(figsize=(max(4.0, 1.3 * len(boxes) + 1.5), 3.8))
    if boxes:
        ax.boxplot(boxes)
        ax.scatter(range(1, len(boxes) + 1), nominal, marker="D", color="tab:orange", zorder=3, label="nominal physics")
        ax.set_xticks(range(1, len(boxes) + 1), labels, fontsize=7)
        ax.legend(fontsize=7)
    ax.set_ylabel("fitness")
    ax.grid(axis="y", alpha=0.3)
    save_figure(fig, out / "robustness.png")
    names = list(PhysicalParameters.__dataclass_fields__)
    write_csv(out / "robustness.csv", ["env", "system", "run", "robot_id", "terrain", "draw", "fitness", *names], rows)
    spread = "; ".join(
        f"{label.replace(chr(10), ' ')}: nominal {n:.3f}, perturbed {np.median(b):.3f} median, "
        f"{min(b):.3f} to {max(b):.3f}"
        for label, n, b in zip(labels, nominal, boxes, strict=True)
    )
    return Section(
        "Robustness of the best robots under perturbed physics",
        f"The best robot of each setup evaluated again in its last terrain under the experiment's protocol, "
        f"with the physics it evolved in (orange) and {draws} draws of friction, servo gains, torque, speed "
        "(log-uniform within the randomization's spread, 20 % if it evolved without) and latency (+-1 tick) "
        f"around it (draw 0 in the CSV is the nominal physics). {spread}.",
        ["robustness.png"],
        ["robustness.csv"],
    )
