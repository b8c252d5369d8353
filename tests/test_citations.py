"""Every citation in the repository resolves inside it.

Code and docs cite the specification as "SPEC n" or "SPEC n.m" (sections of docs/spec.md) and
measurements as docs/field-notes.md. This test scans every tracked (or new, not ignored) .py,
.md, .toml and .cff file and fails on:

* a pointer outside the repository: the development workspace's shared folder, its spec, notes,
  style or helper files, absolute /work paths, the paper's source file;
* a "SPEC n" or "SPEC n.m" whose section docs/spec.md does not have;
* a relative Markdown link to a file that does not exist or lies outside the repository.

It also checks that LICENSE and CITATION.cff agree with pyproject's license. Standard library only.
"""

from __future__ import annotations

import os
import re
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "docs" / "spec.md"
SUFFIXES = (".py", ".md", ".toml", ".cff")
SKIP_DIRS = {".git", ".venv", "build", "dist", "__pycache__", ".pytest_cache", ".ruff_cache", ".hypothesis"}
SELF = Path(__file__).resolve()

#: Pointers to files that live outside the repository (a user of the repository cannot follow them).
OUTSIDE = [
    (re.compile(r"(?<![\w-])shared/"), "a path into a shared folder outside the repository"),
    (re.compile(r"\b(?:SPEC|NOTES|STYLE|HELPERS)\.md\b"), "a file outside the repository (use docs/spec.md)"),
    (re.compile(r"\bNOTES\b"), "the outside notes (cite docs/field-notes.md)"),
    (re.compile(r"/work/"), "an absolute path of the development machine"),
    (re.compile(r"\bpaper/000_"), "the paper's source file outside the repository (cite CITATION.cff)"),
]
#: "SPEC 3", "SPEC 3.2", "SPEC 7-8", "SPEC 7 and 8", "SPEC 1, 2".
CITATION = re.compile(r"\bSPEC\s+(\d+(?:\.\d+)?(?:\s*(?:-|–|,|and|or)\s*\d+(?:\.\d+)?)*)")
NUMBER = re.compile(r"\d+(?:\.\d+)?")
HEADING = re.compile(r"^#{2,4}\s+(\d+(?:\.\d+)?)\.?\s", re.MULTILINE)
LINK = re.compile(r"\]\(([^)\s]+)\)")


def repository_files() -> list[Path]:
    """Tracked and new (not ignored) files with the scanned suffixes; a plain walk without git."""
    try:
        listed = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
            cwd=ROOT,
            capture_output=True,
            check=True,
        ).stdout.decode()
        paths = [ROOT / p for p in listed.split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        paths = []
        for folder, dirs, files in os.walk(ROOT):
            dirs[:] = [d for d in dirs if d not in SKIP_DIRS and not d.endswith(".egg-info")]
            paths += [Path(folder) / f for f in files]
    return sorted(p for p in paths if p.suffix in SUFFIXES and p.is_file())


def spec_sections(text: str) -> set[str]:
    """Section numbers of docs/spec.md: "3" for "## 3. Brain", "3.2" for "### 3.2 Integration"."""
    return set(HEADING.findall(text))


def outside_pointers(text: str) -> list[tuple[int, str, str]]:
    """(line, matched text, why) for every pointer outside the repository."""
    found = []
    for number, line in enumerate(text.splitlines(), start=1):
        for pattern, why in OUTSIDE:
            for m in pattern.finditer(line):
                found.append((number, m.group(0), why))
    return found


def unresolved_citations(text: str, sections: set[str]) -> list[tuple[int, str]]:
    """(line, number) for every SPEC citation naming a section spec.md lacks."""
    missing = []
    for number, line in enumerate(text.splitlines(), start=1):
        for m in CITATION.finditer(line):
            missing += [(number, n) for n in NUMBER.findall(m.group(1)) if n not in sections]
    return missing


def broken_links(path: Path, text: str) -> list[tuple[int, str]]:
    """(line, target) for relative Markdown links to missing files or files outside the repository."""
    broken = []
    for number, line in enumerate(text.splitlines(), start=1):
        for m in LINK.finditer(line):
            target = m.group(1).split("#", 1)[0]
            if not target or re.match(r"[a-zA-Z][a-zA-Z0-9+.-]*:", target):
                continue  # an anchor on the same page, or a URL
            resolved = (path.parent / target).resolve()
            if not resolved.is_relative_to(ROOT) or not resolved.exists():
                broken.append((number, m.group(1)))
    return broken


def test_the_scan_sees_the_repository():
    files = {p.relative_to(ROOT).as_posix() for p in repository_files()}
    assert {"pyproject.toml", "docs/spec.md", "CITATION.cff", "tests/test_citations.py"} <= files
    assert any(f.startswith("shared_cpg/") for f in files)


def test_spec_has_numbered_sections():
    sections = spec_sections(SPEC.read_text(encoding="utf-8"))
    assert {str(n) for n in range(1, 11)} <= sections
    assert "3.2" in sections


def test_nothing_points_outside_the_repository():
    problems = []
    for path in repository_files():
        if path == SELF:
            continue  # its patterns name the outside files
        text = path.read_text(encoding="utf-8")
        rel = path.relative_to(ROOT).as_posix()
        problems += [f"{rel}:{line}: {hit!r} is {why}" for line, hit, why in outside_pointers(text)]
        if path.suffix == ".md":
            problems += [f"{rel}:{line}: link {t!r} does not resolve inside the repository" for line, t in
                         broken_links(path, text)]  # fmt: skip
    assert not problems, "\n".join(problems)


def test_every_spec_citation_has_its_section():
    sections = spec_sections(SPEC.read_text(encoding="utf-8"))
    problems = []
    for path in repository_files():
        if path == SELF:
            continue  # its parser examples cite missing sections on purpose
        text = path.read_text(encoding="utf-8")
        rel = path.relative_to(ROOT).as_posix()
        problems += [f"{rel}:{line}: SPEC {n}: docs/spec.md has no section {n}" for line, n in
                     unresolved_citations(text, sections)]  # fmt: skip
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize(
    ("text", "missing"),
    [
        ("see SPEC 3 and SPEC 3.2", []),
        ("SPEC 7-8: 50 + 25", []),
        ("SPEC 14 says", ["14"]),
        ("SPEC 3.9 says", ["3.9"]),
        ("SPEC 9 and 12", ["12"]),
        ("SPEC 5's worked example", []),
    ],
)
def test_citation_parser(text, missing):
    assert [n for _, n in unresolved_citations(text, {"3", "3.2", "5", "7", "8", "9"})] == missing


@pytest.mark.parametrize(
    ("text", "hits"),
    [
        ("from shared_cpg.body import Body", 0),
        ("see ../shared/SPEC.md", 2),
        ("(NOTES, overhead camera)", 1),
        ("docs/field-notes.md", 0),
        ("/work/main/.venv/bin/python", 1),
    ],
)
def test_outside_patterns(text, hits):
    assert len(outside_pointers(text)) == hits


def test_license_and_citation_agree_with_pyproject():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert project["license"] == "MIT"
    assert (ROOT / "LICENSE").read_text(encoding="utf-8").startswith("MIT License")
    cff = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    assert re.search(r"^cff-version: 1\.2\.0$", cff, re.MULTILINE)
    assert re.search(r"^license: MIT$", cff, re.MULTILINE)
    assert re.search(rf"^version: {re.escape(project['version'])}$", cff, re.MULTILINE)
    assert "preferred-citation:" in cff
