#!/usr/bin/env python3
"""One entry point for a fresh machine: sets up ``.venv`` and runs the toolkit or its tests.

    python3 dev.py run [ARGS...]    # install the simulator and run ``python -m sim.evolve ARGS``
    python3 dev.py test [ARGS...]   # install everything and run the whole test suite (pytest ARGS)
    python3 dev.py lint             # ruff check and ruff format --check, as CI runs them
    python3 dev.py replay [ARGS...] # the replay tests (marker ``replay``) under other BLAS/NumPy
                                    # kernels than this machine's (docs/reliability.md)
    python3 dev.py mutate [MODULE...] [--recheck] [--report]
                                    # mutation testing of the scientific core (docs/testing.md);
                                    # verdicts are kept in tests/mutation_results/ (committed)

Needs only Python 3.11+. The virtual environment is made once and reused; it is refreshed when
``pyproject.toml`` changes. One file on purpose (over 600 lines: the environment and the mutation
runner): it runs on a bare Python before any environment exists, so it imports nothing of ours
at its top; ``replay`` lives in ``tests/numerics.py``.
"""

from __future__ import annotations

import ast
import hashlib
import itertools
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import venv
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
EXTRAS = {"run": "sim", "test": "all", "lint": "all", "mutate": "all", "replay": "all"}
EQUIVALENTS = ROOT / "tests" / "mutation_equivalents.toml"
#: Exact versions of the libraries that decide simulated numbers (MuJoCo, NumPy, ...), used at install.
CONSTRAINTS = ROOT / "constraints.txt"
MUTANTS = ROOT / "mutants"
#: The committed record of every tested mutant's verdict, one file per module (MODULE.json).
RESULTS = ROOT / "tests" / "mutation_results"
#: Seconds between two copies of mutmut's verdicts into the record while mutmut runs.
SYNC_EVERY_S = 15.0
#: mutmut's exit codes of a mutant's test run (mutmut.stats.status_by_exit_code), grouped:
#: a test failed (1, 3), timed out or crashed; the tests passed (0); no test calls it (5, 33);
#: not run yet or interrupted (None, 2). Any other code is "suspicious" and not counted as killed.
KILLED_CODES = {1, 3, 24, -24, 36, 152, 255, -11, -9, 37}
SURVIVED_CODES = {0}
UNTESTED_CODES = {5, 33}
PENDING_CODES = {None, 2}


def mutant_status(code: int | None) -> str:
    if code in KILLED_CODES:
        return "killed"
    if code in SURVIVED_CODES:
        return "survived"
    if code in UNTESTED_CODES:
        return "no tests"
    if code in PENDING_CODES:
        return "pending"
    return "suspicious"


def python_in_venv() -> Path:
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def ensure_environment(extras: str) -> Path:
    if sys.version_info < (3, 11):  # noqa: UP036 - dev.py may be started by an older python3
        sys.exit(f"dev.py: Python 3.11 or newer is needed, this is {sys.version.split()[0]}")
    python = python_in_venv()
    if not python.exists():
        print(f"dev.py: creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    digest = hashlib.sha256(
        b"".join((ROOT / f).read_bytes() for f in ("pyproject.toml", CONSTRAINTS.name))
    ).hexdigest()[:16]
    stamp = VENV / f".installed-{extras}-{digest}"
    covered = stamp.exists() or (VENV / f".installed-all-{digest}").exists()  # [all] includes every extra
    if not covered:
        print(f"dev.py: installing the toolkit with extras [{extras}] (first run only)", flush=True)
        log = VENV / "install.log"
        pip = [str(python), "-m", "pip", "--disable-pip-version-check", "-q"]
        with log.open("w") as out:
            for step in (
                ["install", "--upgrade", "pip"],
                ["install", "-c", str(CONSTRAINTS), "-e", f"{ROOT}[{extras}]"],
            ):
                if subprocess.run(pip + step, stdout=out, stderr=subprocess.STDOUT).returncode != 0:
                    tail = log.read_text(errors="replace").splitlines()[-20:]
                    print("\n".join(tail), file=sys.stderr)
                    sys.exit(f"dev.py: 'pip {' '.join(step)}' failed; the full log is {log}")
        stamp.touch()
    return python


def mutation_modules() -> dict[str, list[str]]:
    """Module name -> the files of ``[tool.mutmut] only_mutate`` it covers (a package's files
    under one name: ``sim/evolution/*`` is ``sim.evolution``)."""
    import tomllib

    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]["only_mutate"]
    modules: dict[str, list[str]] = {}
    for pattern in patterns:
        name = pattern.removesuffix(".py").removesuffix("/*").replace("/", ".")
        files = sorted(str(p.relative_to(ROOT)) for p in ROOT.glob(pattern) if p.suffix == ".py")
        modules[name] = files
    return modules


def mutation_tests() -> dict[str, list[str]]:
    """Module name -> the test files (and pytest options) its mutants run against
    (``[tool.dev-mutate.tests]`` in pyproject.toml)."""
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["dev-mutate"]["tests"]


def mutant_results(name: str, files: list[str]) -> dict[str, int | None]:
    """Every mutant of module ``name`` (its ``files``) with its exit code (None: not run yet),
    from mutants/NAME/*.meta."""
    results: dict[str, int | None] = {}
    for f in files:
        meta = MUTANTS / name / (f + ".meta")
        if meta.exists():
            results.update(json.loads(meta.read_text())["exit_code_by_key"])
    return results


def equivalent_mutants() -> dict[str, str]:
    import tomllib

    if not EQUIVALENTS.exists():
        return {}
    return dict(tomllib.loads(EQUIVALENTS.read_text()).get("equivalent", {}))


# --- the committed record of verdicts -------------------------------------------------------------
# mutmut keeps its verdicts in mutants/MODULE/FILE.meta (git-ignored, lost with the machine): a
# verdict stands while its function's source hash (mutmut's ``hash_by_function_name``) is
# unchanged and mutmut has not seen the tests change. The record, tests/mutation_results/
# MODULE.json, keeps the same in git: per file, the function hashes and every mutant's exit code
# (null: not tested yet); per module, the context of the verdicts (mutmut's version and settings,
# the module's test selection, the hash of every test file it reads). A verdict is reused only
# where its function's hash and the whole context are unchanged.

#: Run by the virtual environment's Python, the interpreter mutmut hashes with: prints mutmut's
#: version and each function's hash, by mutmut's own code, in each file given.
PROBE = """
import importlib.metadata, json, sys
from mutmut.mutation.file_mutation import compute_function_hashes
print(json.dumps({"mutmut": importlib.metadata.version("mutmut"), "hashes": {
    f: compute_function_hashes(open(f, encoding="utf-8").read()) for f in sys.argv[1:]}}))
"""


def probe(python: Path, files: list[str]) -> dict:
    """mutmut's version and the current function hashes of ``files`` (paths relative to ROOT)."""
    out = subprocess.run([str(python), "-c", PROBE, *files], cwd=ROOT, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:12]


def selection_files(selection: list[str]) -> list[str]:
    """The test files a selection (``[tool.dev-mutate.tests]``) reads: those it names, the modules
    of ``tests`` they import (transitively) and every conftest.py above them, relative to ROOT."""
    named, args = [], iter(selection)
    for a in args:
        if a in ("-m", "-k"):
            next(args, None)
        elif not a.startswith("-"):
            named.append(a.split("::")[0])
    found: set[str] = set()
    while named:
        f = named.pop()
        if f in found or not (ROOT / f).is_file():
            continue
        found.add(f)
        for parent in Path(f).parents:
            if (ROOT / parent / "conftest.py").is_file():
                named.append((parent / "conftest.py").as_posix())
        for node in ast.walk(ast.parse((ROOT / f).read_text(encoding="utf-8"))):
            modules = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                modules = [node.module]
            for m in modules:
                if m == "tests" or m.startswith("tests."):
                    path = Path(*m.split("."))
                    named += [p.as_posix() for p in (path.with_suffix(".py"), path / "__init__.py")]
    return sorted(found)


def mutation_context(mutmut_version: str, selection: list[str]) -> dict:
    """What a module's verdicts depend on besides the source of each mutated function."""
    import tomllib

    settings = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]
    settings.pop("only_mutate", None)  # dev.py sets the files of each module itself
    return {
        "mutmut": mutmut_version,
        "mutmut_settings": _sha(json.dumps(settings, sort_keys=True).encode()),
        "selection": list(selection),
        "test_files": {f: _sha((ROOT / f).read_bytes()) for f in selection_files(selection)},
    }


def record_path(name: str) -> Path:
    return RESULTS / f"{name}.json"


def load_record(name: str) -> dict | None:
    try:
        return json.loads(record_path(name).read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def write_atomically(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` in one step: a reader (or a kill) never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(
        "w", encoding="utf-8", dir=path.parent, prefix=path.name, suffix=".tmp", delete=False
    ) as out:
        out.write(text)
    os.replace(out.name, path)


def valid_verdicts(record: dict | None, context: dict, hashes: dict[str, dict[str, str]]) -> dict[str, dict]:
    """Per file of the record, the verdicts still valid under ``context`` and the current function
    ``hashes`` (file -> function -> hash): those of functions whose hash is unchanged, none at all
    if the context changed."""
    if not record or record.get("context") != context:
        return {}
    valid = {}
    for f, entry in record.get("files", {}).items():
        same = {fn for fn, h in entry["functions"].items() if hashes.get(f, {}).get(fn) == h}
        verdicts = {k: v for k, v in entry["verdicts"].items() if v is not None and _function_of(k) in same}
        valid[f] = {"functions": {fn: entry["functions"][fn] for fn in same}, "verdicts": verdicts}
    return valid


def _function_of(mutant: str) -> str:
    """'sim.revde.x_tell__mutmut_5' -> 'x_tell' (the key of mutmut's hash_by_function_name)."""
    return mutant.partition("__mutmut_")[0].rpartition(".")[2]


def restore(name: str, files: list[str], context: dict, hashes: dict[str, dict[str, str]]) -> int:
    """Put the record's valid verdicts into mutmut's state of module ``name`` before it runs, and
    make every other verdict there pending; returns how many were restored. Without a state (a
    fresh checkout) a .meta file is written that mutmut reads when it makes the mutants: it keeps
    a verdict where the function's hash it computes is the recorded one."""
    valid = valid_verdicts(load_record(name), context, hashes)
    restored = 0
    for f in files:
        entry = valid.get(f, {"functions": {}, "verdicts": {}})
        meta_path = MUTANTS / name / (f + ".meta")
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (FileNotFoundError, json.JSONDecodeError):
            meta = None
        if meta is None:
            (MUTANTS / name / f).unlink(missing_ok=True)  # so that mutmut makes the mutants and reads this
            codes = entry["verdicts"]
            meta = {
                "exit_code_by_key": codes,
                "hash_by_function_name": entry["functions"],
                "type_check_error_by_key": {},
                "durations_by_key": {},
                "estimated_durations_by_key": {},
                "source_span_by_key": {},
                "removed_span_by_key": {},
            }
        else:
            current = meta["hash_by_function_name"]
            codes = {
                k: entry["verdicts"].get(k)
                if entry["functions"].get(_function_of(k)) == current.get(_function_of(k))
                else None
                for k in meta["exit_code_by_key"]
            }
            meta["exit_code_by_key"] = codes
        restored += sum(1 for v in codes.values() if v is not None)
        write_atomically(meta_path, json.dumps(meta))
    return restored


def source_hashes(files: list[str]) -> dict[str, str]:
    return {f: _sha((ROOT / f).read_bytes()) for f in files}


def sync_record(name: str, sources: dict[str, str], context: dict) -> bool:
    """Copy mutmut's verdicts of module ``name`` into its record (if they changed): ``sources``,
    the hash of each file as mutmut mutated it, and ``context``, what the verdicts depend on.
    Nothing is copied before mutmut has made the mutants of every file (a .meta file written by
    :func:`restore` for a fresh checkout holds only the verdicts restored). False when a state
    file could not be read (mutmut writes them in place: read again later)."""
    entries = {}
    for f, source in sources.items():
        copy, meta_path = MUTANTS / name / f, MUTANTS / name / (f + ".meta")
        if not copy.is_file() or not meta_path.is_file() or meta_path.stat().st_mtime < copy.stat().st_mtime:
            return True
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except json.JSONDecodeError:
            return False
        codes = {k: v if mutant_status(v) != "pending" else None for k, v in meta["exit_code_by_key"].items()}
        entries[f] = {
            "source": source,
            "functions": dict(meta["hash_by_function_name"]),
            "verdicts": codes,
        }
    text = (
        json.dumps({"module": name, "context": context, "files": entries}, indent=1, sort_keys=True, ensure_ascii=False)
        + "\n"
    )
    path = record_path(name)
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        write_atomically(path, text)
    return True


def recorded_results(
    name: str, files: list[str], context: dict, hashes: dict[str, dict[str, str]]
) -> tuple[dict[str, int | None], str]:
    """Every recorded mutant of module ``name`` with its exit code, a verdict no longer valid
    counted as pending (None), and a note saying why any were."""
    record = load_record(name)
    if record is None:
        return {}, ""
    valid = valid_verdicts(record, context, hashes)
    results: dict[str, int | None] = {}
    for f in files:
        entry = record["files"].get(f)
        if entry is None:
            continue
        kept = valid.get(f, {}).get("verdicts", {})
        results.update({k: kept.get(k) for k in entry["verdicts"]})
    note = ""
    if record.get("context") != context:
        old, new = record.get("context", {}), context
        what = [k for k in sorted(new) if old.get(k) != new[k]]
        if "test_files" in what:
            changed = sorted(
                f
                for f in old.get("test_files", {}).keys() | new["test_files"].keys()
                if old.get("test_files", {}).get(f) != new["test_files"].get(f)
            )
            what[what.index("test_files")] = "test files " + ", ".join(changed)
        note = f"{name}: the record was measured with other {'; '.join(what)}: every verdict is pending"
    else:
        stale = sorted(
            {
                fn
                for f in files
                if f in record["files"]
                for fn in record["files"][f]["functions"]
                if fn not in valid.get(f, {}).get("functions", {})
            }
        )
        if stale:
            note = f"{name}: changed since the record: {', '.join(stale)} (their verdicts are pending)"
        elif any(source_hashes([f])[f] != e["source"] for f, e in record["files"].items() if f in files):
            note = f"{name}: the file changed since the record (no mutated function did; new mutants are not counted)"
    return results, note


def mutate(python: Path, argv: list[str]) -> int:
    """Run mutmut over the named modules (default: all), resuming where a previous run stopped,
    then print the score of every module."""
    import argparse

    modules = mutation_modules()
    parser = argparse.ArgumentParser(prog="dev.py mutate", description="Mutation testing (docs/testing.md).")
    parser.add_argument("modules", nargs="*", metavar="MODULE", help=f"default: all of {', '.join(modules)}")
    parser.add_argument("--nice", type=int, default=15, help="niceness of the mutation run (default 15)")
    parser.add_argument("--children", type=int, default=2, help="mutants tested at once (default 2)")
    parser.add_argument("--report", action="store_true", help="only print the scores of what has run")
    parser.add_argument(
        "--recheck", action="store_true", help="test the surviving mutants again (after adding tests to kill them)"
    )
    parser.add_argument("--show", metavar="MUTANT", help="print the change MUTANT makes (of the one MODULE given)")
    args = parser.parse_args(argv)
    if args.show and len(args.modules) != 1:
        print("dev.py mutate: --show: expected exactly one MODULE (the mutant's)", file=sys.stderr)
        return 2
    unknown = [m for m in args.modules if m not in modules]
    if unknown:
        print(f"dev.py mutate: MODULE: expected one of {', '.join(modules)}, got {', '.join(unknown)}", file=sys.stderr)
        return 2
    chosen = args.modules or list(modules)
    tests = mutation_tests()
    missing = [m for m in chosen if m not in tests]
    if missing:
        print(
            f"dev.py mutate: pyproject.toml [tool.dev-mutate.tests]: no tests for {', '.join(missing)}", file=sys.stderr
        )
        return 2
    if args.show:
        return mutmut(python, chosen[0], modules, tests, ["show", args.show], nice=0)
    info = probe(python, [f for name in chosen for f in modules[name]])
    if args.report:
        return report(modules, tests, chosen, info)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        for name in chosen:
            run_module(python, name, modules, tests, info, children=args.children, nice=args.nice, recheck=args.recheck)
    except KeyboardInterrupt:
        print("dev.py mutate: stopped; every verdict so far is in tests/mutation_results/", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    return report(modules, tests, chosen, info)


class Terminated(KeyboardInterrupt):
    """dev.py got SIGTERM: stop mutmut as Ctrl-C would."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


def run_module(
    python: Path,
    name: str,
    modules: dict[str, list[str]],
    tests: dict[str, list[str]],
    info: dict,
    *,
    children: int,
    nice: int,
    recheck: bool,
) -> None:
    """Test the mutants of module ``name`` that have no valid verdict in its record (with
    ``recheck``, the survivors too), copying each verdict into the record as mutmut finds it."""
    files = modules[name]
    context = mutation_context(info["mutmut"], tests[name])
    where = record_path(name).relative_to(ROOT)
    recorded, note = recorded_results(name, files, context, info["hashes"])
    if not recheck and recorded and not note and all(v is not None for v in recorded.values()):
        print(f"dev.py mutate: {name}: all {len(recorded)} verdicts are in {where}", flush=True)
        return
    if note:
        print(f"dev.py mutate: {note}", flush=True)
    sources = source_hashes(files)
    restored = restore(name, files, context, info["hashes"])
    print(f"dev.py mutate: {name}: {restored} verdicts restored from {where}", flush=True)
    tried: set[str] = set()
    started = time.monotonic()
    for attempt in itertools.count():
        made = all((MUTANTS / name / f).is_file() for f in files)
        again = ("pending", "survived", "no tests") if recheck else ("pending",)
        pending = sorted(
            k for k, v in mutant_results(name, files).items() if mutant_status(v) in again and k not in tried
        )
        if (made and not pending) or (not made and attempt):
            break
        # Without names mutmut makes the mutants (keeping the restored verdicts) and tests every
        # one without a verdict; given names, it tests those (again).
        what = f"{len(pending)} mutants" if made else "every mutant without a verdict"
        print(f"dev.py mutate: {name}: testing {what}", flush=True)
        run = ["run", "--max-children", str(children), *(pending if made else [])]
        code = mutmut(
            python, name, modules, tests, run, nice=nice, progress=lambda: sync_record(name, sources, context)
        )
        if code != 0:
            raise SystemExit(f"dev.py mutate: mutmut stopped with exit code {code} on {name}")
        tried.update(pending if made else ())
    print(f"dev.py mutate: {name}: done in {time.monotonic() - started:.0f} s", flush=True)


#: Runs mutmut for one module: [tool.mutmut] in pyproject.toml, with the module's own mutants
#: directory, its files only and its tests (mutmut reads one configuration per project; its
#: ``Config`` is set here before the command runs). Arguments: one JSON list [module, files,
#: tests, mutmut arguments].
MUTMUT_DRIVER = """
import json, sys
from pathlib import Path
from mutmut import configuration
from mutmut.__main__ import cli
name, files, tests, argv = json.loads(sys.argv[1])
config = configuration.config()
config.mutants_dir = Path("mutants") / name
config.resolved_mutated_source_paths = [(Path.cwd() / config.mutants_dir / p).resolve() for p in config.source_paths]
config.log_file_path = str(config.mutants_dir / "mutmut-debug.log")
config.only_mutate = files
config.pytest_add_cli_args_test_selection = tests
cli.main(args=argv, prog_name="mutmut")
"""


def mutmut(
    python: Path,
    name: str,
    modules: dict[str, list[str]],
    tests: dict[str, list[str]],
    argv: list[str],
    *,
    nice: int,
    progress: Callable[[], object] | None = None,
) -> int:
    """Run ``mutmut ARGV`` on module ``name`` alone, against its own tests, in mutants/NAME, calling
    ``progress`` every SYNC_EVERY_S seconds while it runs and once when it ends. An interrupt
    (Ctrl-C, or SIGTERM to dev.py) stops mutmut the way Ctrl-C does, and ``progress`` still runs."""
    payload = json.dumps([name, modules[name], tests[name], argv])
    child = subprocess.Popen(
        [str(python), "-c", MUTMUT_DRIVER, payload], cwd=ROOT, preexec_fn=(lambda: os.nice(nice)) if nice else None
    )
    try:
        while True:
            try:
                return child.wait(timeout=SYNC_EVERY_S)
            except subprocess.TimeoutExpired:
                if progress:
                    progress()
    except KeyboardInterrupt as stop:
        if isinstance(stop, Terminated):  # Ctrl-C reaches mutmut by itself
            child.send_signal(signal.SIGINT)
        child.wait()
        raise
    finally:
        if progress:
            progress()


def _score_row(label: str, results: dict[str, int | None], equivalents: dict[str, str]) -> tuple[str, list]:
    """One line of the score table for mutmut exit codes ``results``, and the (status, mutant)
    pairs of the mutants left alive (neither killed, pending nor listed as equivalent)."""
    status = {k: mutant_status(v) for k, v in results.items()}
    killed = sum(1 for v in status.values() if v == "killed")
    pending = sum(1 for v in status.values() if v == "pending")
    equivalent = sum(1 for k, v in status.items() if k in equivalents and v not in ("killed", "pending"))
    left = sorted((v, k) for k, v in status.items() if v not in ("killed", "pending") and k not in equivalents)
    scored = killed + len(left)
    score = f"{100.0 * killed / scored:.1f}%" if scored else "-"
    return f"{label:<24} {len(results):>7} {killed:>6} {equivalent:>6} {len(left):>5} {pending:>7} {score:>6}", left


def report(modules: dict[str, list[str]], tests: dict[str, list[str]], chosen: list[str], info: dict) -> int:
    """Print each module's score from its record, tests/mutation_results/MODULE.json:
    killed / (mutants - equivalent - pending); a verdict that is no longer valid (``info``:
    mutmut's version and the current function hashes, from :func:`probe`) counts as pending."""
    equivalents = equivalent_mutants()
    print()
    print(f"{'module':<24} {'mutants':>7} {'killed':>6} {'equiv.':>6} {'alive':>5} {'pending':>7} {'score':>6}")
    alive: list[str] = []
    notes: list[str] = []
    known: set[str] = set()
    ran: list[str] = []
    for name in chosen:
        context = mutation_context(info["mutmut"], tests[name])
        results, note = recorded_results(name, modules[name], context, info["hashes"])
        notes += [note] if note else []
        ran += [name] if results else []
        known |= set(results)
        line, left = _score_row(name, results, equivalents)
        print(line, flush=True)
        alive += [f"  {v:<10} {k}" for v, k in left]
        record = load_record(name)
        if record is not None and record.get("context") != context:  # what it says, for reading only
            raw = {k: v for e in record["files"].values() for k, v in e["verdicts"].items()}
            print(_score_row("  as recorded (stale)", raw, equivalents)[0], flush=True)
    if notes:
        print("\n" + "\n".join(notes))
    if alive:
        print(
            f"\nNot killed and not in {EQUIVALENTS.relative_to(ROOT)} (`dev.py mutate MODULE --show NAME` shows one):"
        )
        print("\n".join(alive))
    prefixes = tuple(f"{name}." for name in ran)  # modules that have run
    stale = sorted(k for k in equivalents if k.startswith(prefixes) and k not in known)
    if stale:
        print("\nListed as equivalent but not a mutant any more (renumbered after a code change?):")
        print("\n".join(f"  {k}" for k in stale))
    print("\nscore = killed / (killed + alive); equivalent and pending mutants are left out")
    return 0


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in EXTRAS:
        print(__doc__.strip())
        return 2
    command, rest = argv[0], argv[1:]
    python = ensure_environment(EXTRAS[command])
    if command == "mutate":
        return mutate(python, rest)
    if command == "replay":
        from tests.numerics import replay

        return replay(python, rest)
    if command == "run":
        args = [str(python), "-m", "sim.evolve", *rest]
    elif command == "lint":
        ruff = [str(python), "-m", "ruff"]
        for check in (["check", "."], ["format", "--check", "."]):
            code = subprocess.run(ruff + check, cwd=ROOT).returncode
            if code != 0:
                return code
        return 0
    else:
        args = [str(python), "-m", "pytest", *rest]
    return subprocess.run(args, cwd=ROOT).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
