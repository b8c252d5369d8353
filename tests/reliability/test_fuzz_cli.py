"""Hostile numbers and paths for every command: one line, exit code 2, nothing written.

Every command's parser is captured (its ``main`` is called with ``parse_args`` intercepted) and
its actions inspected: every numeric option must carry a range (a :class:`shared_cpg.cli.Range`
type, never a bare ``int`` or ``float``), and Hypothesis then feeds each one values outside its
range or not numbers at all (NaN, infinities, 10^400, 1e-300, text). The parser must answer
with exactly one line naming the option and exit code 2, and leave the working folder empty.

``RELIABILITY_LONG=1`` runs many more examples (by hand; CI keeps it small).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import os
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared_cpg.cli import Range
from tests.reliability.faults import ROOT, one_line

LONG = os.environ.get("RELIABILITY_LONG") == "1"
EXAMPLES = 300 if LONG else 12

PACKAGES = ("sim", "shared_cpg", "firmware_pi", "tracking", "calibration")


def _commands() -> dict[str, str]:
    """Every command of the toolkit: each module with a ``main`` that builds a parser (found by
    reading the source, so a new command is fuzzed without anyone adding it here)."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            if "def main(" in text and ("OneLineParser(" in text or "ArgumentParser(" in text):
                module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
                found[module.removesuffix(".__main__")] = module
    found.pop("shared_cpg.cli", None)
    return found


COMMANDS = _commands()


class _Captured(Exception):
    def __init__(self, parser):
        self.parser = parser


@functools.cache
def capture_parser(module_name: str) -> argparse.ArgumentParser:
    """The parser ``main`` builds, taken at its first ``parse_args`` call."""
    module = importlib.import_module(module_name)
    original = argparse.ArgumentParser.parse_args

    def intercept(self, *args, **kwargs):
        raise _Captured(self)

    argparse.ArgumentParser.parse_args = intercept
    try:
        module.main([])
    except _Captured as captured:
        return captured.parser
    finally:
        argparse.ArgumentParser.parse_args = original
    raise AssertionError(f"{module_name}.main never parsed its arguments")


def _parsers(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    """The parser and every sub-command parser, with the words that select it."""
    yield prefix, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*prefix, name))


def numeric_options():
    found = []
    for command, module in COMMANDS.items():
        for words, parser in _parsers(capture_parser(module)):
            for action in parser._actions:
                if action.option_strings and isinstance(action.type, Range):
                    found.append(
                        pytest.param(
                            command,
                            module,
                            words,
                            action,
                            id=f"{command} {' '.join(words)} {action.option_strings[-1]}",
                        )
                    )
    return found


@pytest.mark.parametrize("command, module", COMMANDS.items())
def test_every_number_a_command_takes_has_a_range(command, module):
    for words, parser in _parsers(capture_parser(module)):
        for action in parser._actions:
            assert action.type not in (int, float), (
                f"{command} {' '.join(words)} {action.option_strings or action.dest}: a bare {action.type.__name__}; "
                "use shared_cpg.cli.integer/number/seed/workers so the value has a range"
            )


def outside(bounds: Range) -> st.SearchStrategy[str]:
    """Text that ``bounds`` must refuse: out of range, not finite, not a number at all."""
    junk = st.sampled_from(["nan", "NaN", "inf", "-inf", "1e999", "", " ", "0x10", "1,5", "--", "١", "1e", "None"])
    huge = st.sampled_from([str(10**400), "99999999999", str(2**64), "-" + str(10**30)])
    strategies = [junk, huge, st.text(alphabet="abcxyz!%", min_size=1, max_size=6)]
    if bounds.integer:
        if bounds.low is not None:
            strategies.append(st.integers(max_value=int(bounds.low) - 1).map(str))
        if bounds.high is not None:
            strategies.append(st.integers(min_value=int(bounds.high) + 1).map(str))
    else:
        if bounds.low is not None:
            strategies.append(st.floats(max_value=bounds.low, exclude_max=not bounds.low_open).map(repr))
        if bounds.high is not None:
            strategies.append(st.floats(min_value=bounds.high, exclude_min=not bounds.high_open).map(repr))
    if bounds.integer:
        strategies.append(st.sampled_from(["1.5", "2e3", "0.0"]))
    return st.one_of(*strategies)


@pytest.mark.parametrize("command, module, words, action", numeric_options())
def test_a_hostile_number_is_one_line_and_exit_2(command, module, words, action, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    parser = dict(_parsers(capture_parser(module)))[words]
    option = action.option_strings[-1]

    @settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), derandomize=not LONG)
    @given(value=outside(action.type))
    def check(value):
        capsys.readouterr()
        with pytest.raises(SystemExit) as stopped:
            parser.parse_args([f"{option}={value}"])
        err = capsys.readouterr().err
        assert stopped.value.code == 2, err
        line = one_line(err)
        assert option in line and "error" in line, line
        assert list(tmp_path.iterdir()) == []

    check()


# The issue's own examples, end to end as a user types them (a real process each).
CASES = [
    ("sim.evolve", ["--workers", "100000"], "--workers"),
    ("sim.evolve", ["--workers", "99999999999"], "--workers"),
    ("sim.evolve", ["--seed", "-1"], "--seed"),
    ("sim.evaluate", ["examples/spider.robot.json", "--duration", "1e308"], "--duration"),
    ("sim.evaluate", ["examples/spider.robot.json", "--timestep", "1e-12"], "--timestep"),
    ("sim.evaluate", ["examples/spider.robot.json", "--targets", "nan,0"], "--targets"),
    (
        "tracking.track",
        ["--source", "0", "--camera", "c", "--floor", "f", "--out", "o", "--duration", "inf"],
        "--duration",
    ),
    ("firmware_pi/run.py", ["examples/spider.robot.json", "--watchdog", "0"], "--watchdog"),
    ("firmware_pi/run.py", ["examples/spider.robot.json", "--image-hz", "nan"], "--image-hz"),
]


@pytest.mark.parametrize("command, args, option", CASES, ids=[f"{c} {' '.join(a[-2:])}" for c, a, _ in CASES])
def test_the_issues_examples_end_to_end(command, args, option, tmp_path):
    target = [str(ROOT / command)] if command.endswith(".py") else ["-m", command]
    args = [str(ROOT / a) if a.startswith("examples/") else a for a in args]
    done = subprocess.run(
        [sys.executable, *target, *args], cwd=tmp_path, capture_output=True, text=True, timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    line = one_line(done.stderr)
    assert option in line and "usage:" not in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_config_with_absurd_numbers_is_refused_before_any_work(tmp_path, capsys):
    from sim.evolve import main

    for field, value in (("generations", 10**12), ("learning", {"iterations": 10**9}), ("evaluation_duration_s", 1e308),
                         ("targets", [[float("nan"), 0.0]]), ("population_size", -3), ("control_hz", 1e-300),
                         ("terrain_seed", -1), ("neat", {"max_weight": float("inf")})):  # fmt: skip
        config = tmp_path / "config.json"
        config.write_text(json.dumps({field: value}))
        out = tmp_path / "out"
        capsys.readouterr()
        assert main(["--preset", "micro", "--config", str(config), "--out", str(out)]) == 2
        assert field in one_line(capsys.readouterr().err)
        assert not out.exists()


@pytest.mark.parametrize("command, module", COMMANDS.items())
def test_an_unknown_option_is_one_line_without_the_usage(command, module, capsys):
    for words, parser in _parsers(capture_parser(module)):
        capsys.readouterr()
        with pytest.raises(SystemExit) as stopped:
            parser.parse_args(["--no-such-option"])
        err = capsys.readouterr().err
        assert stopped.value.code == 2
        line = one_line(err)
        assert "usage:" not in err and "error" in line, (command, words, err)


@pytest.mark.parametrize("command, module", COMMANDS.items())
def test_every_help_exits_0_without_a_traceback(command, module, capsys):
    # argparse expands "%" in help texts only when it prints them: a lone "%" crashes --help alone
    for words, parser in _parsers(capture_parser(module)):
        capsys.readouterr()
        with pytest.raises(SystemExit) as stopped:
            parser.parse_args(["--help"])
        out, err = capsys.readouterr()
        assert stopped.value.code == 0, (command, words, err)
        assert out.startswith("usage:") and err == "", (command, words)
