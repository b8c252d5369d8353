"""Every statistic of sim.report.analysis on hand-made inputs with answers worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from sim.report import analysis
from sim.report.analysis import (
    COMPLEX_TO_EASY,
    EASY_TO_COMPLEX,
    MANN_WHITNEY,
    WELCH,
    compare_systems,
    confidence_band,
    correlation,
    cosine_similarity,
    generation_band,
    learning_delta,
    pca,
    per_run_generation,
    ratio_of_means,
    transfer_by_direction,
    transferability,
)

T_975_DF2 = 4.303  # Student's t table, two-sided 95 %, 2 degrees of freedom


def test_confidence_band_is_t_times_standard_error():
    values = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 9.0]])
    mean, lower, upper, n = confidence_band(values)
    np.testing.assert_allclose(mean, [3.0, 5.0])
    # column 0: sd 2, se 2 / sqrt(3); column 1: sd sqrt(13), se sqrt(13 / 3)
    half = T_975_DF2 * np.array([2 / math.sqrt(3), math.sqrt(13 / 3)])
    np.testing.assert_allclose(upper - mean, half, rtol=1e-3)
    np.testing.assert_allclose(mean - lower, half, rtol=1e-3)
    assert n.tolist() == [3, 3]


def test_confidence_band_ignores_missing_runs_and_needs_two():
    values = np.array([[1.0, 5.0], [3.0, math.nan]])
    mean, lower, upper, n = confidence_band(values)
    assert mean.tolist() == [2.0, 5.0]
    assert n.tolist() == [2, 1]
    assert math.isnan(lower[1]) and math.isnan(upper[1])
    assert upper[0] - mean[0] == pytest.approx(12.706 * 1.0, rel=1e-3)  # sd sqrt(2), se 1, t(df=1)


def test_per_run_generation_mean_and_max():
    runs = ["a", "a", "a", "b", "b"]
    gens = [0, 0, 1, 0, 1]
    vals = [1.0, 3.0, 5.0, 10.0, -2.0]
    labels, g, mean = per_run_generation(runs, gens, vals)
    assert labels == ["a", "b"] and g.tolist() == [0, 1]
    np.testing.assert_allclose(mean, [[2.0, 5.0], [10.0, -2.0]])
    _, _, top = per_run_generation(runs, gens, vals, reducer="max")
    np.testing.assert_allclose(top, [[3.0, 5.0], [10.0, -2.0]])
    band = generation_band(runs, gens, vals, reducer="max")
    np.testing.assert_allclose(band.mean, [6.5, 1.5])


def test_learning_delta():
    np.testing.assert_allclose(learning_delta([0.5, 1.0, -0.2], [1.5, 1.0, 0.3]), [1.0, 0.0, 0.5])


SURVIVORS = [
    # run 0: flat -> rugged at generation 10, rugged -> flat at 20
    dict(run=0, generation=10, terrain_before="flat", terrain_after="rugged", fitness_before=2.0, fitness_after=1.0),
    dict(run=0, generation=10, terrain_before="flat", terrain_after="rugged", fitness_before=4.0, fitness_after=1.0),
    dict(run=0, generation=20, terrain_before="rugged", terrain_after="flat", fitness_before=1.0, fitness_after=3.0),
    dict(run=0, generation=20, terrain_before="rugged", terrain_after="flat", fitness_before=3.0, fitness_after=5.0),
    # run 1: a negative mean before the change has no meaningful ratio
    dict(run=1, generation=10, terrain_before="flat", terrain_after="rugged", fitness_before=-1.0, fitness_after=0.2),
    dict(run=1, generation=10, terrain_before="flat", terrain_after="rugged", fitness_before=0.5, fitness_after=0.4),
    dict(run=1, generation=20, terrain_before="rugged", terrain_after="flat", fitness_before=0.5, fitness_after=0.25),
]


def test_transferability_of_a_made_up_survivor_table():
    transfers = transferability(SURVIVORS)
    assert [(t.run, t.generation, t.direction) for t in transfers] == [
        (0, 10, EASY_TO_COMPLEX),
        (0, 20, COMPLEX_TO_EASY),
        (1, 10, EASY_TO_COMPLEX),
        (1, 20, COMPLEX_TO_EASY),
    ]
    assert transfers[0].ratio == pytest.approx(1.0 / 3.0)  # mean 1 / mean 3
    assert transfers[1].ratio == pytest.approx(2.0)  # mean 4 / mean 2
    assert math.isnan(transfers[2].ratio) and transfers[2].mean_before == pytest.approx(-0.25)
    assert transfers[3].ratio == pytest.approx(0.5)
    assert transfers[0].survivors == 2
    by = transfer_by_direction(transfers)
    np.testing.assert_allclose(by["easy_to_complex"], [1 / 3])
    np.testing.assert_allclose(by["complex_to_easy"], [2.0, 0.5])
    np.testing.assert_allclose(sorted(by["all"]), [1 / 3, 0.5, 2.0])


def test_transferability_rejects_a_non_change():
    with pytest.raises(ValueError, match="flat"):
        transferability(
            [dict(run=0, generation=3, terrain_before="flat", terrain_after="flat", fitness_before=1, fitness_after=1)]
        )


def test_mann_whitney_exact_p():
    # Complete separation of 3 vs 3: U = 0, exact two-sided p = 2 / C(6, 3) = 0.1.
    r = compare_systems([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    assert r.test == MANN_WHITNEY
    assert r.statistic == 0.0
    assert r.p_value == pytest.approx(0.1)
    assert (r.n_a, r.n_b) == (3, 3)


def test_welch_t_statistic():
    # means 2.5 and 5, variances 5/3 and 20/3: t = -2.5 / sqrt(5/12 + 20/12) = -sqrt(3)
    r = compare_systems([1.0, 2.0, 3.0, 4.0], [2.0, 4.0, 6.0, 8.0], test="welch")
    assert r.test == WELCH
    assert r.statistic == pytest.approx(-math.sqrt(3))
    assert 0.1 < r.p_value < 0.2


def test_compare_systems_without_data_and_bad_option():
    r = compare_systems([math.nan], [1.0, 2.0])
    assert math.isnan(r.p_value) and r.n_a == 0
    with pytest.raises(ValueError, match="test"):
        compare_systems([1.0], [2.0], test="anova")


def test_cosine_similarity_known_vectors():
    assert cosine_similarity(np.array([1.0, 0.0]), np.array([0.0, 1.0])) == 0.0
    assert cosine_similarity(np.array([1.0, 1.0]), np.array([2.0, 2.0])) == pytest.approx(1.0)
    assert cosine_similarity(np.array([1.0, 0.0]), np.array([-3.0, 0.0])) == pytest.approx(-1.0)
    assert cosine_similarity(np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0])) == pytest.approx(
        32 / math.sqrt(14 * 77)
    )
    assert cosine_similarity(np.ones((2, 3)), np.ones((2, 3))) == pytest.approx(1.0)
    assert cosine_similarity(None, np.ones(3)) == 0.0  # initial population: no parent
    assert cosine_similarity(np.zeros(3), np.ones(3)) == 0.0
    with pytest.raises(ValueError):
        cosine_similarity(np.ones(3), np.ones(4))


def test_correlation():
    x = np.arange(6.0)
    c = correlation(x, 2 * x + 1)
    assert c.n == 6 and c.pearson_r == pytest.approx(1.0) and c.spearman_rho == pytest.approx(1.0)
    c = correlation(x, x**3)
    assert c.spearman_rho == pytest.approx(1.0) and c.pearson_r < 0.95
    c = correlation([1.0, 2.0, math.nan, 4.0], [4.0, 3.0, 9.0, 1.0])
    assert c.n == 3 and c.pearson_r < -0.9
    assert math.isnan(correlation([1.0, 2.0], [2.0, 1.0]).pearson_r)


def test_pca_of_points_on_a_line():
    traits = np.array([[0.0, 0.0, 5.0], [1.0, 1.0, 5.0], [2.0, 2.0, 5.0]])
    r = pca(traits)
    np.testing.assert_allclose(r.explained_variance_ratio, [1.0, 0.0], atol=1e-12)
    # both varying traits correlate perfectly with PC1; the constant one not at all
    np.testing.assert_allclose(r.loadings[:, 0], [1.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(r.scores[:, 0], [-math.sqrt(2), 0.0, math.sqrt(2)], atol=1e-12)
    np.testing.assert_allclose(r.scale, [1.0, 1.0, 1.0])


def test_pca_of_independent_traits_and_sign_convention():
    traits = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 2.0], [0.0, -2.0]])
    r = pca(traits)
    # after standardising both traits have variance 1 and are uncorrelated: equal shares
    np.testing.assert_allclose(r.explained_variance_ratio, [0.5, 0.5])
    assert np.all(r.loadings.max(axis=0) > 0)
    with pytest.raises(ValueError):
        pca(np.ones((1, 8)))


def test_ratio_of_means():
    assert ratio_of_means([2.0, 4.0], [1.0, 2.0, math.nan]) == pytest.approx(2.0)
    assert math.isnan(ratio_of_means([1.0], [0.0]))


def test_vargha_delaney_a_counts_wins_and_half_ties():
    assert analysis.vargha_delaney_a([3, 4, 5], [1, 2]) == 1.0
    assert analysis.vargha_delaney_a([1, 2], [3, 4, 5]) == 0.0
    assert analysis.vargha_delaney_a([1, 2], [1, 2]) == 0.5
    # 2 > 1 and the tie 2 = 2: (1 + 0.5) / 4
    assert analysis.vargha_delaney_a([2, 0], [1, 2]) == pytest.approx(1.5 / 4)
    # equals the Mann-Whitney U statistic over m x n
    a, b = [0.3, 1.2, 0.8, 2.0, 0.1], [0.5, 0.9, 0.2, 0.4]
    u = stats.mannwhitneyu(a, b).statistic
    assert analysis.vargha_delaney_a(a, b) == pytest.approx(u / 20)
    assert math.isnan(analysis.vargha_delaney_a([], [1.0]))


def test_linear_trend_and_generations_to_reach():
    assert analysis.linear_trend([0, 1, 2, 3], [1.0, 3.0, 5.0, 7.0]) == pytest.approx(2.0)
    assert analysis.linear_trend([0, 1, 2], [5.0, math.nan, 1.0]) == pytest.approx(-2.0)
    assert math.isnan(analysis.linear_trend([1, 1], [0.0, 2.0]))
    assert analysis.generations_to_reach([0.1, 0.3, 0.2, 0.5], 0.3) == 1.0
    assert analysis.generations_to_reach([0.1, 0.2], 0.3) == 2.0  # never: censored at the length


# --- the rest of each statistic's contract (issue 12) ------------------------------------------


def test_confidence_band_at_another_level_and_a_single_row():
    values = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 9.0]])
    mean, lower, upper, n = confidence_band(values, confidence=0.9)
    se = np.array([2.0, math.sqrt(13.0)]) / math.sqrt(3.0)
    np.testing.assert_allclose(upper - mean, stats.t.ppf(0.95, 2) * se, rtol=1e-12)
    np.testing.assert_allclose(mean - lower, stats.t.ppf(0.95, 2) * se, rtol=1e-12)
    # One run (a 1-D input is one row): the mean is that run, no band.
    mean, lower, upper, n = confidence_band(np.array([2.0, math.nan]))
    assert mean[0] == 2.0 and math.isnan(mean[1]) and n.tolist() == [1, 0]
    assert np.isnan(lower).all() and np.isnan(upper).all()


@pytest.mark.filterwarnings("error")  # a report prints no NumPy or SciPy warnings
def test_per_run_generation_leaves_all_missing_cells_nan_and_orders_runs_by_label_text():
    runs = [10, 9, 9, 10]
    gens = [1, 0, 1, 0]
    vals = [math.nan, 2.0, math.nan, 4.0]
    labels, g, matrix = per_run_generation(runs, gens, vals, reducer="max")
    assert labels == [10, 9] and g.tolist() == [0, 1]  # "10" < "9"
    assert matrix[0, 0] == 4.0 and matrix[1, 0] == 2.0
    assert np.isnan(matrix[:, 1]).all()
    _, _, mean = per_run_generation(["a", "a"], [0, 0], [1.0, math.nan])
    assert mean.tolist() == [[1.0]]  # NaN ignored within a cell
    band = generation_band(["a", "b", "b"], [0, 0, 1], [1.0, 3.0, 5.0])
    assert band.generations.tolist() == [0, 1] and band.n.tolist() == [2, 1]
    assert band.mean.tolist() == [2.0, 5.0]
    assert band.upper[0] - band.mean[0] == pytest.approx(12.706, rel=1e-3) and math.isnan(band.lower[1])


def test_transferability_groups_sorts_and_refuses_disagreeing_survivors():
    rows = [
        dict(run="b", generation=20, terrain_before="rugged", terrain_after="flat", fitness_before=2.0,
             fitness_after=1.0),
        dict(run="a", generation=10, terrain_before="flat", terrain_after="rugged", fitness_before=0.0,
             fitness_after=1.0),
        dict(run="b", generation=10, terrain_before="flat", terrain_after="rugged", fitness_before=1.0,
             fitness_after=3.0),
    ]  # fmt: skip
    transfers = transferability(rows)
    assert [(t.run, t.generation) for t in transfers] == [("a", 10), ("b", 10), ("b", 20)]
    assert math.isnan(transfers[0].ratio)  # a mean of exactly 0 before the change: no ratio
    assert (transfers[1].mean_before, transfers[1].mean_after, transfers[1].ratio) == (1.0, 3.0, 3.0)
    assert transfers[2] == analysis.Transfer("b", 20, COMPLEX_TO_EASY, 2.0, 1.0, 0.5, 1)
    by = transfer_by_direction(transfers)
    assert by["easy_to_complex"].tolist() == [3.0] and by["all"].tolist() == [3.0, 0.5]
    disagreeing = rows[1:2] + [dict(rows[1], terrain_before="rugged", terrain_after="flat")]
    with pytest.raises(ValueError, match="disagree"):
        transferability(disagreeing)
    with pytest.raises(ValueError, match="'flat' and 'rugged'"):
        analysis.change_direction("rugged", "rugged")


@pytest.mark.filterwarnings("error")  # a report prints no NumPy or SciPy warnings
def test_compare_systems_drops_nan_and_needs_two_values_a_side_for_welch():
    r = compare_systems([1.0, math.nan, 2.0, 3.0], [4.0, 5.0, 6.0, math.nan])
    assert (r.n_a, r.n_b, r.statistic) == (3, 3, 0.0) and r.p_value == pytest.approx(0.1)
    r = compare_systems([1.0, 2.0], [3.0], test="welch")
    assert r.test == WELCH and math.isnan(r.statistic) and math.isnan(r.p_value) and (r.n_a, r.n_b) == (2, 1)
    r = compare_systems([1.0], [3.0, 4.0], test="welch")
    assert math.isnan(r.p_value) and (r.n_a, r.n_b) == (1, 2)
    r = compare_systems([1.0, 2.0], [], test="mann-whitney")
    assert r.test == MANN_WHITNEY and math.isnan(r.statistic) and (r.n_a, r.n_b) == (2, 0)
    expected = stats.ttest_ind([1.0, 2.0, 4.0], [3.0, 5.0, 9.0], equal_var=False)
    r = compare_systems([1.0, 2.0, 4.0], [3.0, 5.0, 9.0], test="welch")
    assert (r.statistic, r.p_value) == (float(expected.statistic), float(expected.pvalue))
    assert compare_systems([1.0, 2.0], [3.0, 4.0]).p_value == float(
        stats.mannwhitneyu([1.0, 2.0], [3.0, 4.0], alternative="two-sided").pvalue
    )


@pytest.mark.filterwarnings("error")  # a report prints no NumPy or SciPy warnings
def test_correlation_values_are_scipy_s_and_need_spread_in_both():
    x, y = [1.0, 2.0, 3.0, 4.0, 5.0], [2.0, 1.0, 4.0, 3.0, 6.0]
    c = correlation(x, y)
    pearson, spearman = stats.pearsonr(x, y), stats.spearmanr(x, y)
    assert c == analysis.Correlation(5, float(pearson.statistic), float(pearson.pvalue),
                                     float(spearman.statistic), float(spearman.pvalue))  # fmt: skip
    assert math.isnan(correlation([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]).spearman_rho)
    flat_y = correlation([1.0, 2.0, 3.0], [5.0, 5.0, 5.0])
    assert flat_y.n == 3 and math.isnan(flat_y.pearson_p) and math.isnan(flat_y.spearman_p)
    assert correlation([1.0, 2.0, 3.0], [1.0, math.nan, 3.0]).n == 2


def test_pca_scores_loadings_and_scale_of_a_worked_example():
    traits = np.array([[2.0, 0.0], [0.0, 0.0], [4.0, 3.0], [2.0, 3.0]])
    r = pca(traits, n_components=1)
    np.testing.assert_allclose(r.mean, [2.0, 1.5])
    np.testing.assert_allclose(r.scale, [np.std([2.0, 0.0, 4.0, 2.0], ddof=1), np.std([0, 0, 3, 3], ddof=1)])
    z = (traits - r.mean) / r.scale
    u, s, vt = np.linalg.svd(z, full_matrices=False)
    direction = vt[0] * np.sign(vt[0][np.argmax(np.abs(vt[0]))])
    np.testing.assert_allclose(r.scores[:, 0], z @ direction, atol=1e-12)
    np.testing.assert_allclose(r.loadings[:, 0], direction * s[0] / math.sqrt(3), atol=1e-12)
    np.testing.assert_allclose(r.explained_variance_ratio, [s[0] ** 2 / np.sum(s**2)])
    assert r.scores.shape == (4, 1) and r.loadings.shape == (2, 1)
    # The component's largest loading is positive, whatever the sign of the data.
    assert r.loadings[np.argmax(np.abs(r.loadings[:, 0])), 0] > 0
    flipped = pca(-traits, n_components=1)
    np.testing.assert_allclose(flipped.loadings, r.loadings, atol=1e-12)
    np.testing.assert_allclose(flipped.scores, -r.scores, atol=1e-12)
    assert pca(np.zeros((3, 2))).explained_variance_ratio.tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="traits"):
        pca(np.ones(4))


def test_ratio_of_means_and_trends_drop_missing_values():
    assert ratio_of_means([math.nan, 3.0], [2.0]) == 1.5
    assert math.isnan(ratio_of_means([], [1.0])) and math.isnan(ratio_of_means([1.0], [math.nan]))
    assert analysis.vargha_delaney_a([math.nan, 3.0], [1.0, math.nan]) == 1.0
    assert math.isnan(analysis.vargha_delaney_a([1.0], []))
    assert analysis.linear_trend([0.0, math.nan, 2.0], [1.0, 5.0, 5.0]) == 2.0
    assert analysis.generations_to_reach([math.nan, 0.2, 0.4], 0.3) == 2.0
    assert analysis.generations_to_reach([0.5], 0.5) == 0.0


@pytest.mark.filterwarnings("error")
def test_none_is_a_missing_value_like_nan():
    # A NULL read from a database arrives as None: every statistic reads it as NaN (missing).
    mean, _, _, n = confidence_band(np.array([[1.0, None], [3.0, 2.0]], dtype=object))
    assert mean.tolist() == [2.0, 2.0] and n.tolist() == [2, 1]
    delta = learning_delta([None, 1.0], [2.0, None])
    assert delta.dtype == np.float64 and np.isnan(delta).all()
    r = compare_systems([1.0, None, 2.0, 3.0], [None, 4.0, 5.0, 6.0])
    assert (r.n_a, r.n_b, r.statistic) == (3, 3, 0.0)
    assert correlation([1.0, 2.0, None, 4.0], [4.0, 3.0, 9.0, 1.0]).n == 3
    assert correlation([4.0, 3.0, 9.0, 1.0], [1.0, 2.0, None, 4.0]).n == 3
    assert ratio_of_means([None, 3.0], [2.0, None]) == 1.5
    assert analysis.vargha_delaney_a([None, 3.0], [1.0, None]) == 1.0
    assert analysis.linear_trend([0.0, None, 2.0], [1.0, 5.0, 5.0]) == 2.0
    assert analysis.linear_trend([0.0, 1.0, 2.0], [1.0, None, 5.0]) == 2.0
    assert analysis.generations_to_reach([None, 0.2, 0.4], 0.3) == 2.0


@pytest.mark.filterwarnings("error")
def test_confidence_band_skips_missing_entries_in_the_spread_without_warnings():
    values = np.array([[1.0, 2.0, math.nan], [3.0, math.nan, math.nan], [5.0, 4.0, math.nan]])
    mean, lower, upper, n = confidence_band(values)
    assert n.tolist() == [3, 2, 0] and mean[1] == 3.0 and math.isnan(mean[2])
    # column 1: values 2 and 4, sd sqrt(2), se 1
    assert upper[1] - mean[1] == pytest.approx(stats.t.ppf(0.975, 1), rel=1e-12)
    assert np.isnan(lower[2]) and np.isnan(upper[2])


def test_per_run_generation_needs_one_run_generation_and_value_each():
    with pytest.raises(ValueError):
        per_run_generation(["a", "a"], [0, 1], [1.0])
    with pytest.raises(ValueError):
        per_run_generation(["a"], [0, 1], [1.0, 2.0])


def test_transferability_orders_by_run_label_text_then_generation():
    def row(run, generation):
        # the generation first: an order taken from the rows themselves would differ
        return dict(generation=generation, run=run, terrain_before="flat", terrain_after="rugged",
                    fitness_before=1.0, fitness_after=2.0)  # fmt: skip

    transfers = transferability([row(9, 10), row(10, 20), row(10, 5)])
    assert [(t.run, t.generation) for t in transfers] == [(10, 5), (10, 20), (9, 10)]
    transfers = transferability([row("b", 5), row("a", 30)])
    assert [(t.run, t.generation) for t in transfers] == [("a", 30), ("b", 5)]


def test_pca_of_two_samples_and_of_a_single_varying_trait():
    r = pca(np.array([[0.0, 1.0], [2.0, 3.0]]), n_components=1)
    np.testing.assert_allclose(r.explained_variance_ratio, [1.0])
    # One varying trait of two samples: the standardised variances sum to exactly 1.
    single = pca(np.array([[-1.0, 5.0], [1.0, 5.0]]))
    np.testing.assert_allclose(single.explained_variance_ratio, [1.0, 0.0], atol=1e-12)


def test_cosine_similarity_of_small_arrays():
    assert cosine_similarity(np.array([0.3, 0.0]), np.array([0.2, 0.0])) == pytest.approx(1.0)
    assert cosine_similarity(np.array([0.1, 0.1]), np.array([-0.1, 0.1])) == pytest.approx(0.0)


@pytest.mark.filterwarnings("error")
def test_an_empty_side_gives_nan_without_warnings():
    assert math.isnan(ratio_of_means([], [1.0])) and math.isnan(ratio_of_means([1.0], []))
    assert math.isnan(analysis.vargha_delaney_a([], [1.0])) and math.isnan(analysis.vargha_delaney_a([1.0], []))


def test_the_smallest_samples_each_test_accepts():
    # Mann-Whitney: one value a side is enough; Welch: two a side.
    r = compare_systems([1.0], [2.0, 3.0])
    expected = stats.mannwhitneyu([1.0], [2.0, 3.0], alternative="two-sided")
    assert (r.statistic, r.p_value) == (float(expected.statistic), float(expected.pvalue)) and r.statistic == 0.0
    r = compare_systems([1.0, 2.0], [3.0, 5.0], test="welch")
    expected = stats.ttest_ind([1.0, 2.0], [3.0, 5.0], equal_var=False)
    assert (r.statistic, r.p_value) == (float(expected.statistic), float(expected.pvalue)) and r.p_value > 0
