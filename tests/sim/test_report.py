"""sim.report end to end on a micro evolution made here, and its one-line errors on bad input.

The micro run (both systems, flat_5 so the terrain flips every generation in both directions, 2
runs) takes a few seconds; every figure's PNG must be a real image referenced by the HTML, and
the numbers in the CSV tables are recomputed here straight from the databases with SQL.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import sqlite3
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from shared_cpg import ModuleSpec, build_body, robot_from_dict  # noqa: E402
from sim import evolve, report  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = (
    "fitness.png",
    "learning_delta.png",
    "transferability.png",
    "similarity.png",
    "similarity_scatter.png",
    "pca.png",
    "trajectories.png",
    "robustness.png",
    "best_flat_5_lamarckian.png",
    "best_flat_5_darwinian.png",
)


@pytest.fixture(scope="module")
def micro_results(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("results")
    code = evolve.main(
        [
            "--preset",
            "micro",
            "--env",
            "flat_5",
            "--runs",
            "2",
            "--workers",
            "1",
            "--no-export",
            "--seed",
            "3",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    assert sorted(p.name for p in out.glob("*.sqlite")) == ["flat_5-darwinian.sqlite", "flat_5-lamarckian.sqlite"]
    return out


def _csv(path: Path) -> list[dict]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _num(text: str) -> float:
    return math.nan if text == "" else float(text)


def test_report_end_to_end(micro_results, tmp_path, capsys):
    out = tmp_path / "report"
    assert report.main([str(micro_results), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip() == str(out / "report.html")
    assert "[11/11]" in captured.err  # progress lines

    page = (out / "report.html").read_text(encoding="utf-8")
    assert "http://" not in page and "https://" not in page and "<script" not in page  # opens offline
    linked = set(re.findall(r"src='([^']+)'", page)) | set(re.findall(r"href='([^'#]+)'", page))
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == PNG_MAGIC, name
        image = mpimg.imread(out / name)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100, name
        assert image.std() > 0.01, f"{name} is blank"
        assert name in linked, f"{name} not referenced by report.html"
    for name in linked:
        assert (out / name).is_file(), f"report.html links to missing {name}"
    for name in (
        "fitness.csv", "learning_delta.csv", "transferability.csv", "transferability_tests.csv", "similarity.csv",
        "similarity_scatter.csv", "correlations.csv", "pca_scores.csv", "pca_loadings.csv", "best_robots.csv",
        "trajectories.csv", "summary.csv", "experiments.csv", "robustness.csv",
    ):  # fmt: skip
        assert name in linked, name
        assert _csv(out / name), f"{name} has no rows"
    for system in ("lamarckian", "darwinian"):
        robot = robot_from_dict(json.loads((out / f"best_flat_5_{system}.robot.json").read_text()))
        assert robot.body.modules
    assert "Mann-Whitney U" in page and "seeds" in page.lower()
    assert not list(tmp_path.glob(".report-*")), "temporary build folder left behind"


def test_robustness_section_perturbs_the_best_robots_physics(micro_results, tmp_path):
    out = tmp_path / "report"
    assert report.main([str(micro_results), "--out", str(out), "--quiet", "--robustness-draws", "4"]) == 0
    rows = _csv(out / "robustness.csv")
    assert len(rows) == 2 * 5  # two setups: the nominal physics and four draws each
    for system in ("lamarckian", "darwinian"):
        mine = [r for r in rows if r["system"] == system]
        assert mine[0]["draw"] == "0" and float(mine[0]["sliding_friction"]) == 1.0  # recorded: the defaults
        assert len({r["sliding_friction"] for r in mine}) == 5
        assert len({r["fitness"] for r in mine}) > 1  # the perturbations move the fitness
    assert "perturbed physics" in (out / "report.html").read_text(encoding="utf-8")


def _db(results: Path, system: str) -> sqlite3.Connection:
    return sqlite3.connect(results / f"flat_5-{system}.sqlite")


def test_report_numbers_match_the_databases(micro_results, tmp_path):
    out = tmp_path / "r"
    assert report.main([str(micro_results), "--out", str(out), "--quiet", "--render", "drawing"]) == 0

    assert {r["picture"] for r in _csv(out / "best_robots.csv")} == {"drawing"}  # the fallback picture
    assert "drawing of the module boxes" in (out / "report.html").read_text()

    summary = {row["system"]: row for row in _csv(out / "summary.csv")}
    transfers = _csv(out / "transferability.csv")
    fitness = _csv(out / "fitness.csv")
    finals = {}
    for system in ("lamarckian", "darwinian"):
        db = _db(micro_results, system)
        per_run_mean, per_run_max = [], []
        for (run_id,) in db.execute("SELECT run_id FROM runs ORDER BY run_id"):
            (last,) = db.execute("SELECT MAX(generation) FROM population WHERE run_id = ?", (run_id,)).fetchone()
            values = [
                v
                for (v,) in db.execute(
                    "SELECT fitness_after FROM population WHERE run_id = ? AND generation = ?", (run_id, last)
                )
            ]
            per_run_mean.append(np.mean(values))
            per_run_max.append(np.max(values))
        finals[system] = per_run_mean
        row = summary[system]
        assert int(row["runs"]) == 2
        assert _num(row["final_mean"]) == pytest.approx(np.mean(per_run_mean))
        assert _num(row["final_max"]) == pytest.approx(np.mean(per_run_max))
        assert _num(row["best"]) == pytest.approx(np.max(per_run_max))

        # generation 0 mean fitness: mean over runs of each run's population mean
        gen0 = [
            np.mean(
                [
                    v
                    for (v,) in db.execute(
                        "SELECT fitness_after FROM population WHERE run_id = ? AND generation = 0", (r,)
                    )
                ]
            )
            for r in (0, 1)
        ]
        row0 = next(r for r in fitness if r["system"] == system and r["statistic"] == "mean" and r["generation"] == "0")
        assert _num(row0["mean"]) == pytest.approx(np.mean(gen0))
        half = 12.706 * np.std(gen0, ddof=1) / math.sqrt(2)  # t(0.975, 1) x SE
        assert _num(row0["ci95_high"]) - _num(row0["mean"]) == pytest.approx(half, rel=1e-3)

        # transferability at generation 1 of run 0 (flat -> rugged): recomputed with SQL
        before, after = db.execute(
            "SELECT AVG(fitness_old), AVG(fitness_after) FROM reevaluations WHERE run_id = 0 AND generation = 1"
        ).fetchone()
        t = next(r for r in transfers if r["system"] == system and r["run"].endswith("#0") and r["generation"] == "1")
        assert t["direction"] == "easy_to_complex"
        assert _num(t["mean_before"]) == pytest.approx(before)
        expected = after / before if before > 0 else math.nan
        assert _num(t["ratio"]) == pytest.approx(expected, nan_ok=True)
        directions = {r["direction"] for r in transfers if r["system"] == system}
        assert directions == {"easy_to_complex", "complex_to_easy"}  # flat_5 flips both ways
        db.close()
    lam = summary["lamarckian"]
    assert _num(lam["ratio_mean"]) == pytest.approx(np.mean(finals["lamarckian"]) / np.mean(finals["darwinian"]))
    assert 0.0 <= _num(lam["p_mean"]) <= 1.0

    # controller similarity is 0 for the initial population and a cosine afterwards
    sims = [r for r in _csv(out / "similarity.csv") if r["similarity"] == "controller_similarity"]
    assert all(_num(r["mean"]) == 0.0 for r in sims if r["generation"] == "0")
    assert all(-1.0 <= _num(r["mean"]) <= 1.0 for r in sims)
    scatter = _csv(out / "similarity_scatter.csv")
    morph = [_num(r["value"]) for r in scatter if r["similarity"] in ("descriptor_similarity", "tree_similarity")]
    assert morph and min(morph) >= 0.0 and max(morph) <= 1.0
    for kind in ("descriptor_similarity", "tree_similarity"):  # max-normalised: the farthest child scores 0
        values = [_num(r["value"]) for r in scatter if r["similarity"] == kind]
        assert min(values) == 0.0 or set(values) == {1.0}
    expressed = [_num(r["value"]) for r in scatter if r["similarity"] == "expressed_similarity"]
    assert expressed and all(-1.0 <= v <= 1.0 for v in expressed)


def _one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    assert lines[0].startswith("error: ")
    return lines[0]


def test_empty_folder_is_one_line_and_exit_2(tmp_path, capsys):
    assert report.main([str(tmp_path), "--quiet"]) == 2
    line = _one_error_line(capsys)
    assert str(tmp_path) in line and "*.sqlite" in line
    assert not (tmp_path / "report").exists()


def test_missing_folder(tmp_path, capsys):
    assert report.main([str(tmp_path / "nowhere"), "--quiet"]) == 2
    assert "no such folder" in _one_error_line(capsys)


def test_random_bytes_database(tmp_path, capsys):
    bad = tmp_path / "flat_0-lamarckian.sqlite"
    bad.write_bytes(np.random.default_rng(0).bytes(4096))
    assert report.main([str(tmp_path), "--quiet"]) == 2
    line = _one_error_line(capsys)
    assert str(bad) in line and "not an experiment database" in line
    assert not (tmp_path / "report").exists()


def test_database_missing_a_table(micro_results, tmp_path, capsys):
    broken = tmp_path / "flat_5-lamarckian.sqlite"
    broken.write_bytes((micro_results / "flat_5-lamarckian.sqlite").read_bytes())
    with sqlite3.connect(broken) as db:
        db.execute("DROP TABLE reevaluations")
    assert report.main([str(tmp_path), "--quiet"]) == 2
    line = _one_error_line(capsys)
    assert str(broken) in line and "reevaluations" in line


def test_a_corrupt_database_beside_good_ones_fails_the_report(micro_results, tmp_path, capsys):
    for p in micro_results.glob("*.sqlite"):
        (tmp_path / p.name).write_bytes(p.read_bytes())
    (tmp_path / "rugged_0-darwinian.sqlite").write_bytes(b"")  # empty file: sqlite sees no tables
    out = tmp_path / "report"
    # loaded by two worker processes: the error still comes back as one line
    assert report.main([str(tmp_path), "--quiet", "--out", str(out), "--workers", "2"]) == 2
    assert "rugged_0-darwinian.sqlite" in _one_error_line(capsys)
    assert not out.exists()


def test_database_without_runs(tmp_path, capsys):
    from sim.evolution import storage

    storage.connect(tmp_path / "flat_0-darwinian.sqlite", create=True).close()
    assert report.main([str(tmp_path), "--quiet"]) == 2  # as sim.evolve leaves it before a run starts
    line = _one_error_line(capsys)
    assert "expected a database with a committed generation, found none" in line and "left out" not in line


def test_unknown_option_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        report.main([str(tmp_path), "--render", "opengl"])
    assert exit_info.value.code == 2


def test_terrain_changes():
    schedule = ["flat", "flat", "rugged", "rugged", "flat"]
    assert report.terrain_changes(schedule) == [(2, "easy_to_complex"), (4, "complex_to_easy")]
    assert report.terrain_changes(["rugged"] * 3) == []


def test_drawing_of_a_body_places_every_module():
    body = build_body(
        [ModuleSpec(0, "core"), ModuleSpec(1, "hinge", 0, "left"), ModuleSpec(2, "brick", 1, "front", 90)]
    )
    fig, (top, side) = plt.subplots(1, 2)
    report.draw_body(top, side, body)
    centres = sorted(
        (round(p.get_x() + p.get_width() / 2, 6), round(p.get_y() + p.get_height() / 2, 6)) for p in top.patches
    )
    assert centres == [(0.0, 0.0), (0.0, 1.0), (0.0, 2.0)]
    assert len(side.patches) == 3
    plt.close(fig)


def test_offscreen_render_of_a_robot(tmp_path):
    robot = json.loads((Path(__file__).resolve().parents[1] / "vectors" / "spider.robot.json").read_text())
    png = tmp_path / "spider.png"
    backend = report.render_robots([{"robot_json": robot, "png": str(png), "terrain": "rugged", "terrain_seed": 0}])
    if backend is None:
        pytest.skip(
            f"no offscreen GL backend works here (tried MUJOCO_GL in {report._gl_candidates()}); the report draws instead"
        )
    image = mpimg.imread(png)
    assert image.shape[:2] == report.RENDER_SIZE_PX
    # the yellow core must be in the picture: some pixels with high red+green and low blue
    rgb = image[..., :3]
    assert np.any((rgb[..., 0] > 0.7) & (rgb[..., 1] > 0.6) & (rgb[..., 2] < 0.3))


def test_confidence_ellipse_axes():
    # four points at (+-2, 0), (0, +-1): sample covariance diag(8/3, 2/3)
    points = np.array([[2.0, 0.0], [-2.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    outline = report._ellipse(points)
    assert np.max(np.abs(outline[:, 0])) == pytest.approx(math.sqrt(5.991 * 8 / 3), rel=1e-3)
    assert np.max(np.abs(outline[:, 1])) == pytest.approx(math.sqrt(5.991 * 2 / 3), rel=1e-3)
    assert report._ellipse(points[:2]) is None


def _tree(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("where", ["results", "parent"])
def test_out_holding_other_files_is_refused_and_nothing_is_lost(micro_results, tmp_path, where, capsys):
    # Issue 10: `--out results` used to replace the results folder (databases gone).
    results = tmp_path / "parent" / "results"
    results.parent.mkdir()
    (results / "best").mkdir(parents=True)
    for db in micro_results.glob("*.sqlite"):
        (results / db.name).write_bytes(db.read_bytes())
    (results / "best" / "mine.robot.json").write_text("{}")
    before = _tree(tmp_path / "parent")
    out = results if where == "results" else results.parent
    assert report.main([str(results), "--out", str(out), "--render", "drawing", "--quiet"]) == 2
    line = _one_error_line(capsys)
    assert str(out) in line and "did not write" in line
    assert _tree(tmp_path / "parent") == before
    assert not list(results.parent.glob(".*")) and not list(results.glob(".*"))


def test_an_earlier_report_is_replaced_but_a_file_added_to_it_is_kept(micro_results, tmp_path, capsys):
    out = tmp_path / "report"
    args = [str(micro_results), "--out", str(out), "--render", "drawing", "--quiet"]
    assert report.main(args) == 0
    (out / "fitness.png").write_bytes(b"stale")
    assert report.main(args) == 0  # our own earlier report: replaced
    assert (out / "fitness.png").read_bytes()[:8] == PNG_MAGIC
    assert not list(tmp_path.glob(".report-*"))
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert report.main(args) == 2  # now it holds a file the report did not write: refused
    assert "notes.txt" in _one_error_line(capsys)
    assert (out / "notes.txt").read_text() == "mine" and (out / "report.html").is_file()


def test_out_that_is_a_file_or_read_only_is_one_line(micro_results, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("keep")
    with pytest.raises(SystemExit) as refused:
        report.main([str(micro_results), "--out", str(afile), "--quiet"])
    err = capsys.readouterr().err
    assert refused.value.code == 2 and "is a file" in err and len(err.strip().splitlines()) == 1
    assert afile.read_text() == "keep"
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        assert report.main([str(micro_results), "--out", str(locked / "report"), "--quiet"]) == 2
        assert "not writable" in _one_error_line(capsys)
    finally:
        locked.chmod(0o755)
