"""The offline HTML page and the record of what was run."""

from __future__ import annotations

import html
import json
import platform
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sim.report.common import Section, csv_value, write_csv
from sim.report.loading import Experiment


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in ("lamarck-robots", "numpy", "scipy", "matplotlib", "mujoco", "apted"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    return out


def what_was_run(experiments: Sequence[Experiment], out: Path) -> Section:
    """What was run: databases, runs, seeds, budget, configuration, versions."""
    rows, blocks = [], []
    for e in experiments:
        births = len(e.robots)
        evaluations = sum(int(r.get("evaluations", 0)) for r in e.robots) + sum(
            int(r.get("evaluations", 0)) for r in e.reevaluations
        )
        seeds = sorted({int(r["seed"]) for r in e.runs})
        finished = sum(1 for r in e.runs if r.get("finished"))
        generations = max((r["last_generation"] for r in e.runs), default=-1) + 1
        recorded_command = e.metadata.get("command")
        argv = recorded_command.get("argv") if isinstance(recorded_command, dict) else None
        command = "python -m sim.evolve " + " ".join(str(a) for a in argv[1:]) if argv else "not recorded"
        recorded_versions = e.metadata.get("versions")
        toolkit = (
            recorded_versions.get("git", "not recorded") if isinstance(recorded_versions, dict) else "not recorded"
        )
        rows.append(
            (str(e.path), e.env, e.system, len(e.runs), finished, generations, births, len(e.reevaluations), evaluations,
             " ".join(map(str, seeds)), toolkit, command)
        )  # fmt: skip
        configs = {json.dumps(r["config"], sort_keys=True) for r in e.runs}
        config_text = "\n".join(json.dumps(json.loads(c), indent=2, sort_keys=True) for c in sorted(configs))
        blocks.append(
            f"<details><summary>{html.escape(e.path.name)}: configuration and metadata</summary>"
            f"<pre>{html.escape(config_text)}</pre><pre>{html.escape(json.dumps(e.metadata, indent=2, sort_keys=True, default=str))}</pre></details>"
        )
    header = [
        "database", "env", "system", "runs", "finished", "generations", "robots born", "re-evaluations", "evaluations",
        "seeds", "git version", "command",
    ]  # fmt: skip
    write_csv(out / "experiments.csv", header, rows)
    versions = _versions()
    (out / "report_info.json").write_text(
        json.dumps(
            {"command": sys.argv, "created_utc": datetime.now(UTC).isoformat(timespec="seconds"), "versions": versions},
            indent=2,
        )
        + "\n",
        encoding="utf-8",
    )
    text = (
        "Each database's runs, seeds and budget (evaluations = simulations run for learning at birth "
        "and at re-evaluations). The configuration of every run and the metadata the evolution "
        "stored (versions, host, command) follow; the same seed and configuration reproduce a run "
        "exactly. Report made with: " + ", ".join(f"{k} {v}" for k, v in versions.items()) + "."
    )
    return Section(
        "What was run", text, [], ["experiments.csv", "report_info.json"], [html_table(header, rows)] + blocks
    )


def html_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(csv_value(v)))}</td>" for v in row) + "</tr>" for row in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_CSS = """
body { font-family: sans-serif; max-width: 1250px; margin: 2em auto; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; margin-top: 2em; }
img { max-width: 100%; border: 1px solid #eee; margin: 0.5em 0; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.8em 0; }
td, th { border: 1px solid #ccc; padding: 3px 7px; text-align: left; }
th { background: #f3f3f3; } pre { background: #f7f7f7; padding: 0.6em; overflow-x: auto; font-size: 0.8em; }
.csv { font-size: 0.85em; color: #555; }
"""


def write_html(sections: Sequence[Section], out: Path, *, title: str, intro: str) -> Path:
    """Write ``report.html`` (relative links to the PNG and CSV files beside it)."""
    parts = [
        f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
    ]
    parts.append(f"<h1>{html.escape(title)}</h1><p>{html.escape(intro)}</p><ul>")
    parts += [f"<li><a href='#s{i}'>{html.escape(s.title)}</a></li>" for i, s in enumerate(sections)]
    parts.append("</ul>")
    for i, s in enumerate(sections):
        parts.append(f"<h2 id='s{i}'>{html.escape(s.title)}</h2><p>{html.escape(s.text)}</p>")
        parts += [f"<img src='{html.escape(f)}' alt='{html.escape(s.title)}'>" for f in s.figures]
        parts += s.tables
        if s.csvs:
            parts.append(
                "<p class='csv'>Data: "
                + ", ".join(f"<a href='{html.escape(c)}'>{html.escape(c)}</a>" for c in s.csvs)
                + "</p>"
            )
    parts.append("</body></html>\n")
    path = out / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
