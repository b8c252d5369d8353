"""The paper's figures and tables, each a :class:`Section` with its PNG and the CSV behind it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sim.genome import morphology
from sim.report import analysis
from sim.report.common import (
    N_TRAJECTORIES,
    Section,
    Setups,
    band_csv_rows,
    band_plot,
    fmt,
    fmt_p,
    grid,
    mark_changes,
    save_figure,
    write_csv,
)
from sim.report.loading import robot_body
from sim.report.page import html_table


def figure_fitness(setups: Setups, out: Path) -> Section:
    """Figure 1: mean and max population fitness per generation with 95 % bands."""
    fig, axes = grid(len(setups.envs))
    rows = []
    for ax, env in zip(axes, setups.envs, strict=True):
        for system in setups.systems:
            pop = setups.rows(env, system, "population")
            if not pop:
                continue
            args = ([p["run"] for p in pop], [p["generation"] for p in pop], [p["fitness_after"] for p in pop])
            mean = analysis.generation_band(*args, reducer="mean")
            top = analysis.generation_band(*args, reducer="max")
            band_plot(ax, mean, setups.colour(system), f"{system} mean")
            band_plot(ax, top, setups.colour(system), f"{system} max", dots=True, alpha=0.1)
            for stat, band in (("mean", mean), ("max", top)):
                rows += band_csv_rows(band, env, system, stat)
        mark_changes(ax, setups.schedule(env))
        ax.set_title(env)
        ax.set_xlabel("generation")
        ax.set_ylabel("fitness")
    if axes:
        axes[0].legend(fontsize=7)
    save_figure(fig, out / "fitness.png")
    write_csv(
        out / "fitness.csv", ["env", "system", "statistic", "generation", "mean", "ci95_low", "ci95_high", "runs"], rows
    )
    return Section(
        "Fitness per generation",
        "Lines: mean over runs of each run's mean population fitness (after learning); dots: mean "
        "over runs of each run's best. Bands: 95 % confidence (t x standard error over runs). Dotted "
        "verticals mark terrain changes: red from flat to rugged (easy to complex), black from rugged "
        "to flat.",
        ["fitness.png"],
        ["fitness.csv"],
    )


def figure_learning_delta(setups: Setups, out: Path) -> Section:
    """Figure 2: learning delta of the newborns per generation with 95 % bands."""
    fig, axes = grid(len(setups.envs))
    rows = []
    for ax, env in zip(axes, setups.envs, strict=True):
        for system in setups.systems:
            robots = setups.rows(env, system, "robots")
            if not robots:
                continue
            band = analysis.generation_band(
                [r["run"] for r in robots],
                [r["generation"] for r in robots],
                analysis.learning_delta([r["fitness_before"] for r in robots], [r["fitness_after"] for r in robots]),
            )
            band_plot(ax, band, setups.colour(system), system)
            rows += band_csv_rows(band, env, system)
        mark_changes(ax, setups.schedule(env))
        ax.set_title(env)
        ax.set_xlabel("generation")
        ax.set_ylabel("learning delta")
    if axes:
        axes[0].legend(fontsize=7)
    save_figure(fig, out / "learning_delta.png")
    write_csv(
        out / "learning_delta.csv", ["env", "system", "generation", "mean", "ci95_low", "ci95_high", "runs"], rows
    )
    return Section(
        "Learning delta",
        "Fitness after learning minus fitness before learning of the robots born in each generation "
        "(mean per run, then mean over runs with the 95 % t band).",
        ["learning_delta.png"],
        ["learning_delta.csv"],
    )


_DIRECTION_TITLES = {
    analysis.EASY_TO_COMPLEX: "easy to complex",
    analysis.COMPLEX_TO_EASY: "complex to easy",
    analysis.ALL_CHANGES: "all changes",
}


def figure_transferability(setups: Setups, out: Path) -> tuple[Section, dict]:
    """Figure 3: transferability per direction, with the test between the systems.

    Returns:
        The section and the ratios keyed by (env, system, direction).
    """
    import matplotlib.pyplot as plt

    per_run, values = _transfer_ratios(setups)
    dynamic = [
        env
        for env in setups.envs
        if any(values.get((env, s, analysis.ALL_CHANGES), np.array([])).size for s in setups.systems)
    ]
    tests = []
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), squeeze=False)
    for ax, direction in zip(axes[0], analysis.DIRECTIONS, strict=True):
        tests += _transfer_panel(ax, direction, setups, values, dynamic)
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        axes[0][0].legend(fontsize=7)
    save_figure(fig, out / "transferability.png")
    write_csv(
        out / "transferability.csv",
        ["env", "system", "run", "generation", "direction", "mean_before", "mean_after", "ratio", "survivors"],
        per_run,
    )
    write_csv(
        out / "transferability_tests.csv",
        ["env", "direction", "system_a", "system_b", "n_a", "n_b", "mean_a", "mean_b", "test", "statistic", "p_value"],
        tests,
    )
    return _transfer_section(setups, tests), values


def _transfer_ratios(setups: Setups) -> tuple[list[tuple], dict[tuple[str, str, str], np.ndarray]]:
    """The CSV rows of every run's transferability per change, and the ratios by (env, system, direction)."""
    per_run = []
    values: dict[tuple[str, str, str], np.ndarray] = {}
    for env in setups.envs:
        for system in setups.systems:
            reevals = setups.rows(env, system, "reevaluations")
            survivors = [
                dict(
                    run=r["run"],
                    generation=r["generation"],
                    terrain_before=r["terrain_old"],
                    terrain_after=r["terrain_new"],
                    fitness_before=r["fitness_old"],
                    fitness_after=r["fitness_after"],
                )
                for r in reevals
            ]
            transfers = analysis.transferability(survivors)
            per_run += [
                (env, system, t.run, t.generation, t.direction, t.mean_before, t.mean_after, t.ratio, t.survivors)
                for t in transfers
            ]
            for direction, ratios in analysis.transfer_by_direction(transfers).items():
                values[(env, system, direction)] = ratios
    return per_run, values


def _transfer_panel(ax, direction: str, setups: Setups, values: dict, dynamic: list[str]) -> list[tuple]:
    """One direction's bars and single values per dynamic environment; returns the rows of its tests."""
    tests = []
    width = 0.8 / max(len(setups.systems), 1)
    for e, env in enumerate(dynamic):
        for s, system in enumerate(setups.systems):
            v = values.get((env, system, direction), np.array([]))
            x = e + (s - (len(setups.systems) - 1) / 2) * width
            if v.size:
                ax.bar(
                    x, v.mean(), width * 0.9, color=setups.colour(system), alpha=0.6, label=system if e == 0 else None
                )
                ax.plot(np.full(v.size, x), v, ".", color="k", markersize=3)
        if len(setups.systems) >= 2:
            tests.append(_transfer_test(setups, values, env, direction))
    ax.axhline(1.0, color="grey", linewidth=0.8)
    p_values = {t[0]: t[-1] for t in tests}
    ax.set_xticks(range(len(dynamic)), [f"{env}\np={fmt_p(p_values.get(env, math.nan))}" for env in dynamic])
    ax.set_title(_DIRECTION_TITLES[direction])
    ax.set_ylabel("transferability (after / before)")
    if not any(values.get((env, s, direction), np.array([])).size for env in dynamic for s in setups.systems):
        ax.text(0.5, 0.5, "no change with a ratio\nin this direction", ha="center", va="center", transform=ax.transAxes)
    return tests


def _transfer_test(setups: Setups, values: dict, env: str, direction: str) -> tuple:
    """The row of the test between the first two systems' ratios in one environment and direction."""
    a = values.get((env, setups.systems[0], direction), np.array([]))
    b = values.get((env, setups.systems[1], direction), np.array([]))
    result = analysis.compare_systems(a, b)
    return (
        env,
        direction,
        setups.systems[0],
        setups.systems[1],
        result.n_a,
        result.n_b,
        float(np.mean(a)) if a.size else math.nan,
        float(np.mean(b)) if b.size else math.nan,
        result.test,
        result.statistic,
        result.p_value,
    )


def _transfer_section(setups: Setups, tests: list[tuple]) -> Section:
    """The transferability section: the figure, its CSVs and the table of the tests."""
    table = html_table(
        ["environment", "direction", "n (runs x changes)", "mean ratio", "test", "p-value"],
        [
            (env, _DIRECTION_TITLES[d], f"{na} / {nb}", f"{fmt(ma)} / {fmt(mb)}", test, fmt_p(p))
            for env, d, _, _, na, nb, ma, mb, test, _, p in tests
        ],
    )
    return Section(
        "Transferability at terrain changes",
        "At each change every survivor is evaluated again in the new terrain (learning included). "
        "Transferability = mean survivor fitness in the new terrain / mean fitness they had in the "
        "old one, one value per run and change (changes whose old mean is not positive have no "
        "meaningful ratio and are left out). Bars: mean; dots: single values. The systems are "
        f"compared with the {analysis.MANN_WHITNEY} test on these values: a rank test, because ten "
        "runs are too few to trust normality and ratios of means are skewed. "
        + (f"Columns in the table: {setups.systems[0]} / {setups.systems[1]}." if len(setups.systems) >= 2 else ""),
        ["transferability.png"],
        ["transferability.csv", "transferability_tests.csv"],
        [table] if tests else [],
    )


def _similarity_rows(setups: Setups, env: str) -> dict[str, list[dict]]:
    """Children of every system in ``env`` with the max-normalised morphological similarities
    (normalised over both systems together, so their curves share one scale)."""
    per_system = {s: [dict(r) for r in setups.rows(env, s, "robots")] for s in setups.systems}
    everyone = [r for rows in per_system.values() for r in rows]
    for key, name in (("descriptor_distance", "descriptor_similarity"), ("tree_distance", "tree_similarity")):
        sims = morphology.max_normalised_similarity([r[key] for r in everyone])
        for r, s in zip(everyone, sims, strict=True):
            r[name] = float(s)
    return per_system


_SIMILARITY_KINDS = (
    ("controller_similarity", "controller (cosine)"),
    ("expressed_similarity", "controller (expressed genes)"),
    ("descriptor_similarity", "morphology (descriptors)"),
    ("tree_similarity", "morphology (tree edit)"),
)


def figure_similarity(setups: Setups, out: Path) -> list[Section]:
    """Figure 4: parent-offspring similarities per generation, and fitness against them."""
    import matplotlib.pyplot as plt

    kinds = _SIMILARITY_KINDS
    n = len(setups.envs)
    fig, axes = plt.subplots(n, len(kinds), figsize=(4.3 * len(kinds), 3.0 * n), squeeze=False)
    sfig, saxes = plt.subplots(n, len(kinds), figsize=(4.3 * len(kinds), 3.0 * n), squeeze=False)
    band_rows, point_rows, corr_rows = [], [], []
    for i, env in enumerate(setups.envs):
        per_system = _similarity_rows(setups, env)
        for j, (key, title) in enumerate(kinds):
            bands, points, correlations = _similarity_panels(axes[i][j], saxes[i][j], setups, env, key, per_system)
            band_rows += bands
            point_rows += points
            corr_rows += correlations
            _label_similarity_panels(axes[i][j], saxes[i][j], setups, env, title)
        axes[i][0].legend(fontsize=7)
    save_figure(fig, out / "similarity.png")
    save_figure(sfig, out / "similarity_scatter.png")
    write_csv(
        out / "similarity.csv",
        ["env", "system", "similarity", "generation", "mean", "ci95_low", "ci95_high", "runs"],
        band_rows,
    )
    write_csv(
        out / "similarity_scatter.csv",
        ["env", "system", "run", "robot_id", "generation", "similarity", "value", "fitness"],
        point_rows,
    )
    write_csv(
        out / "correlations.csv",
        ["env", "system", "similarity", "n", "pearson_r", "pearson_p", "spearman_rho", "spearman_p"],
        corr_rows,
    )
    return _similarity_sections(corr_rows)


def _similarity_panels(
    ax, sax, setups: Setups, env: str, key: str, per_system: dict[str, list[dict]]
) -> tuple[list, list, list]:
    """One similarity in one environment: its band per generation on ``ax``, fitness against it on
    ``sax``; returns the rows of the band, point and correlation CSVs."""
    band_rows, point_rows, corr_rows = [], [], []
    for system, rows in per_system.items():
        # controller similarities count generation 0 as 0 (no parent), as in the paper;
        # morphological ones have no value there
        used = [r for r in rows if math.isfinite(r[key])]
        if not used:
            continue
        band = analysis.generation_band(
            [r["run"] for r in used], [r["generation"] for r in used], [r[key] for r in used]
        )
        band_plot(ax, band, setups.colour(system), system)
        band_rows += band_csv_rows(band, env, system, key)
        children = [r for r in rows if r.get("fitter_parent_id") is not None and math.isfinite(r[key])]
        x = [r[key] for r in children]
        y = [r["fitness_after"] for r in children]
        c = analysis.correlation(x, y)
        corr_rows.append((env, system, key, c.n, c.pearson_r, c.pearson_p, c.spearman_rho, c.spearman_p))
        sax.plot(
            x,
            y,
            ".",
            color=setups.colour(system),
            alpha=0.35,
            markersize=3,
            label=f"{system}: r={fmt(c.pearson_r, 2)}, rho={fmt(c.spearman_rho, 2)}",
        )
        point_rows += [
            (env, system, r["run"], r["robot_id"], r["generation"], key, r[key], r["fitness_after"]) for r in children
        ]
    return band_rows, point_rows, corr_rows


def _label_similarity_panels(ax, sax, setups: Setups, env: str, title: str) -> None:
    """Terrain changes, titles, axis labels and the scatter's legend of one similarity's panels."""
    mark_changes(ax, setups.schedule(env))
    ax.set_title(f"{env}: {title}", fontsize=9)
    ax.set_xlabel("generation")
    ax.set_ylabel("similarity to fitter parent")
    sax.set_title(f"{env}: fitness vs {title}", fontsize=9)
    sax.set_xlabel("similarity to fitter parent")
    sax.set_ylabel("fitness")
    if sax.get_legend_handles_labels()[0]:
        sax.legend(fontsize=6)


def _similarity_sections(corr_rows: list[tuple]) -> list[Section]:
    """The similarity section and the fitness-against-similarity section with its table of correlations."""
    table = html_table(
        ["environment", "system", "similarity", "n", "Pearson r (p)", "Spearman rho (p)"],
        [
            (e, s, k.replace("_similarity", ""), n, f"{fmt(r, 2)} ({fmt_p(rp)})", f"{fmt(rho, 2)} ({fmt_p(sp)})")
            for e, s, k, n, r, rp, rho, sp in corr_rows
        ],
    )
    return [
        Section(
            "Parent-offspring similarity",
            "Controller similarity: cosine of the fitter parent's and the child's brain arrays after "
            "learning (440 x 14, flattened; for a parent re-learned at a terrain change, its latest "
            "learned array before the child's birth); 0 for the initial population. The paper's "
            "cosine runs over the whole array, most of which no body reads and which mutation alone "
            "moves; the second column restricts it to the genes the child's body expresses (its brain "
            "parameter vector), where inheritance of learned weights shows. Morphological "
            "similarity: Euclidean distance of the 8 descriptors (see docs/report.md) and the APTED "
            "tree edit distance between child and fitter parent, turned into similarities by "
            "1 - d / max(d), the maximum taken over all children of both systems in the environment.",
            ["similarity.png"],
            ["similarity.csv"],
        ),
        Section(
            "Fitness against similarity",
            "Every child with a parent (generation 1 on), fitness after learning against its "
            "similarity to its fitter parent, with Pearson's r and Spearman's rho.",
            ["similarity_scatter.png"],
            ["similarity_scatter.csv", "correlations.csv"],
            [table],
        ),
    ]


def _ellipse(points: np.ndarray, *, chi2_95: float = 5.991) -> np.ndarray | None:
    """Outline of the 95 % normal confidence ellipse of 2D points (None when degenerate)."""
    if len(points) < 3:
        return None
    cov = np.cov(points.T)
    if not np.all(np.isfinite(cov)):
        return None
    values, vectors = np.linalg.eigh(cov)
    values = np.clip(values, 0.0, None)
    t = np.linspace(0, 2 * np.pi, 90)
    circle = np.stack([np.cos(t), np.sin(t)])
    return (vectors @ (np.sqrt(chi2_95 * values)[:, None] * circle)).T + points.mean(axis=0)


def figure_pca(setups: Setups, out: Path) -> Section:
    """Figure 5: PCA biplot of the 8 traits of the last generations, per environment."""
    fig, axes = grid(len(setups.envs), width=4.6, height=4.2)
    score_rows, loading_rows = [], []
    for ax, env in zip(axes, setups.envs, strict=True):
        samples, systems = [], []
        for system in setups.systems:
            for f in (f for e in setups.get(env, system) for f in e.final):
                body = robot_body(f.robot_json, f"{env} {system} robot {f.robot_id}")
                samples.append(morphology.descriptor_vector(body))
                systems.append(system)
        if len(samples) < 2:
            ax.text(0.5, 0.5, "too few robots", ha="center", transform=ax.transAxes)
            ax.set_title(env)
            continue
        result = analysis.pca(np.array(samples))
        scores = (
            result.scores if result.scores.shape[1] == 2 else np.column_stack([result.scores, np.zeros(len(samples))])
        )
        for system in setups.systems:
            mask = np.array([s == system for s in systems])
            if not mask.any():
                continue
            pts = scores[mask]
            ax.plot(pts[:, 0], pts[:, 1], ".", color=setups.colour(system), alpha=0.5, label=system)
            outline = _ellipse(pts)
            if outline is not None:
                ax.plot(outline[:, 0], outline[:, 1], "-", color=setups.colour(system), linewidth=1)
        loadings = result.loadings if result.loadings.shape[1] == 2 else np.column_stack([result.loadings, np.zeros(8)])
        reach = float(np.max(np.abs(scores))) if np.max(np.abs(scores)) > 0 else 1.0
        arrow_scale = 0.8 * reach / max(float(np.max(np.abs(loadings))), 1e-9)
        for name, (lx, ly) in zip(morphology.DESCRIPTOR_NAMES, loadings, strict=True):
            ax.annotate(
                "",
                xy=(lx * arrow_scale, ly * arrow_scale),
                xytext=(0, 0),
                arrowprops=dict(arrowstyle="->", color="#444444"),
            )
            ax.text(
                lx * arrow_scale * 1.1,
                ly * arrow_scale * 1.1,
                name,
                fontsize=7,
                color="#444444",
                ha="center",
                va="center",
            )
            loading_rows.append((env, name, lx, ly))
        ax.set_xlim(min(ax.get_xlim()[0], -1.2 * reach), max(ax.get_xlim()[1], 1.2 * reach))
        ax.set_ylim(min(ax.get_ylim()[0], -1.2 * reach), max(ax.get_ylim()[1], 1.2 * reach))
        ratio = list(result.explained_variance_ratio) + [0.0]
        ax.set_xlabel(f"Dim1 ({100 * ratio[0]:.0f} %)")
        ax.set_ylabel(f"Dim2 ({100 * ratio[1]:.0f} %)")
        ax.set_title(env)
        ax.legend(fontsize=7)
        score_rows += [(env, s, float(p[0]), float(p[1]), *v) for s, p, v in zip(systems, scores, samples, strict=True)]
    save_figure(fig, out / "pca.png")
    write_csv(out / "pca_scores.csv", ["env", "system", "dim1", "dim2", *morphology.DESCRIPTOR_NAMES], score_rows)
    write_csv(out / "pca_loadings.csv", ["env", "trait", "dim1", "dim2"], loading_rows)
    return Section(
        "Morphological traits (PCA)",
        "Principal components of the 8 standardised traits of the robots in the last generation of "
        "every run, both systems together per environment (points), with each system's 95 % "
        "confidence ellipse and the traits' loadings as arrows (scaled to the plot).",
        ["pca.png"],
        ["pca_scores.csv", "pca_loadings.csv"],
    )


def figure_trajectories(setups: Setups, out: Path) -> Section:
    """Figure 7: trajectories of the 10 best robots of the last generation per setup."""
    pairs = [(env, system) for env in setups.envs for system in setups.systems if setups.get(env, system)]
    fig, axes = grid(len(pairs), width=3.8, height=3.8, cols=4)
    rows = []
    for ax, (env, system) in zip(axes, pairs, strict=True):
        exps = setups.get(env, system)
        finals = sorted((f for e in exps for f in e.final), key=lambda f: -f.fitness)[:N_TRAJECTORIES]
        targets = exps[0].targets
        cmap = __import__("matplotlib").colormaps["viridis"]
        for k, f in enumerate(finals):
            traj = f.trajectory
            if traj.size == 0:
                continue
            ax.plot(
                traj[:, 1],
                traj[:, 2],
                "-",
                color=cmap(k / max(len(finals) - 1, 1)),
                linewidth=1,
                label=f"{f.fitness:.2f}" if k < 3 else None,
            )
            rows += [
                (env, system, k + 1, f.run, f.robot_id, f.fitness, float(t), float(x), float(y)) for t, x, y in traj
            ]
        ax.plot([0], [0], "ks", markersize=6, label="start")
        tx = [t[0] for t in targets]
        ty = [t[1] for t in targets]
        ax.plot(tx, ty, "s", color="#d62728", markersize=7, label="targets")
        for i, (x, y) in enumerate(targets):
            ax.text(x + 0.05, y + 0.05, f"P{i + 1}", fontsize=7)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{env} {system}", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(fontsize=6, loc="best")
    save_figure(fig, out / "trajectories.png")
    write_csv(
        out / "trajectories.csv", ["env", "system", "rank", "run", "robot_id", "fitness", "t_s", "x_m", "y_m"], rows
    )
    return Section(
        "Trajectories of the best robots",
        f"The core's path of the {N_TRAJECTORIES} fittest robots of the last generation (all runs "
        "together), as stored by the evolution (learned brain; a survivor's latest re-evaluation), "
        "with the start and the targets in order.",
        ["trajectories.png"],
        ["trajectories.csv"],
    )


def _final_per_run(population: Sequence[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Per run, the mean and the max fitness of its last generation's population."""
    by_run: dict[str, list[dict]] = {}
    for p in population:
        by_run.setdefault(p["run"], []).append(p)
    means, maxes = [], []
    for members in by_run.values():
        last = max(m["generation"] for m in members)
        f = [m["fitness_after"] for m in members if m["generation"] == last]
        means.append(float(np.mean(f)))
        maxes.append(float(np.max(f)))
    return np.array(means), np.array(maxes)


def summary(setups: Setups, out: Path) -> Section:
    """Table 8: final mean/max fitness, the ratio between the systems and its significance."""
    rows, html_rows = [], []
    pair = setups.systems[:2] if len(setups.systems) >= 2 else []
    for env in setups.envs:
        finals = {s: _final_per_run(setups.rows(env, s, "population")) for s in setups.systems}
        finals = {s: v for s, v in finals.items() if v[0].size}
        ratio = ratio_max = p_mean = p_max = math.nan
        if pair and all(s in finals for s in pair):
            (a_mean, a_max), (b_mean, b_max) = finals[pair[0]], finals[pair[1]]
            ratio, ratio_max = analysis.ratio_of_means(a_mean, b_mean), analysis.ratio_of_means(a_max, b_max)
            p_mean = analysis.compare_systems(a_mean, b_mean).p_value
            p_max = analysis.compare_systems(a_max, b_max).p_value
        for system, (means, maxes) in finals.items():
            m, lo, hi, n = (float(v[0]) for v in analysis.confidence_band(means[:, None]))
            mx, mx_lo, mx_hi, _ = (float(v[0]) for v in analysis.confidence_band(maxes[:, None]))
            first = bool(pair) and system == pair[0]
            extra = (ratio, ratio_max, p_mean, p_max) if first else (math.nan,) * 4
            rows.append((env, system, int(n), m, lo, hi, mx, mx_lo, mx_hi, float(maxes.max()), *extra))
            html_rows.append(
                (
                    env,
                    system,
                    int(n),
                    f"{fmt(m)} [{fmt(lo)}, {fmt(hi)}]",
                    f"{fmt(mx)} [{fmt(mx_lo)}, {fmt(mx_hi)}]",
                    fmt(float(maxes.max())),
                    f"{fmt(ratio)} / {fmt(ratio_max)}" if first else "",
                    f"{fmt_p(p_mean)} / {fmt_p(p_max)}" if first else "",
                )
            )
    header = [
        "env", "system", "runs", "final_mean", "final_mean_ci95_low", "final_mean_ci95_high", "final_max",
        "final_max_ci95_low", "final_max_ci95_high", "best", "ratio_mean", "ratio_max", "p_mean", "p_max",
    ]  # fmt: skip
    write_csv(out / "summary.csv", header, rows)
    names = f"{pair[0]} / {pair[1]}" if pair else "n/a"
    table = html_table(
        [
            "environment",
            "system",
            "runs",
            "final mean [95 % CI]",
            "final max [95 % CI]",
            "best",
            f"ratio {names} (mean / max)",
            "p (mean / max)",
        ],
        html_rows,
    )
    return Section(
        "Summary",
        "Per run, the mean and the maximum fitness of the last generation's population; then the "
        "mean over runs with its 95 % t interval, and the best robot overall. The ratio divides the "
        f"first system's mean by the second's ({names}; ratio and p sit on the first system's row); "
        f"p is the {analysis.MANN_WHITNEY} test between the two systems' per-run values.",
        [],
        ["summary.csv"],
        [table],
    )
