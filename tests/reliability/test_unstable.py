"""sim.evaluate on a simulation that goes unstable: flagged, exit code 1, never a normal fitness line.

The fault is injected at the lowest boundary: MuJoCo's own ``mj_step`` runs, and after some
steps the state is poisoned with NaN velocities, so MuJoCo itself warns (bad acceleration) and
resets the state, as it does for a real blow-up.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np

from sim import evaluate
from sim.physics import evaluator
from tests.reliability.faults import ROOT

ROBOT = ROOT / "examples" / "spider.robot.json"


def _poison_after(monkeypatch, calls: int) -> None:
    step = mujoco.mj_step
    count = [0]

    def poisoned(model, data, *args, **kwargs):
        count[0] += 1
        if count[0] == calls:
            data.qvel[:] = np.nan
        return step(model, data, *args, **kwargs)

    monkeypatch.setattr(evaluator.mujoco, "mj_step", poisoned)


def test_an_unstable_simulation_is_reported_as_unstable(monkeypatch, capsys):
    _poison_after(monkeypatch, 10)
    assert evaluate.main([str(ROBOT), "--duration", "2"]) == evaluate.UNSTABLE
    out = capsys.readouterr().out
    assert "UNSTABLE simulation" in out and "MuJoCo" in out
    assert "targets reached" not in out  # no normal fitness line


def test_the_json_flags_it_too(monkeypatch, capsys):
    _poison_after(monkeypatch, 10)
    assert evaluate.main([str(ROBOT), "--duration", "2", "--json"]) == evaluate.UNSTABLE
    document = json.loads(capsys.readouterr().out)
    assert document["unstable"] is True and "MuJoCo" in document["reason"]
    assert document["fitness"] == evaluator.FAILED_FITNESS


def test_a_stable_run_exits_0(capsys):
    assert evaluate.main([str(ROBOT), "--duration", "1"]) == 0
    assert "targets reached" in capsys.readouterr().out
