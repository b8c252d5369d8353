"""From per-frame tag poses to the scored 5 Hz trajectory of a run.

Steps, each a function so tests and tools can run them one by one:

1. :func:`reject_outliers`: a pose further than ``tolerance_m`` from the median of its
   neighbours within +-``window_s`` (or whose heading is off by more than ``tolerance_rad``) is
   dropped. The robot moves a few centimetres per second, so the local median is where it is.
2. :func:`find_gaps`: where no pose was kept for longer than ``max_interval_s``, the track has a
   gap (the robot was hidden or left the view). Gaps are never bridged by smoothing.
3. :func:`smooth`: per continuous segment, a median filter (3) then a Savitzky-Golay filter
   (9 samples, quadratic, 0.3 s at 30 fps), on x, y and the unwrapped heading. This removes
   the jitter that would otherwise inflate the path length the fitness penalises (omega * L)
   but keeps the core's real sway: a robot's gait rocks its core at 1-3 Hz and the simulator's
   path length counts that sway, so a longer window (docs/field-notes.md: 5 then 15) would make real runs
   look straighter than simulated ones. On the twin's gecko run with 3 mm added jitter, 3/9
   gave 1.8 mm median and 4.7 mm max error, 5/15 1.8 mm and 8.8 mm.
4. :func:`resample`: linear interpolation at 5 Hz over [t0, t0 + duration]; a sample inside a
   gap is interpolated across it (a straight line, never a jump) and marked ``gap``; samples
   before the first or after the last pose hold the nearest pose and are marked too.
5. :func:`to_start_frame`: floor coordinates into the scorer's frame, the robot's start frame:
   origin at the start point S, +x along the start heading h0, +y to its left (the simulation
   spawns robots at the origin facing +x, so simulated and tracked runs share targets).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shared_cpg.tracked_run import TrajectorySample as Sample


@dataclass(frozen=True)
class Observation:
    """The tag's floor pose in one frame (heading of the robot's +x from floor +x)."""

    frame: int
    t_s: float
    x_m: float
    y_m: float
    heading_rad: float


@dataclass(frozen=True)
class Gap:
    """No kept pose between ``after_s`` (last pose before) and ``before_s`` (first pose after)."""

    after_s: float
    before_s: float

    @property
    def duration_s(self) -> float:
        return self.before_s - self.after_s


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def reject_outliers(
    observations: Sequence[Observation],
    *,
    window_s: float = 0.25,
    tolerance_m: float = 0.03,
    tolerance_rad: float = math.radians(25),
) -> tuple[list[Observation], list[Observation]]:
    """(kept, rejected): poses far from the median of their neighbours in time are rejected."""
    if len(observations) < 3:
        return list(observations), []
    t = np.array([o.t_s for o in observations])
    xy = np.array([(o.x_m, o.y_m) for o in observations])
    heading = np.array([o.heading_rad for o in observations])
    kept, rejected = [], []
    lo = hi = 0
    for i, o in enumerate(observations):
        while t[lo] < o.t_s - window_s:
            lo += 1
        while hi < len(t) and t[hi] <= o.t_s + window_s:
            hi += 1
        if hi - lo < 3:
            kept.append(o)
            continue
        centre = np.median(xy[lo:hi], axis=0)
        far = np.hypot(*(xy[i] - centre)) > tolerance_m
        # Heading: a window centred on the pose (a one-sided one lags a turning robot).
        k = min(i - lo, hi - 1 - i)
        turned = False
        if k >= 2:
            mean_dir = np.angle(np.mean(np.exp(1j * heading[i - k : i + k + 1])))
            turned = abs(_wrap(np.array(heading[i] - mean_dir))) > tolerance_rad
        (rejected if far or turned else kept).append(o)
    return kept, rejected


def find_gaps(observations: Sequence[Observation], *, max_interval_s: float) -> list[Gap]:
    """Intervals longer than ``max_interval_s`` without a pose."""
    return [
        Gap(a.t_s, b.t_s)
        for a, b in zip(observations, observations[1:], strict=False)
        if b.t_s - a.t_s > max_interval_s
    ]


def _median_filter(y: np.ndarray, size: int) -> np.ndarray:
    if len(y) < size:
        return y.copy()
    half = size // 2
    padded = np.pad(y, half, mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, size), axis=-1)


def savgol(y: np.ndarray, window: int, order: int) -> np.ndarray:
    """Savitzky-Golay smoothing; the ends are fitted by the polynomial of the first/last window."""
    n = len(y)
    if n <= order + 1:
        return y.copy()
    window = min(window, n if n % 2 else n - 1)
    if window <= order:
        return y.copy()
    half = window // 2
    x = np.arange(-half, half + 1, dtype=np.float64)
    vander = np.vander(x, order + 1, increasing=True)
    coeffs = np.linalg.pinv(vander)  # row 0: the fitted value at the window centre
    out = np.convolve(y, coeffs[0][::-1], mode="same")
    for edge, idx in ((y[:window], range(half)), (y[-window:], range(n - half, n))):
        poly = coeffs @ edge
        positions = np.arange(window) - half
        offset = 0 if idx.start == 0 else n - window
        for i in idx:
            out[i] = np.polyval(poly[::-1], positions[i - offset])
    return out


def smooth(
    observations: Sequence[Observation], gaps: Sequence[Gap], *, median: int = 3, window: int = 9
) -> list[Observation]:
    """Median then Savitzky-Golay filter each continuous segment (segments end at gaps)."""
    result: list[Observation] = []
    cuts = {g.after_s for g in gaps}
    segment: list[Observation] = []
    for o in observations:
        segment.append(o)
        if o.t_s in cuts:
            result += _smooth_segment(segment, median, window)
            segment = []
    if segment:
        result += _smooth_segment(segment, median, window)
    return result


def _smooth_segment(segment: Sequence[Observation], median: int, window: int) -> list[Observation]:
    x = savgol(_median_filter(np.array([o.x_m for o in segment]), median), window, 2)
    y = savgol(_median_filter(np.array([o.y_m for o in segment]), median), window, 2)
    h = savgol(_median_filter(np.unwrap([o.heading_rad for o in segment]), median), window, 2)
    return [
        Observation(o.frame, o.t_s, float(a), float(b), float(c)) for o, a, b, c in zip(segment, x, y, h, strict=True)
    ]


def resample(
    observations: Sequence[Observation], gaps: Sequence[Gap], *, t0_s: float, duration_s: float, rate_hz: float = 5.0
) -> list[tuple[float, float, float, float, bool]]:
    """(t - t0, x, y, heading, gap) at ``rate_hz`` for t in [t0, t0 + duration], floor frame."""
    t = np.array([o.t_s for o in observations])
    x = np.array([o.x_m for o in observations])
    y = np.array([o.y_m for o in observations])
    h = np.unwrap([o.heading_rad for o in observations])
    count = int(round(duration_s * rate_hz)) + 1
    times = t0_s + np.arange(count) / rate_hz
    xs, ys, hs = np.interp(times, t, x), np.interp(times, t, y), np.interp(times, t, h)
    out = []
    for k, tk in enumerate(times):
        in_gap = tk < t[0] - 1e-9 or tk > t[-1] + 1e-9 or any(g.after_s < tk < g.before_s for g in gaps)
        out.append((float(tk - t0_s), float(xs[k]), float(ys[k]), float(_wrap(np.array(hs[k]))), bool(in_gap)))
    return out


def interpolate_pose(observations: Sequence[Observation], t_s: float) -> tuple[float, float, float]:
    """The (x, y, heading) of a track at ``t_s`` (linear; held beyond its ends)."""
    t = np.array([o.t_s for o in observations])
    h = np.unwrap([o.heading_rad for o in observations])
    return (
        float(np.interp(t_s, t, [o.x_m for o in observations])),
        float(np.interp(t_s, t, [o.y_m for o in observations])),
        float(_wrap(np.array(np.interp(t_s, t, h)))),
    )


def to_start_frame(
    resampled: Sequence[tuple[float, float, float, float, bool]], start: tuple[float, float, float]
) -> list[Sample]:
    """Express floor samples in the robot's start frame (origin S, +x along h0, +y to its left)."""
    sx, sy, h0 = start
    c, s = math.cos(h0), math.sin(h0)
    samples = []
    for t, x, y, h, gap in resampled:
        dx, dy = x - sx, y - sy
        local_h = float(_wrap(np.array(h - h0)))
        samples.append(Sample(t, c * dx + s * dy, -s * dx + c * dy, local_h, x, y, h, gap))
    return samples


def motion_start(
    observations: Sequence[Observation],
    *,
    threshold_m: float = 0.01,
    threshold_rad: float = math.radians(5),
    settle: int = 5,
) -> float | None:
    """When the robot starts moving: the last pose still within a quarter of the thresholds of
    where it stood, before it first goes ``threshold_m`` away or turns by ``threshold_rad``
    (many gaits turn the core before they move it). Where it stood is the median of the first
    ``settle`` poses. None if it never moves."""
    if len(observations) < settle + 1:
        return None
    xy = np.array([(o.x_m, o.y_m) for o in observations])
    heading = np.array([o.heading_rad for o in observations])
    rest = np.median(xy[:settle], axis=0)
    rest_heading = np.angle(np.mean(np.exp(1j * heading[:settle])))
    distance = np.hypot(*(xy - rest).T)
    turn = np.abs(_wrap(heading - rest_heading))
    moved = np.nonzero((distance > threshold_m) | (turn > threshold_rad))[0]
    if len(moved) == 0:
        return None
    first = moved[0]
    still = np.nonzero((distance[:first] <= threshold_m / 4) & (turn[:first] <= threshold_rad / 4))[0]
    return observations[still[-1] if len(still) else 0].t_s


def heading_travel_offset(
    observations: Sequence[Observation], *, window_s: float = 0.5, min_step_m: float = 0.01
) -> tuple[float, float, int]:
    """How the tracked heading sits against the direction of travel over a track.

    For every pose, the displacement over the next ``window_s`` (when at least ``min_step_m``)
    gives a direction of travel; its angle from the mean heading over the same window is one
    offset. Returns (circular mean offset in radians, its consistency in [0, 1]: the mean
    resultant length, 1 when every offset is the same, number of offsets). A robot that walks
    forwards has offsets near 0; one whose tag's mounting yaw is wrong by a has offsets near a
    for the whole run, with a consistency near 1 (a wriggling snake's are spread: near 0).
    """
    t = np.array([o.t_s for o in observations])
    if len(t) < 2:
        return 0.0, 0.0, 0
    xy = np.array([(o.x_m, o.y_m) for o in observations])
    heading = np.unwrap([o.heading_rad for o in observations])
    later = np.searchsorted(t, t + window_s)
    offsets = []
    for i, j in enumerate(later):
        if j >= len(t):
            break
        step = xy[j] - xy[i]
        if np.hypot(*step) < min_step_m:
            continue
        offsets.append(math.atan2(step[1], step[0]) - (heading[i] + heading[j]) / 2)
    if not offsets:
        return 0.0, 0.0, 0
    mean = np.mean(np.exp(1j * np.array(offsets)))
    return float(np.angle(mean)), float(abs(mean)), len(offsets)


#: The tracker warns when the robot moved this far off its tracked heading for a whole run,
#: with a consistency of at least :data:`HEADING_CONSISTENCY` (a robot that wriggles or turns has
#: a low one): the robot tag's mounting yaw is then likely wrong. 15 degrees: on the 30 twin runs
#: of data/calibration/reality-video30 (correct mountings) the runs that reach that consistency
#: (the spider's ten, 0.93-0.95) sit 3.1-3.7 degrees off; a mounting measured 23 degrees wrong
#: gave 23 with consistency 1.00. Four times the largest honest offset, below the first error seen.
HEADING_WARNING_RAD = math.radians(15)
HEADING_CONSISTENCY = 0.7


@dataclass(frozen=True)
class HeadingTravel:
    """How a run's tracked heading sat against its direction of travel (:func:`heading_travel_offset`
    over the run's own span) and whether that calls for the mounting warning."""

    offset_rad: float
    consistency: float
    steps: int

    @property
    def warned(self) -> bool:
        return (
            self.steps >= 10 and self.consistency >= HEADING_CONSISTENCY and abs(self.offset_rad) >= HEADING_WARNING_RAD
        )


def heading_travel(smoothed: Sequence[Observation], t0_s: float, duration_s: float) -> HeadingTravel:
    """:class:`HeadingTravel` of the observations from ``t0_s`` for ``duration_s``."""
    return HeadingTravel(*heading_travel_offset([o for o in smoothed if t0_s <= o.t_s <= t0_s + duration_s]))


def heading_warnings(run) -> list[str]:
    """One warning line when the run's travel and its tracked heading disagree throughout, else
    none. ``run``: a :class:`tracking.track.TrackedRun` (its ``heading_travel``)."""
    h = run.heading_travel
    if not h.warned:
        return []
    return [
        f"the robot moved {math.degrees(h.offset_rad):+.0f} degrees off its tracked heading for the whole run "
        f"({h.steps} steps, consistency {h.consistency:.2f}); unless it walks that way, the robot tag's mounting yaw "
        f"({math.degrees(run.settings.tag_yaw_rad):+.1f} degrees) is wrong: measure it again with "
        "python -m calibration.robot_tag"
    ]
