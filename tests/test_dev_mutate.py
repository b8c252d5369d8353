"""``python3 dev.py mutate``: which files it mutates and how it scores (mutmut itself is not run)."""

from __future__ import annotations

import json

import pytest

import dev

#: The scientific core of issue 12: CPG, steering, fitness, body; genotypes, RevDE, the loop,
#: environments and the analysis metrics.
CORE = {
    "shared_cpg.cpg",
    "shared_cpg.steering",
    "shared_cpg.fitness",
    "shared_cpg.body",
    "sim.brain_genotype",
    "sim.body_genotype",
    "sim.revde",
    "sim.environments",
    "sim.analysis",
}


def test_every_module_of_the_core_is_mutated_and_exists():
    modules = dev.mutation_modules()
    assert CORE <= set(modules)
    assert any(name.startswith("sim.evolution") for name in modules)
    for name, files in modules.items():
        assert files, f"{name}: [tool.mutmut] only_mutate names no existing file"
        assert all((dev.ROOT / f).is_file() for f in files)


def test_every_module_runs_against_existing_test_files_of_its_own():
    tests = dev.mutation_tests()
    assert set(tests) == set(dev.mutation_modules())
    for name, args in tests.items():
        files, options = [], iter(args)
        for a in options:
            if a in ("-m", "-k"):
                next(options)  # a marker or keyword expression
            elif not a.startswith("-") or a.startswith("--deselect="):
                files.append(a.split("::")[0].removeprefix("--deselect="))
        assert files and all((dev.ROOT / f).is_file() for f in files), name
        # Narrow selections: never the whole suite, never the end-to-end MuJoCo evolution.
        assert "tests" not in files and "tests/sim/test_evolution.py" not in files, name


@pytest.mark.parametrize(
    ("code", "status"),
    [(1, "killed"), (3, "killed"), (-24, "killed"), (36, "killed"), (0, "survived"), (33, "no tests"),
     (5, "no tests"), (None, "pending"), (2, "pending"), (99, "suspicious")],
)  # fmt: skip
def test_exit_codes_are_grouped_like_mutmut_does(code, status):
    assert dev.mutant_status(code) == status


def test_the_score_leaves_out_equivalent_and_pending_mutants(tmp_path, monkeypatch, capsys):
    mutants = tmp_path / "mutants"
    (mutants / "pkg.mod" / "pkg").mkdir(parents=True)
    codes = {f"pkg.mod.x_f__mutmut_{i}": code for i, code in enumerate([1, 1, 1, 1, 1, 1, 0, 0, 33, None], 1)}
    (mutants / "pkg.mod" / "pkg" / "mod.py.meta").write_text(json.dumps({"exit_code_by_key": codes}))
    equivalents = tmp_path / "equivalents.toml"
    equivalents.write_text('[equivalent]\n"pkg.mod.x_f__mutmut_7" = "same result"\n"pkg.mod.x_g__mutmut_1" = "gone"\n')
    monkeypatch.setattr(dev, "MUTANTS", mutants)
    monkeypatch.setattr(dev, "EQUIVALENTS", equivalents)
    monkeypatch.setattr(dev, "ROOT", tmp_path)
    dev.report({"pkg.mod": ["pkg/mod.py"]}, ["pkg.mod"])
    out = capsys.readouterr().out
    # 10 mutants: 6 killed, 1 equivalent, 1 survivor, 1 without tests, 1 pending -> 6 / 8.
    assert "pkg.mod                       10      6      1     2       1  75.0%" in out
    assert "survived   pkg.mod.x_f__mutmut_8" in out and "no tests   pkg.mod.x_f__mutmut_9" in out
    assert "pkg.mod.x_f__mutmut_7" not in out.split("Not killed")[1].split("Listed")[0]
    assert "  pkg.mod.x_g__mutmut_1" in out.split("Listed as equivalent")[1]


def test_an_unknown_module_is_one_line_and_exit_code_2(capsys):
    assert dev.mutate(dev.ROOT / ".venv" / "bin" / "python", ["sim.nothing"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "MODULE: expected one of" in err and "sim.nothing" in err


def test_show_needs_exactly_one_module(capsys):
    assert dev.mutate(dev.ROOT / ".venv" / "bin" / "python", ["--show", "sim.revde.x_tell__mutmut_5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--show: expected exactly one MODULE" in err
