"""Properties over random robots and random calibrations (hypothesis)."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_pi.fake_bus import fake_servo_hat
from firmware_pi.hardware import Hardware, ServoCalibration, dumps_hardware, loads_hardware
from firmware_pi.loop import SteppedClock, run_control_loop
from firmware_pi.servos import open_servo_bank, pulse_for_angle, pwm_step_us
from shared_cpg import Controller
from tests.strategies import robots


@st.composite
def hardware_for(draw, hinge_ids: list[int]) -> Hardware:
    channels = draw(st.permutations(list(range(16))))[: len(hinge_ids)]
    servos = []
    for hinge, channel in zip(hinge_ids, channels, strict=True):
        low = draw(st.floats(500.0, 1400.0))
        high = draw(st.floats(1600.0, 2500.0))
        servos.append(
            ServoCalibration(
                hinge=hinge,
                channel=channel,
                centre_us=draw(st.floats(low, high)),
                direction=draw(st.sampled_from((1, -1))),
                us_per_rad=draw(st.floats(100.0, 1500.0)),
                min_pulse_us=low,
                max_pulse_us=high,
            )
        )
    order = draw(st.permutations(servos))  # the file may list them in any order
    return Hardware(servos=tuple(order), pwm_hz=draw(st.sampled_from((50.0, 60.0, 100.0))), slew_rate_rad_s=1000.0)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_every_pulse_is_the_clamped_calibration_of_the_brain(data):
    robot = data.draw(robots(min_hinges=1))
    hinge_ids = [h.id for h in robot.body.hinges]
    hw = data.draw(hardware_for(hinge_ids))
    servos = [hw.servo_for_hinge(h) for h in hinge_ids]
    clock = SteppedClock()
    bus, chip = fake_servo_hat(clock=clock.now)
    bank = open_servo_bank(bus, hw, servos)
    run_control_loop(robot, hw, bank, clock=clock, duration_s=0.5, neutral_hold_s=0.0)
    reference = Controller(robot)
    expected = [reference.tick(None) for _ in range(10)]
    step = pwm_step_us(chip.frequency_hz)
    for j, servo in enumerate(servos):
        writes = chip.history(servo.channel)
        assert len(writes) == 12
        for k in range(10):
            assert abs(writes[k].pulse_us - pulse_for_angle(servo, expected[k][j])) <= step / 2 + 1e-6
            assert servo.min_pulse_us - step / 2 <= writes[k].pulse_us <= servo.max_pulse_us + step / 2
        assert writes[-1].pulse_us is None
    untouched = set(range(16)) - {s.channel for s in servos}
    assert all(not chip.history(ch) for ch in untouched)


@settings(max_examples=50, deadline=None)
@given(data=st.data())
def test_hardware_files_round_trip(data):
    n = data.draw(st.integers(0, 10))
    hw = data.draw(hardware_for(list(range(1, n + 1))))
    assert loads_hardware(dumps_hardware(hw)) == hw
