"""One generation as ask and tell on plain state, and inheritance as a strategy object."""

from __future__ import annotations

import numpy as np
import pytest

from sim.evolution import PRESETS, step
from sim.evolution.environments import terrain_schedule
from sim.evolution.inheritance import DARWINIAN, LAMARCKIAN, inheritance
from sim.evolution.learning import learn_all
from sim.physics.terrain import Terrain


def _context(system: str, env: str = "flat_5") -> step.RunContext:
    config = PRESETS["micro"]
    return step.RunContext(0, env, 0, config, tuple(terrain_schedule(env, config.generations)), inheritance(system))


def _generation(state, ctx):
    plan = step.ask(state, ctx)
    outcomes = learn_all(plan.jobs, terrain=Terrain(ctx.schedule[plan.generation]), config=ctx.config)
    return plan, *step.tell(plan, outcomes, ctx)


def test_the_strategies_differ_only_in_what_is_passed_on():
    inherited, learned = np.zeros(3), np.ones(3)
    assert LAMARCKIAN.heritable(inherited, learned) is learned
    assert DARWINIAN.heritable(inherited, learned) is inherited
    with pytest.raises(ValueError, match="system: expected one of lamarckian, darwinian"):
        inheritance("baldwinian")


@pytest.mark.parametrize("system", ["lamarckian", "darwinian"])
def test_ask_and_tell_run_generations_without_a_database(system):
    ctx = _context(system)
    plan, state, record = _generation(step.GenerationState(0, (), 0), ctx)
    assert len(plan.births) == ctx.config.population_size and not plan.survivors and not plan.relearn
    assert state.generation == 1 and state.next_id == ctx.config.population_size
    assert [m.robot_id for m in state.population] == list(range(ctx.config.population_size))
    for born in record.born:  # what each newborn passes on is the strategy's choice
        expected = born.learned if system == "lamarckian" else born.birth.job.start_genotype
        np.testing.assert_array_equal(born.child.heritable, expected)
        assert born.child.fitness_after == born.outcome.fitness_after
    # flat_5 over the micro preset's 4 generations: flat rugged flat rugged, so generation 1 is a change
    plan, state2, record = _generation(state, ctx)
    assert ctx.schedule[:2] == ("flat", "rugged")
    assert len(plan.relearn) == len(plan.survivors) == ctx.config.survivors
    assert [r.before.robot_id for r in record.relearned] == [m.robot_id for m in plan.survivors]
    for r in record.relearned:
        expected = r.learned if system == "lamarckian" else r.before.heritable
        np.testing.assert_array_equal(r.after.heritable, expected)
    assert record.previous_terrain == "flat" and record.terrain == "rugged"
    # the same state and context plan the same generation: ask is a function of its arguments
    again = step.ask(state, ctx)
    assert [b.robot_id for b in again.births] == [b.robot_id for b in plan.births]
    assert [b.parents[0].robot_id for b in again.births] == [b.parents[0].robot_id for b in plan.births]
