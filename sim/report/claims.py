"""The report's section on the paper's claims: :mod:`sim.report.reproduction` on the loaded experiments."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from sim.report import reproduction
from sim.report.common import Section
from sim.report.loading import Experiment


def paper_claims(experiments: Sequence[Experiment], out: Path) -> Section:
    """Every claim of the paper's results section tested per environment, with its figures and
    tables (written into ``out/reproduction``)."""
    title, text, figures, csvs, tables = reproduction.report_section(experiments, out / "reproduction")
    return Section(title, text, [f"reproduction/{f}" for f in figures], [f"reproduction/{c}" for c in csvs], tables)
