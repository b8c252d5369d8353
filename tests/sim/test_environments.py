"""Environment schedules (SPEC 6): which terrain each generation sees."""

from __future__ import annotations

import pytest

from sim.evolution import stream
from sim.evolution.environments import (
    ENVIRONMENTS,
    Environment,
    block_length,
    change_generations,
    environment,
    stream_key,
    terrain_schedule,
)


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


F, R = "flat", "rugged"
PAPER_SCHEDULES = {
    "flat_0": (F,) * 30,
    "rugged_0": (R,) * 30,
    "flat_2": (F,) * 10 + (R,) * 10 + (F,) * 10,
    "rugged_2": (R,) * 10 + (F,) * 10 + (R,) * 10,
    "flat_5": ((F,) * 5 + (R,) * 5) * 3,
    "rugged_5": ((R,) * 5 + (F,) * 5) * 3,
}
PAPER_CHANGES = {
    "flat_0": (),
    "rugged_0": (),
    "flat_2": (10, 20),
    "rugged_2": (10, 20),
    "flat_5": (5, 10, 15, 20, 25),
    "rugged_5": (5, 10, 15, 20, 25),
}


@pytest.mark.parametrize("name", sorted(PAPER_SCHEDULES))
def test_the_paper_schedule_of_every_environment(name):
    assert terrain_schedule(name, 30) == PAPER_SCHEDULES[name]
    assert change_generations(name, 30) == PAPER_CHANGES[name]
    env = environment(name)
    assert env.dynamic == (env.changes > 0) == bool(PAPER_CHANGES[name])


def test_block_length_is_the_ceiling():
    assert [block_length(2, g) for g in (3, 6, 7, 9, 10, 30, 31)] == [1, 2, 3, 3, 4, 10, 11]
    assert block_length(0, 30) == 30 and block_length(5, 30) == 5 and block_length(5, 31) == 6
    # 31 generations, 2 changes: blocks of 11, the last one shorter.
    assert change_generations("flat_2", 31) == (11, 22)
    assert terrain_schedule("rugged_5", 7) == (R, R, F, F, R, R, F)


def test_the_paper_s_environments_keep_their_stream_keys():
    # Existing databases resume with the generators they started with.
    assert [stream_key(name) for name in ENVIRONMENTS] == [0, 1, 2, 3, 4, 5]


def test_two_different_environments_never_share_a_stream():
    names = [f"{start}_{n}" for start in ("flat", "rugged") for n in range(200)]
    keys = [stream_key(name) for name in names]
    assert len(set(keys)) == len(names)
    first = {name: stream(7, name, 0, 0, 0, 0).random() for name in ("flat_3", "rugged_7", "flat_2", "flat_4")}
    assert len(set(first.values())) == 4


@pytest.mark.parametrize("name", ["flat_02", "flat_²", "flat_-1", "flat_ 2"])
def test_an_environment_has_one_spelling(name):
    with pytest.raises(ValueError, match="flat_N or rugged_N"):
        environment(name)


def test_stream_keys_keep_the_paper_s_six_and_give_every_other_name_its_own():
    assert [stream_key(name) for name in ENVIRONMENTS] == [0, 1, 2, 3, 4, 5]
    # 6 + 2 N, +1 for a rugged start.
    assert [stream_key(n) for n in ("flat_1", "rugged_1", "flat_3", "rugged_3", "flat_10")] == [8, 9, 12, 13, 26]
    assert environment("flat_3") == Environment("flat_3", "flat", 3)
    assert environment("rugged_7").name == "rugged_7"
