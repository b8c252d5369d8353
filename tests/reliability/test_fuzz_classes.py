"""The five classes an outside fuzz campaign found, each fixed where it starts and tested here.

1. A robot id that cannot be printed (a lone surrogate, a control character) is refused by the
   reader in ``shared_cpg``, so every command that reads a robot says so in one line.
2. A refused ``--resume`` is decided before any banner: one line, nothing announced.
3. FFmpeg's own log lines never reach the user when a video cannot be opened (the firmware's
   case is in test_firmware_faults.py; the tracker's here).
4. An output folder that is an existing file is bad input (exit 2) for every command.
5. A report on a folder whose runs are still being written reports what is finished and names
   what it left out.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from shared_cpg import RobotFileError, loads_robot
from shared_cpg.cli import output_folder
from tests.reliability.faults import ROOT, one_line
from tests.reliability.test_fuzz_cli import COMMANDS, _parsers, capture_parser

SPIDER = json.loads((ROOT / "examples" / "spider.robot.json").read_text())


def _run(*args, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env, timeout=300
    )


@pytest.mark.parametrize("robot_id", ["\ud800", "a\x07b", "tab\tid", "\u202e"])
def test_an_unprintable_robot_id_is_refused_by_the_reader(robot_id):
    text = json.dumps({**SPIDER, "id": robot_id})  # valid JSON: the escape \\ud800 is allowed
    with pytest.raises(RobotFileError) as refused:
        loads_robot(text, source="bad.robot.json")
    message = str(refused.value)
    assert message.startswith("bad.robot.json") and "id" in message and "printable" in message
    message.encode("utf-8")  # the message itself can be printed
    assert loads_robot(json.dumps({**SPIDER, "id": "spider é 1"}), source="ok.json").id == "spider é 1"


def test_every_command_that_reads_a_robot_refuses_a_lone_surrogate_in_one_line(tmp_path):
    bad = tmp_path / "bad.robot.json"
    bad.write_text(json.dumps({**SPIDER, "id": "\ud800"}))
    hardware = tmp_path / "hardware.json"
    from tests.firmware_pi.helpers import hardware_dict, hinge_ids

    hardware.write_text(json.dumps(hardware_dict(hinge_ids(loads_robot(json.dumps(SPIDER))))))
    for args in (
        ("-m", "shared_cpg", "check", bad),
        ("-m", "sim.evaluate", bad),
        ("-m", "firmware_pi.run", bad, "--hardware", hardware, "--dry-run", "--duration", "0.2"),
    ):
        done = _run(*args, cwd=tmp_path)
        assert done.returncode == 2, (args, done.stderr)
        assert "printable" in one_line(done.stderr) and str(bad) in done.stderr, args


@pytest.mark.parametrize("change", [["--seed", "5"], ["--preset", "quick"]])
def test_a_refused_resume_is_one_line_and_announces_nothing(tmp_path, change):
    base = ["-m", "sim.evolve", "--preset", "micro", "--env", "flat_0", "--system", "lamarckian", "--runs", "1"]
    base += ["--out", tmp_path / "r", "--no-export", "--no-plot", "--workers", "1"]
    config = tmp_path / "one.json"
    config.write_text(json.dumps({"generations": 1}))
    assert _run(*base, "--config", config, cwd=tmp_path).returncode == 0
    before = sorted(p.name for p in (tmp_path / "r").iterdir())
    done = _run(*base, "--config", config, "--resume", *change, cwd=tmp_path)
    assert done.returncode == 2
    assert "another system, environment, seed or config" in one_line(done.stderr)
    assert "planned" not in done.stderr and done.stdout == ""
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == before


def test_the_tracker_keeps_ffmpegs_own_lines_to_itself(tmp_path):
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(bytes(range(256)) * 12)
    done = _run("-m", "tracking.track", "--source", garbage, "--out", tmp_path / "out", cwd=tmp_path)
    assert done.returncode == 2
    assert "moov" not in done.stderr and "@ 0x" not in done.stderr
    one_line(done.stderr)


def _folder_options():
    for command, module in COMMANDS.items():
        for words, parser in _parsers(capture_parser(module)):
            for action in parser._actions:
                if action.type is output_folder:
                    yield pytest.param(action, id=" ".join([command, *words, action.option_strings[-1]]))


FOLDER_OPTIONS = list(_folder_options())


def test_the_folder_options_are_found():
    found = {p.id for p in FOLDER_OPTIONS}
    for expected in (
        "tracking.track --out",
        "sim.evolve --out",
        "tracking.twin.reality_bench --out",
        "sim.reality.gap --out",
    ):
        assert expected in found, sorted(found)


@pytest.mark.parametrize("action", FOLDER_OPTIONS)
def test_an_output_folder_that_is_a_file_is_bad_input(action, tmp_path):
    existing = tmp_path / "results"
    existing.write_text("someone's file")
    with pytest.raises(argparse.ArgumentTypeError) as refused:
        action.type(str(existing))
    assert "is a file, expected a folder" in str(refused.value)
    assert existing.read_text() == "someone's file"


def test_every_out_option_is_typed():
    # an --out left as a bare string or Path is checked by nobody: it must be one of the typed kinds
    untyped = [
        " ".join([command, *words])
        for command, module in COMMANDS.items()
        for words, parser in _parsers(capture_parser(module))
        for action in parser._actions
        if "--out" in action.option_strings and action.type in (None, str, Path)
    ]
    # these write one file and decide on it themselves (exists: refused, or --overwrite), exit 2
    assert sorted(untyped) == ["sim.reality.calibrate_cli", "tracking.robot_tag"], untyped


def test_an_existing_file_as_the_trackers_out_is_exit_2(tmp_path):
    existing = tmp_path / "out"
    existing.write_text("x")
    done = _run("-m", "tracking.track", "--source", tmp_path, "--out", existing, cwd=tmp_path)
    assert done.returncode == 2 and "--out" in one_line(done.stderr)


def test_a_report_on_a_folder_being_written_reports_what_is_finished(tmp_path, capsys):
    from sim.evolution import storage
    from sim.evolve import main as evolve
    from sim.report.cli import main as report

    results = tmp_path / "r"
    args = ["--preset", "micro", "--env", "flat_2", "--system", "lamarckian", "--no-export", "--no-plot"]
    config = tmp_path / "two.json"
    config.write_text(json.dumps({"generations": 2}))
    assert evolve([*args, "--workers", "1", "--config", str(config), "--out", str(results)]) == 0
    # the second system's database as sim.evolve leaves it before its first generation commits
    storage.connect(results / "flat_2-darwinian.sqlite", create=True).close()
    capsys.readouterr()
    assert report([str(results), "--out", str(tmp_path / "report"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "flat_2-darwinian.sqlite: no committed generation yet (still being written?), left out" in err
    assert (tmp_path / "report" / "report.html").is_file()


def test_an_output_file_that_is_a_folder_is_bad_input_before_any_work(tmp_path, capsys):
    # sim.studies.bench --convergence --save FOLDER ran the whole study before failing to write
    from sim.studies import bench

    with pytest.raises(SystemExit) as stopped:
        bench.main(["--convergence", "--save", str(tmp_path)])
    assert stopped.value.code == 2 and "is a folder, expected a file name" in one_line(capsys.readouterr().err)
