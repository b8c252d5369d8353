"""The declared analysis of the confirmatory study (docs/records/2026-12-24-confirmatory-declaration.md).

``python -m sim.studies.confirm analyze --out data/confirmatory`` reads the cells' CSV files
(:mod:`sim.studies.confirm`), computes every declared measure per run, the tests, their
corrections (Holm over the six primary tests; Benjamini-Hochberg over all secondary ones), the
effect sizes with bootstrap intervals and the verdicts, and writes ``results.csv``,
``verdicts.md`` (with the measured cost and the scale that would settle each inconclusive verdict,
from ``OUT/cost.csv``) and one figure per environment into ``OUT/analysis``. Only run indices complete
in every environment and both systems count (K runs a side); with K below the declared 20 every
output says "at K runs" and that it is not the declared analysis.
"""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

ALPHA = 0.05
SMALL_A = 0.56  # Vargha and Delaney's "small" effect
BOOTSTRAP = 10_000
LAST = (9, 10, 11)
ENVIRONMENTS = ("flat_0", "rugged_0", "flat_2", "rugged_2", "flat_5", "rugged_5")
DYNAMIC = ("flat_2", "rugged_2", "flat_5", "rugged_5")
SYSTEMS = ("lamarckian", "darwinian")
REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE = "reproduced", "not reproduced", "inconclusive"


def _read(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _float(text: str) -> float:
    return float(text) if text != "" else math.nan


@dataclass
class Cell:
    generations: list[dict]
    children: list[dict]
    switches: list[dict]

    def curve(self, column: str) -> dict[int, float]:
        return {int(r["generation"]): _float(r[column]) for r in self.generations}

    def terrain(self) -> dict[int, str]:
        return {int(r["generation"]): r["terrain"] for r in self.generations}


def read_cells(cells_dir: Path) -> dict[tuple[str, str, int], Cell]:
    out = {}
    for folder in sorted(p for p in cells_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
        env, system, run = folder.name.rsplit("-", 2)
        out[(env, system, int(run))] = Cell(
            *(_read(folder / f"{n}.csv") for n in ("generations", "children", "switches"))
        )
    return out


def complete_runs(cells: dict[tuple[str, str, int], Cell]) -> int:
    """K: the run indices 0..K-1 present in every environment and both systems."""
    k = 0
    while all((env, s, k) in cells for env in ENVIRONMENTS for s in SYSTEMS):
        k += 1
    return k


# --- measures per run (None: not defined for this run) -------------------------------------


def _slope(curve: dict[int, float], first: int = 0) -> float | None:
    xs = [g for g in sorted(curve) if g >= first and math.isfinite(curve[g])]
    if len(xs) < 3:
        return None
    return float(np.polyfit(xs, [curve[g] for g in xs], 1)[0])


def _changes(cell: Cell, old: str | None = None, new: str | None = None) -> list[int]:
    t = cell.terrain()
    return [g for g in sorted(t) if g > 0 and t[g] != t[g - 1] and old in (None, t[g - 1]) and new in (None, t[g])]


def primary(cell: Cell) -> float:
    c = cell.curve("mean_fitness")
    return float(np.mean([c[g] for g in LAST]))


def best(cell: Cell) -> float:
    c = cell.curve("best_fitness")
    return float(np.mean([c[g] for g in LAST]))


def area(cell: Cell) -> float:
    c = cell.curve("mean_fitness")
    return float(np.mean([c[g] for g in sorted(c)]))


def delta_slope(cell: Cell) -> float | None:
    return _slope(cell.curve("mean_learning_delta"), first=1)


def before_slope(cell: Cell) -> float | None:
    return _slope(cell.curve("mean_fitness_before"))


def recovery(cell: Cell) -> float | None:
    c = cell.curve("mean_fitness")
    steps = [
        c[g + 2] - c[g] for g in _changes(cell, "flat", "rugged") if g + 2 in c and cell.terrain()[g + 2] == "rugged"
    ]
    return float(np.mean(steps)) if steps else None


def _transfer(cell: Cell, old: str, new: str, column: str) -> float | None:
    ratios = []
    for g in _changes(cell, old, new):
        rows = [r for r in cell.switches if int(r["generation"]) == g]
        before = np.mean([_float(r["fitness_old"]) for r in rows]) if rows else math.nan
        if rows and before > 0:
            ratios.append(float(np.mean([_float(r[column]) for r in rows]) / before))
    return float(np.mean(ratios)) if ratios else None


def similarity_jump(cell: Cell) -> float | None:
    by: dict[int, list[float]] = {}
    for r in cell.children:
        by.setdefault(int(r["generation"]), []).append(_float(r["controller_similarity"]))
    jumps = [np.mean(by[g]) - np.mean(by[g - 1]) for g in _changes(cell) if g in by and g - 1 in by]
    return float(np.mean(jumps)) if jumps else None


def similarity_correlation(cell: Cell) -> float | None:
    x = [_float(r["controller_similarity"]) for r in cell.children]
    y = [_float(r["fitness_after"]) for r in cell.children]
    if len(x) < 3 or np.std(x) == 0 or np.std(y) == 0:
        return None
    return float(stats.spearmanr(x, y).statistic)


# --- statistics ------------------------------------------------------------------------------


def vargha_delaney(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A over the last axis (vectorised over leading axes): P(a > b) + P(a = b) / 2."""
    greater = (a[..., :, None] > b[..., None, :]).mean(axis=(-1, -2))
    equal = (a[..., :, None] == b[..., None, :]).mean(axis=(-1, -2))
    return greater + 0.5 * equal


def bootstrap_interval(
    a: np.ndarray, b: np.ndarray | None, statistic: Callable, *, seed: int = 0
) -> tuple[float, float]:
    """Percentile 95 % interval: the runs resampled within each system."""
    rng = np.random.default_rng(seed)
    ra = a[rng.integers(len(a), size=(BOOTSTRAP, len(a)))]
    values = statistic(ra) if b is None else statistic(ra, b[rng.integers(len(b), size=(BOOTSTRAP, len(b)))])
    lo, hi = np.percentile(values, [2.5, 97.5])
    return float(lo), float(hi)


def holm(p: Sequence[float]) -> list[float]:
    order = np.argsort(p)
    m, adjusted, running = len(p), [0.0] * len(p), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted


def benjamini_hochberg(p: Sequence[float]) -> list[float]:
    return [float(v) for v in stats.false_discovery_control(np.asarray(p, dtype=float), method="bh")] if p else []


def van_elteren(strata: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[float, float]:
    """Van Elteren's stratified rank-sum test (two-sided, normal approximation with the tie
    correction): per stratum the first group's Wilcoxon rank sum, weighted by 1 / (N + 1)."""
    num, var = 0.0, 0.0
    for a, b in strata:
        n1, n2 = len(a), len(b)
        n = n1 + n2
        ranks = stats.rankdata(np.concatenate([a, b]))
        _, counts = np.unique(np.concatenate([a, b]), return_counts=True)
        ties = float(np.sum(counts**3 - counts))
        w = 1.0 / (n + 1)
        num += w * (ranks[:n1].sum() - n1 * (n + 1) / 2)
        var += w * w * n1 * n2 / 12 * ((n + 1) - ties / (n * (n - 1)))
    z = num / math.sqrt(var)
    return z, float(2 * stats.norm.sf(abs(z)))


@dataclass
class Test:
    family: str  # "primary", "pooled" or "secondary"
    claim: str
    env: str
    what: str  # "L vs D" or the system of a one-sample test
    paper_sign: int  # +1: the paper's direction is Lamarckian larger (or the value above 0); -1: smaller
    lam: np.ndarray = field(default_factory=lambda: np.array([]))
    dar: np.ndarray | None = None
    p: float = math.nan
    p_adjusted: float = math.nan
    effect: float = math.nan  # A (two-sample) or the mean (one-sample)
    effect_ci: tuple[float, float] = (math.nan, math.nan)
    difference: float = math.nan
    difference_ci: tuple[float, float] = (math.nan, math.nan)
    verdict: str = ""


def run_test(t: Test) -> Test:
    if t.dar is None:  # one sample against 0
        t.p = float(stats.wilcoxon(t.lam).pvalue) if np.any(t.lam != 0) else 1.0
        t.effect = float(t.lam.mean())
        t.effect_ci = bootstrap_interval(t.lam, None, lambda a: a.mean(axis=-1))
    else:
        t.p = float(stats.mannwhitneyu(t.lam, t.dar, alternative="two-sided").pvalue)
        t.effect = float(vargha_delaney(t.lam, t.dar))
        t.effect_ci = bootstrap_interval(t.lam, t.dar, vargha_delaney)
        t.difference = float(t.lam.mean() - t.dar.mean())
        t.difference_ci = bootstrap_interval(t.lam, t.dar, lambda a, b: a.mean(axis=-1) - b.mean(axis=-1))
    return t


def verdict(t: Test) -> str:
    """The declared rule, on the corrected p."""
    centre = 0.5 if t.dar is not None else 0.0
    sign = np.sign(t.effect - centre) * t.paper_sign
    if t.p_adjusted < ALPHA:
        return REPRODUCED if sign > 0 else NOT_REPRODUCED
    if t.dar is not None:
        lo, hi = t.effect_ci
        small = 0.5 + (SMALL_A - 0.5) * t.paper_sign
        excluded = hi < small if t.paper_sign > 0 else lo > small
    else:
        lo, hi = t.effect_ci
        excluded = hi < 0 if t.paper_sign > 0 else lo > 0
    return NOT_REPRODUCED if excluded else INCONCLUSIVE


# --- the declared tests ----------------------------------------------------------------------


def _values(cells, env: str, system: str, k: int, measure: Callable[[Cell], float | None]) -> np.ndarray:
    values = [measure(cells[(env, system, r)]) for r in range(k)]
    return np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)


def declared_tests(cells, k: int) -> list[Test]:
    """Every test of the declaration, in its order, with the runs 0..k-1."""
    tests: list[Test] = []

    def two(family, claim, envs, measure, sign=1):
        for env in envs:
            lam, dar = _values(cells, env, "lamarckian", k, measure), _values(cells, env, "darwinian", k, measure)
            if len(lam) >= 2 and len(dar) >= 2:
                tests.append(Test(family, claim, env, "L vs D", sign, lam, dar))

    def one(claim, envs, measure, sign=1):
        for env in envs:
            for system in SYSTEMS:
                values = _values(cells, env, system, k, measure)
                if len(values) >= 2:
                    tests.append(Test("secondary", claim, env, system, sign, values))

    two("primary", "P: population mean, generations 9-11", ENVIRONMENTS, primary)
    two("secondary", "S1: best fitness, generations 9-11", ENVIRONMENTS, best)
    two("secondary", "S2: area under the mean-fitness curve", ENVIRONMENTS, area)
    one("S3: learning-delta slope", ENVIRONMENTS, delta_slope)
    two("secondary", "S4: recovery two generations after a flat-to-rugged change", ("flat_2", "rugged_2"), recovery)
    two("secondary", "S5: transferability complex to easy (unchanged controller)", DYNAMIC,
        lambda c: _transfer(c, "rugged", "flat", "fitness_transferred"))  # fmt: skip
    two("secondary", "S5: transferability easy to complex (unchanged controller)", DYNAMIC,
        lambda c: _transfer(c, "flat", "rugged", "fitness_transferred"), sign=-1)  # fmt: skip
    two("secondary", "S6a: controller similarity jump at a change", DYNAMIC, similarity_jump)
    one("S6b: similarity-fitness correlation", ENVIRONMENTS, similarity_correlation)
    two("secondary", "S6b: similarity-fitness correlation", ENVIRONMENTS, similarity_correlation)
    two("secondary", "M: newborns' fitness before learning, slope", ENVIRONMENTS, before_slope)
    return tests


def paper_transfer(cells, k: int) -> list[Test]:
    """The paper's transferability (after re-learning), reported beside S5 without a verdict."""
    out = []
    for env in DYNAMIC:
        for old, new, name in (("rugged", "flat", "complex to easy"), ("flat", "rugged", "easy to complex")):

            def measure(c, old=old, new=new):
                return _transfer(c, old, new, "fitness_relearned")

            lam, dar = _values(cells, env, "lamarckian", k, measure), _values(cells, env, "darwinian", k, measure)
            if len(lam) >= 2 and len(dar) >= 2:
                out.append(
                    run_test(
                        Test("descriptive", f"paper's transferability {name} (re-learned)", env, "L vs D", 1, lam, dar)
                    )
                )
    return out


def analyse(cells, k: int) -> tuple[list[Test], Test | None]:
    tests = [run_test(t) for t in declared_tests(cells, k)]
    primaries = [t for t in tests if t.family == "primary"]
    for t, p in zip(primaries, holm([t.p for t in primaries]), strict=True):
        t.p_adjusted = p
    secondaries = [t for t in tests if t.family == "secondary"]
    for t, p in zip(secondaries, benjamini_hochberg([t.p for t in secondaries]), strict=True):
        t.p_adjusted = p
    pooled = None
    if primaries:
        z, p = van_elteren([(t.lam, t.dar) for t in primaries])
        pooled = Test("pooled", "P: population mean, generations 9-11 (van Elteren, stratified)", "all", "L vs D", 1)
        pooled.p = pooled.p_adjusted = p
        pooled.effect = float(np.mean([t.effect for t in primaries]))
        rng = np.random.default_rng(0)
        draws = np.mean([vargha_delaney(t.lam[rng.integers(len(t.lam), size=(BOOTSTRAP, len(t.lam)))],
                                        t.dar[rng.integers(len(t.dar), size=(BOOTSTRAP, len(t.dar)))])
                         for t in primaries], axis=0)  # fmt: skip
        pooled.effect_ci = tuple(float(v) for v in np.percentile(draws, [2.5, 97.5]))
        pooled.dar = np.array([0.0])  # two-sample for the verdict's rule
    for t in [*tests, *([pooled] if pooled else [])]:
        t.verdict = verdict(t)
    return tests, pooled


def runs_for_power(t: Test, *, power: float = 0.8) -> float:
    """Runs a side for ``power`` at the measured standardized difference (one-sample tests: the
    mean over its standard deviation) and the test's own corrected level (normal approximation,
    the rank tests' efficiency 0.955); inf: no difference. The pooled test: van Elteren's z at n
    runs a side in each of the six environments has mean S n sqrt(2 / (2n + 1)), S the sum of the
    six (A - 0.5), and about unit variance."""
    if t.family == "pooled":
        spread = len(ENVIRONMENTS) * abs(t.effect - 0.5)
        if spread == 0:
            return math.inf
        z = stats.norm.isf(ALPHA / 2) + stats.norm.isf(1 - power)
        c = z * z / (2 * spread * spread)
        return math.ceil(c + math.sqrt(c * c + c))
    if t.dar is not None:
        sd = math.sqrt((t.lam.var(ddof=1) + t.dar.var(ddof=1)) / 2)
        d, sides = (abs(t.lam.mean() - t.dar.mean()) / sd if sd > 0 else 0.0), 2
    else:
        sd = t.lam.std(ddof=1)
        d, sides = (abs(t.lam.mean()) / sd if sd > 0 else 0.0), 1
    alpha = ALPHA * t.p / t.p_adjusted if t.p_adjusted > 0 else ALPHA
    if d == 0:
        return math.inf
    z = stats.norm.isf(alpha / 2) + stats.norm.isf(1 - power)
    return math.ceil(sides * z * z / (d * d) / 0.955)


@dataclass(frozen=True)
class Cost:
    """The measured CPU time of one pair of cells (both systems of one environment and run) per
    environment, from ``cost.csv`` (written beside the cells while the study runs; pairs resumed
    after a restart are left out, their CPU time being only a part)."""

    cpu_s: dict[str, list[float]]
    wall_s: dict[str, list[float]]

    @classmethod
    def read(cls, path: Path) -> Cost:
        cpu: dict[str, list[float]] = {env: [] for env in ENVIRONMENTS}
        wall: dict[str, list[float]] = {env: [] for env in ENVIRONMENTS}
        if path.is_file():
            for row in _read(path):
                if row.get("resumed") == "0" and row.get("env") in cpu:
                    cpu[row["env"]].append(float(row["cpu_s"]))
                    if row.get("wall_s"):
                        wall[row["env"]].append(float(row["wall_s"]))
        return cls(cpu, wall)

    def pair_hours(self, env: str, *, wall: bool = False) -> float:
        """The mean CPU-hours (``wall``: hours) of a pair in ``env``; nan where none was measured."""
        values = (self.wall_s if wall else self.cpu_s).get(env, [])
        return float(np.mean(values)) / 3600 if values else math.nan

    def hours(self, t: Test, runs: float) -> float:
        """CPU-hours of ``runs`` runs a side of the test's environment (the pooled test: of all six)."""
        if not math.isfinite(runs):
            return math.inf
        per_run = sum(self.pair_hours(e) for e in ENVIRONMENTS) if t.env == "all" else self.pair_hours(t.env)
        return runs * per_run


# --- outputs ---------------------------------------------------------------------------------

RESULTS_HEADER = ("family", "claim", "env", "what", "n_lamarckian", "n_darwinian", "lamarckian_mean", "darwinian_mean",
                  "p", "p_adjusted", "effect", "effect_lo", "effect_hi", "difference", "difference_lo",
                  "difference_hi", "verdict", "runs_a_side_for_80_percent_power",
                  "cpu_hours_for_80_percent_power")  # fmt: skip


def _row(t: Test, cost: Cost) -> list:
    two = t.dar is not None and len(t.dar) > 1
    needed = runs_for_power(t) if t.verdict == INCONCLUSIVE else ""
    hours = cost.hours(t, needed) if needed != "" else math.nan
    return [t.family, t.claim, t.env, t.what, len(t.lam), len(t.dar) if two else "",
            repr(float(t.lam.mean())) if len(t.lam) else "", repr(float(t.dar.mean())) if two else "",
            repr(t.p), repr(t.p_adjusted), repr(t.effect), repr(t.effect_ci[0]), repr(t.effect_ci[1]),
            repr(t.difference) if two else "", repr(t.difference_ci[0]) if two else "",
            repr(t.difference_ci[1]) if two else "", t.verdict, needed,
            f"{hours:.1f}" if math.isfinite(hours) else ("inf" if needed == math.inf else "")]  # fmt: skip


def _fmt_p(p: float) -> str:
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def _hours(h: float) -> str:
    return "-" if math.isnan(h) else ("never (no difference measured)" if math.isinf(h) else f"{h:,.0f}")


def cost_and_scale_markdown(tests: list[Test], cost: Cost, runs: int) -> list[str]:
    """The cost per pair of cells, and the scale that would settle every inconclusive verdict."""
    lines = ["", "## Cost", "",
             "CPU time of a pair of cells (both systems of one run), measured while the study ran",
             "(`cost.csv`; pairs resumed after a restart left out):", "",
             f"| env | pairs measured | CPU-minutes a pair: mean (min-max) | CPU-hours for {runs} runs |", "|---|---|---|---|"]  # fmt: skip
    for env in ENVIRONMENTS:
        v = cost.cpu_s.get(env, [])
        if v:
            lines.append(f"| {env} | {len(v)} | {np.mean(v) / 60:.1f} ({min(v) / 60:.1f}-{max(v) / 60:.1f}) | "
                         f"{runs * cost.pair_hours(env):.1f} |")  # fmt: skip
        else:
            lines.append(f"| {env} | 0 | - | - |")
    total = sum(runs * cost.pair_hours(env) for env in ENVIRONMENTS)
    lines.append(f"| all six | {sum(len(v) for v in cost.cpu_s.values())} | | {_hours(total)} |")
    open_tests = [t for t in tests if t.verdict == INCONCLUSIVE]
    if open_tests:
        lines += ["", "## What would settle the inconclusive verdicts", "",
                  "Runs a side for 80 % power at the measured effect and variance, at the test's corrected",
                  "level (normal approximation; the pooled test: the measured mean A in all six environments),",
                  "and the CPU-hours they cost at the measured cost per pair:", "",
                  "| claim | env | what | runs a side | CPU-hours |", "|---|---|---|---|---|"]  # fmt: skip
        for t in open_tests:
            n = runs_for_power(t)
            lines.append(f"| {t.claim} | {t.env} | {t.what} | {'never' if math.isinf(n) else n} | "
                         f"{_hours(cost.hours(t, n))} |")  # fmt: skip
    return lines


def verdicts_markdown(
    tests: list[Test], pooled: Test | None, descriptive: list[Test], k: int, runs: int, cost: Cost | None = None
) -> str:
    label = f"at {k} runs a side" + (
        "" if k >= runs else f" (the study is incomplete: {k} of {runs}; not the declared analysis)"
    )
    lines = [f"# Confirmatory reproduction: verdicts {label}", "",
             "Effect: Vargha-Delaney A (Lamarckian against Darwinian; 0.5 = no difference) or, for one-sample",
             "trends, the mean slope or correlation; 95 % bootstrap intervals. p corrected: Holm (primary),",
             "Benjamini-Hochberg over all secondary tests.", "",
             "| claim | env | what | n | p | p corrected | effect [95 %] | verdict |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for t in [*([pooled] if pooled else []), *tests]:
        n = (
            f"{len(t.lam)}/{len(t.dar)}"
            if t.dar is not None and len(t.dar) > 1
            else (f"{len(t.lam)}" if len(t.lam) else f"{k}/{k} x 6")
        )
        lines.append(f"| {t.claim} | {t.env} | {t.what} | {n} | {_fmt_p(t.p)} | {_fmt_p(t.p_adjusted)} | "
                     f"{t.effect:.3f} [{t.effect_ci[0]:.3f}, {t.effect_ci[1]:.3f}] | {t.verdict} |")  # fmt: skip
    if descriptive:
        lines += ["", "Reported beside S5, without a verdict (favours the Lamarckian system by construction):", "",
                  "| measure | env | n | p (uncorrected) | A [95 %] |", "|---|---|---|---|---|"]  # fmt: skip
        for t in descriptive:
            lines.append(f"| {t.claim} | {t.env} | {len(t.lam)}/{len(t.dar)} | {_fmt_p(t.p)} | "
                         f"{t.effect:.3f} [{t.effect_ci[0]:.3f}, {t.effect_ci[1]:.3f}] |")  # fmt: skip
    if cost is not None:
        lines += cost_and_scale_markdown([*([pooled] if pooled else []), *tests], cost, runs)
    return "\n".join(lines) + "\n"


def figures(cells, k: int, out: Path) -> list[Path]:
    """Per environment: mean and best fitness per generation, 95 % t intervals across runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    colours = {"lamarckian": "#c0392b", "darwinian": "#2471a3"}
    for env in ENVIRONMENTS:
        fig, ax = plt.subplots(figsize=(4.8, 3.0), dpi=100)
        for system in SYSTEMS:
            for column, style in (("mean_fitness", "-"), ("best_fitness", ":")):
                curves = np.array(
                    [[v for _, v in sorted(cells[(env, system, r)].curve(column).items())] for r in range(k)]
                )
                mean = curves.mean(axis=0)
                half = stats.t.ppf(0.975, k - 1) * curves.std(axis=0, ddof=1) / math.sqrt(k) if k > 1 else 0 * mean
                g = np.arange(len(mean))
                ax.plot(g, mean, style, color=colours[system], label=f"{system} {column.split('_')[0]}")
                ax.fill_between(g, mean - half, mean + half, color=colours[system], alpha=0.15, linewidth=0)
        terrain = cells[(env, "lamarckian", 0)].terrain()
        for gen, kind in terrain.items():
            if kind == "rugged":
                ax.axvspan(gen - 0.5, gen + 0.5, color="0.9", zorder=0)
        ax.set_title(f"{env}, {k} runs a side", fontsize=9)
        ax.set_xlabel("generation", fontsize=8)
        ax.set_ylabel("fitness", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6, ncol=2)
        fig.tight_layout()
        path = out / f"fitness-{env}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def is_study(study: Path) -> bool:
    """Whether ``study`` holds cells/; if not, says so in one line on stderr."""
    if (study / "cells").is_dir():
        return True
    print(f"python -m sim.studies.confirm: error: {study}: expected a study folder with cells/ (sim.studies.confirm run)",
          file=sys.stderr)  # fmt: skip
    return False


def analyze(study: Path, *, runs: int, say=print) -> int:
    """Write ``study/analysis``: results.csv, verdicts.md, figures; returns 0 (2: no complete run)."""
    from shared_cpg.files import write_text_atomic

    if not is_study(study):
        return 2
    cells = read_cells(study / "cells")
    k = complete_runs(cells)
    if k < 2:
        print(f"python -m sim.studies.confirm: error: {study / 'cells'}: expected at least 2 runs complete in every "
              f"environment and system, found {k}", file=sys.stderr)  # fmt: skip
        return 2
    tests, pooled = analyse(cells, k)
    descriptive = paper_transfer(cells, k)
    out = study / "analysis"
    out.mkdir(exist_ok=True)
    cost = Cost.read(study / "cost.csv")
    rows = [_row(t, cost) for t in [*([pooled] if pooled else []), *tests, *descriptive]]
    import io

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(RESULTS_HEADER)
    writer.writerows(rows)
    write_text_atomic(out / "results.csv", buffer.getvalue())
    text = verdicts_markdown(tests, pooled, descriptive, k, runs, cost)
    write_text_atomic(out / "verdicts.md", text)
    paths = figures(cells, k, out)
    say(text)
    say(f"sim.studies.confirm: wrote {out}/results.csv, verdicts.md and {len(paths)} figures ({k} runs a side)")
    return 0
