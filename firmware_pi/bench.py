"""Benchmarks of the firmware's time budgets: ``python -m firmware_pi.bench``.

Every figure is printed as a ratio against a reference measured in the same run, so it reads
the same on a laptop and on the Pi:

* control tick (brain + slew limit + pulses through the Adafruit driver) against the control
  period (50 ms at 20 Hz): the share of each period the loop needs;
* red-target detection per frame against the camera's frame period;
* MCAP logging of one tick against the control period;
* wall-clock scheduling: lateness of a real-time run on the fake bus (mean and max, and the
  drift of the last tick against its deadline);
* software in the loop (``--sil``): a whole physical-protocol run with the rendered camera
  against the simulated time it covers, and against ``sim.physics.evaluator.evaluate`` of the robot.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from shared_cpg import Controller, load_robot
from shared_cpg.cli import OneLineParser, number
from shared_cpg.protocol import PHYSICAL_PROTOCOL

from .fake_bus import fake_servo_hat
from .hardware import CameraSettings, default_hardware
from .loop import WallClock, run_control_loop
from .servos import SlewLimiter, open_servo_bank

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_ROBOT = ROOT / "tests" / "vectors" / "spider.robot.json"


def _best_of(fn, *, repeat: int, number: int) -> float:
    """Seconds per call: the best of ``repeat`` batches of ``number`` calls."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def bench_tick(robot) -> float:
    hw = default_hardware([h.id for h in robot.body.hinges])
    bus, _ = fake_servo_hat()
    bank = open_servo_bank(bus, hw, hw.servos)
    controller = Controller(robot)
    slew = SlewLimiter(hw.slew_rate_rad_s, dt_s=1 / robot.control_hz, n=len(hw.servos))

    def tick() -> None:
        bank.command_angles(slew.step(controller.tick(0.3)))

    return _best_of(tick, repeat=5, number=200)


def bench_detector(width: int, height: int) -> float:
    import cv2

    from .camera import RedTargetDetector

    rng = np.random.default_rng(0)
    frame = rng.integers(60, 160, size=(height, width, 3), dtype=np.uint8)
    cv2.rectangle(
        frame, (width // 2, height // 3), (width // 2 + width // 10, height // 3 + width // 10), (30, 20, 210), -1
    )
    detector = RedTargetDetector(CameraSettings(width_px=width, height_px=height))
    return _best_of(lambda: detector.detect(frame), repeat=5, number=50)


def bench_log_tick(n_hinges: int) -> float:
    from mcap_log import McapLog

    with tempfile.TemporaryDirectory() as tmp:
        log = McapLog(Path(tmp) / "b.mcap")
        k = [0]

        def one() -> None:
            k[0] += 1
            t = k[0] * 50_000_000
            targets = [0.1 * i for i in range(n_hinges)]
            log.log(
                "/joints",
                {"tick": k[0], "t_s": k[0] * 0.05, "targets_rad": targets, "commanded_rad": targets},
                time_ns=t,
            )
            log.log(
                "/pulses", {"tick": k[0], "channels": list(range(n_hinges)), "pulse_us": [1500.0] * n_hinges}, time_ns=t
            )
            log.log("/steering", {"tick": k[0], "seen": True, "theta_rad": 0.1}, time_ns=t)
            log.log("/loop", {"tick": k[0], "lateness_ms": 0.1, "compute_ms": 0.2, "missed": 0}, time_ns=t)

        seconds = _best_of(one, repeat=3, number=500)
        log.close()
    return seconds


def bench_wall_schedule(robot, duration_s: float):
    hw = default_hardware([h.id for h in robot.body.hinges])
    bus, _ = fake_servo_hat()
    bank = open_servo_bank(bus, hw, hw.servos)
    records = []
    stats = run_control_loop(
        robot, hw, bank, clock=WallClock(), duration_s=duration_s, neutral_hold_s=0.0, on_tick=records.append
    )
    period = 1.0 / robot.control_hz
    last = records[-1]
    drift_ms = 1e3 * (last.time_s - last.tick * period)  # the last tick against its own deadline
    return stats, drift_ms


def bench_sil(robot, duration_s: float) -> None:
    from gpiozero.pins.mock import MockFactory, MockPWMPin

    from .plant_sim import SimPlant
    from .run import run

    hw = default_hardware([h.id for h in robot.body.hinges])
    t0 = time.perf_counter()
    plant = SimPlant(robot, hw, duration_s=duration_s, compare=True)
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        result = run(
            robot,
            hw,
            bus=plant.bus,
            clock=plant.clock,
            duration_s=duration_s,
            frame_source=plant.frame_source,
            pin_factory=MockFactory(pin_class=MockPWMPin),
            plant=plant,
            neutral_hold_s=0.0,
        )
    finally:
        plant.close()
    evaluate_s = result.plant_summary["reference_wall_s"]  # sim.physics.evaluator.evaluate, timed by the plant
    sil_s = time.perf_counter() - t0 - evaluate_s
    print(
        f"software in the loop: {duration_s:g} s simulated in {sil_s:.2f} s wall ({duration_s / sil_s:.1f}x real time), "
        f"{plant.frames_rendered} frames rendered ({plant.camera_note or 'camera on'}), setup {setup_s:.2f} s"
    )
    print(
        f"  sim.physics.evaluator.evaluate of the same robot: {evaluate_s:.2f} s -> SIL costs {sil_s / evaluate_s:.1f}x an evaluation"
    )
    print(f"  {result.summary_line()}")


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m firmware_pi.bench", description=__doc__.splitlines()[0])
    p.add_argument("--robot", default=str(DEFAULT_ROBOT), help="robot.json to time (default: the spider test vector)")
    p.add_argument(
        "--wall-s",
        type=number(0.0, 3600.0, low_open=True),
        default=5.0,
        help="length of the real-time scheduling run (default: %(default)s)",
    )
    p.add_argument("--sil", action="store_true", help="also time a software-in-the-loop run (needs the [sim] extra)")
    args = p.parse_args(argv)
    robot = load_robot(args.robot)
    period_s = 1.0 / robot.control_hz
    n = len(robot.body.hinges)
    tick_s = bench_tick(robot)
    print(f"robot {robot.id}: {n} hinges, {robot.control_hz:g} Hz (period {1e3 * period_s:.0f} ms)")
    print(
        f"control tick (CPG + steering + slew + {n} pulses via adafruit_pca9685 on the fake bus): "
        f"{1e3 * tick_s:.3f} ms = {100 * tick_s / period_s:.2f}% of the period"
    )
    log_s = bench_log_tick(n)
    print(
        f"MCAP logging of one tick (4 JSON messages): {1e3 * log_s:.3f} ms = {100 * log_s / period_s:.2f}% of the period"
    )
    for w, h in ((320, 240), (640, 480)):
        det_s = bench_detector(w, h)
        frame_period = 1.0 / 15.0
        print(
            f"red-target detection {w}x{h}: {1e3 * det_s:.2f} ms = {100 * det_s / frame_period:.1f}% of a 15 fps frame period"
        )
    stats, drift_ms = bench_wall_schedule(robot, args.wall_s)
    print(
        f"real-time run {args.wall_s:g} s on the wall clock: {stats.line()}; last tick {drift_ms:+.2f} ms from its deadline"
    )
    lateness = [stats.lateness_mean_ms, stats.lateness_max_ms]
    print(
        f"  lateness mean/max = {lateness[0] / (1e3 * period_s) * 100:.2f}% / {lateness[1] / (1e3 * period_s) * 100:.1f}% of the period"
    )
    if args.sil:
        bench_sil(robot, PHYSICAL_PROTOCOL.duration_s)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
