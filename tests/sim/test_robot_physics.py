"""The physics file: strict reading, what its parameters do to the model and the control loop,
domain randomization, and the --physics option of sim.evaluate and sim.gap."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from shared_cpg import load_robot
from sim import evaluate as evaluate_cli
from sim.physics.evaluator import PHYSICAL_PROTOCOL, BodyEvaluator, Protocol, evaluate
from sim.physics.model import PhysicsSettings, build_model
from sim.physics.robot_physics import (
    DEFAULT,
    RANGES,
    PhysicalParameters,
    PhysicsFile,
    PhysicsFileError,
    Randomization,
    load_physics,
    loads_physics,
    parameters_of,
    physics_to_dict,
    save_physics,
    settings_with,
)
from sim.physics.terrain import FLAT

ROOT = Path(__file__).resolve().parents[2]
SNAKE = ROOT / "examples" / "snake.robot.json"
WEAK = PhysicalParameters(0.6, 3.0, 0.1, 0.6, 4.0, 2)


def _doc(**parameters) -> dict:
    return {
        "format": "physics-parameters",
        "version": 2,
        "parameters": {**physics_to_dict(DEFAULT)["parameters"], **parameters},
    }


def test_round_trip_and_defaults(tmp_path):
    path = tmp_path / "physics.json"
    original = PhysicsFile(WEAK, {"sliding_friction": 0.02}, {"sliding_friction": True}, {"note": "test"})
    save_physics(original, path)
    loaded = load_physics(path)
    assert (loaded.parameters, loaded.uncertainty, loaded.identified, loaded.fit) == (
        WEAK,
        {"sliding_friction": 0.02},
        {"sliding_friction": True},
        {"note": "test"},
    )
    assert settings_with(DEFAULT) == PhysicsSettings()  # the defaults change nothing
    assert parameters_of(settings_with(WEAK)) == WEAK


@pytest.mark.parametrize(
    ("change", "field", "expected"),
    [
        ({"parameters": {"servo_kp": 5.0}}, "parameters.sliding_friction", "missing required field"),
        ({"extra": 1}, "extra", "unknown field"),
        ({"format": "hardware.json"}, "format", "expected 'physics-parameters'"),
        ({"version": 3}, "version", "expected one of (1, 2)"),
        (
            {"parameters": {**_doc()["parameters"], "sliding_friction": 9.0}},
            "parameters.sliding_friction",
            "[0.05, 3.0]",
        ),
        (
            {"parameters": {**_doc()["parameters"], "control_latency_s": 0.07}},
            "parameters.control_latency_s",
            "expected a multiple of 0.05 s (the simulator delays by whole ticks of the 20 Hz control rate), got 0.07",
        ),
        (
            {"parameters": {**_doc()["parameters"], "control_latency_s": 2}},
            "parameters.control_latency_s",
            "[0.0, 1.0]",
        ),
        (
            {"version": 1, "parameters": {**_doc()["parameters"]}},
            "parameters.control_latency_s",
            "unknown field",
        ),
        ({"parameters": {**_doc()["parameters"], "warp": 1}}, "parameters.warp", "unknown field"),
        ({"identified": {"servo_kp": "yes"}}, "identified.servo_kp", "true or false"),
        ({"uncertainty": {"servo_kp": -1}}, "uncertainty.servo_kp", "expected a number in [0.0"),
    ],
)
def test_strict_reader_names_the_field(change, field, expected):
    doc = {**_doc(), **change}
    with pytest.raises(PhysicsFileError) as caught:
        loads_physics(json.dumps(doc), source="p.json")
    message = str(caught.value)
    assert message.startswith(f"p.json: {field}: ") and expected in message and "\n" not in message


def test_the_file_holds_the_latency_in_seconds_and_version_1_files_still_read(tmp_path):
    """Version 2 writes seconds (a physical constant); a version-1 file's ticks read as ticks of
    the 20 Hz control rate it was fitted at, the committed fits' files included, and its
    uncertainty in ticks becomes seconds when written again."""
    doc = physics_to_dict(PhysicsFile(WEAK, {"control_latency_ticks": 0.5}, {"control_latency_ticks": True}))
    assert doc["version"] == 2 and doc["parameters"]["control_latency_s"] == 0.1
    assert doc["uncertainty"] == {"control_latency_s": 0.025} and doc["identified"] == {"control_latency_s": True}
    assert "control_latency_ticks" not in doc["parameters"]
    back = loads_physics(json.dumps(doc))
    assert back.parameters == WEAK and back.uncertainty == {"control_latency_ticks": 0.5}
    old = ROOT / "data" / "calibration" / "reality-novideo24" / "physics-simulated.json"
    raw = json.loads(old.read_text())
    assert raw["version"] == 1
    loaded = load_physics(old)
    assert loaded.parameters.control_latency_ticks == raw["parameters"]["control_latency_ticks"]
    assert loaded.parameters.sliding_friction == raw["parameters"]["sliding_friction"]
    assert loaded.identified["control_latency_ticks"] == raw["identified"]["control_latency_ticks"]
    save_physics(loaded, tmp_path / "again.json")
    again = json.loads((tmp_path / "again.json").read_text())
    assert again["parameters"]["control_latency_s"] == pytest.approx(raw["parameters"]["control_latency_ticks"] / 20)
    assert load_physics(tmp_path / "again.json").parameters == loaded.parameters


def test_nan_is_refused():
    text = json.dumps(_doc()).replace('"servo_kd": 0.05', '"servo_kd": NaN')
    with pytest.raises(PhysicsFileError, match="parameters.servo_kd: expected a finite number"):
        loads_physics(text, source="p.json")


def test_parameters_reach_the_compiled_model():
    model = build_model(load_robot(SNAKE).body, terrain=FLAT, physics=settings_with(WEAK))
    for k in range(model.nu):
        resistance, motor_constant, _, _, kp, _, kd, voltage = model.actuator_gainprm[k][:8]
        assert (kp, kd) == (3.0, 0.1)
        assert motor_constant * voltage / resistance == pytest.approx(0.6)  # stall torque
        assert voltage / motor_constant == pytest.approx(4.0)  # no-load speed
        assert tuple(model.actuator_forcerange[k]) == (-0.6, 0.6)
    assert np.allclose(model.geom_friction[:, 0], 0.6)


def test_latency_delays_the_joint_targets_by_whole_ticks():
    robot = load_robot(SNAKE)
    protocol = Protocol(2.0, ())  # no steering: the targets do not depend on the pose

    def record(latency: int) -> np.ndarray:
        rows = []
        physics = replace(PhysicsSettings(), latency_ticks=latency)
        evaluator = BodyEvaluator(robot.body, protocol=protocol, physics=physics)
        evaluator.evaluate(
            robot.brain, control_hz=robot.control_hz, on_tick=lambda k, theta, ctrl: rows.append(ctrl.copy())
        )
        return np.array(rows)

    now, late = record(0), record(2)
    assert np.array_equal(late[2:], now[:-2])
    assert not late[:2].any()  # the servos hold the spawn pose until the first targets arrive
    # the batch path applies the same delay
    physics = replace(PhysicsSettings(), latency_ticks=2)
    one = BodyEvaluator(robot.body, protocol=PHYSICAL_PROTOCOL, physics=physics).evaluate(robot.brain)
    many = BodyEvaluator(robot.body, protocol=PHYSICAL_PROTOCOL, physics=physics).evaluate_many([robot.brain] * 2)
    assert many[0] == one and many[1] == one


def test_weaker_servos_and_latency_change_the_walk():
    robot = load_robot(SNAKE)
    default = evaluate(robot, protocol=PHYSICAL_PROTOCOL)
    weak = evaluate(robot, protocol=PHYSICAL_PROTOCOL, physics=settings_with(WEAK))
    assert default.trajectory[-1] != weak.trajectory[-1]
    assert evaluate(robot, protocol=PHYSICAL_PROTOCOL, physics=settings_with(DEFAULT)) == default


def test_randomization_is_deterministic_and_stays_in_its_ranges():
    r = Randomization(spread=0.2, latency_spread=1)
    draws = [r.draw(WEAK, np.random.default_rng(7)) for _ in range(2)]
    assert draws[0] == draws[1]
    rng = np.random.default_rng(0)
    many = [r.draw(WEAK, rng) for _ in range(200)]
    friction = np.array([d.sliding_friction for d in many])
    assert friction.min() >= 0.6 / 1.2 - 1e-12 and friction.max() <= 0.6 * 1.2 + 1e-12
    assert friction.std() > 0.02
    assert {d.control_latency_ticks for d in many} == {1, 2, 3}
    assert all(RANGES["servo_kd"][0] <= d.servo_kd <= RANGES["servo_kd"][1] for d in many)
    with pytest.raises(ValueError, match="spread"):
        Randomization(spread=-0.1)


def test_evaluate_cli_takes_physics_and_refuses_a_bad_file(tmp_path, capsys):
    path = tmp_path / "physics.json"
    save_physics(WEAK, path)
    assert evaluate_cli.main([str(SNAKE), "--protocol", "physical", "--physics", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["physics"]["latency_ticks"] == 2 and doc["physics"]["servo"]["effort_nm"] == 0.6
    expected = evaluate(load_robot(SNAKE), protocol=PHYSICAL_PROTOCOL, physics=settings_with(WEAK))
    assert doc["fitness"] == expected.fitness
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_doc(servo_kp=-1)))
    assert evaluate_cli.main([str(SNAKE), "--physics", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "parameters.servo_kp" in err and str(bad) in err
