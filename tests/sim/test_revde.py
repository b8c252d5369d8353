"""RevDE (SPEC 7): budget, operators, selection, and performance on known functions."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from sim.learning import revde


def sphere(x: np.ndarray) -> np.ndarray:
    return -np.sum(x**2, axis=1)


def rastrigin(x: np.ndarray) -> np.ndarray:
    return -(10.0 * x.shape[1] + np.sum(x**2 - 10.0 * np.cos(2.0 * np.pi * x), axis=1))


def test_default_budget_is_280_assessments():
    params = revde.RevDEParameters()
    assert params.budget == 10 + 9 * 30 == 280
    calls = []

    def objective(batch):
        calls.append(len(batch))
        return sphere(batch)

    state = revde.learn(np.ones(5), objective, np.random.default_rng(0))
    assert calls == [10] + [30] * 9
    assert len(state.history) == 280 and state.done


def test_initial_population_is_the_inherited_vector_plus_noise():
    x0 = np.linspace(-1.0, 1.0, 400)
    state, candidates = revde.ask(revde.init(x0), np.random.default_rng(1))
    assert candidates.shape == (10, 400)
    assert np.array_equal(candidates[0], x0)
    noise = candidates[1:] - x0
    assert noise.std() == pytest.approx(0.5, rel=0.05) and abs(noise.mean()) < 0.03


def test_candidates_follow_the_reversible_mutation_and_crossover():
    params = revde.RevDEParameters(population_size=10, crossover_probability=0.9)
    rng = np.random.default_rng(2)
    state = revde.init(np.zeros(6), params=params)
    state, first = revde.ask(state, rng)
    state = revde.tell(state, sphere(first))
    w = state.population
    replay = copy.deepcopy(rng)
    state, candidates = revde.ask(state, rng)
    assert candidates.shape == (30, 6)
    f = params.scaling_factor
    for t in range(10):
        i, j, k = replay.choice(10, size=3, replace=False)
        v1 = w[i] + f * (w[j] - w[k])
        v2 = w[j] + f * (w[k] - v1)
        v3 = w[k] + f * (v1 - v2)
        keep = replay.random((3, 6)) < 0.9
        expected = np.where(keep, np.stack([v1, v2, v3]), np.stack([w[i], w[j], w[k]]))
        np.testing.assert_array_equal(candidates[3 * t : 3 * t + 3], expected)


def test_selection_keeps_the_best_of_parents_and_candidates():
    rng = np.random.default_rng(3)
    state = revde.init(np.full(4, 2.0))
    seen_rewards = []
    while not state.done:
        state, candidates = revde.ask(state, rng)
        rewards = sphere(candidates)
        seen_rewards.extend(rewards)
        state = revde.tell(state, rewards)
        # The population is the top 10 of everything seen so far, best first.
        np.testing.assert_array_equal(state.rewards, np.sort(seen_rewards)[::-1][:10])
    assert state.best_reward == max(seen_rewards) == state.rewards[0]
    assert sphere(state.best_vector[None])[0] == state.best_reward
    assert list(state.history) == seen_rewards


def test_ask_and_tell_must_alternate():
    state = revde.init(np.zeros(3))
    with pytest.raises(ValueError, match="tell"):
        revde.tell(state, np.zeros(10))
    state, candidates = revde.ask(state, np.random.default_rng(0))
    with pytest.raises(ValueError, match="tell the rewards"):
        revde.ask(state, np.random.default_rng(0))
    with pytest.raises(ValueError, match="expected 10 rewards"):
        revde.tell(state, np.zeros(9))


def test_same_generator_same_learning():
    a = revde.learn(np.ones(8), rastrigin, np.random.default_rng(7))
    b = revde.learn(np.ones(8), rastrigin, np.random.default_rng(7))
    assert a.history == b.history and np.array_equal(a.best_vector, b.best_vector)


def _random_search(x0: np.ndarray, objective, rng: np.random.Generator, budget: int) -> float:
    """Plain random search with RevDE's budget and starting distribution: x0 and x0 + N(0, 0.5)."""
    samples = np.vstack([x0[None, :], x0 + rng.normal(0.0, 0.5, size=(budget - 1, x0.size))])
    return float(objective(samples).max())


def test_revde_beats_random_search_on_rastrigin_10d():
    wins, revde_best, random_best = 0, [], []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        x0 = rng.uniform(-5.12, 5.12, size=10)
        learned = revde.learn(x0, rastrigin, rng).best_reward
        searched = _random_search(x0, rastrigin, np.random.default_rng(1000 + seed), 280)
        wins += learned > searched
        revde_best.append(learned)
        random_best.append(searched)
    assert wins >= 9
    assert np.mean(revde_best) > np.mean(random_best) + 10.0


def test_revde_improves_the_inherited_vector_on_the_sphere():
    for seed in range(5):
        rng = np.random.default_rng(seed)
        x0 = rng.uniform(-2.0, 2.0, size=10)
        state = revde.learn(x0, sphere, rng)
        start = sphere(x0[None])[0]
        assert state.history[0] == start
        assert state.best_reward > start + 0.3 * abs(start)


def test_selection_ties_go_to_the_earlier_member_parents_first():
    params = revde.RevDEParameters(population_size=3, iterations=3)
    state, first = revde.ask(revde.init(np.zeros(2), params=params), np.random.default_rng(0))
    state = revde.tell(state, np.array([1.0, 2.0, 1.0]))
    # Best first; the tie between candidates 0 and 2 keeps the earlier one.
    np.testing.assert_array_equal(state.population, first[[1, 0, 2]])
    np.testing.assert_array_equal(state.rewards, [2.0, 1.0, 1.0])
    state, second = revde.ask(state, np.random.default_rng(1))
    rewards = np.zeros(9)
    rewards[[4, 7]] = 2.0  # ties the best parent: the parent stays ahead of both candidates
    state = revde.tell(state, rewards)
    np.testing.assert_array_equal(state.population, np.stack([first[1], second[4], second[7]]))
    assert state.iteration == 2 and not state.done


def test_the_best_vector_is_the_first_assessed_with_the_highest_reward():
    params = revde.RevDEParameters(population_size=3, iterations=2)
    state, first = revde.ask(revde.init(np.zeros(2), params=params), np.random.default_rng(0))
    state = revde.tell(state, np.array([0.5, 0.5, 0.25]))
    np.testing.assert_array_equal(state.best_vector, first[0])
    assert state.best_reward == 0.5
    state, second = revde.ask(state, np.random.default_rng(1))
    state = revde.tell(state, np.array([0.5] * 9))  # equal is no improvement
    np.testing.assert_array_equal(state.best_vector, first[0])
    assert state.done and state.history == (0.5, 0.5, 0.25) + (0.5,) * 9
    with pytest.raises(ValueError, match="budget is spent"):
        revde.ask(state, np.random.default_rng(2))


def test_a_worse_round_keeps_the_best_and_the_population():
    params = revde.RevDEParameters(population_size=3, iterations=2)
    state, first = revde.ask(revde.init(np.zeros(1), params=params), np.random.default_rng(3))
    state = revde.tell(state, np.array([3.0, 2.0, 1.0]))
    state, _ = revde.ask(state, np.random.default_rng(4))
    state = revde.tell(state, np.full(9, -1.0))
    np.testing.assert_array_equal(state.best_vector, first[0])
    np.testing.assert_array_equal(state.population, first)
    assert state.best_reward == 3.0 and list(state.rewards) == [3.0, 2.0, 1.0]


def test_ties_in_a_full_pool_keep_the_earlier_members():
    # 10 members + 30 candidates with many equal rewards: an unstable sort would reorder the ties.
    rewards = np.random.default_rng(0).integers(0, 3, size=40).astype(float)
    state, first = revde.ask(revde.init(np.arange(3.0)), np.random.default_rng(5))
    state = revde.tell(state, rewards[:10])
    members = state.population.copy()
    state, candidates = revde.ask(state, np.random.default_rng(6))
    pool = np.vstack([members, candidates])
    pool_rewards = np.concatenate([state.rewards, rewards[10:]])
    order = sorted(range(40), key=lambda i: (-pool_rewards[i], i))[:10]
    state = revde.tell(state, rewards[10:])
    np.testing.assert_array_equal(state.population, pool[order])
    np.testing.assert_array_equal(state.rewards, pool_rewards[order])


def test_learn_uses_the_given_parameters():
    calls = []

    def objective(batch):
        calls.append(len(batch))
        return sphere(batch)

    params = revde.RevDEParameters(population_size=4, iterations=3)
    state = revde.learn(np.ones(2), objective, np.random.default_rng(0), params=params)
    assert calls == [4, 12, 12] and len(state.history) == params.budget == 28


class ZeroUniforms:
    """A generator whose uniform draws are all 0.0 (the smallest ``random()`` returns); triplets
    come from a real generator."""

    def __init__(self, seed: int):
        self.real = np.random.default_rng(seed)

    def choice(self, *args, **kwargs):
        return self.real.choice(*args, **kwargs)

    def random(self, shape):
        return np.zeros(shape)


def test_a_crossover_probability_of_zero_keeps_every_member_s_value():
    params = revde.RevDEParameters(population_size=3, iterations=2, crossover_probability=0.0)
    state, first = revde.ask(revde.init(np.zeros(4), params=params), np.random.default_rng(0))
    state = revde.tell(state, np.array([3.0, 2.0, 1.0]))
    _, candidates = revde.ask(state, ZeroUniforms(1))
    replay = np.random.default_rng(1)
    for t in range(3):
        i, j, k = replay.choice(3, size=3, replace=False)
        np.testing.assert_array_equal(candidates[3 * t : 3 * t + 3], state.population[[i, j, k]])
