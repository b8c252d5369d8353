"""The control loop against the real Adafruit driver on the fake chip, checked with tests/vectors."""

from __future__ import annotations

import math
import threading
import time

import pytest

from firmware_pi.camera import Detection
from firmware_pi.fake_bus import fake_servo_hat
from firmware_pi.hardware import hardware_from_dict
from firmware_pi.loop import SteppedClock, WallClock, WatchdogStop, run_control_loop
from firmware_pi.servos import angle_for_pulse, open_servo_bank, pulse_for_angle, pwm_step_us
from shared_cpg import JOINT_RANGE_RAD
from tests.firmware_pi.helpers import ROBOT_NAMES, hardware_dict, hinge_ids, vector_robot

RUN_S = 2.0


def _setup(robot, clock=None, **overrides):
    hw = hardware_from_dict(hardware_dict(hinge_ids(robot), **overrides), source="hw.json")
    bus, chip = fake_servo_hat(clock=clock.now) if clock is not None else fake_servo_hat()
    servos = [hw.servo_for_hinge(h) for h in hinge_ids(robot)]
    bank = open_servo_bank(bus, hw, servos)
    return hw, chip, bank, servos


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_pulses_match_the_vectors_through_the_calibration(name):
    robot, vectors = vector_robot(name)
    assert vectors["hinge_ids"] == hinge_ids(robot)
    clock = SteppedClock()
    hw, chip, bank, servos = _setup(robot, clock, slew_rate_rad_s=1000.0)  # no slew limit: pulses follow the brain
    stats = run_control_loop(robot, hw, bank, clock=clock, duration_s=RUN_S, neutral_hold_s=0.5)
    ticks = round(RUN_S * robot.control_hz)
    assert (stats.ticks, stats.missed_ticks, stats.ended_by) == (ticks, 0, "completed")
    step = pwm_step_us(chip.frequency_hz)
    for j, servo in enumerate(servos):
        writes = chip.history(servo.channel)
        assert len(writes) == ticks + 2  # one per tick, then neutral, then off
        for k in range(ticks):
            expected = pulse_for_angle(servo, vectors["unsteered"][k][j])
            assert abs(writes[k].pulse_us - expected) <= step, (name, servo.hinge, k)
            assert writes[k].time_s == pytest.approx(k / robot.control_hz)  # tick k at t = k / control_hz
        assert abs(writes[-2].pulse_us - servo.centre_us) <= step
        assert writes[-1].pulse_us is None
    assert chip.pulses_us() == [None] * 16


class _ScriptedTheta:
    """Detections whose theta follows the vectors' theta[k] at tick k (a camera stand-in)."""

    def __init__(self, thetas, control_hz):
        self.thetas, self.control_hz = thetas, control_hz

    def latest(self, now_s):
        k = round(now_s * self.control_hz)
        return Detection(now_s, k, self.thetas[k])


def test_steered_pulses_match_the_steered_vectors():
    robot, vectors = vector_robot("spider")
    hw, chip, bank, servos = _setup(robot, slew_rate_rad_s=1000.0)
    run_control_loop(
        robot,
        hw,
        bank,
        clock=SteppedClock(),
        duration_s=RUN_S,
        steering=_ScriptedTheta(vectors["theta"], robot.control_hz),
    )
    step = pwm_step_us(chip.frequency_hz)
    differs = 0
    for j, servo in enumerate(servos):
        writes = chip.history(servo.channel)
        for k in range(round(RUN_S * robot.control_hz)):
            assert abs(writes[k].pulse_us - pulse_for_angle(servo, vectors["steered"][k][j])) <= step
            differs += abs(vectors["steered"][k][j] - vectors["unsteered"][k][j]) > 0.05
    assert differs > 0  # steering really changed some pulses


def test_slew_limit_and_calibrated_clamp_hold_whatever_the_robot_asks():
    robot, vectors = vector_robot("plus")
    data = hardware_dict(hinge_ids(robot))
    for s in data["servos"]:
        s.update(min_pulse_us=s["centre_us"] - 150.0, max_pulse_us=s["centre_us"] + 150.0)
    hw = hardware_from_dict(data)
    bus, chip = fake_servo_hat()
    servos = [hw.servo_for_hinge(h) for h in hinge_ids(robot)]
    bank = open_servo_bank(bus, hw, servos)
    run_control_loop(robot, hw, bank, clock=SteppedClock(), duration_s=RUN_S)
    step = pwm_step_us(chip.frequency_hz)
    max_step_rad = hw.slew_rate_rad_s / robot.control_hz
    clamped = 0
    for servo in servos:
        pulses = [w.pulse_us for w in chip.history(servo.channel)[:-1]]
        assert all(servo.min_pulse_us - step <= p <= servo.max_pulse_us + step for p in pulses)
        clamped += sum(abs(p - servo.max_pulse_us) <= step or abs(p - servo.min_pulse_us) <= step for p in pulses)
        angles = [0.0] + [angle_for_pulse(servo, p) for p in pulses]
        jumps = [abs(b - a) for a, b in zip(angles, angles[1:], strict=False)]
        assert max(jumps) <= max_step_rad + step / servo.us_per_rad + 1e-9
    assert clamped > 0  # the brain asked for more than the limits allow (targets up to 1.047 rad)
    assert max(abs(a) for row in vectors["unsteered"] for a in row) > 150.0 / 600.0


class _LateClock(SteppedClock):
    """Oversleeps once, as a loaded machine would: wakes ``late_s`` after the deadline of tick ``k``."""

    def __init__(self, *, period_s, k, late_s):
        super().__init__()
        self.when, self.late_s = k * period_s, late_s

    def sleep_until(self, t_s, stop):
        super().sleep_until(t_s + (self.late_s if abs(t_s - self.when) < 1e-9 else 0.0), stop)


def test_late_wake_up_skips_ticks_and_keeps_the_gait_in_phase():
    robot, vectors = vector_robot("snake")
    hw, chip, bank, servos = _setup(robot, slew_rate_rad_s=1000.0)
    period = 1.0 / robot.control_hz
    stats = run_control_loop(
        robot, hw, bank, clock=_LateClock(period_s=period, k=10, late_s=2.5 * period), duration_s=RUN_S
    )
    assert stats.missed_ticks == 2 and stats.ticks == round(RUN_S * robot.control_hz) - 2
    assert stats.lateness_max_ms == pytest.approx(2.5 * period * 1e3)  # the wake-up, in full
    writes = chip.history(servos[0].channel)
    ticks_done = [k for k in range(40) if k not in (10, 11)]  # ticks 10 and 11 were missed
    step = pwm_step_us(chip.frequency_hz)
    for w, k in zip(writes, ticks_done, strict=False):
        assert abs(w.pulse_us - pulse_for_angle(servos[0], vectors["unsteered"][k][0])) <= step


def test_stop_event_ends_the_run_neutral_then_off():
    robot, _ = vector_robot("spider")
    hw, chip, bank, servos = _setup(robot)
    stop = threading.Event()
    clock = SteppedClock(on_advance=lambda t0, t1: stop.set() if t1 >= 0.5 else None)
    stats = run_control_loop(robot, hw, bank, clock=clock, duration_s=RUN_S, stop=stop)
    assert stats.ended_by == "stopped" and stats.ticks == 10
    step = pwm_step_us(chip.frequency_hz)
    for servo in servos:
        writes = chip.history(servo.channel)
        assert abs(writes[-2].pulse_us - servo.centre_us) <= step and writes[-1].pulse_us is None


def test_an_exception_in_the_loop_still_leaves_neutral_then_off():
    robot, _ = vector_robot("plus")
    hw, chip, bank, servos = _setup(robot)

    class Broken:
        def latest(self, now_s):
            if now_s >= 0.3:
                raise RuntimeError("camera exploded")
            return None

    with pytest.raises(RuntimeError, match="camera exploded"):
        run_control_loop(robot, hw, bank, clock=SteppedClock(), duration_s=RUN_S, steering=Broken())
    for servo in servos:
        writes = chip.history(servo.channel)
        assert len(writes) == 6 + 2 and writes[-1].pulse_us is None
        assert writes[-2].pulse_us == pytest.approx(servo.centre_us, abs=pwm_step_us(chip.frequency_hz))


def test_watchdog_stops_a_stalled_loop_and_nothing_is_written_after():
    robot, _ = vector_robot("snake")
    hw, chip, bank, servos = _setup(robot)

    class Stalling:
        def latest(self, now_s):
            if self.start is None:
                self.start = now_s
            if now_s - self.start >= 0.2 and not self.stalled:
                self.stalled = True
                time.sleep(1.5)  # the loop hangs here, three times the watchdog's limit
            return None

        start = None
        stalled = False

    events = []
    with pytest.raises(WatchdogStop, match="stalled"):
        run_control_loop(
            robot,
            hw,
            bank,
            clock=WallClock(),
            duration_s=RUN_S,
            steering=Stalling(),
            watchdog_timeout_s=0.5,
            on_event=lambda level, message, t: events.append((level, message)),
        )
    assert any(level == "ERROR" and "watchdog" in message for level, message in events)
    for servo in servos:
        writes = chip.history(servo.channel)
        first_off = next(i for i, w in enumerate(writes) if w.pulse_us is None)
        assert all(w.pulse_us is None for w in writes[first_off:])  # never re-energised, no neutral
        assert first_off >= 1  # it was running before the stall
    assert bank.tripped


def test_joint_range_matches_the_servo_spec():
    assert math.isclose(JOINT_RANGE_RAD, 1.047)
