"""Files named as a command's output: absent, or of the command's own kind (replaced); never anything else."""

from __future__ import annotations

import json

import pytest

from tests.reliability.faults import ROOT, one_line

ROBOT = ROOT / "examples" / "spider.robot.json"


def _refused(main, argv, capsys, victim):
    before = victim.read_bytes()
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    assert stopped.value.code == 2
    line = one_line(capsys.readouterr().err)
    assert "never overwritten" in line and str(victim) in line
    assert victim.read_bytes() == before


@pytest.mark.parametrize(
    "module, option, extra",
    [
        ("calibration.camera", "--out", ["--source", "0"]),
        ("calibration.floor", "--out", ["--source", "0", "--camera", "c.json", "--layout", "l.json"]),
        ("calibration.servo", "--out", ["--hardware", "h.json"]),
        ("sim.evaluate", "--video", [str(ROBOT)]),
    ],
)
def test_an_output_file_of_another_kind_is_never_overwritten(module, option, extra, tmp_path, capsys):
    import importlib

    victim = tmp_path / "precious.robot.json"
    victim.write_bytes(ROBOT.read_bytes())
    _refused(importlib.import_module(module).main, [*extra, option, str(victim)], capsys, victim)


def test_firmware_plot_and_bus_log_never_overwrite_another_file(tmp_path, capsys):
    from firmware_pi import run

    victim = tmp_path / "notes.txt"
    victim.write_text("mine")
    for option in ("--plot", "--bus-log"):
        _refused(run.main, [str(ROBOT), option, str(victim)], capsys, victim)


def test_an_earlier_output_of_the_same_kind_may_be_replaced(tmp_path):
    from shared_cpg.cli import output_file
    from shared_cpg.outputs import json_of_format
    from tracking.calibration_files import camera_to_dict
    from tracking.twin import default_arena

    earlier = tmp_path / "camera.json"
    earlier.write_text(json.dumps(camera_to_dict(default_arena().camera)))
    assert output_file("a camera calibration", json_of_format("camera-calibration"))(str(earlier)) == earlier
