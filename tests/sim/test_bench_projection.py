"""The paper-run projection that ``python -m sim.studies.bench`` prints beside the physics table."""

from __future__ import annotations

import pytest

from sim.evolution import PRESETS, planned_evaluations
from sim.evolution.environments import ENVIRONMENTS
from sim.studies.bench import paper_projection
from sim.studies.evolve_bench import planned_by_terrain


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip("|").split("|")]


def test_projection_weighs_each_terrain_by_the_evaluations_a_paper_run_spends_there():
    cpu = {"flat": {"legacy": 0.6, "default": 0.2}, "rugged": {"legacy": 1.2, "default": 1.2}}
    lines = paper_projection(cpu)
    rows = {_cells(line)[0]: _cells(line) for line in lines if line.startswith("| ") and "---" not in line}
    paper = PRESETS["paper"]
    for env in ENVIRONMENTS:
        planned = planned_by_terrain(paper, env)
        assert planned["flat"] + planned["rugged"] == planned_evaluations(paper, env)
        env_row = rows[env]
        assert (int(env_row[1]), int(env_row[2])) == (planned["flat"], planned["rugged"])
        before = (planned["flat"] * 0.6 + planned["rugged"] * 1.2) / 3600
        after = (planned["flat"] * 0.2 + planned["rugged"] * 1.2) / 3600
        assert float(env_row[3]) == pytest.approx(before, abs=0.05)
        assert float(env_row[4]) == pytest.approx(after, abs=0.05)
    # Only flat got cheaper: flat_0 is 3x cheaper, rugged_0 not at all.
    assert rows["flat_0"][5] == "3.00x" and rows["rugged_0"][5] == "1.00x"
    total = rows[f"all {len(ENVIRONMENTS)} environments"]
    assert float(total[3]) == pytest.approx(sum(float(rows[e][3]) for e in ENVIRONMENTS), abs=0.3)
    # The campaign: every environment's run for both systems, 10 times (120 runs).
    campaign = lines[-1]
    assert "120 runs" in campaign
    legacy_hours = sum(
        (planned_by_terrain(paper, e)["flat"] * 0.6 + planned_by_terrain(paper, e)["rugged"] * 1.2) / 3600
        for e in ENVIRONMENTS
    )
    assert f"{legacy_hours * 20:,.0f} core-hours before" in campaign
