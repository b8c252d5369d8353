"""The reproduction study's tools: the study preset keeps the paper's invariants, summary.csv is
the same whichever command ran a cell, and the claim verdicts follow the rule written down first."""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import re

import numpy as np
import pytest

from shared_cpg import SIM_TARGETS
from sim.evolution import PRESETS
from sim.evolution.environments import ENVIRONMENTS, change_generations, terrain_schedule
from sim.evolve import main as evolve
from sim.report import find_databases, load_experiments, reproduction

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
    from sim.evolution import storage

    storage.connect(tmp_path / "r" / "rugged_5-darwinian.sqlite", create=True).close()  # created, never started
    capsys.readouterr()
    assert reproduction.main([str(tmp_path / "r"), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "rugged_5-darwinian.sqlite: no committed generation yet (still being written?), left out" in err
    assert (tmp_path / "out" / "summary.csv").read_text().count("\nflat_0,lamarckian,0,") == 4
    (tmp_path / "empty").mkdir()
    storage.connect(tmp_path / "empty" / "flat_0-lamarckian.sqlite", create=True).close()
    assert reproduction.main([str(tmp_path / "empty"), "--out", str(tmp_path / "out2")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


# --- the committed outputs carry the cells across sittings (--cells) ----------------------------

OUTPUTS = ("summary.csv", "cells.csv", "transfers.csv", "claims.md", "claims.csv")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Micro rugged_5 databases: folder a with both systems' run 0, folder b with Lamarckian run 1."""
    root = tmp_path_factory.mktemp("study")
    args = ["--preset", "micro", "--env", "rugged_5", "--runs", "1", "--no-export", "--no-plot", "--workers", "1"]
    assert evolve([*args, "--out", str(root / "a")]) == 0
    assert evolve([*args, "--system", "lamarckian", "--first-run", "1", "--out", str(root / "b")]) == 0
    return root


def _exact(value):
    """A cell's fields, floats as their repr (so NaN equals NaN and 0.1 only 0.1)."""
    if dataclasses.is_dataclass(value):
        return _exact(dataclasses.astuple(value))
    if isinstance(value, list | tuple):
        return tuple(_exact(v) for v in value)
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return value


def _texts(folder):
    return {name: (folder / name).read_text() for name in OUTPUTS}


def test_cells_written_to_csv_and_read_back_give_the_same_outputs_byte_for_byte(study, tmp_path, capsys):
    from_db = reproduction.write_all(load_experiments(find_databases(study / "a")), tmp_path / "db")
    assert len((tmp_path / "db" / "transfers.csv").read_text().splitlines()) == 1 + 2 * 3  # 3 changes per run
    assert _exact(reproduction.read_cells(tmp_path / "db")) == _exact(from_db["cells"])  # every field of every cell
    assert reproduction.main(["--cells", str(tmp_path / "db"), "--out", str(tmp_path / "csv")]) == 0
    assert _texts(tmp_path / "csv") == _texts(tmp_path / "db")
    # read back into the folder it came from: everything is read first, nothing is left half written
    capsys.readouterr()
    assert reproduction.main(["--cells", str(tmp_path / "db"), "--out", str(tmp_path / "db")]) == 0
    assert _texts(tmp_path / "db") == _texts(tmp_path / "csv")
    assert sorted(p.name for p in (tmp_path / "db").iterdir() if p.name.startswith(".")) == []
    assert "(2 cells)" in capsys.readouterr().err


def test_cells_from_a_folder_and_from_databases_are_merged(study, tmp_path, capsys):
    reproduction.write_all(load_experiments(find_databases(study / "a")), tmp_path / "a")
    capsys.readouterr()
    assert reproduction.main([str(study / "b"), "--cells", str(tmp_path / "a"), "--out", str(tmp_path / "merged")]) == 0
    assert "is used" not in capsys.readouterr().err
    both = reproduction.write_all(
        load_experiments(find_databases(study / "a") + find_databases(study / "b")), tmp_path / "both"
    )
    assert [(c.system, c.run_id) for c in both["cells"]] == [("lamarckian", 0), ("lamarckian", 1), ("darwinian", 0)]
    assert _texts(tmp_path / "merged") == _texts(tmp_path / "both")


def test_a_cell_in_a_database_and_in_a_folder_is_taken_from_the_database(study, tmp_path, capsys):
    reproduction.write_all(load_experiments(find_databases(study / "a")), tmp_path / "a")
    db = [str(study / "a"), "--cells", str(tmp_path / "a")]
    capsys.readouterr()
    assert reproduction.main([*db, "--out", str(tmp_path / "same")]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if "is used" in line]
    assert lines == [
        f"rugged_5 {system} run 0: in the databases and in {tmp_path / 'a'}; the cell from the databases is used "
        "(their rows are identical)"
        for system in ("lamarckian", "darwinian")
    ]
    assert _texts(tmp_path / "same") == _texts(tmp_path / "a")
    # the folder's Lamarckian cell differs (a generation less): the database's still wins, and the line says so
    summary = tmp_path / "a" / "summary.csv"
    rows = summary.read_text().splitlines(keepends=True)
    summary.write_text("".join(r for r in rows if not r.startswith("rugged_5,lamarckian,0,3,")))
    assert reproduction.main([*db, "--out", str(tmp_path / "differ")]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if "is used" in line]
    assert lines[0].endswith(
        "the cell from the databases is used (their rows differ: 4 generations, finished against 3 generations, finished)"
    )
    assert lines[1].endswith("(their rows are identical)")
    assert _texts(tmp_path / "differ") == _texts(tmp_path / "same")


def _folder(path):
    """summary.csv, cells.csv and transfers.csv of two hand-built cells (one with a terrain change)."""
    lam = _cell("lamarckian", 0, [0.1, 0.2, 0.3], schedule=["flat", "rugged", "rugged"])
    lam.transfers = [reproduction.analysis.Transfer(0, 1, "easy_to_complex", 0.25, 0.125, 0.5, 3)]
    dar = _cell("darwinian", 0, [0.1, 0.15, 0.2], schedule=["flat", "rugged", "rugged"])
    dar.tree_distance = float("nan")
    path.mkdir()
    reproduction.write_csv(path / "summary.csv", reproduction.SUMMARY_HEADER, reproduction.summary_rows([lam, dar]))
    reproduction.write_csv(path / "cells.csv", reproduction.CELLS_HEADER, reproduction.cell_rows([lam, dar]))
    reproduction.write_csv(path / "transfers.csv", reproduction.TRANSFERS_HEADER, reproduction.transfer_rows([lam]))
    return [lam, dar]


def _edit(path, line, field, value):
    rows = list(csv.reader(io.StringIO(path.read_text())))
    if line == 1:  # the header: drop the column
        k = rows[0].index(field)
        rows = [r[:k] + r[k + 1 :] for r in rows]
    else:
        rows[line - 1][rows[0].index(field)] = value
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerows(rows)
    path.write_text(buffer.getvalue())


def test_a_hand_built_folder_reads_back_exactly(tmp_path):
    built = _folder(tmp_path / "cells")
    assert _exact(reproduction.read_cells(tmp_path / "cells")) == _exact(sorted(built, key=reproduction._cell_key))


@pytest.mark.parametrize(
    ("name", "line", "field", "value", "message"),
    [
        ("cells.csv", 1, "schedule", None, "cells.csv: line 1: expected the column 'schedule' in the header, found none"),
        ("summary.csv", 1, "newborns", None, "summary.csv: line 1: expected the column 'newborns' in the header"),
        ("summary.csv", 3, "mean_fitness", "0.2x", "summary.csv: line 3, field mean_fitness: expected a number "
         "written exactly (repr, e.g. 0.25) or empty (not finite), found '0.2x'"),
        ("transfers.csv", 2, "ratio", "0.50", "transfers.csv: line 2, field ratio: expected a number written exactly"),
        ("summary.csv", 2, "newborns", "-1", "summary.csv: line 2, field newborns: expected a whole number >= 0"),
        ("cells.csv", 2, "env", "flat_9", "cells.csv: line 2, field env: expected one of flat_0, "),
        ("summary.csv", 4, "system", "baldwinian", "summary.csv: line 4, field system: expected one of lamarckian, "
         "darwinian, found 'baldwinian'"),
        ("cells.csv", 3, "finished", "yes", "cells.csv: line 3, field finished: expected 1 or 0, found 'yes'"),
        ("cells.csv", 2, "schedule", "flat hilly rugged", "cells.csv: line 2, field schedule: expected terrains"),
        ("transfers.csv", 2, "direction", "sideways", "transfers.csv: line 2, field direction: expected easy_to_complex"),
        ("summary.csv", 2, "terrain", "rugged", "summary.csv: line 2, field terrain: expected generation 0 of the "
         "schedule in cells.csv ('flat'), found 'rugged'"),
        ("summary.csv", 2, "run", "7", "summary.csv: line 2: expected a row for flat_0 lamarckian run 7 in cells.csv"),
        ("transfers.csv", None, None, None, "transfers.csv: expected the file"),
    ],
)  # fmt: skip
def test_bad_cells_are_refused_with_one_line_naming_the_file_and_field(tmp_path, capsys, name, line, field, value,
                                                                       message):  # fmt: skip
    _folder(tmp_path / "cells")
    if line is None:
        (tmp_path / "cells" / name).unlink()
    else:
        _edit(tmp_path / "cells" / name, line, field, value)
    with pytest.raises(reproduction.CellsInputError, match=re.escape(message)):
        reproduction.read_cells(tmp_path / "cells")
    capsys.readouterr()
    assert reproduction.main(["--cells", str(tmp_path / "cells"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("python -m sim.report.reproduction: error: ")
    assert str(tmp_path / "cells" / name) + ":" in err[0] and message in err[0]
    assert not (tmp_path / "out").exists()  # nothing written


def test_the_command_needs_an_input(capsys):
    with pytest.raises(SystemExit) as stop:
        reproduction.main(["--out", "unused"])
    assert stop.value.code == 2 and "expected RESULTS_DIR or --cells DIR" in capsys.readouterr().err
