"""The statistics of the paper's analyses (SPEC 10), as pure functions of plain arrays.

Nothing here reads a database or draws a figure: :mod:`sim.report` loads experiments and hands
these functions NumPy arrays, so every number in the report can be checked on hand-made inputs.
A missing value is NaN; None (a NULL read from a database) is read as NaN too.

* Confidence bands: sample mean +- t(0.975, n - 1) x standard error over independent runs (the
  paper's "Sample Mean +- t-value x Standard Error"), per generation.
* Learning delta: fitness after learning - fitness before learning (SPEC 7).
* Transferability at a terrain change: mean survivor fitness in the new terrain / mean in the old
  one (SPEC 8), per run and change; a change from flat to rugged is "easy to complex", from
  rugged to flat "complex to easy". A ratio is only meaningful when the old mean is positive
  (fitness can be negative: a robot that walks away from the target); other changes give NaN
  and are left out of the summaries.
* Comparing the two systems: the two-sided Mann-Whitney U test on the per-run values. Ten runs a
  side are too few to trust normality, and ratios of means are skewed, so a rank test that
  assumes neither normality nor equal variances is the safer default; Welch's t test is offered
  for those who want the parametric answer (:func:`compare_systems` ``test="welch"``).
* Controller similarity: cosine of the fitter parent's and the child's brain arrays after
  learning; 0 for the initial population (no parent), as in the paper.
* Correlations: Pearson's r and Spearman's rho with their p-values (scipy.stats).
* PCA: singular value decomposition of the standardised trait matrix (zero mean, unit sample
  standard deviation per trait; a constant trait is centred but not scaled).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

FLAT = "flat"
RUGGED = "rugged"
EASY_TO_COMPLEX = "easy_to_complex"
COMPLEX_TO_EASY = "complex_to_easy"
ALL_CHANGES = "all"
DIRECTIONS = (EASY_TO_COMPLEX, COMPLEX_TO_EASY, ALL_CHANGES)


@dataclass(frozen=True)
class Band:
    """Per-generation mean over runs with its 95 % confidence band (NaN where n < 2)."""

    generations: np.ndarray
    mean: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    n: np.ndarray


def confidence_band(
    values: np.ndarray, *, confidence: float = 0.95
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean and t x standard-error band over the first axis (runs), ignoring NaN entries.

    Args:
        values: array of shape (runs, columns); NaN marks a missing value.
        confidence: two-sided confidence level.

    Returns:
        (mean, lower, upper, n) per column; the band is NaN where fewer than two runs have a value.
    """
    values = np.atleast_2d(np.asarray(values, dtype=float))
    n = np.sum(np.isfinite(values), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        total = np.nansum(values, axis=0)
        mean = np.where(n > 0, total / np.maximum(n, 1), math.nan)
        deviations = np.where(np.isfinite(values), values - mean, 0.0)
        variance = np.where(n > 1, np.sum(deviations**2, axis=0) / np.maximum(n - 1, 1), math.nan)
        se = np.sqrt(variance / n)
        t = stats.t.ppf(0.5 + confidence / 2.0, np.maximum(n - 1, 1))
        half = np.where(n > 1, t * se, math.nan)
    return mean, mean - half, mean + half, n


def per_run_generation(
    runs: Sequence, generations: Sequence[int], values: Sequence[float], *, reducer: str = "mean"
) -> tuple[list, np.ndarray, np.ndarray]:
    """Reduce individual values to one value per (run, generation).

    Args:
        runs: run label of each individual.
        generations: generation of each individual.
        values: the value of each individual (e.g. fitness after learning).
        reducer: "mean" or "max" over the individuals of one run and generation (NaN ignored).

    Returns:
        (run labels, generations, matrix of shape (runs, generations)); NaN where a run has no
        individual in a generation.
    """
    reduce = {"mean": np.nanmean, "max": np.nanmax}[reducer]
    run_labels = sorted(set(runs), key=str)
    gens = np.array(sorted(set(int(g) for g in generations)), dtype=int)
    row = {r: i for i, r in enumerate(run_labels)}
    col = {int(g): j for j, g in enumerate(gens)}
    buckets: dict[tuple[int, int], list[float]] = {}
    for r, g, v in zip(runs, generations, values, strict=True):
        buckets.setdefault((row[r], col[int(g)]), []).append(float(v))
    matrix = np.full((len(run_labels), len(gens)), math.nan)
    for (i, j), vs in buckets.items():
        arr = np.asarray(vs)
        if np.isfinite(arr).any():
            matrix[i, j] = reduce(arr)
    return run_labels, gens, matrix


def generation_band(
    runs: Sequence, generations: Sequence[int], values: Sequence[float], *, reducer: str = "mean"
) -> Band:
    """Per-generation band over runs of the per-run ``reducer`` (mean or max) of ``values``."""
    _, gens, matrix = per_run_generation(runs, generations, values, reducer=reducer)
    mean, lower, upper, n = confidence_band(matrix)
    return Band(gens, mean, lower, upper, n)


def learning_delta(fitness_before: Sequence[float], fitness_after: Sequence[float]) -> np.ndarray:
    """Fitness after learning minus fitness before learning (SPEC 7), element-wise."""
    return np.asarray(fitness_after, dtype=float) - np.asarray(fitness_before, dtype=float)


def change_direction(terrain_before: str, terrain_after: str) -> str:
    """``easy_to_complex`` for flat -> rugged, ``complex_to_easy`` for rugged -> flat.

    Raises:
        ValueError: for terrains other than flat and rugged, or no change at all.
    """
    pair = (terrain_before, terrain_after)
    if pair == (FLAT, RUGGED):
        return EASY_TO_COMPLEX
    if pair == (RUGGED, FLAT):
        return COMPLEX_TO_EASY
    raise ValueError(f"expected a change between {FLAT!r} and {RUGGED!r}, got {terrain_before!r} -> {terrain_after!r}")


@dataclass(frozen=True)
class Transfer:
    """Transferability of one run at one terrain change."""

    run: object
    generation: int
    direction: str
    mean_before: float
    mean_after: float
    ratio: float
    survivors: int


def transferability(
    survivors: Iterable[dict],
) -> list[Transfer]:
    """Transferability per run and change from survivor re-evaluations.

    Args:
        survivors: one mapping per re-evaluated survivor with keys ``run``, ``generation`` (the
            first generation in the new terrain), ``terrain_before``, ``terrain_after``,
            ``fitness_before`` (its fitness in the old terrain) and ``fitness_after`` (after
            learning again in the new terrain).

    Returns:
        One :class:`Transfer` per (run, generation), sorted by run then generation. ``ratio`` is
        ``mean_after / mean_before``, NaN when ``mean_before <= 0``.
    """
    groups: dict[tuple, list[dict]] = {}
    for s in survivors:
        groups.setdefault((s["run"], int(s["generation"])), []).append(s)
    result = []
    for (run, generation), rows in sorted(groups.items(), key=lambda kv: (str(kv[0][0]), kv[0][1])):
        directions = {change_direction(r["terrain_before"], r["terrain_after"]) for r in rows}
        if len(directions) != 1:
            raise ValueError(f"run {run} generation {generation}: survivors disagree on the terrain change")
        before = float(np.mean([r["fitness_before"] for r in rows]))
        after = float(np.mean([r["fitness_after"] for r in rows]))
        ratio = after / before if before > 0 else math.nan
        result.append(Transfer(run, generation, directions.pop(), before, after, ratio, len(rows)))
    return result


def transfer_by_direction(transfers: Sequence[Transfer]) -> dict[str, np.ndarray]:
    """The finite ratios of each direction, and of all changes together (key ``all``)."""
    out = {d: [] for d in DIRECTIONS}
    for t in transfers:
        if math.isfinite(t.ratio):
            out[t.direction].append(t.ratio)
            out[ALL_CHANGES].append(t.ratio)
    return {d: np.asarray(v, dtype=float) for d, v in out.items()}


@dataclass(frozen=True)
class TestResult:
    """A two-sample test between the systems; ``p_value`` NaN when a side has no data."""

    test: str
    statistic: float
    p_value: float
    n_a: int
    n_b: int

    __test__ = False  # not a pytest class


MANN_WHITNEY = "Mann-Whitney U (two-sided)"
WELCH = "Welch's t test (two-sided)"


def compare_systems(a: Sequence[float], b: Sequence[float], *, test: str = "mann-whitney") -> TestResult:
    """Two-sided test of a difference between two samples (NaN values are dropped).

    Args:
        a: e.g. the Lamarckian runs' values.
        b: e.g. the Darwinian runs' values.
        test: ``"mann-whitney"`` (default, see the module docstring) or ``"welch"``.
    """
    xa = np.asarray(a, dtype=float)
    xb = np.asarray(b, dtype=float)
    xa, xb = xa[np.isfinite(xa)], xb[np.isfinite(xb)]
    if test == "mann-whitney":
        name = MANN_WHITNEY
        if len(xa) == 0 or len(xb) == 0:
            return TestResult(name, math.nan, math.nan, len(xa), len(xb))
        res = stats.mannwhitneyu(xa, xb, alternative="two-sided")
    elif test == "welch":
        name = WELCH
        if len(xa) < 2 or len(xb) < 2:
            return TestResult(name, math.nan, math.nan, len(xa), len(xb))
        res = stats.ttest_ind(xa, xb, equal_var=False)
    else:
        raise ValueError(f"test: expected 'mann-whitney' or 'welch', got {test!r}")
    return TestResult(name, float(res.statistic), float(res.pvalue), len(xa), len(xb))


def cosine_similarity(a: np.ndarray | None, b: np.ndarray | None) -> float:
    """Cosine of the angle between two brain arrays (flattened); 0 when either is missing or zero.

    The paper sets the initial population (no parent) to 0; a zero array has no direction, so it
    gets 0 as well rather than NaN.
    """
    if a is None or b is None:
        return 0.0
    va = np.asarray(a, dtype=float).ravel()
    vb = np.asarray(b, dtype=float).ravel()
    if va.shape != vb.shape:
        raise ValueError(f"brain arrays differ in size: {va.size} and {vb.size}")
    norm = float(np.linalg.norm(va) * np.linalg.norm(vb))
    return float(np.dot(va, vb) / norm) if norm > 0 else 0.0


@dataclass(frozen=True)
class Correlation:
    """Pearson and Spearman correlation of two variables over the finite pairs."""

    n: int
    pearson_r: float
    pearson_p: float
    spearman_rho: float
    spearman_p: float


def correlation(x: Sequence[float], y: Sequence[float]) -> Correlation:
    """Pearson's r and Spearman's rho (with p-values); NaN with fewer than 3 pairs or no spread."""
    xs = np.asarray(x, dtype=float)
    ys = np.asarray(y, dtype=float)
    keep = np.isfinite(xs) & np.isfinite(ys)
    xs, ys = xs[keep], ys[keep]
    n = int(len(xs))
    if n < 3 or np.ptp(xs) == 0 or np.ptp(ys) == 0:
        return Correlation(n, math.nan, math.nan, math.nan, math.nan)
    pearson = stats.pearsonr(xs, ys)
    spearman = stats.spearmanr(xs, ys)
    return Correlation(
        n, float(pearson.statistic), float(pearson.pvalue), float(spearman.statistic), float(spearman.pvalue)
    )


@dataclass(frozen=True)
class PCAResult:
    """Principal components of a standardised trait matrix.

    Attributes:
        scores: (samples, k) coordinates of each sample on the components.
        loadings: (traits, k) correlation-scale loadings (component direction x its standard
            deviation), the arrows of a biplot.
        explained_variance_ratio: (k,) share of the total variance of each component.
        mean: (traits,) the trait means removed.
        scale: (traits,) the trait standard deviations divided by (1 for constant traits).
    """

    scores: np.ndarray
    loadings: np.ndarray
    explained_variance_ratio: np.ndarray
    mean: np.ndarray
    scale: np.ndarray


def pca(traits: np.ndarray, *, n_components: int = 2) -> PCAResult:
    """PCA by SVD of the standardised traits; each component's sign makes its largest loading
    positive, so the result does not depend on the SVD routine's sign choice.

    Args:
        traits: (samples, traits) matrix, at least two samples.
        n_components: how many components to keep (at most min(samples, traits)).
    """
    x = np.asarray(traits, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"traits: expected a (samples >= 2, traits) matrix, got shape {x.shape}")
    mean = x.mean(axis=0)
    scale = x.std(axis=0, ddof=1)
    scale = np.where(scale > 0, scale, 1.0)
    z = (x - mean) / scale
    u, s, vt = np.linalg.svd(z, full_matrices=False)
    k = min(n_components, len(s))
    signs = np.sign(vt[np.arange(k), np.argmax(np.abs(vt[:k]), axis=1)])
    signs[signs == 0] = 1.0
    vt_k = vt[:k] * signs[:, None]
    u_k = u[:, :k] * signs[None, :]
    variance = s**2 / (x.shape[0] - 1)
    total = variance.sum()
    ratio = variance[:k] / total if total > 0 else np.zeros(k)
    return PCAResult(
        scores=u_k * s[:k],
        loadings=vt_k.T * np.sqrt(variance[:k]),
        explained_variance_ratio=ratio,
        mean=mean,
        scale=scale,
    )


def ratio_of_means(a: Sequence[float], b: Sequence[float]) -> float:
    """mean(a) / mean(b) over finite values (e.g. Lamarckian / Darwinian); NaN if mean(b) is 0."""
    xa = np.asarray(a, dtype=float)
    xb = np.asarray(b, dtype=float)
    xa, xb = xa[np.isfinite(xa)], xb[np.isfinite(xb)]
    if len(xa) == 0 or len(xb) == 0:
        return math.nan
    mb = float(xb.mean())
    return float(xa.mean()) / mb if mb != 0 else math.nan


def vargha_delaney_a(a: Sequence[float], b: Sequence[float]) -> float:
    """Vargha and Delaney's A: the probability that a value of ``a`` exceeds one of ``b`` (ties
    count half). 0.5 = no effect; 0.71 / 0.64 / 0.56 are the usual large / medium / small
    thresholds (and their mirror images below 0.5). NaN values are dropped; NaN if a side is empty.
    """
    xa = np.asarray(a, dtype=float)
    xb = np.asarray(b, dtype=float)
    xa, xb = xa[np.isfinite(xa)], xb[np.isfinite(xb)]
    if len(xa) == 0 or len(xb) == 0:
        return math.nan
    greater = np.sum(xa[:, None] > xb[None, :])
    ties = np.sum(xa[:, None] == xb[None, :])
    return float((greater + 0.5 * ties) / (len(xa) * len(xb)))


def linear_trend(x: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of ``y`` against ``x`` over the finite pairs; NaN with fewer than 2
    distinct x values."""
    xs = np.asarray(x, dtype=float)
    ys = np.asarray(y, dtype=float)
    keep = np.isfinite(xs) & np.isfinite(ys)
    xs, ys = xs[keep], ys[keep]
    if len(np.unique(xs)) < 2:
        return math.nan
    xc = xs - xs.mean()
    return float(np.sum(xc * (ys - ys.mean())) / np.sum(xc**2))


def generations_to_reach(curve: Sequence[float], threshold: float) -> float:
    """The first generation (index) whose value is at least ``threshold``; the curve's length
    when it never gets there (a censored value: "not within the run")."""
    values = np.asarray(curve, dtype=float)
    hits = np.flatnonzero(np.isfinite(values) & (values >= threshold))
    return float(hits[0]) if hits.size else float(len(values))
