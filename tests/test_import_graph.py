"""The package graph has no cycle: each package imports only the packages below it.

Every import counts, lazy ones inside functions and ``TYPE_CHECKING`` blocks included, parsed
with ``ast`` (nothing is imported to check). The picture is in README.md ("Architecture") and
docs/architecture.md says why each edge exists.
"""

from __future__ import annotations

import ast
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: What each package may import (besides itself, the standard library and third-party packages).
ALLOWED: dict[str, set[str]] = {
    "shared_cpg": set(),  # standard library only (tests/shared_cpg/test_stdlib_only.py)
    "mcap_log": set(),
    "sim": {"shared_cpg"},
    "firmware_pi": {"shared_cpg", "mcap_log", "sim"},  # sim: only the SIL bridge, below
    "tracking": {"shared_cpg", "mcap_log", "sim"},  # sim: only the twin, below
    "calibration": {"tracking", "firmware_pi"},  # the documented commands, nothing else
}
#: Edges only one place of a package may make (a file, or a folder ending in "/").
BRIDGES = {
    ("firmware_pi", "sim"): "firmware_pi/plant_sim.py",  # --plant sim: software in the loop
    ("tracking", "sim"): "tracking/twin/",  # the digital twin simulates the runs it renders
}
PACKAGES = set(ALLOWED)


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path, root: Path = ROOT) -> set[str]:
    """Absolute names of every module ``path`` imports, wherever the import statement is."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = _module_name(path, root).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                names.add(node.module or "")
            else:
                base = package[: len(package) - (node.level - 1)]
                assert len(base) > 0, f"{path}: relative import climbs out of its package"
                names.add(".".join(base + ([node.module] if node.module else [])))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None)) in (
            "import_module",
            "__import__",
        ):
            arg = node.args[0] if node.args else None
            assert isinstance(arg, ast.Constant), f"{path}:{node.lineno}: dynamic import of a computed name"
            names.add(arg.value)
    return names


def package_edges(root: Path = ROOT) -> dict[tuple[str, str], set[str]]:
    """(importer, imported) package pairs, each with the files that make the edge."""
    edges: dict[tuple[str, str], set[str]] = {}
    for package in sorted(PACKAGES):
        for path in sorted((root / package).rglob("*.py")):
            for name in imported_modules(path, root):
                target = name.split(".")[0]
                if target in PACKAGES and target != package:
                    edges.setdefault((package, target), set()).add(str(path.relative_to(root)))
    return edges


def _within(path: str, place: str) -> bool:
    return path.startswith(place) if place.endswith("/") else path == place


def test_every_package_is_listed():
    found = {p.parent.name for p in ROOT.glob("*/__init__.py")} - {"tests"}
    assert found == PACKAGES


def test_no_upward_import():
    upward = {
        f"{a} -> {b}": sorted(files)
        for (a, b), files in package_edges().items()
        if b not in ALLOWED[a] or ((a, b) in BRIDGES and not all(_within(f, BRIDGES[(a, b)]) for f in files))
    }
    assert upward == {}


def test_the_allowed_graph_has_no_cycle_and_is_all_used():
    try:
        order = list(TopologicalSorter(ALLOWED).static_order())
    except CycleError as error:  # pragma: no cover - the assertion below names the cycle
        raise AssertionError(f"cycle in ALLOWED: {error.args[1]}") from None
    assert order[0] in ("shared_cpg", "mcap_log") and order[-1] == "calibration"
    declared = {(a, b) for a, targets in ALLOWED.items() for b in targets}
    assert declared == set(package_edges())  # the README's picture shows no edge that is not there


def test_the_parser_sees_lazy_relative_and_dynamic_imports(tmp_path):
    # The checker itself, on a copy-free fake tree: an import inside a function, a relative one
    # and an import_module call all count.
    (tmp_path / "sim" / "sub").mkdir(parents=True)
    (tmp_path / "sim" / "__init__.py").write_text("", encoding="utf-8")
    probe = tmp_path / "sim" / "sub" / "probe.py"
    probe.write_text(
        "def f():\n    from tracking import track\n    from ..terrain import Terrain\n"
        "    import importlib\n    importlib.import_module('calibration.camera')\n",
        encoding="utf-8",
    )
    assert imported_modules(probe, tmp_path) == {"tracking", "sim.terrain", "importlib", "calibration.camera"}
    assert set(package_edges(tmp_path)) == {("sim", "tracking"), ("sim", "calibration")}
