"""``python -m shared_cpg``: the check summary, the targets CSV, and exit codes (real subprocesses)."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from shared_cpg.__main__ import main

ROOT = Path(__file__).resolve().parents[2]
VECTORS = ROOT / "tests" / "vectors"


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "shared_cpg", *args], capture_output=True, text=True, cwd=ROOT, timeout=60
    )


def test_check_summarises_a_robot():
    result = run_cli("check", str(VECTORS / "stacked.robot.json"))
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    lines = result.stdout.splitlines()
    assert lines[0].endswith("stacked.robot.json: ok")
    assert "modules: 8 (1 core, 2 bricks, 5 hinges)" in result.stdout
    assert "4 @ (0,1,0), 5 @ (0,-1,0), 6 @ (2,0,0), 2 @ (1,0,1), 3 @ (1,0,2)" in result.stdout
    assert "connections: 3" in result.stdout
    assert "control rate: 20 Hz" in result.stdout


def test_check_many_files_reports_each_and_fails_if_one_is_bad(tmp_path):
    bad = tmp_path / "bad.robot.json"
    bad.write_text(json.dumps({"format": "robot.json", "version": 9}), encoding="utf-8")
    good = [str(p) for p in sorted(VECTORS.glob("*.robot.json"))]
    result = run_cli("check", good[0], str(bad), good[1])
    assert result.returncode == 2
    assert result.stdout.count(": ok") == 2
    assert result.stderr.splitlines() == [
        f"error: {bad}: version: expected one of (1,) (this toolkit's formats), got number 9"
    ]


def test_targets_prints_the_vector_sequence_as_csv():
    result = run_cli("targets", str(VECTORS / "spider.robot.json"), "--seconds", "2")
    assert result.returncode == 0, result.stderr
    rows = list(csv.reader(io.StringIO(result.stdout)))
    vector = json.loads((VECTORS / "spider.targets.json").read_text(encoding="utf-8"))
    assert rows[0] == ["t_s"] + [f"hinge_{i}" for i in vector["hinge_ids"]]
    assert len(rows) == 1 + 40  # 2 s at 20 Hz
    for k, row in enumerate(rows[1:]):
        assert float(row[0]) == k / 20.0
        assert [float(v) for v in row[1:]] == vector["unsteered"][k]  # repr round-trips exactly


def test_targets_with_a_fixed_theta_steers(capsys):
    assert main(["targets", str(VECTORS / "snake.robot.json"), "--seconds", "0.5", "--theta", "-1.0"]) == 0
    steered = list(csv.reader(io.StringIO(capsys.readouterr().out)))
    assert main(["targets", str(VECTORS / "snake.robot.json"), "--seconds", "0.5"]) == 0
    free = list(csv.reader(io.StringIO(capsys.readouterr().out)))
    g = ((math.pi - 1.0) / math.pi) ** 7
    hinge_ids = [int(h.split("_")[1]) for h in free[0][1:]]
    # snake hinges 1, 2, 3 are on the left (y > 0): slowed when the target is on the left.
    for s_row, f_row in zip(steered[1:], free[1:], strict=True):
        for hinge_id, s, f in zip(hinge_ids, s_row[1:], f_row[1:], strict=True):
            expected = g * float(f) if hinge_id in (1, 2, 3) else float(f)
            assert float(s) == pytest.approx(expected, rel=1e-15, abs=1e-300)


def test_zero_seconds_prints_only_the_header():
    result = run_cli("targets", str(VECTORS / "plus.robot.json"), "--seconds", "0")
    assert result.returncode == 0
    assert result.stdout.splitlines() == ["t_s,hinge_1,hinge_2,hinge_3,hinge_4,hinge_6,hinge_7"]


@pytest.mark.parametrize(
    "args",
    [
        ("targets", "tests/vectors/plus.robot.json", "--seconds", "-1"),
        ("targets", "tests/vectors/plus.robot.json", "--seconds", "nan"),
        ("targets", "tests/vectors/plus.robot.json", "--theta", "4"),
        ("targets", "tests/vectors/plus.robot.json", "--colour", "red"),
        ("check",),
        ("launch", "x.json"),
        (),
    ],
    ids=[
        "negative seconds",
        "nan seconds",
        "theta out of range",
        "unknown option",
        "no file",
        "unknown command",
        "nothing",
    ],
)
def test_bad_options_exit_2_without_a_traceback(args):
    result = run_cli(*args)
    assert result.returncode == 2
    assert result.stdout == ""
    assert "Traceback" not in result.stderr
    assert "error:" in result.stderr.splitlines()[-1]


def test_missing_file_is_one_line():
    for command in (("check",), ("targets",)):
        result = run_cli(*command, "no/such/robot.json")
        assert result.returncode == 2
        assert result.stderr.splitlines() == [
            "error: no/such/robot.json: file: expected a readable UTF-8 text file (FileNotFoundError: No such file or directory)"
        ]


def test_help_exits_0_and_explains():
    for args in ((), ("check",), ("targets",)):
        result = run_cli(*args, "--help")
        assert result.returncode == 0
        assert "robot" in result.stdout.lower()
    assert "--seconds" in run_cli("targets", "--help").stdout


def test_a_closed_pipe_is_not_an_error():
    cli = subprocess.Popen(
        [sys.executable, "-m", "shared_cpg", "targets", str(VECTORS / "spider.robot.json"), "--seconds", "3000"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=ROOT,
    )
    cli.stdout.readline()
    cli.stdout.close()
    _, stderr = cli.communicate(timeout=60)
    assert cli.returncode == 0
    assert b"Traceback" not in stderr


def test_bench_reports_build_and_tick_against_the_control_period():
    result = run_cli("bench", str(VECTORS / "spider.robot.json"), "--ticks", "50")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].endswith("spider.robot.json: 8 hinges, 10 connections, 20 Hz")
    assert "expm of a 16 x 16 matrix" in lines[1]
    assert "mean of 50" in lines[2]
    share = float(lines[3].rsplit(":", 1)[1])
    assert 0 < share < 1  # a tick must fit in the 50 ms control period on any machine that runs tests
    assert run_cli("bench", str(VECTORS / "spider.robot.json"), "--ticks", "0").returncode == 2


def test_one_line_parser_reports_a_bad_option_in_one_line(capsys):
    from shared_cpg.cli import USAGE_ERROR, OneLineParser

    parser = OneLineParser(prog="tool")
    parser.add_argument("--n", type=int, default=1)
    with pytest.raises(SystemExit) as info:
        parser.parse_args(["--n", "x"])
    assert info.value.code == USAGE_ERROR == 2
    assert capsys.readouterr().err == "tool: error: argument --n: invalid int value: 'x' (see --help)\n"
