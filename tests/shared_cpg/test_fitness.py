"""The point-navigation scorer of SPEC 5, checked against values worked out by hand.

F = sum_{i<=k} d(P_{i-1}, P_i) + [k < N] (d(P_k, P_{k+1}) - d(P_T, P_{k+1})) - omega L,
with P0 = (0, 0), P1 = (1, -1), P2 = (0, -2), r = 0.1, omega = 0.1 by default.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_cpg import PHYSICAL_TARGETS, SIM_TARGETS, path_length, point_navigation_fitness

SQRT2 = math.sqrt(2.0)


def _line(a, b, samples):
    return [(a[0] + (b[0] - a[0]) * k / samples, a[1] + (b[1] - a[1]) * k / samples) for k in range(samples + 1)]


def test_straight_run_through_both_targets():
    # 0 -> P1 -> P2 on straight lines, nothing after: 2 sqrt2 - 0.1 * 2 sqrt2.
    trajectory = _line((0, 0), (1, -1), 150) + _line((1, -1), (0, -2), 150)[1:]
    score = point_navigation_fitness(trajectory)
    assert score.targets_reached == 2
    assert score.path_length == pytest.approx(2 * SQRT2, abs=1e-12)
    assert score.fitness == pytest.approx(2 * SQRT2 - 0.2 * SQRT2, abs=1e-12)
    assert score.fitness == pytest.approx(2.546, abs=5e-4)  # SPEC 5's worked example


def test_still_robot_scores_zero():
    # k = 0: d(P0, P1) - d(P_T, P1) with P_T = P0 is 0, and L = 0.
    score = point_navigation_fitness([(0.0, 0.0)] * 301)
    assert (score.fitness, score.targets_reached, score.path_length) == (0.0, 0, 0.0)


def test_partial_progress_towards_the_first_target():
    # Straight from P0 to (0.5, -0.5): halfway to P1, not reached.
    trajectory = _line((0, 0), (0.5, -0.5), 10)
    score = point_navigation_fitness(trajectory)
    assert score.targets_reached == 0
    # sqrt2 - sqrt(0.5) - 0.1 * sqrt(0.5) = 0.9 sqrt(0.5)
    assert score.fitness == pytest.approx(0.9 * math.sqrt(0.5), abs=1e-12)


def test_moving_away_is_negative():
    # Straight back to (-1, 0): d(P_T, P1) = sqrt(5), L = 1.
    score = point_navigation_fitness(_line((0, 0), (-1, 0), 4))
    assert score.fitness == pytest.approx(SQRT2 - math.sqrt(5) - 0.1, abs=1e-12)


def test_partial_progress_after_the_first_target():
    # Reach P1, then go halfway to P2 and stop at (0.5, -1.5).
    trajectory = _line((0, 0), (1, -1), 20) + _line((1, -1), (0.5, -1.5), 10)[1:]
    score = point_navigation_fitness(trajectory)
    assert score.targets_reached == 1
    expected = SQRT2 + (SQRT2 - math.sqrt(0.5)) - 0.1 * (SQRT2 + math.sqrt(0.5))
    assert score.fitness == pytest.approx(expected, abs=1e-12)


def test_targets_count_only_in_order():
    # Straight to P2 first (passing nowhere near P1), then to P1: P2 is not counted on the
    # way; P1 counts at the end, so k = 1 and the partial term measures from P_T = P1 to P2.
    trajectory = _line((0, 0), (0, -2), 20) + _line((0, -2), (1, -1), 20)[1:]
    score = point_navigation_fitness(trajectory)
    assert score.targets_reached == 1
    expected = SQRT2 + (SQRT2 - SQRT2) - 0.1 * (2 + SQRT2)
    assert score.fitness == pytest.approx(expected, abs=1e-12)


def test_a_sample_within_r_reaches_the_target_and_one_outside_does_not():
    inside = [(0.0, 0.0), (1.0 - 0.099, -1.0)]
    outside = [(0.0, 0.0), (1.0 - 0.101, -1.0)]
    assert point_navigation_fitness(inside).targets_reached == 1
    assert point_navigation_fitness(outside).targets_reached == 0
    # A larger radius counts the second one too.
    assert point_navigation_fitness(outside, r=0.2).targets_reached == 1


def test_the_reach_test_uses_samples_not_the_path_between_them():
    # Two samples straddle P1 (the segment passes through it) but neither is within r.
    score = point_navigation_fitness([(0.0, 0.0), (0.8, -0.8), (1.2, -1.2)])
    assert score.targets_reached == 0


def test_only_one_target_per_sample():
    # With r large enough for both targets, the first sample can still only reach P1.
    score = point_navigation_fitness([(0.5, -1.5)], r=1.0)
    assert score.targets_reached == 1
    score = point_navigation_fitness([(0.5, -1.5), (0.5, -1.5)], r=1.0)
    assert score.targets_reached == 2
    assert score.fitness == pytest.approx(2 * SQRT2, abs=1e-12)


def test_time_stamped_samples_and_options():
    timed = [(0.2 * k, x, y) for k, (x, y) in enumerate(_line((0, 0), (0.4, 0), 8))]
    # Physical protocol targets: P1 = (0.4, 0) reached, partial progress towards P2 = (0, -0.4) is 0.
    score = point_navigation_fitness(timed, PHYSICAL_TARGETS, omega=0.0)
    assert score.targets_reached == 1
    assert score.fitness == pytest.approx(0.4, abs=1e-12)
    shifted = point_navigation_fitness([(1.0, 1.0), (2.0, 0.0)], SIM_TARGETS, start=(1.0, 1.0), omega=0.5)
    # From start (1,1) to P1 (1,-1): 2 - d((2,0),(1,-1)) - 0.5 * sqrt2
    assert shifted.fitness == pytest.approx(2 - SQRT2 - 0.5 * SQRT2, abs=1e-12)


def test_empty_trajectory_is_an_error():
    with pytest.raises(ValueError, match="trajectory"):
        point_navigation_fitness([])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=40))
def test_fitness_never_exceeds_the_course_and_path_length_is_additive(points):
    score = point_navigation_fitness(points)
    course = 2 * SQRT2
    assert score.fitness <= course + 1e-12
    assert score.path_length == pytest.approx(
        path_length(points[: len(points) // 2 + 1]) + path_length(points[len(points) // 2 :])
    )
    # F + omega L is the progress term: at most the length of the course P0 -> P1 -> P2.
    assert score.fitness + 0.1 * score.path_length <= course + 1e-9


def test_a_sample_exactly_r_from_the_target_reaches_it():
    # The reach test is d <= r (SPEC 5: "within r"). 0.1 is exact here: P2 = (0, -2), sample (0.1, -2).
    on_the_circle = [(0.0, 0.0), (1.0, -1.0), (0.1, -2.0)]
    score = point_navigation_fitness(on_the_circle)
    assert score.targets_reached == 2
    assert score.fitness == 2 * SQRT2 - 0.1 * score.path_length
    # The same with a radius of 0.25 (exact in binary) on P1, and a hair outside it is not reached.
    assert point_navigation_fitness([(1.25, -1.0)], r=0.25).targets_reached == 1
    assert point_navigation_fitness([(1.25 + 2**-40, -1.0)], r=0.25).targets_reached == 0


def test_all_targets_reached_leaves_no_partial_term():
    # k = N: the course length alone, whatever happens after the last target, less omega L.
    wander = [(0.0, 0.0), (1.0, -1.0), (0.0, -2.0), (5.0, 5.0)]
    score = point_navigation_fitness(wander)
    length = 2 * SQRT2 + math.hypot(5.0, 7.0)
    assert score.targets_reached == 2
    assert score.path_length == pytest.approx(length, abs=1e-12)
    assert score.fitness == pytest.approx(2 * SQRT2 - 0.1 * length, abs=1e-12)


def test_the_partial_term_uses_the_last_sample_not_the_closest():
    # Gets within 0.2 of P1 (not reached), then goes back to the start: P_T = P0, progress 0.
    trajectory = [(0.0, 0.0), (0.8, -1.0), (0.0, 0.0)]
    score = point_navigation_fitness(trajectory)
    assert score.targets_reached == 0
    assert score.fitness == pytest.approx(-0.1 * 2 * math.hypot(0.8, 1.0), abs=1e-12)


def test_one_sample_is_a_still_robot_and_omega_scales_the_path():
    assert point_navigation_fitness([(0.0, 0.0)]) == point_navigation_fitness([(0.0, 0.0)] * 5)
    moved = [(0.0, 0.0), (0.0, 1.0)]
    a, b = point_navigation_fitness(moved, omega=0.0), point_navigation_fitness(moved, omega=1.0)
    assert a.fitness - b.fitness == pytest.approx(1.0, abs=1e-12)
    assert a.fitness == pytest.approx(SQRT2 - math.hypot(1.0, 2.0), abs=1e-12)


def test_the_start_is_read_as_x_then_y():
    # From (2, 0) towards (3, 0): half the way is 0.5 of progress (a start read as (y, y) gives 2.5).
    score = point_navigation_fitness([(2.0, 0.0), (2.5, 0.0)], [(3.0, 0.0)], start=(2.0, 0.0), omega=0.0)
    assert score.fitness == 0.5 and score.path_length == 0.5
