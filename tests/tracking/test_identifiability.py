"""The identifiability study's command: fits on the first runs of each robot, verdicts kept per fit, resumable."""

from __future__ import annotations

import json

from tracking.twin import identifiability


def test_the_study_fits_each_run_count_and_resumes_without_refitting(tmp_path, capsys):
    out = tmp_path / "study"
    argv = ["--out", str(out), "--no-video", "--seeds", "5", "--runs", "2", "3", "--robots", "spider",
            "--duration", "3", "--budget", "4", "--bootstrap", "0", "--workers", "1"]  # fmt: skip
    assert identifiability.main(argv) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert [(r["seed"], r["runs"]) for r in summary["results"]] == [(5, 2), (5, 3)]
    first = summary["results"][0]["parameters"]
    assert set(first) == set(identifiability.FITTED)
    for name, verdict in first.items():
        assert isinstance(verdict["identified"], bool) and isinstance(verdict["within_tolerance"], bool)
        assert verdict["hidden"] == getattr(identifiability.HIDDEN, name)
    # the first 2 and 3 runs of the same recording; a fit's result is read back, not refitted
    runs2 = sorted(p.name for p in (out / "seed5" / "runs2" / "spider" / "flat").iterdir())
    assert runs2 == ["run01", "run02"]
    assert (out / "seed5" / "runs2" / "spider" / "flat" / "run01" / "trajectory.csv").read_text() == (
        out / "seed5" / "runs" / "spider" / "flat" / "run01" / "trajectory.csv"
    ).read_text()
    stamp = (out / "seed5" / "result-runs3.json").stat().st_mtime_ns
    assert identifiability.main(argv) == 0
    assert (out / "seed5" / "result-runs3.json").stat().st_mtime_ns == stamp
    assert capsys.readouterr().out.splitlines()[0] == printed.splitlines()[0]
    assert "identified" in printed.splitlines()[0] and "WRONG" in printed.splitlines()[0]
