"""``python -m tracking.twin.identifiability``: how often the fit's "identified" and its intervals
are right, at 3, 5 and 10 runs a robot, over fresh realities.

    python -m tracking.twin.identifiability --out data/identifiability            # the declared study
    python -m tracking.twin.identifiability --out /tmp/id --no-video --seeds 1    # a quick look

For each seed, the reality benchmark's hidden physics (:data:`tracking.twin.reality_runs.HIDDEN`,
every run varied as there) produces the largest number of runs asked for per example robot:
filmed by the twin and tracked from the first motion (or, ``--no-video``, written straight from
the simulation). The fit (:func:`tracking.twin.reality_bench.validate`, the benchmark's
settings) then sees the first 3, the first 5 and all 10 runs of each robot. Per fit and
parameter it records whether the fit called it identified, whether the fitted value is within
the benchmark's tolerance of the hidden one (:data:`TOLERANCES`), and whether the 95 % interval
covers the hidden value. The summary counts, per number of runs and parameter:

* *identified and right*: identified, within the tolerance and the interval covers the truth;
* *identified and wrong*: identified, but outside the tolerance or the interval misses (the
  verdict a lab must never get);
* *not identified, but within*: a value the tool was too careful about;
* the interval's coverage over every fit that gave a finite interval.

"Identified" here is the runs' own verdict (:func:`sim.reality.fit_report.bounded`): the study
measures it, and its result is the reason ``sim.calibrate`` itself calls nothing identified with
fewer than :data:`sim.reality.intervals.MIN_RUNS_IDENTIFIED` runs of some robot.

Resumable: each seed's runs and each fit's evaluations and result are kept in ``--out``; a fit
whose ``result-runsR.json`` exists is not repeated. The protocol and its results:
docs/records/2026-12-24-identifiability.md.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path
from typing import Any

from shared_cpg import load_robot
from shared_cpg.cli import OneLineParser, integer, number, output_folder, workers
from shared_cpg.files import write_json_atomic
from shared_cpg.protocol import PHYSICAL_PROTOCOL
from sim.physics.robot_physics import FITTED
from tracking.twin.reality_runs import HIDDEN, ROBOTS, TOLERANCES, record_runs, robot_file, simulate_runs

#: The declared study (docs/records/2026-12-24-identifiability.md): fresh seeds, run counts.
SEEDS = (11, 12, 13)
RUN_COUNTS = (3, 5, 10)


def _parser() -> OneLineParser:
    parser = OneLineParser(prog="python -m tracking.twin.identifiability", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=output_folder, required=True, help="folder of the study (resumable)")
    parser.add_argument("--seeds", type=integer(0, 2**31 - 1), nargs="+", default=list(SEEDS),
                        help=f"the realities (default {' '.join(map(str, SEEDS))})")  # fmt: skip
    parser.add_argument("--runs", type=integer(2, 100), nargs="+", default=list(RUN_COUNTS),
                        help=f"runs a robot each fit sees (default {' '.join(map(str, RUN_COUNTS))})")  # fmt: skip
    parser.add_argument("--no-video", action="store_true", help="runs straight from the simulation (--align none)")
    parser.add_argument(
        "--robots", nargs="+", choices=ROBOTS, default=list(ROBOTS), help="example robots (default all)"
    )
    parser.add_argument("--duration", type=number(1.0, 600.0), default=PHYSICAL_PROTOCOL.duration_s,
                        help=f"seconds a run (default {PHYSICAL_PROTOCOL.duration_s:g})")  # fmt: skip
    parser.add_argument("--budget", type=integer(1, 100000), default=240, help="the fit's budget (default 240)")
    parser.add_argument("--bootstrap", type=integer(0, 1000), default=6, help="bootstrap refits (default 6)")
    parser.add_argument("--bootstrap-budget", type=integer(1, 100000), default=50, help="per refit (default 50)")
    parser.add_argument("--workers", type=workers(), default=2, help="processes (default 2)")
    return parser


def _subset(runs_dir: Path, target: Path, count: int, robot_ids: list[str]) -> None:
    """``target`` holds the first ``count`` runs of each robot in ``runs_dir`` (copied: small files)."""
    for robot_id in robot_ids:
        for k in range(count):
            name = f"run{k + 1:02d}"
            source, copy = runs_dir / robot_id / "flat" / name, target / robot_id / "flat" / name
            if not (copy / "fitness.json").exists():
                shutil.rmtree(copy, ignore_errors=True)
                shutil.copytree(source, copy)


def verdicts(v) -> dict[str, dict[str, Any]]:
    """Per fitted parameter of a :class:`tracking.twin.reality_bench.Validation`: what the fit said
    and whether it was right."""
    from sim.reality.fit_report import bounded
    from sim.reality.intervals import interval_share

    c, out = v.calibration, {}
    for name in c.names:
        true, got = getattr(HIDDEN, name), getattr(c.fitted, name)
        lo, hi = (c.interval or {}).get(name, (math.nan, math.nan))
        if name == "control_latency_ticks":
            within = covers = got == true
            finite = True
        else:
            within = abs(got - true) <= TOLERANCES[name] * abs(true)
            finite = math.isfinite(lo) and math.isfinite(hi) and lo > 0
            covers = bool(finite and lo <= true <= hi)
        out[name] = {
            "identified": bool(bounded(c)[name]),
            "fitted": got,
            "hidden": true,
            "within_tolerance": bool(within),
            "interval": [lo, hi] if name != "control_latency_ticks" and finite else None,
            "interval_share": interval_share(name, lo, hi) if name != "control_latency_ticks" and finite else None,
            "covers": bool(covers) if finite else None,
            "note": c.notes.get(name, ""),
        }
    return out


def _fit_one(args, robots, seed_dir: Path, count: int, executor) -> dict:
    """Fit the first ``count`` runs a robot of one seed (or read the result kept from before)."""
    from tracking.twin.reality_bench import validate

    result = seed_dir / f"result-runs{count}.json"
    if result.exists():
        return json.loads(result.read_text(encoding="utf-8"))
    subset = seed_dir / f"runs{count}"
    _subset(seed_dir / "runs", subset, count, [r.id for r in robots])
    v = validate(
        robots, subset, budget=args.budget, bootstrap=args.bootstrap, bootstrap_budget=args.bootstrap_budget,
        executor=executor, align="none" if args.no_video else "motion", quiet=True,
        store=seed_dir / f"evaluations-runs{count}.jsonl",
    )  # fmt: skip
    doc = {"runs": count, "parameters": verdicts(v), "evaluations": v.calibration.evaluations}
    write_json_atomic(result, doc)
    return doc


def summary(results: list[dict]) -> list[str]:
    """The table of the study: per run count and parameter, how often the verdicts were right."""
    lines = [
        f"{'runs':>4}  {'parameter':<22}{'fits':>5}{'identified':>11}{'right':>7}{'WRONG':>7}"
        f"{'careful':>9}{'interval covers':>17}"
    ]
    for count in sorted({r["runs"] for r in results}):
        mine = [r for r in results if r["runs"] == count]
        for name in FITTED:
            rows = [r["parameters"][name] for r in mine if name in r["parameters"]]
            ident = [p for p in rows if p["identified"]]
            right = sum(p["within_tolerance"] and p["covers"] is not False for p in ident)
            careful = sum(p["within_tolerance"] for p in rows if not p["identified"])
            finite = [p for p in rows if p["covers"] is not None]
            covers = f"{sum(p['covers'] for p in finite)}/{len(finite)}"
            lines.append(
                f"{count:>4}  {name:<22}{len(rows):>5}{len(ident):>11}{right:>7}{len(ident) - right:>7}"
                f"{careful:>9}{covers:>17}"
            )
    return lines


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from sim.physics.parallel import process_pool

    robots = [load_robot(robot_file(n)) for n in args.robots]
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    with process_pool(args.workers) as pool:
        executor = pool if args.workers > 1 else None
        for seed in args.seeds:
            seed_dir = args.out / f"seed{seed}"
            most = max(args.runs)
            if args.no_video:
                simulate_runs(robots, seed_dir / "runs", runs=most, seed=seed, duration_s=args.duration)
            else:
                say = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
                record_runs(robots, seed_dir / "runs", runs=most, fps=15.0, seed=seed, executor=executor, progress=say,
                            duration_s=args.duration)  # fmt: skip
            for count in sorted(args.runs):
                print(f"tracking.twin.identifiability: seed {seed}, {count} runs a robot", file=sys.stderr, flush=True)
                results.append({"seed": seed, **_fit_one(args, robots, seed_dir, count, executor)})
    lines = summary(results)
    write_json_atomic(args.out / "summary.json", {"results": results, "table": lines})
    print("\n".join(lines))
    print(f"tracking.twin.identifiability: results in {args.out} (summary.json)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
