"""Environment schedules (SPEC 6): which terrain each generation sees."""

from __future__ import annotations

import pytest

from sim.environments import ENVIRONMENTS, change_generations, environment, terrain_schedule


def test_flat_2_is_flat_rugged_flat_in_blocks_of_ten():
    schedule = terrain_schedule("flat_2", 30)
    assert schedule == ("flat",) * 10 + ("rugged",) * 10 + ("flat",) * 10
    assert change_generations("flat_2", 30) == (10, 20)


def test_flat_5_and_rugged_5_flip_every_five_generations():
    flat = terrain_schedule("flat_5", 30)
    rugged = terrain_schedule("rugged_5", 30)
    for g in range(30):
        expected = "flat" if (g // 5) % 2 == 0 else "rugged"
        assert flat[g] == expected
        assert rugged[g] == ("rugged" if expected == "flat" else "flat")
    assert change_generations("flat_5", 30) == (5, 10, 15, 20, 25)


def test_rugged_2_starts_rugged_and_static_environments_never_change():
    assert terrain_schedule("rugged_2", 30)[:10] == ("rugged",) * 10
    assert terrain_schedule("rugged_2", 30)[10] == "flat"
    assert set(terrain_schedule("flat_0", 30)) == {"flat"}
    assert set(terrain_schedule("rugged_0", 30)) == {"rugged"}
    assert change_generations("rugged_0", 30) == ()


@pytest.mark.parametrize("name", ENVIRONMENTS)
def test_the_number_of_changes_is_the_name_s(name):
    assert len(change_generations(name, 30)) == environment(name).changes


def test_short_runs_keep_the_rule():
    # ceil(6 / 3) = 2: flat 0-1, rugged 2-3, flat 4-5.
    assert terrain_schedule("flat_2", 6) == ("flat", "flat", "rugged", "rugged", "flat", "flat")


@pytest.mark.parametrize("name", ["flat", "bumpy_2", "flat_x", "", "rugged_-1"])
def test_unknown_names_are_refused(name):
    with pytest.raises(ValueError, match="expected one of flat_0"):
        environment(name)
