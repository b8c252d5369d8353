"""What a real build differs in: the modules' mass (in the physics file, fitted or weighed) and
the servo-to-servo spread of torque (in the simulator, for realities outside the model)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from shared_cpg import load_robot
from sim.physics.evaluator import Protocol, evaluate
from sim.physics.model import PhysicsSettings, body_mass_kg, build_model
from sim.physics.robot_physics import (
    DEFAULT,
    FITTED,
    PhysicsFile,
    Randomization,
    load_physics,
    loads_physics,
    parameters_of,
    physics_to_dict,
    save_physics,
    settings_with,
)
from sim.physics.terrain import FLAT
from sim.reality import calibrate
from tests.sim.test_holdout import DURATION_S, TARGETS, _write_run

ROOT = Path(__file__).resolve().parents[2]
SPIDER = ROOT / "examples" / "spider.robot.json"


def _robot_mass(model: mujoco.MjModel) -> float:
    return float(model.body_mass[1:].sum())  # every body but the world (the ground has no mass)


def test_mass_scale_scales_every_module_and_the_default_changes_nothing():
    body = load_robot(SPIDER).body
    plain = build_model(body, terrain=FLAT)
    assert _robot_mass(plain) == pytest.approx(body_mass_kg(body))
    heavy = build_model(body, terrain=FLAT, physics=PhysicsSettings(mass_scale=1.3))
    assert _robot_mass(heavy) == pytest.approx(1.3 * body_mass_kg(body))
    assert np.allclose(heavy.body_inertia[1:], 1.3 * plain.body_inertia[1:])
    same = build_model(body, terrain=FLAT, physics=PhysicsSettings(mass_scale=1.0, servo_strength=()))
    assert same.body_mass.tolist() == plain.body_mass.tolist()
    assert same.actuator_forcerange.tolist() == plain.actuator_forcerange.tolist()


def test_servo_strength_spreads_the_stall_torque_servo_by_servo():
    body = load_robot(SPIDER).body
    plain = build_model(body, terrain=FLAT)
    spread = build_model(body, terrain=FLAT, physics=PhysicsSettings(servo_strength=(0.8, 1.1)))
    factors = spread.actuator_forcerange[:, 1] / plain.actuator_forcerange[:, 1]
    expected = [0.8 if k % 2 == 0 else 1.1 for k in range(plain.nu)]
    assert plain.nu >= 4 and np.allclose(factors, expected)
    with pytest.raises(ValueError, match="servo_strength"):
        PhysicsSettings(servo_strength=(0.0,))
    with pytest.raises(ValueError, match="mass_scale"):
        PhysicsSettings(mass_scale=9.0)


def test_the_physics_file_carries_the_mass_scale_and_older_files_read_as_one(tmp_path):
    heavy = replace(DEFAULT, module_mass_scale=1.25)
    assert settings_with(heavy).mass_scale == 1.25 and parameters_of(settings_with(heavy)) == heavy
    save_physics(PhysicsFile(heavy), tmp_path / "p.json")
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["parameters"]["module_mass_scale"] == 1.25 and load_physics(tmp_path / "p.json").parameters == heavy
    del doc["parameters"]["module_mass_scale"]
    assert loads_physics(json.dumps(doc)).parameters.module_mass_scale == 1.0
    doc["parameters"]["module_mass_scale"] = 3.0
    with pytest.raises(Exception, match=r"parameters\.module_mass_scale: .*\[0\.5, 2\.0\]"):
        loads_physics(json.dumps(doc), source="p.json")
    old = ROOT / "data" / "calibration" / "reality-novideo24" / "physics-simulated.json"
    assert load_physics(old).parameters.module_mass_scale == 1.0
    assert "module_mass_scale" not in FITTED and "module_mass_scale" in physics_to_dict(DEFAULT)["parameters"]


def test_randomization_keeps_the_measured_mass_and_draws_as_before():
    """The mass scale is a measurement: domain randomization keeps it, and draws the other
    parameters with the same random numbers as before it existed."""
    heavy = replace(DEFAULT, module_mass_scale=1.2)
    a = Randomization().draw(heavy, np.random.default_rng(3))
    b = Randomization().draw(DEFAULT, np.random.default_rng(3))
    assert a.module_mass_scale == 1.2 and replace(a, module_mass_scale=1.0) == b
    # five uniforms and one integer, as before the mass scale existed: the same stream afterwards
    rng = np.random.default_rng(3)
    Randomization().draw(heavy, rng)
    reference = np.random.default_rng(3)
    reference.uniform(-1.0, 1.0, size=5)
    reference.integers(-1, 2)
    assert rng.random() == reference.random()


@pytest.fixture(scope="module")
def heavy_runs(tmp_path_factory) -> Path:
    """Two runs of a spider whose modules weigh 40 % more than SPEC 1's."""
    root = tmp_path_factory.mktemp("heavy")
    robot = load_robot(SPIDER)
    physics = settings_with(replace(DEFAULT, module_mass_scale=1.4))
    sim = evaluate(robot, protocol=Protocol(DURATION_S + 1.2, TARGETS), physics=physics)
    for k, shift in enumerate((0.2, 0.35)):
        _write_run(root / robot.id / "flat" / f"run{k + 1:02d}", SPIDER, sim.trajectory, shift)
    return root


def test_the_fit_recovers_a_hidden_mass_scale_when_asked(heavy_runs):
    groups = calibrate.run_groups([load_robot(SPIDER)], [heavy_runs], None)
    result = calibrate.calibrate(
        groups, names=("module_mass_scale",), budget=16, bootstrap=2, bootstrap_budget=6, refine_budget=0, quiet=True
    )
    assert result.fitted.module_mass_scale == pytest.approx(1.4, rel=0.1)
    assert result.error_after_m < 0.5 * result.error_before_m
    lo, hi = result.interval["module_mass_scale"]
    assert lo <= 1.4 <= hi
    assert any(line.startswith("module_mass_scale") for line in calibrate.report_lines(result))
