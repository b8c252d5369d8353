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


def imported_modules(path: Path, root: Path = ROOT, *, submodules: set[str] = frozenset()) -> set[str]:
    """Absolute names of every module ``path`` imports, wherever the import statement is;
    ``from P import name`` counts as ``P.name`` where that is one of ``submodules``."""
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
                module = node.module or ""
            else:
                base = package[: len(package) - (node.level - 1)]
                assert len(base) > 0, f"{path}: relative import climbs out of its package"
                module = ".".join(base + ([node.module] if node.module else []))
            subs = {f"{module}.{a.name}" for a in node.names} & submodules
            names |= subs if len(subs) == len(node.names) else subs | {module}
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


#: sim's rooms (sub-packages; "commands": the modules at sim's top level, the documented
#: ``python -m sim.*`` entry points) and what each may import inside sim. sim/__init__.py says
#: what each room is for.
SIM_ALLOWED: dict[str, set[str]] = {
    "physics": set(),
    "genome": set(),
    "learning": set(),
    "reality": {"physics"},
    "evolution": {"physics", "genome", "learning"},
    "report": {"physics", "genome", "evolution"},
    "studies": {"physics", "genome", "learning", "reality", "evolution", "report", "commands"},
    "commands": {"physics", "learning", "reality", "evolution", "report", "commands"},
}


def _room(path: Path) -> str:
    parts = path.relative_to(ROOT / "sim").parts
    return parts[0] if len(parts) > 1 else "commands"


def sim_room_edges() -> dict[tuple[str, str], set[str]]:
    edges: dict[tuple[str, str], set[str]] = {}
    for path in sorted((ROOT / "sim").rglob("*.py")):
        if path == ROOT / "sim" / "__init__.py":
            continue
        source = _room(path)
        for name in imported_modules(path):
            parts = name.split(".")
            if parts[0] != "sim" or len(parts) < 2:
                continue
            target = parts[1] if parts[1] in SIM_ALLOWED and parts[1] != "commands" else "commands"
            if target != source or source == "commands":
                if (source, target) != ("commands", "commands") or parts[1] not in SIM_ALLOWED:
                    edges.setdefault((source, target), set()).add(str(path.relative_to(ROOT)))
    return edges


def test_every_room_of_sim_imports_only_the_rooms_below_it():
    assert {p.parent.name for p in (ROOT / "sim").glob("*/__init__.py")} == set(SIM_ALLOWED) - {"commands"}
    upward = {f"{a} -> {b}": sorted(f) for (a, b), f in sim_room_edges().items() if b not in SIM_ALLOWED[a]}
    assert upward == {}
    rooms = {a: targets - {a} for a, targets in SIM_ALLOWED.items()}
    list(TopologicalSorter(rooms).static_order())  # no cycle among the rooms
    assert not any(b == "studies" for _, b in sim_room_edges())  # nothing in the library uses a study


def test_no_module_of_sim_imports_itself_in_a_circle():
    paths = {_module_name(p, ROOT): p for p in sorted((ROOT / "sim").rglob("*.py"))}
    modules = set(paths)
    graph = {
        name: {n if n in modules else n.rsplit(".", 1)[0] for n in imported_modules(path, submodules=modules)}
        & modules - {name, "sim"}
        for name, path in paths.items()
    }
    try:
        list(TopologicalSorter(graph).static_order())
    except CycleError as error:
        raise AssertionError(f"an import circle: {' -> '.join(error.args[1])}") from None
