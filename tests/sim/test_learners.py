"""The learner interface (sim.learners): one budget and round structure for RevDE, random search
and CMA-ES; RevDE unchanged behind it; each learner's randomness from its own generator."""

from __future__ import annotations

import numpy as np
import pytest

from sim.learning import learners, revde


def sphere(x: np.ndarray) -> np.ndarray:
    return -np.sum((x - 0.7) ** 2, axis=1)


def run(learner, objective=sphere) -> list[int]:
    sizes = []
    while not learner.done:
        candidates = learner.ask()
        sizes.append(len(candidates))
        learner.tell(objective(candidates))
    return sizes


@pytest.mark.parametrize("name", learners.LEARNERS)
def test_every_learner_spends_the_same_budget_in_the_same_rounds_and_starts_with_x0(name):
    params = revde.RevDEParameters(population_size=4, iterations=3)
    x0 = np.linspace(-0.5, 0.5, 5)
    learner = learners.make_learner(name, x0, params=params, rng=np.random.default_rng(0))
    first = learner.ask()
    assert np.array_equal(first[0], x0)
    learner.tell(sphere(first))
    assert learner.history[0] == sphere(x0[None, :])[0]  # fitness before learning = the inherited vector's
    sizes = [len(first), *run(learner)]
    assert sizes == [4, 12, 12]
    assert len(learner.history) == params.budget == 28
    assert learner.best_reward == max(learner.history)
    assert sphere(learner.best_vector[None, :])[0] == learner.best_reward
    with pytest.raises(ValueError, match="budget is spent"):
        learner.ask()


def test_revde_behind_the_interface_draws_exactly_what_the_revde_module_draws():
    params = revde.RevDEParameters(population_size=5, iterations=4)
    x0 = np.array([0.1, -0.3, 0.8])
    direct = revde.learn(x0, sphere, np.random.default_rng(7), params=params)
    learner = learners.make_learner("revde", x0, params=params, rng=np.random.default_rng(7))
    run(learner)
    assert learner.history == direct.history
    assert np.array_equal(learner.best_vector, direct.best_vector)


def test_random_search_ignores_the_rewards_and_draws_uniformly_in_the_gene_range():
    params = revde.RevDEParameters(population_size=5, iterations=3)
    a = learners.make_learner("random", np.zeros(400), params=params, rng=np.random.default_rng(3), scale=1.0)
    b = learners.make_learner("random", np.zeros(400), params=params, rng=np.random.default_rng(3), scale=1.0)
    drawn = []
    for learner, objective in ((a, sphere), (b, lambda x: -sphere(x))):
        out = []
        while not learner.done:
            c = learner.ask()
            out.append(c)
            learner.tell(objective(c))
        drawn.append(np.vstack(out))
    assert np.array_equal(drawn[0], drawn[1])  # opposite rewards, same candidates
    draws = drawn[0][1:]
    assert draws.min() >= -1.0 and draws.max() <= 1.0
    assert abs(draws.mean()) < 0.02 and draws.std() == pytest.approx(1 / np.sqrt(3), rel=0.03)


def test_cma_es_is_deterministic_and_leaves_numpys_global_state_alone():
    params = revde.RevDEParameters(population_size=5, iterations=5)
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    histories = []
    for _ in range(2):
        learner = learners.make_learner("cma", np.zeros(6), params=params, rng=np.random.default_rng(11))
        run(learner)
        histories.append(learner.history)
    assert histories[0] == histories[1]
    assert np.array_equal(np.random.get_state()[1], before)


def test_cma_es_beats_random_search_and_revde_on_a_smooth_10d_function():
    """A learner that cannot beat the control on a sphere is not learning (same budget: 280).
    RevDE improves on its start but, its population collapsing (docs/evolution.md), ends about
    where uniform random search does (measured: -2.43 against -1.97 on these seeds)."""
    params = revde.RevDEParameters()
    scores = {name: [] for name in learners.LEARNERS}
    for seed in range(5):
        for name in learners.LEARNERS:
            learner = learners.make_learner(name, np.zeros(10), params=params, rng=np.random.default_rng(seed))
            run(learner)
            scores[name].append(learner.best_reward)
    assert min(scores["cma"]) > max(scores["random"])
    assert min(scores["cma"]) > max(scores["revde"])
    assert min(scores["revde"]) > sphere(np.zeros((1, 10)))[0]


def test_cma_es_works_on_a_one_gene_brain():
    learner = learners.make_learner(
        "cma", np.zeros(1), params=revde.RevDEParameters(population_size=3, iterations=3), rng=np.random.default_rng(0)
    )
    run(learner)
    assert len(learner.history) == 3 + 2 * 9
    assert learner.best_vector.shape == (1,)


def test_unknown_learner_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="revde, random, cma"):
        learners.make_learner("adam", np.zeros(2), params=revde.RevDEParameters(), rng=np.random.default_rng(0))
