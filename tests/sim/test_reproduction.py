"""The reproduction study's tools: the study preset keeps the paper's invariants, summary.csv is
the same whichever command ran a cell, and the claim verdicts follow the rule written down first."""

from __future__ import annotations

import dataclasses
import itertools

import pytest

from shared_cpg import SIM_TARGETS
from sim import reproduction
from sim.environments import ENVIRONMENTS, change_generations, terrain_schedule
from sim.evolution import PRESETS
from sim.evolve import main as evolve
from sim.report import find_databases, load_experiments

STUDY, PAPER = PRESETS["study"], PRESETS["paper"]


def test_the_study_preset_shrinks_only_the_scale():
    # What shrinks: population, generations, learning budget, assessment length.
    assert STUDY.population_size < PAPER.population_size and STUDY.generations < PAPER.generations
    assert STUDY.learning.budget < PAPER.learning.budget
    assert STUDY.evaluation_duration_s < PAPER.evaluation_duration_s
    # What must not change: selection, variation, inheritance, learning operators, control, terrain.
    same = {f.name for f in dataclasses.fields(PAPER)} - {
        "preset", "population_size", "offspring_size", "generations", "learning", "evaluation_duration_s", "targets",
    }  # fmt: skip
    for name in same:
        assert getattr(STUDY, name) == getattr(PAPER, name), name
    for name in ("scaling_factor", "crossover_probability", "initial_sigma"):
        assert getattr(STUDY.learning, name) == getattr(PAPER.learning, name), name
    assert STUDY.offspring_size / STUDY.population_size == PAPER.offspring_size / PAPER.population_size == 0.5
    assert STUDY.learning.population_size >= 3 and STUDY.learning.iterations >= 2  # RevDE does at least one step


def test_the_study_targets_are_the_papers_scaled_to_the_assessment_length():
    scale = STUDY.evaluation_duration_s / PAPER.evaluation_duration_s
    assert STUDY.targets == tuple((x * scale, y * scale) for x, y in SIM_TARGETS)
    assert reproduction.fitness_scale(STUDY.targets) == pytest.approx(scale)
    assert reproduction.fitness_scale(PAPER.targets) == 1.0


@pytest.mark.parametrize("env", ENVIRONMENTS)
def test_every_schedule_keeps_its_shape_scaled_to_the_generations(env):
    """Same number of changes, blocks of equal length, and the study's generation g in the
    terrain of the paper's generation g x 30 / G."""
    g_study, g_paper = STUDY.generations, PAPER.generations
    study, paper = terrain_schedule(env, g_study), terrain_schedule(env, g_paper)
    assert len(change_generations(env, g_study)) == len(change_generations(env, g_paper)) == int(env.split("_")[1])
    for g in range(g_study):
        assert study[g] == paper[g * g_paper // g_study]
    blocks = [len(list(b)) for _, b in itertools.groupby(study)]
    assert len(set(blocks)) == 1


def _summary(out):
    experiments = load_experiments(find_databases(out))
    return reproduction.summary_rows(reproduction.cells(experiments))


def test_a_cell_rerun_alone_gives_the_same_summary_rows(tmp_path):
    both = [
        "--preset",
        "micro",
        "--env",
        "flat_2",
        "--system",
        "lamarckian",
        "--no-export",
        "--no-plot",
        "--workers",
        "1",
    ]
    assert evolve([*both, "--runs", "2", "--out", str(tmp_path / "a")]) == 0
    assert evolve([*both, "--runs", "1", "--first-run", "1", "--out", str(tmp_path / "b")]) == 0
    rows_a = _summary(tmp_path / "a")
    rows_b = _summary(tmp_path / "b")
    run1 = [r for r in rows_a if r[2] == 1]
    assert run1 == rows_b and len(run1) == PRESETS["micro"].generations
    assert len(rows_a) == 2 * PRESETS["micro"].generations
    # written exactly and reproducibly
    result = reproduction.write_all(load_experiments(find_databases(tmp_path / "b")), tmp_path / "out1")
    again = reproduction.write_all(load_experiments(find_databases(tmp_path / "b")), tmp_path / "out2")
    text = (tmp_path / "out1" / "summary.csv").read_text()
    assert text == (tmp_path / "out2" / "summary.csv").read_text()
    assert text.splitlines()[0] == ",".join(reproduction.SUMMARY_HEADER)
    assert result["figures"] == again["figures"] and (tmp_path / "out1" / "fitness.png").stat().st_size < 200_000


def _cell(system, run_id, mean, *, before=None, delta=None, schedule=None):
    n = len(mean)
    cell = reproduction.Cell("flat_0", system, run_id, tuple(schedule or ["flat"] * n), True)
    cell.generations = list(range(n))
    cell.mean, cell.best = list(mean), [m + 0.1 for m in mean]
    cell.before = list(before if before is not None else mean)
    cell.delta = list(delta if delta is not None else [0.1] * n)
    cell.newborns = [5] * n
    return cell


def _verdict(found, claim, measure_start):
    return next(f for f in found if f.claim == claim and f.measure.startswith(measure_start))


def test_verdicts_follow_the_rule():
    lam = [_cell("lamarckian", k, [0.1 * g + 1 + 0.01 * k for g in range(6)], delta=[0.01 * g + 0.001 * k for g in range(6)])
           for k in range(5)]  # fmt: skip
    dar = [_cell("darwinian", k, [0.05 * g + 0.2 + 0.01 * k for g in range(6)],
                 before=[0.5 - 0.01 * g + 0.001 * k for g in range(6)])
           for k in range(5)]  # fmt: skip
    found = reproduction.findings(lam + dar)
    final = _verdict(found, "1", "final population mean")
    assert final.verdict == reproduction.REPRODUCED and final.effect_a == 1.0 and final.p_value < 0.05
    assert _verdict(found, "2", "generations").verdict == reproduction.REPRODUCED
    assert _verdict(found, "M", "slope").verdict == reproduction.REPRODUCED
    # Lamarckian deltas rise, Darwinian ones are flat: not reproduced for both (inconclusive)
    deltas = [f for f in found if f.claim == "3"]
    assert [f.verdict for f in deltas] == [reproduction.REPRODUCED, reproduction.INCONCLUSIVE]
    assert reproduction.overall(found)["3"] == reproduction.INCONCLUSIVE
    # the systems swapped: not reproduced
    swapped = [dataclasses.replace(c, system="darwinian" if c.system == "lamarckian" else "lamarckian")
               for c in lam + dar]  # fmt: skip
    assert _verdict(reproduction.findings(swapped), "1", "final population mean").verdict == reproduction.NOT_REPRODUCED
    # no difference: inconclusive
    same = [_cell(s, k, [1.0 + 0.01 * k] * 6) for s in ("lamarckian", "darwinian") for k in range(5)]
    assert _verdict(reproduction.findings(same), "1", "final population mean").verdict == reproduction.INCONCLUSIVE


def test_recovery_after_an_easy_to_complex_switch_is_the_step_into_the_second_rugged_generation():
    schedule = ["flat", "flat", "rugged", "rugged", "flat", "flat"]
    cell = _cell("lamarckian", 0, [1.0, 1.1, 0.4, 0.9, 1.0, 1.0], schedule=schedule)
    assert reproduction._recovery_steps(cell) == [pytest.approx(0.5)]


def test_the_report_has_the_claims_section_with_its_figures(tmp_path):
    from sim.report import build_report

    args = ["--preset", "micro", "--env", "rugged_5", "--no-export", "--no-plot", "--workers", "1"]
    assert evolve([*args, "--out", str(tmp_path / "r")]) == 0
    page = build_report(load_experiments(find_databases(tmp_path / "r")), tmp_path / "report", render="drawing")
    text = page.read_text()
    assert "Does it reproduce the paper?" in text and "Vargha-Delaney" in text
    assert (tmp_path / "report" / "reproduction" / "fitness.png").is_file()
    assert "reproduction/claims.csv" in text and "rugged_5" in text


def test_the_command_leaves_out_databases_without_a_generation_and_refuses_an_empty_folder(tmp_path, capsys):
    args = [
        "--preset",
        "micro",
        "--env",
        "flat_0",
        "--system",
        "lamarckian",
        "--no-export",
        "--no-plot",
        "--workers",
        "1",
    ]
    assert evolve([*args, "--out", str(tmp_path / "r")]) == 0
    from sim import storage

    storage.connect(tmp_path / "r" / "rugged_5-darwinian.sqlite", create=True).close()  # created, never started
    capsys.readouterr()
    assert reproduction.main([str(tmp_path / "r"), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "rugged_5-darwinian.sqlite: no committed generation yet, left out" in err
    assert (tmp_path / "out" / "summary.csv").read_text().count("\nflat_0,lamarckian,0,") == 4
    (tmp_path / "empty").mkdir()
    storage.connect(tmp_path / "empty" / "flat_0-lamarckian.sqlite", create=True).close()
    assert reproduction.main([str(tmp_path / "empty"), "--out", str(tmp_path / "out2")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
