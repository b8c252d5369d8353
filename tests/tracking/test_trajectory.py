"""Outlier rejection, gaps, smoothing, resampling and the start frame, on synthetic tracks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import savgol_filter

from tracking.trajectory import (
    Observation,
    find_gaps,
    heading_travel_offset,
    motion_start,
    reject_outliers,
    resample,
    savgol,
    smooth,
    to_start_frame,
)


def _track(n=240, fps=30.0, *, seed=0, jitter_m=0.002):
    rng = np.random.default_rng(seed)
    obs = []
    for k in range(n):
        t = k / fps
        x, y = 0.05 * t, 0.02 * math.sin(t)
        obs.append(
            Observation(
                k, t, x + rng.normal(0, jitter_m), y + rng.normal(0, jitter_m), 0.3 + 0.1 * t + rng.normal(0, 0.01)
            )
        )
    return obs


def test_savgol_matches_scipy():
    y = np.random.default_rng(1).normal(size=50).cumsum()
    np.testing.assert_allclose(savgol(y, 9, 2), savgol_filter(y, 9, 2, mode="interp"), atol=1e-9)
    np.testing.assert_allclose(savgol(y, 15, 3), savgol_filter(y, 15, 3, mode="interp"), atol=1e-9)


def test_outliers_are_rejected_and_true_poses_kept():
    obs = _track()
    spikes = {40: (0.15, 0.0, 0.0), 41: (0.0, -0.2, 0.0), 120: (0.0, 0.0, 2.5)}
    bad = [
        Observation(
            o.frame, o.t_s, o.x_m + spikes[o.frame][0], o.y_m + spikes[o.frame][1], o.heading_rad + spikes[o.frame][2]
        )
        if o.frame in spikes
        else o
        for o in obs
    ]
    kept, rejected = reject_outliers(bad)
    assert sorted(o.frame for o in rejected) == sorted(spikes)
    assert len(kept) == len(obs) - len(spikes)


def test_gaps_are_found_and_bridged_by_a_straight_marked_line():
    obs = [o for o in _track(jitter_m=0.0) if not 60 <= o.frame < 75]  # half a second hidden
    gaps = find_gaps(obs, max_interval_s=0.1)
    assert len(gaps) == 1 and gaps[0].after_s == pytest.approx(59 / 30) and gaps[0].before_s == pytest.approx(75 / 30)
    smoothed = smooth(obs, gaps)
    samples = resample(smoothed, gaps, t0_s=0.0, duration_s=7.0)
    assert len(samples) == 36
    marked = [s for s in samples if s[4]]
    assert [round(s[0], 1) for s in marked] == [2.0, 2.2, 2.4]
    a = next(o for o in smoothed if o.frame == 59)
    b = next(o for o in smoothed if o.frame == 75)
    for t, x, y, _, _ in marked:  # on the segment between the poses either side
        f = (t - a.t_s) / (b.t_s - a.t_s)
        assert x == pytest.approx(a.x_m + f * (b.x_m - a.x_m)) and y == pytest.approx(a.y_m + f * (b.y_m - a.y_m))
    # past the end of the data: held and marked
    late = resample(smoothed, gaps, t0_s=7.0, duration_s=2.0)
    assert all(s[4] for s in late if s[0] > 0.97) and late[-1][1] == pytest.approx(smoothed[-1].x_m)


def test_smoothing_removes_jitter_but_not_the_path():
    obs = _track(jitter_m=0.003)
    gaps = find_gaps(obs, max_interval_s=0.1)
    smoothed = smooth(obs, gaps)
    raw_err = np.median([math.hypot(o.x_m - 0.05 * o.t_s, o.y_m - 0.02 * math.sin(o.t_s)) for o in obs])
    err = np.median([math.hypot(o.x_m - 0.05 * o.t_s, o.y_m - 0.02 * math.sin(o.t_s)) for o in smoothed])
    assert err < 0.6 * raw_err


def test_start_frame_puts_the_start_at_the_origin_facing_x():
    floor = [(0.0, 1.0, 2.0, math.pi / 2, False), (0.2, 1.0, 2.1, math.pi / 2, False), (0.4, 0.9, 2.1, math.pi, False)]
    samples = to_start_frame(floor, (1.0, 2.0, math.pi / 2))
    assert (samples[0].x_m, samples[0].y_m, samples[0].heading_rad) == (0.0, 0.0, 0.0)
    assert samples[1].x_m == pytest.approx(0.1) and samples[1].y_m == pytest.approx(0.0)  # straight ahead
    assert samples[2].y_m == pytest.approx(0.1) and samples[2].heading_rad == pytest.approx(math.pi / 2)  # left is +y


def test_motion_start_is_when_it_leaves_its_place():
    still = [Observation(k, k / 30, 0.5, 0.5, 0.0) for k in range(30)]
    moving = [Observation(30 + k, (30 + k) / 30, 0.5 + 0.002 * k, 0.5, 0.0) for k in range(30)]
    assert motion_start(still + moving) == pytest.approx(30 / 30 + 1 / 30)
    turning = [Observation(30 + k, (30 + k) / 30, 0.5, 0.5, 0.02 * k) for k in range(30)]
    assert motion_start(still + turning) == pytest.approx(31 / 30)
    assert motion_start(still) is None


@pytest.mark.parametrize("mount_error_deg", [0.0, 90.0, -150.0])
def test_heading_against_the_direction_of_travel(mount_error_deg):
    """A robot walking forwards along a curve: offset 0; the same robot tracked with a mounting yaw
    off by a: offset a for the whole run, consistently. A wriggle (heading swinging +-60 deg about
    a straight path) is offset by nothing on average."""
    rng = np.random.default_rng(1)
    err = math.radians(mount_error_deg)
    obs = []
    for k in range(300):
        t = k / 30
        h = 0.2 * t  # turning gently, walking along its heading at 5 cm/s
        x, y = (0.25 / 0.2) * math.sin(h), (0.25 / 0.2) * (1 - math.cos(h))
        obs.append(Observation(k, t, x + rng.normal(0, 0.001), y + rng.normal(0, 0.001), h - err))
    offset, consistency, n = heading_travel_offset(obs)
    assert n > 200 and consistency > 0.95
    assert math.degrees(math.remainder(offset - err, 2 * math.pi)) == pytest.approx(0.0, abs=3.0)
    wriggle = [
        Observation(k, k / 30, 0.05 * k / 30, 0.0, math.radians(60) * math.sin(2 * math.pi * k / 30 * 1.5))
        for k in range(300)
    ]
    assert abs(math.degrees(heading_travel_offset(wriggle)[0])) < 5  # swings about its direction of travel
    still = [Observation(k, k / 30, 0.0, 0.0, 0.0) for k in range(60)]
    assert heading_travel_offset(still) == (0.0, 0.0, 0)
