"""The fidelity study (``python -m sim.studies.bench --fidelity``): criterion, resumable cache, report."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from sim.learning import revde
from sim.physics.model import LEGACY_PHYSICS
from sim.studies.bench import main as bench_main
from sim.studies.fidelity import Candidate, Row, measure, passes, study


def _row(**changes) -> Row:
    base = Row(
        rho_robots=0.95, rho_iteration=0.90, rho_iteration_min=0.5, targets_agreement=0.95, mean=0.0,
        quantiles=(0.0, 0.0, 0.0), unstable=0, cpu_s=1.0, wall_s=1.0, mean_shift_sd=0.1,
    )  # fmt: skip
    return dataclasses.replace(base, **changes)


def test_the_criterion_of_docs_physics_md_at_its_boundaries():
    reference = _row(rho_robots=1.0, rho_iteration=1.0, targets_agreement=1.0, mean_shift_sd=0.0)
    assert passes(_row(), reference)  # every measure exactly at its bound passes
    for failing in (
        _row(rho_robots=0.949),
        _row(rho_iteration=0.899),
        _row(targets_agreement=0.94),
        _row(unstable=1),
        _row(mean_shift_sd=0.101),
        _row(rho_robots=math.nan),
    ):
        assert not passes(failing, reference)
    assert passes(_row(unstable=2), dataclasses.replace(reference, unstable=2))


def test_measures_rank_agreement_per_group():
    samples = [type("S", (), {"key": f"r{i}", "group": "robots"})() for i in range(5)]
    samples += [type("S", (), {"key": f"c{i}", "group": "iteration-0"})() for i in range(4)]
    ref = {s.key: {"fitness": float(i), "targets_reached": 0, "unstable": False, "cpu_s": 2.0, "wall_s": 2.0}
           for i, s in enumerate(samples)}  # fmt: skip
    flipped = {k: dict(v) for k, v in ref.items()}
    flipped["c0"]["fitness"], flipped["c3"]["fitness"] = ref["c3"]["fitness"], ref["c0"]["fitness"]
    flipped["r4"]["targets_reached"] = 1
    row = measure(flipped, ref, samples)
    assert row.rho_robots == pytest.approx(1.0)
    assert row.rho_iteration == pytest.approx(-0.8)  # extremes swapped among 4: 1 - 6 * 18 / 60
    assert row.targets_agreement == pytest.approx(8 / 9)
    assert row.mean_shift_sd == 0.0 and row.cpu_s == 2.0


def test_a_small_study_runs_resumes_from_its_cache_and_reports(tmp_path):
    cache = tmp_path / "fidelity.jsonl"
    rows = (
        Candidate("reference", LEGACY_PHYSICS),
        Candidate("2 ms", dataclasses.replace(LEGACY_PHYSICS, timestep_s=0.002)),
    )
    kwargs = dict(cache_path=cache, robots=3, bodies=1, workers=1, duration_s=0.5,
                  learning=revde.RevDEParameters(population_size=3), rows=rows)  # fmt: skip
    text, chosen = study(**kwargs)
    lines = cache.read_text().splitlines()
    # 3 initial RevDE members, then (3 robots + 9 candidates) x 2 settings x 2 terrains.
    assert len(lines) == 3 + 12 * 2 * 2
    assert "| reference | flat | 1.000 | 1.000 / 1.000 | 100% |" in text
    assert "| 2 ms | rugged |" in text
    # Resumed: nothing is evaluated again and the report is the same.
    again, _ = study(**kwargs)
    assert cache.read_text().splitlines() == lines and again == text
    # A result whose setting changed is recomputed, not reused.
    changed = (rows[0], Candidate("2 ms", dataclasses.replace(LEGACY_PHYSICS, timestep_s=0.0025)))
    study(**{**kwargs, "rows": changed})
    assert len(cache.read_text().splitlines()) == len(lines) + 12 * 2
    # Written whole and sorted, through a temporary file that does not stay behind.
    assert lines == sorted(lines, key=lambda line: (json.loads(line)["key"], json.loads(line)["stamp"]))
    assert [p.name for p in tmp_path.iterdir()] == ["fidelity.jsonl"]
    # A partial last line (a killed run) is recomputed.
    cache.write_text("\n".join(lines[:-1]) + '\n{"key": "trunc')
    study(**kwargs)
    assert json.loads(cache.read_text().splitlines()[-1])["key"] == json.loads(lines[-1])["key"]


@pytest.mark.replay
def test_the_full_study_resumes_from_the_committed_cache():
    from sim.studies.fidelity import CACHE_PATH, candidates

    assert CACHE_PATH.relative_to(Path(__file__).resolve().parents[2]).as_posix() == "data/physics/fidelity.jsonl"
    labels = [c.label for c in candidates()]
    assert len(set(labels)) == len(labels)  # a label is part of each result's key
    assert labels[24:] == ["default, merged collision boxes", "default, unreachable pairs excluded",
                           "default, merged boxes, unreachable pairs excluded",
                           "2 ms, no islands, no frame contacts, merged boxes, unreachable pairs excluded"]  # fmt: skip


def test_the_cache_is_written_whole_sorted_and_through_a_rename(tmp_path):
    from sim.studies.fidelity import Cache

    path = tmp_path / "fidelity.jsonl"
    cache = Cache(path, write_interval_s=3600.0)
    for key in ("b", "a", "c"):
        cache.put(key, "s", {"fitness": 0.0})
    assert not path.exists()  # within the interval nothing is written yet
    cache.close()
    assert [json.loads(line)["key"] for line in path.read_text().splitlines()] == ["a", "b", "c"]
    assert [p.name for p in tmp_path.iterdir()] == ["fidelity.jsonl"]
    again = Cache(path, write_interval_s=0.0)
    assert again.get("b", "s") == {"fitness": 0.0} and again.get("b", "other") is None
    inode = path.stat().st_ino
    again.put("0", "s", {"fitness": 1.0})  # interval 0: written at once, as a new file renamed over
    assert path.stat().st_ino != inode and path.read_text().splitlines()[0].startswith('{"key": "0"')


def test_a_file_that_is_not_a_cache_is_refused_in_one_line(tmp_path, capsys):
    bad = tmp_path / "notes.txt"
    bad.write_text("my notes\nmore notes\n")
    assert bench_main(["--fidelity", "--quick", "--cache", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "notes.txt" in err[0] and "line 1" in err[0]
    assert bad.read_text() == "my notes\nmore notes\n"


def test_a_cached_result_keeps_its_stamp_when_physics_fields_are_added():
    """The stamp of a result computed before the servo, latency, convex-collision and
    collision-geometry fields existed (this digest is in the study's cache) is unchanged while they keep the values that
    result ran with; a field set otherwise changes it."""
    from sim.physics.evaluator import SIM_PROTOCOL, Protocol
    from sim.physics.terrain import Terrain
    from sim.studies.fidelity import _random_robots, _stamp

    robot, _ = _random_robots(1, 0)[0]
    protocol = Protocol(60.0, SIM_PROTOCOL.targets)
    stamp = _stamp(LEGACY_PHYSICS, 0.0, Terrain("rugged", seed=0), protocol, robot)
    assert stamp == "a12c603aa9e03af5"
    changes = ({"ccd_tolerance": 1e-4}, {"ccd_iterations": 10}, {"nativeccd": False}, {"latency_ticks": 1},
               {"merged_collision_boxes": True}, {"exclude_unreachable_pairs": True})  # fmt: skip
    for change in changes:
        changed = dataclasses.replace(LEGACY_PHYSICS, **change)
        assert _stamp(changed, 0.0, Terrain("rugged", seed=0), protocol, robot) != stamp


@pytest.mark.parametrize("rows", ["0", "3-1", "x", "99"])
def test_bad_rows_are_refused_in_one_line(tmp_path, capsys, rows):
    cache = tmp_path / "fidelity.jsonl"
    with pytest.raises(SystemExit) as stop:
        code = bench_main(["--fidelity", "--quick", "--cache", str(cache), "--rows", rows])
        raise SystemExit(code)
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--rows" in err[0]
    assert not cache.exists()
