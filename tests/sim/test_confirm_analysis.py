"""The confirmatory study's declared analysis on hand-made cells and hand-checked statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from sim.studies import confirm
from sim.studies import confirm_analysis as ca


def test_holm_and_benjamini_hochberg_by_hand():
    assert ca.holm([0.01, 0.04, 0.03, 0.5]) == pytest.approx([0.04, 0.09, 0.09, 0.5])
    # BH: sorted 0.01, 0.03, 0.04, 0.5 -> 0.04, 0.0533, 0.0533, 0.5
    assert ca.benjamini_hochberg([0.01, 0.04, 0.03, 0.5]) == pytest.approx([0.04, 0.16 / 3, 0.16 / 3, 0.5])


def test_van_elteren_with_one_stratum_is_the_rank_sum_test():
    rng = np.random.default_rng(3)
    a, b = rng.normal(1, 1, 20), rng.normal(0, 1, 20)
    z, p = ca.van_elteren([(a, b)])
    expected = stats.mannwhitneyu(a, b, method="asymptotic", use_continuity=False).pvalue
    assert p == pytest.approx(expected, rel=1e-9) and z > 0
    # two strata of opposite effects cancel; two of the same effect add up
    assert ca.van_elteren([(a, b), (b, a)])[1] == pytest.approx(1.0)
    assert ca.van_elteren([(a, b), (a, b)])[1] < p


def test_vargha_delaney_and_its_interval():
    assert ca.vargha_delaney(np.array([2.0, 3.0]), np.array([1.0, 2.0])) == pytest.approx(0.875)
    lo, hi = ca.bootstrap_interval(np.arange(20.0) + 5, np.arange(20.0), ca.vargha_delaney)
    assert 0.5 < lo < ca.vargha_delaney(np.arange(20.0) + 5, np.arange(20.0)) < hi <= 1.0


def _verdict(lam, dar, p_adjusted, sign=1):
    t = ca.run_test(ca.Test("secondary", "c", "e", "L vs D", sign, np.asarray(lam, float), np.asarray(dar, float)))
    t.p_adjusted = p_adjusted
    return ca.verdict(t)


def test_the_declared_verdict_rule():
    hi, lo = np.linspace(1, 2, 20), np.linspace(0, 1, 20) - 0.5
    assert _verdict(hi, lo, 0.01) == ca.REPRODUCED
    assert _verdict(lo, hi, 0.01) == ca.NOT_REPRODUCED  # significant, the other way
    assert _verdict(hi, lo, 0.01, sign=-1) == ca.NOT_REPRODUCED  # the paper expects Lamarckian lower
    same = np.linspace(0, 1, 20)
    assert _verdict(same, same[::-1].copy(), 0.9) == ca.INCONCLUSIVE  # A = 0.5, interval includes 0.56
    # not significant after correction, but the interval of A lies below 0.56: a small effect excluded
    assert _verdict(lo, hi, 0.2) == ca.NOT_REPRODUCED


def _cells(effect: float, runs: int = 3) -> dict:
    """Hand-made cells: the Lamarckian population mean higher by ``effect`` at every generation."""
    from sim.evolution.environments import terrain_schedule

    rng = np.random.default_rng(0)
    cells = {}
    for env in ca.ENVIRONMENTS:
        schedule = terrain_schedule(env, 12)
        for system in ca.SYSTEMS:
            for run in range(runs):
                shift = effect if system == "lamarckian" else 0.0
                noise = rng.normal(0, 0.01, 12)
                generations = [
                    {"generation": str(g), "terrain": schedule[g], "mean_fitness": repr(float(0.1 + 0.01 * g + shift + noise[g])),
                     "best_fitness": repr(0.2 + 0.01 * g + shift), "mean_fitness_before": repr(0.05 + shift * g / 12),
                     "mean_learning_delta": repr(float(0.01 * g + noise[g])), "newborns": "5"}
                    for g in range(12)
                ]  # fmt: skip
                children = [
                    {"generation": str(g), "robot_id": str(10 * g + i), "fitness_before": "0.1",
                     "fitness_after": repr(0.2 + i * 0.01), "controller_similarity": repr(0.5 + i * 0.05),
                     "tree_distance": "1.0"}
                    for g in range(1, 12) for i in range(5)
                ]  # fmt: skip
                switches = [
                    {"generation": str(g), "terrain_old": schedule[g - 1], "terrain_new": schedule[g],
                     "robot_id": str(i), "fitness_old": "0.3", "fitness_relearned": repr(0.25 + shift),
                     "fitness_transferred": repr(0.2 + shift)}
                    for g in range(1, 12) if schedule[g] != schedule[g - 1] for i in range(5)
                ]  # fmt: skip
                cells[(env, system, run)] = ca.Cell(generations, children, switches)
    return cells


def test_every_declared_test_runs_on_cells_and_a_clear_effect_is_reproduced():
    cells = _cells(0.5, runs=8)
    assert ca.complete_runs(cells) == 8
    tests, pooled = ca.analyse(cells, 8)
    claims = {t.claim for t in tests}
    assert len([t for t in tests if t.family == "primary"]) == 6 and len(claims) == 10 and len(tests) == 6 + 62
    primary = [t for t in tests if t.family == "primary"]
    assert all(t.verdict == ca.REPRODUCED and t.effect == 1.0 for t in primary)
    assert pooled.verdict == ca.REPRODUCED and pooled.p < 1e-6
    s4 = [t for t in tests if t.claim.startswith("S4")]
    assert sorted(t.env for t in s4) == ["flat_2", "rugged_2"]
    # the unchanged controller's transferability: 0.7 / 0.3 against 0.2 / 0.3, Lamarckian higher
    c2e = [t for t in tests if t.claim.startswith("S5: transferability complex")]
    assert sorted(t.env for t in c2e) == sorted(ca.DYNAMIC)
    assert all(t.lam.mean() == pytest.approx(0.7 / 0.3) and t.dar.mean() == pytest.approx(0.2 / 0.3) for t in c2e)
    assert all(math.isfinite(t.p_adjusted) for t in tests)


def test_an_incomplete_run_index_is_left_out(tmp_path):
    cells = _cells(0.0, runs=3)
    del cells[("rugged_5", "darwinian", 2)]
    assert ca.complete_runs(cells) == 2


def test_analyze_writes_results_verdicts_and_figures(tmp_path):
    cells = _cells(0.3, runs=4)
    for (env, system, run), cell in cells.items():
        folder = tmp_path / "cells" / confirm.cell_name(env, system, run)
        folder.mkdir(parents=True)
        for name, rows in (("generations", cell.generations), ("children", cell.children), ("switches", cell.switches)):
            header = list(rows[0]) if rows else list(confirm.SWITCHES_HEADER)
            lines = [",".join(header)] + [",".join(r[h] for h in header) for r in rows]
            (folder / f"{name}.csv").write_text("\n".join(lines) + "\n")
    pairs = [f"{env},{run},{600.0 + run},300,0" for env in ca.ENVIRONMENTS for run in range(4)]
    (tmp_path / "cost.csv").write_text("env,run,cpu_s,wall_s,resumed\n" + "\n".join(pairs) + "\n")
    assert ca.analyze(tmp_path, runs=20, say=lambda line: None) == 0
    text = (tmp_path / "analysis" / "verdicts.md").read_text()
    assert "| flat_0 | 4 | 10.0 (10.0-10.1) | 3.3 |" in text  # 20 runs of 601.5 CPU-s a pair
    assert "| all six | 24 | | 20 |" in text
    assert "at 4 runs a side (the study is incomplete: 4 of 20; not the declared analysis)" in text
    assert (tmp_path / "analysis" / "fitness-rugged_2.png").read_bytes()[:4] == b"\x89PNG"
    rows = (tmp_path / "analysis" / "results.csv").read_text().splitlines()
    assert rows[0].startswith("family,claim,env") and any(r.startswith("pooled,") for r in rows)


def _simulated_power(n: int, d: float, strata: int, test, *, draws: int = 300) -> float:
    rng = np.random.default_rng(11)
    hits = 0
    for _ in range(draws):
        samples = [(rng.normal(d, 1, n), rng.normal(0, 1, n)) for _ in range(strata)]
        hits += test(samples) < ca.ALPHA
    return hits / draws


def test_the_runs_for_80_percent_power_give_80_percent_power():
    d = 0.35
    a_value = float(stats.norm.cdf(d / math.sqrt(2)))  # A of two normal samples d apart
    pooled = ca.Test("pooled", "P", "all", "L vs D", 1, effect=a_value, p=0.2, p_adjusted=0.2)
    n = ca.runs_for_power(pooled)
    assert 20 < n < 40
    power = _simulated_power(n, d, 6, lambda s: ca.van_elteren(s)[1])
    assert 0.72 < power < 0.88
    z = stats.norm.ppf((np.arange(400) + 0.5) / 400)
    z = (z - z.mean()) / z.std(ddof=1)  # samples exactly d standard deviations apart
    two = ca.Test("primary", "P", "flat_0", "L vs D", 1, z + d, z, p=0.2, p_adjusted=0.2)
    n = ca.runs_for_power(two)
    power = _simulated_power(n, d, 1, lambda s: stats.mannwhitneyu(*s[0]).pvalue)
    assert 0.72 < power < 0.88
    # a corrected level four times stricter asks for more runs; no difference: never
    assert (
        ca.runs_for_power(ca.Test("primary", "P", "flat_0", "L vs D", 1, two.lam, two.dar, p=0.05, p_adjusted=0.2)) > n
    )
    assert ca.runs_for_power(ca.Test("pooled", "P", "all", "L vs D", 1, effect=0.5)) == math.inf
    one = ca.Test("secondary", "S3", "flat_0", "darwinian", 1, z + d, p=0.2, p_adjusted=0.2)
    m = ca.runs_for_power(one)
    assert m < n  # a one-sample trend needs about half the runs of a comparison
    assert 0.72 < _simulated_power(m, d, 1, lambda s: stats.wilcoxon(s[0][0]).pvalue) < 0.88


def test_the_cost_reads_measured_pairs_and_prices_the_scale(tmp_path):
    (tmp_path / "cost.csv").write_text(
        "env,run,cpu_s,wall_s,resumed\nflat_0,7,300.0,160,0\nflat_0,8,420.0,200,0\nflat_0,9,50.0,,1\nrugged_5,7,720.0,400,0\n"
    )
    cost = ca.Cost.read(tmp_path / "cost.csv")
    assert cost.cpu_s["flat_0"] == [300.0, 420.0]  # the resumed pair is only a part: left out
    assert cost.pair_hours("flat_0") == pytest.approx(0.1) and math.isnan(cost.pair_hours("rugged_0"))
    assert cost.hours(ca.Test("primary", "P", "flat_0", "L vs D", 1), 30) == pytest.approx(3.0)
    assert math.isnan(cost.hours(ca.Test("pooled", "P", "all", "L vs D", 1), 30))  # four environments unmeasured
    assert ca.Cost.read(tmp_path / "missing.csv").cpu_s["flat_0"] == []
