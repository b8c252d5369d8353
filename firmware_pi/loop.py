"""The control loop: the exported brain ticking at the robot's control rate on a monotonic clock.

Tick k is due at ``start + k / control_hz`` (deadline scheduling): a late tick never delays
the ones after it, so the run does not drift however long it lasts. At each tick the loop

1. reads the newest camera detection without waiting (theta, or None: no target seen);
2. asks the robot's :class:`shared_cpg.Controller` for the joint targets (CPG + steering);
3. limits their rate of change (slew limit of the hardware file);
4. writes the calibrated, clamped pulses through the :class:`firmware_pi.servos.ServoBank`;
5. feeds the watchdog and logs targets, pulses, theta and its own timing.

If the loop wakes more than a whole period late, the missed ticks are counted and the CPG is
advanced through them (without writing to the servos), so the gait stays in phase with the
clock. Lateness (wake-up time minus the deadline slept for, so a stall shows in full) and
compute time are measured for every tick.

Whatever ends the run (the duration, a signal, the watchdog, an exception) the loop puts
every servo in the neutral pose, holds it briefly, and then turns the PWM off.

Clocks: :class:`WallClock` (the robot: ``time.monotonic``) and :class:`SteppedClock` (time that
moves only when the loop sleeps: tests, and the base of the simulated plant's clock).
"""

from __future__ import annotations

import statistics
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from shared_cpg import Controller, Robot

from .hardware import Hardware
from .servos import ServoBank, SlewLimiter, Watchdog


class Clock(Protocol):
    """Seconds on a monotonic scale, a way to sleep until a time, and wall time for logs."""

    def now(self) -> float: ...

    def sleep_until(self, t_s: float, stop: threading.Event) -> None: ...

    def epoch_ns(self, t_s: float) -> int: ...


class WallClock:
    """``time.monotonic`` for scheduling; log times are UTC nanoseconds anchored at creation."""

    def __init__(self) -> None:
        self._mono0 = time.monotonic()
        self._epoch0_ns = time.time_ns()

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t_s: float, stop: threading.Event) -> None:
        remaining = t_s - time.monotonic()
        if remaining > 0:
            stop.wait(remaining)

    def epoch_ns(self, t_s: float) -> int:
        return self._epoch0_ns + round((t_s - self._mono0) * 1e9)


class SteppedClock:
    """A clock that moves only when someone sleeps on it; ``on_advance(t0, t1)`` runs the world.

    With no ``on_advance`` it is a perfect, instant clock (tests of the loop's logic).
    """

    def __init__(self, *, start_s: float = 0.0, on_advance: Callable[[float, float], None] | None = None):
        self.t_s = start_s
        self.on_advance = on_advance
        self._epoch0_ns = time.time_ns()

    def now(self) -> float:
        return self.t_s

    def sleep_until(self, t_s: float, stop: threading.Event) -> None:
        if t_s > self.t_s and not stop.is_set():
            before = self.t_s
            if self.on_advance is not None:
                self.on_advance(before, t_s)
            self.t_s = t_s

    def epoch_ns(self, t_s: float) -> int:
        return self._epoch0_ns + round(t_s * 1e9)


class WatchdogStop(RuntimeError):
    """The watchdog turned the outputs off because the loop stalled."""


@dataclass(frozen=True)
class TickRecord:
    """What one tick did (passed to ``on_tick`` for progress and logging)."""

    tick: int
    time_s: float
    lateness_s: float
    compute_s: float
    missed: int
    theta_rad: float | None
    targets_rad: tuple[float, ...]
    commanded_rad: tuple[float, ...]
    pulses_us: tuple[float, ...]


@dataclass(frozen=True)
class LoopStats:
    """Timing and steering figures of a finished run."""

    ticks: int
    planned_ticks: int
    missed_ticks: int
    duration_s: float
    lateness_mean_ms: float
    lateness_max_ms: float
    compute_mean_ms: float
    compute_max_ms: float
    target_seen_ticks: int
    ended_by: str

    def line(self) -> str:
        seen = 100.0 * self.target_seen_ticks / self.ticks if self.ticks else 0.0
        return (
            f"{self.ticks}/{self.planned_ticks} ticks in {self.duration_s:.2f} s ({self.ended_by}), "
            f"lateness mean {self.lateness_mean_ms:.2f} ms max {self.lateness_max_ms:.2f} ms, "
            f"{self.missed_ticks} missed, compute mean {self.compute_mean_ms:.2f} ms max {self.compute_max_ms:.2f} ms, "
            f"target seen {seen:.0f}% of ticks"
        )


class Steering(Protocol):
    def latest(self, now_s: float | None = None) -> Any: ...


@dataclass
class _Tally:
    """The running figures of a loop: per-tick lateness and compute time, missed and seen counts."""

    lateness: list[float] = field(default_factory=list)
    compute: list[float] = field(default_factory=list)
    missed: int = 0
    seen_ticks: int = 0
    ticks: int = 0
    was_seen: bool | None = None

    def stats(self, *, planned: int, duration_s: float, ended_by: str) -> LoopStats:
        """The finished run's :class:`LoopStats` (means and maxima in ms; 0 with no ticks)."""
        lateness, compute = self.lateness, self.compute
        return LoopStats(
            ticks=self.ticks,
            planned_ticks=planned,
            missed_ticks=self.missed,
            duration_s=duration_s,
            lateness_mean_ms=1e3 * statistics.fmean(lateness) if lateness else 0.0,
            lateness_max_ms=1e3 * max(lateness) if lateness else 0.0,
            compute_mean_ms=1e3 * statistics.fmean(compute) if compute else 0.0,
            compute_max_ms=1e3 * max(compute) if compute else 0.0,
            target_seen_ticks=self.seen_ticks,
            ended_by=ended_by,
        )


@dataclass(frozen=True)
class _Wiring:
    """What every tick of one run uses: schedule, brain, servos, watchdog and callbacks."""

    clock: Clock
    stop: threading.Event
    bank: ServoBank
    controller: Controller
    slew: SlewLimiter
    watchdog: Watchdog
    steering: Steering | None
    on_tick: Callable[[TickRecord], None] | None
    event: Callable[[str, str, float], None]
    start_s: float
    period_s: float
    planned: int


def run_control_loop(
    robot: Robot,
    hardware: Hardware,
    bank: ServoBank,
    *,
    clock: Clock,
    duration_s: float,
    steering: Steering | None = None,
    stop: threading.Event | None = None,
    watchdog_timeout_s: float = 0.5,
    neutral_hold_s: float = 0.5,
    on_tick: Callable[[TickRecord], None] | None = None,
    on_event: Callable[[str, str, float], None] | None = None,
) -> LoopStats:
    """Run the robot's brain on the servos for ``duration_s`` (or until ``stop`` is set).

    Args:
        robot: the robot (its brain and control rate).
        hardware: the validated hardware file (slew rate).
        bank: the robot's servos in hinge order (:func:`firmware_pi.servos.open_servo_bank`).
        clock: scheduling clock (:class:`WallClock` on the robot).
        duration_s: run length; ``round(duration_s * control_hz)`` ticks.
        steering: gives the newest camera detection (``.latest(now)``, with ``.theta_rad``);
            None = no camera, the brain runs unsteered.
        stop: set it (signal handler) to end the run early; the shutdown still happens.
        watchdog_timeout_s: outputs go off if no tick happens for this long.
        neutral_hold_s: how long the neutral pose is held before the PWM goes off.
        on_tick: called after every tick with its :class:`TickRecord`.
        on_event: called with (level, message, time_s) for notable events (target lost...).

    Returns:
        The run's :class:`LoopStats`. The servos are neutral, then off, when this returns or raises.

    Raises:
        WatchdogStop: the loop stalled for longer than ``watchdog_timeout_s``.
    """
    stop = stop or threading.Event()
    period_s = 1.0 / robot.control_hz
    planned = round(duration_s * robot.control_hz)
    controller = Controller(robot)
    slew = SlewLimiter(hardware.slew_rate_rad_s, dt_s=period_s, n=len(bank.servos))

    def event(level: str, message: str, t_s: float) -> None:
        if on_event is not None:
            on_event(level, message, t_s)

    watchdog = Watchdog(
        bank, timeout_s=watchdog_timeout_s, clock=clock.now, on_trip=lambda m: event("ERROR", m, clock.now())
    )
    tally = _Tally()
    start_s = clock.now()
    wiring = _Wiring(
        clock=clock,
        stop=stop,
        bank=bank,
        controller=controller,
        slew=slew,
        watchdog=watchdog,
        steering=steering,
        on_tick=on_tick,
        event=event,
        start_s=start_s,
        period_s=period_s,
        planned=planned,
    )
    watchdog.start()
    try:
        ended_by = _run_ticks(wiring, tally)
    finally:
        watchdog.stop()
        end_s = clock.now()
        shutdown(bank, clock=clock, hold_s=neutral_hold_s, on_event=event)
    return tally.stats(planned=planned, duration_s=end_s - start_s, ended_by=ended_by)


def _run_ticks(w: _Wiring, tally: _Tally) -> str:
    """Tick on the deadline schedule until the planned ticks are done; returns how the run ended."""
    k = 0
    while k < w.planned:
        deadline = w.start_s + k * w.period_s
        w.clock.sleep_until(deadline, w.stop)
        if w.stop.is_set():
            return "stopped"
        if w.bank.tripped:
            raise WatchdogStop(w.bank.trip_reason)
        now = w.clock.now()
        late_s = now - deadline  # wake-up lateness against the deadline slept for
        late_s = 0.0 if abs(late_s) < 1e-9 else late_s  # float dust of k * period
        skipped = _catch_up(w, late_s, k)
        k += skipped
        tally.missed += skipped
        _tick(w, tally, k=k, now=now, late_s=late_s, skipped=skipped)
        k += 1
    w.clock.sleep_until(w.start_s + w.planned * w.period_s, w.stop)  # hold the last command for its period
    return "stopped" if w.stop.is_set() else "completed"


def _catch_up(w: _Wiring, late_s: float, k: int) -> int:
    """Advance the CPG through the ticks a late wake-up missed (nothing written); returns how many."""
    behind = int(late_s // w.period_s)
    if behind < 1:
        return 0
    # woke a whole period or more late: keep the CPG in phase with the clock
    skipped = min(behind, w.planned - 1 - k)
    for _ in range(skipped):
        w.controller.tick(None)  # not written: the servos keep the last command
    return skipped


def _tick(w: _Wiring, tally: _Tally, *, k: int, now: float, late_s: float, skipped: int) -> None:
    """One tick: steer, write the slew-limited pulses, feed the watchdog, then count and report it."""
    t_compute = time.perf_counter()
    detection = w.steering.latest(now) if w.steering is not None else None
    theta = detection.theta_rad if detection is not None else None
    targets = w.controller.tick(theta)
    commanded = w.slew.step(targets)
    pulses = w.bank.command_angles(commanded)
    if w.bank.tripped:
        raise WatchdogStop(w.bank.trip_reason)
    w.watchdog.feed()
    compute_s = time.perf_counter() - t_compute
    tally.ticks += 1
    seen = theta is not None
    tally.seen_ticks += seen
    if w.steering is not None and seen != tally.was_seen:
        w.event(
            "INFO" if seen else "WARNING",
            "target seen: steering" if seen else "no target seen: no steering",
            now,
        )
        tally.was_seen = seen
    tally.lateness.append(late_s)
    tally.compute.append(compute_s)
    if w.on_tick is not None:
        record = TickRecord(
            k, now - w.start_s, late_s, compute_s, skipped, theta, tuple(targets), tuple(commanded), tuple(pulses)
        )
        w.on_tick(record)


def shutdown(
    bank: ServoBank,
    *,
    clock: Clock,
    hold_s: float = 0.5,
    on_event: Callable[[str, str, float], None] | None = None,
) -> None:
    """Neutral pose, hold it ``hold_s``, then PWM off. After a watchdog stop: straight to off
    (a loop that stalled is not trusted to re-energise the servos)."""
    if not bank.tripped:
        bank.neutral()
        if on_event is not None:
            on_event("INFO", "servos neutral", clock.now())
        clock.sleep_until(clock.now() + hold_s, threading.Event())
    bank.off()
    if on_event is not None:
        on_event("INFO", "servo PWM off", clock.now())
