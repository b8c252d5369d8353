"""``python3 dev.py mutate``: which files it mutates, how it scores, and the committed record of
verdicts that a fresh checkout restores (the last test runs mutmut itself on a tiny project)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import textwrap
from pathlib import Path

import pytest

import dev

#: The scientific core of issue 12: CPG, steering, fitness, body; genotypes, RevDE, the loop,
#: environments and the analysis metrics.
CORE = {
    "shared_cpg.cpg",
    "shared_cpg.steering",
    "shared_cpg.fitness",
    "shared_cpg.body",
    "sim.genome.brain_genotype",
    "sim.genome.body_genotype",
    "sim.learning.revde",
    "sim.evolution.environments",
    "sim.report.analysis",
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
    project = tiny_project(tmp_path, monkeypatch)
    codes = {f"pkg.mod.x_add__mutmut_{i}": code for i, code in enumerate([1, 1, 1, 1, 1, 1, 0, 0, 33, None], 1)}
    write_state(project, codes, {"x_add": "a1"})
    context = dev.mutation_context("3.10.0", SELECTION)
    dev.sync_record("pkg.mod", dev.source_hashes(["pkg/mod.py"]), context)
    (project / "equivalents.toml").write_text(
        '[equivalent]\n"pkg.mod.x_add__mutmut_7" = "same result"\n"pkg.mod.x_g__mutmut_1" = "gone"\n'
    )
    monkeypatch.setattr(dev, "EQUIVALENTS", project / "equivalents.toml")
    shutil.rmtree(project / "mutants")  # the score comes from the record alone
    info = {"mutmut": "3.10.0", "hashes": {"pkg/mod.py": {"x_add": "a1"}}}
    dev.report({"pkg.mod": ["pkg/mod.py"]}, {"pkg.mod": SELECTION}, ["pkg.mod"], info)
    out = capsys.readouterr().out
    # 10 mutants: 6 killed, 1 equivalent, 1 survivor, 1 without tests, 1 pending -> 6 / 8.
    assert "pkg.mod                       10      6      1     2       1  75.0%" in out
    assert "survived   pkg.mod.x_add__mutmut_8" in out and "no tests   pkg.mod.x_add__mutmut_9" in out
    assert "pkg.mod.x_add__mutmut_7" not in out.split("Not killed")[1].split("Listed")[0]
    assert "  pkg.mod.x_g__mutmut_1" in out.split("Listed as equivalent")[1]
    # The function changed since: its verdicts are pending, and the report says why.
    info["hashes"]["pkg/mod.py"]["x_add"] = "a2"
    dev.report({"pkg.mod": ["pkg/mod.py"]}, {"pkg.mod": SELECTION}, ["pkg.mod"], info)
    out = capsys.readouterr().out
    assert "pkg.mod                       10      0      0     0      10      -" in out
    assert "pkg.mod: changed since the record: x_add" in out
    assert "as recorded" not in out  # the context is the same: only x_add's verdicts are stale
    # A test file changed: every verdict is pending, and what the record says is shown beside.
    info["hashes"]["pkg/mod.py"]["x_add"] = "a1"
    (project / "tests" / "test_mod.py").write_text("# edited\n")
    dev.report({"pkg.mod": ["pkg/mod.py"]}, {"pkg.mod": SELECTION}, ["pkg.mod"], info)
    out = capsys.readouterr().out
    assert "pkg.mod                       10      0      0     0      10      -" in out
    assert "  as recorded (stale)         10      6      1     2       1  75.0%" in out


def test_an_unknown_module_is_one_line_and_exit_code_2(capsys):
    assert dev.mutate(dev.ROOT / ".venv" / "bin" / "python", ["sim.nothing"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "MODULE: expected one of" in err and "sim.nothing" in err


def test_show_needs_exactly_one_module(capsys):
    assert dev.mutate(dev.ROOT / ".venv" / "bin" / "python", ["--show", "sim.revde.x_tell__mutmut_5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--show: expected exactly one MODULE" in err


# --- the record of verdicts (tests/mutation_results/) ---------------------------------------------

SELECTION = ["tests/test_mod.py"]
MOD = """\
def add(a, b):
    return a + b


def half(x):
    return x / 2
"""


def tiny_project(tmp_path: Path, monkeypatch) -> Path:
    """A project of one module, pkg.mod (two functions), and its tests, with dev.py pointed at it."""
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "mod.py").write_text(MOD)
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_mod.py").write_text(
        "from pkg.mod import add, half\n\n\ndef test_add():\n    assert add(2, 3) == 5\n\n\n"
        "def test_half():\n    assert half(4) > 0\n"
    )
    (tmp_path / "pyproject.toml").write_text(
        textwrap.dedent("""\
            [tool.mutmut]
            source_paths = ["pkg"]
            only_mutate = ["pkg/mod.py"]

            [tool.dev-mutate.tests]
            "pkg.mod" = ["tests/test_mod.py"]

            [tool.pytest.ini_options]
            pythonpath = ["."]
            addopts = "--import-mode=importlib"
        """)
    )
    monkeypatch.setattr(dev, "ROOT", tmp_path)
    monkeypatch.setattr(dev, "MUTANTS", tmp_path / "mutants")
    monkeypatch.setattr(dev, "RESULTS", tmp_path / "tests" / "mutation_results")
    monkeypatch.setattr(dev, "EQUIVALENTS", tmp_path / "tests" / "mutation_equivalents.toml")
    return tmp_path


def write_state(project: Path, codes: dict, hashes: dict) -> Path:
    """mutmut's state of pkg.mod, as mutmut writes it (mutants/pkg.mod/pkg/mod.py.meta)."""
    meta = project / "mutants" / "pkg.mod" / "pkg" / "mod.py.meta"
    meta.parent.mkdir(parents=True, exist_ok=True)
    (project / "mutants" / "pkg.mod" / "pkg" / "mod.py").write_text("# the mutated copy\n")
    meta.write_text(json.dumps({"exit_code_by_key": codes, "hash_by_function_name": hashes,
                                "type_check_error_by_key": {}, "durations_by_key": {},
                                "estimated_durations_by_key": {}, "source_span_by_key": {},
                                "removed_span_by_key": {}}))  # fmt: skip
    return meta


CODES = {"pkg.mod.x_add__mutmut_1": 1, "pkg.mod.x_add__mutmut_2": 0, "pkg.mod.x_half__mutmut_1": 36,
         "pkg.mod.x_half__mutmut_2": None, "pkg.mod.x_half__mutmut_3": 2}  # fmt: skip
HASHES = {"x_add": "a1", "x_half": "h1"}


def recorded(project: Path) -> dict:
    return json.loads((project / "tests" / "mutation_results" / "pkg.mod.json").read_text())


def test_the_record_keeps_every_verdict_with_its_function_hashes_and_context(tmp_path, monkeypatch):
    project = tiny_project(tmp_path, monkeypatch)
    write_state(project, CODES, HASHES)
    context = dev.mutation_context("3.10.0", SELECTION)
    assert context["test_files"] == {"tests/test_mod.py": dev._sha((project / "tests" / "test_mod.py").read_bytes())}
    assert dev.sync_record("pkg.mod", {"pkg/mod.py": "s1"}, context)
    record = recorded(project)
    assert record == {
        "module": "pkg.mod",
        "context": context,
        "files": {"pkg/mod.py": {"source": "s1", "functions": HASHES,
                                 "verdicts": {**CODES, "pkg.mod.x_half__mutmut_3": None}}},  # 2: interrupted
    }  # fmt: skip
    # Sorted keys, one entry a line: the same verdicts give the same bytes.
    text = (project / "tests" / "mutation_results" / "pkg.mod.json").read_text()
    assert text == json.dumps(record, indent=1, sort_keys=True, ensure_ascii=False) + "\n"


def test_a_fresh_checkout_gets_the_valid_verdicts_and_only_those(tmp_path, monkeypatch):
    project = tiny_project(tmp_path, monkeypatch)
    meta = write_state(project, CODES, HASHES)
    context = dev.mutation_context("3.10.0", SELECTION)
    dev.sync_record("pkg.mod", {"pkg/mod.py": "s1"}, context)
    meta.unlink()  # a fresh checkout (or a state lost)
    # half changed since: only add's verdicts come back, with the hashes mutmut compares against
    # when it makes the mutants (it keeps a verdict of a function whose hash is the same).
    assert dev.restore("pkg.mod", ["pkg/mod.py"], context, {"pkg/mod.py": {"x_add": "a1", "x_half": "h2"}}) == 2
    state = json.loads(meta.read_text())
    assert state["exit_code_by_key"] == {"pkg.mod.x_add__mutmut_1": 1, "pkg.mod.x_add__mutmut_2": 0}
    assert state["hash_by_function_name"] == {"x_add": "a1"}
    assert not (project / "mutants" / "pkg.mod" / "pkg" / "mod.py").exists()  # mutmut makes the mutants again
    # Until it has, the record is left as it is (a kill then loses no pending mutant and no hash).
    before = recorded(project)
    dev.sync_record("pkg.mod", {"pkg/mod.py": "s1"}, context)
    assert recorded(project) == before
    # Another test file, another mutmut or other mutmut settings: nothing is valid.
    for changed in ({"mutmut": "3.11.0"}, {"test_files": {"tests/test_mod.py": "t2"}}, {"mutmut_settings": "m2"}):
        shutil.rmtree(project / "mutants")
        assert dev.restore("pkg.mod", ["pkg/mod.py"], {**context, **changed}, {"pkg/mod.py": HASHES}) == 0
        assert json.loads(meta.read_text())["exit_code_by_key"] == {}


def test_an_existing_state_keeps_only_the_recorded_valid_verdicts(tmp_path, monkeypatch):
    project = tiny_project(tmp_path, monkeypatch)
    meta = write_state(project, CODES, HASHES)
    context = dev.mutation_context("3.10.0", SELECTION)
    dev.sync_record("pkg.mod", {"pkg/mod.py": "s1"}, context)
    # A state with verdicts the record does not have (made against other tests, say), and one
    # whose mutants of half were made from other source.
    write_state(project, {k: 0 for k in CODES} | {"pkg.mod.x_add__mutmut_3": 1}, {"x_add": "a1", "x_half": "h0"})
    assert dev.restore("pkg.mod", ["pkg/mod.py"], context, {"pkg/mod.py": HASHES}) == 2
    assert json.loads(meta.read_text())["exit_code_by_key"] == {
        "pkg.mod.x_add__mutmut_1": 1, "pkg.mod.x_add__mutmut_2": 0, "pkg.mod.x_add__mutmut_3": None,
        "pkg.mod.x_half__mutmut_1": None, "pkg.mod.x_half__mutmut_2": None, "pkg.mod.x_half__mutmut_3": None,
    }  # fmt: skip


def test_the_report_says_why_a_record_no_longer_counts(tmp_path, monkeypatch):
    project = tiny_project(tmp_path, monkeypatch)
    write_state(project, CODES, HASHES)
    context = dev.mutation_context("3.10.0", SELECTION)
    dev.sync_record("pkg.mod", dev.source_hashes(["pkg/mod.py"]), context)
    results, note = dev.recorded_results("pkg.mod", ["pkg/mod.py"], context, {"pkg/mod.py": HASHES})
    assert results == {**CODES, "pkg.mod.x_half__mutmut_3": None} and note == ""
    (project / "tests" / "test_mod.py").write_text("# edited\n")
    results, note = dev.recorded_results("pkg.mod", ["pkg/mod.py"], dev.mutation_context("3.10.0", SELECTION),
                                         {"pkg/mod.py": HASHES})  # fmt: skip
    assert set(results) == set(CODES) and set(results.values()) == {None}
    assert note == "pkg.mod: the record was measured with other test files tests/test_mod.py: every verdict is pending"
    (project / "pkg" / "mod.py").write_text(MOD + "\n\nX = 1\n")
    results, note = dev.recorded_results("pkg.mod", ["pkg/mod.py"], context, {"pkg/mod.py": HASHES})
    assert results == {**CODES, "pkg.mod.x_half__mutmut_3": None}
    assert "the file changed since the record (no mutated function did" in note


def test_a_test_file_s_imports_from_tests_and_conftests_are_part_of_the_context(tmp_path, monkeypatch):
    project = tiny_project(tmp_path, monkeypatch)
    (project / "tests" / "helpers.py").write_text("VALUE = 1\n")
    (project / "tests" / "conftest.py").write_text("")
    (project / "tests" / "test_mod.py").write_text("from tests.helpers import VALUE\nimport tests.other\n")
    (project / "tests" / "other.py").write_text("from tests import helpers\n")
    selection = ["tests/test_mod.py", "--deselect=tests/test_mod.py::test_x", "-m", "not loop"]
    assert dev.selection_files(selection) == [
        "tests/conftest.py", "tests/helpers.py", "tests/other.py", "tests/test_mod.py"
    ]  # fmt: skip


def test_the_loop_s_context_has_the_test_file_its_tests_import():
    files = dev.selection_files(dev.mutation_tests()["sim.evolution.loop"])
    assert files == ["tests/sim/test_body_genotype.py", "tests/sim/test_evolution_operators.py"]


def test_a_failed_write_leaves_the_record_as_it_was(tmp_path, monkeypatch):
    path = tmp_path / "results" / "m.json"
    dev.write_atomically(path, "old\n")

    def killed(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(dev.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        dev.write_atomically(path, "new\n" * 100_000)
    assert path.read_text() == "old\n"


def test_verdicts_are_copied_while_mutmut_runs_and_when_it_is_stopped(tmp_path, monkeypatch):
    """dev.py calls ``progress`` while mutmut runs; on SIGTERM it stops mutmut as Ctrl-C does
    (SIGINT) and copies what mutmut left, then stops too."""
    stopped, ready = tmp_path / "stopped", tmp_path / "ready"
    fake = tmp_path / "python"  # stands in for the venv's python running mutmut
    # A Python stand-in (a shell's trap was not reliable under load): it records SIGINT and exits
    # as mutmut does on Ctrl-C, after saying it is ready to receive it.
    fake.write_text(
        f"#!{sys.executable}\nimport pathlib, signal, sys, time\n"
        f"def stop(*_):\n    pathlib.Path({str(stopped)!r}).write_text('SIGINT\\n')\n    sys.exit(130)\n"
        f"signal.signal(signal.SIGINT, stop)\npathlib.Path({str(ready)!r}).touch()\ntime.sleep(30)\n"
    )
    fake.chmod(0o755)
    monkeypatch.setattr(dev, "SYNC_EVERY_S", 0.05)
    calls = []  # "call" per progress call, and "sent" where SIGTERM was sent

    def progress():
        calls.append("call")
        # Only once the fake has set its handler (a loaded machine can take longer than three
        # periods to start it), so that it is SIGINT that stops it, not the default action.
        if "sent" not in calls and ready.exists() and len(calls) >= 3:
            calls.append("sent")
            os.kill(os.getpid(), signal.SIGTERM)

    previous = signal.signal(signal.SIGTERM, dev._terminate)
    try:
        with pytest.raises(dev.Terminated):
            dev.mutmut(fake, "m", {"m": []}, {"m": []}, ["run"], nice=0, progress=progress)
    finally:
        signal.signal(signal.SIGTERM, previous)
    before, after = calls[: calls.index("sent")], calls[calls.index("sent") + 1 :]
    assert len(before) >= 3 and len(after) == 1  # three or more while it ran, one after it stopped
    assert stopped.read_text() == "SIGINT\n"


@pytest.mark.slow
def test_a_fresh_checkout_tests_only_the_mutants_without_a_valid_verdict(tmp_path, monkeypatch, capsys):
    """mutmut itself, on the tiny project: a first run records 3 verdicts; on a fresh checkout
    with one function edited, only that function's mutants are tested again."""
    pytest.importorskip("mutmut")
    project = tiny_project(tmp_path, monkeypatch)
    python = Path(sys.executable)
    assert dev.mutate(python, ["--nice", "0", "--children", "1"]) == 0
    first = recorded(project)["files"]["pkg/mod.py"]
    assert first["verdicts"] == {"pkg.mod.x_add__mutmut_1": 1, "pkg.mod.x_half__mutmut_1": 0,
                                 "pkg.mod.x_half__mutmut_2": 0}  # fmt: skip
    shutil.rmtree(project / "mutants")
    capsys.readouterr()
    # The record alone: a complete, valid record runs nothing.
    assert dev.mutate(python, ["--nice", "0"]) == 0
    assert "pkg.mod: all 3 verdicts are in tests/mutation_results/pkg.mod.json" in capsys.readouterr().out
    assert not (project / "mutants").exists()
    (project / "pkg" / "mod.py").write_text(MOD.replace("x / 2", "x / 2.0"))
    assert dev.mutate(python, ["--nice", "0", "--children", "1"]) == 0
    state = json.loads((project / "mutants" / "pkg.mod" / "pkg" / "mod.py.meta").read_text())
    assert set(state["durations_by_key"]) == {"pkg.mod.x_half__mutmut_1", "pkg.mod.x_half__mutmut_2"}
    again = recorded(project)["files"]["pkg/mod.py"]
    assert again["verdicts"] == first["verdicts"]
    assert again["functions"]["x_add"] == first["functions"]["x_add"]
    assert again["functions"]["x_half"] != first["functions"]["x_half"]


def test_an_environment_dev_py_made_holds_the_pinned_library_versions():
    # constraints.txt pins the libraries that decide simulated numbers; dev.py installs with it.
    from importlib import metadata

    pins = {}
    for line in dev.CONSTRAINTS.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[name.strip()] = version.strip()
    assert {"mujoco", "mujoco-core", "numpy"} <= set(pins) and all(pins.values())
    if Path(sys.prefix).resolve() != dev.VENV.resolve():
        pytest.skip("this interpreter is not dev.py's environment")
    installed = {}
    for name in pins:
        try:
            installed[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue  # an extra that is not installed
    assert installed == {name: pins[name] for name in installed}
    assert "mujoco" in installed
