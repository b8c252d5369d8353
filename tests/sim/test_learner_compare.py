"""``python -m sim.studies.learner_compare``: same bodies, starts and seeds for every learner; resumable."""

from __future__ import annotations

import json

from sim.studies.learner_compare import main


def test_learners_share_bodies_and_starts_and_a_rerun_skips_what_is_done(tmp_path, capsys):
    args = ["--preset", "micro", "--bodies", "2", "--seeds", "1", "--terrains", "flat", "--learners", "revde,random",
            "--out", str(tmp_path)]  # fmt: skip
    assert main(args) == 0
    rows = [json.loads(line) for line in (tmp_path / "results.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and {r["learner"] for r in rows} == {"revde", "random"}
    for body in {r["body"] for r in rows}:
        mine = [r for r in rows if r["body"] == body]
        assert len({r["before"] for r in mine}) == 1  # the same inherited vector scored first
        assert all(r["hinges"] >= 3 and r["evaluations"] == 12 for r in mine)
        assert all(r["after"] >= r["before"] for r in mine)
    assert main(args) == 0
    assert len((tmp_path / "results.jsonl").read_text().splitlines()) == 4  # nothing run twice
    assert "revde vs random" in (tmp_path / "learners.md").read_text()
    capsys.readouterr()
    assert main([*args[:-2], "--out", str(tmp_path), "--min-hinges", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "setup.json" in err[0]
