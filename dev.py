#!/usr/bin/env python3
"""One entry point for a fresh machine: sets up ``.venv`` and runs the toolkit or its tests.

    python3 dev.py run [ARGS...]    # install the simulator and run ``python -m sim.evolve ARGS``
    python3 dev.py test [ARGS...]   # install everything and run the whole test suite (pytest ARGS)
    python3 dev.py lint             # ruff check and ruff format --check, as CI runs them
    python3 dev.py mutate [MODULE...] [--recheck] [--report]
                                    # mutation testing of the scientific core (docs/testing.md)

Needs only Python 3.11+. The virtual environment is made once and reused; it is refreshed when
``pyproject.toml`` changes.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
EXTRAS = {"run": "sim", "test": "all", "lint": "all", "mutate": "all"}
EQUIVALENTS = ROOT / "tests" / "mutation_equivalents.toml"
MUTANTS = ROOT / "mutants"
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
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()[:16]
    stamp = VENV / f".installed-{extras}-{digest}"
    covered = stamp.exists() or (VENV / f".installed-all-{digest}").exists()  # [all] includes every extra
    if not covered:
        print(f"dev.py: installing the toolkit with extras [{extras}] (first run only)", flush=True)
        log = VENV / "install.log"
        pip = [str(python), "-m", "pip", "--disable-pip-version-check", "-q"]
        with log.open("w") as out:
            for step in (["install", "--upgrade", "pip"], ["install", "-e", f"{ROOT}[{extras}]"]):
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
    for name in chosen if not args.report else ():
        tried: set[str] = set()
        started = time.monotonic()
        while True:
            results = mutant_results(name, modules[name])
            again = ("pending", "survived", "no tests") if args.recheck else ("pending",)
            pending = sorted(k for k, v in results.items() if mutant_status(v) in again and k not in tried)
            if results and not pending:
                break
            # Before the first run no mutant exists yet: a pattern makes mutmut create them.
            names = pending or [f"{name}.*"]
            print(f"dev.py mutate: {name}: {len(pending) or 'all'} mutants to test", flush=True)
            run = ["run", "--max-children", str(args.children), *names]
            code = mutmut(python, name, modules, tests, run, nice=args.nice)
            if code != 0:
                print(f"dev.py mutate: mutmut stopped with exit code {code} on {name}", file=sys.stderr)
                return code
            tried.update(pending or results)
            if not pending:
                tried.update(mutant_results(name, modules[name]))
        print(f"dev.py mutate: {name}: done in {time.monotonic() - started:.0f} s", flush=True)
    return report(modules, chosen)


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
    python: Path, name: str, modules: dict[str, list[str]], tests: dict[str, list[str]], argv: list[str], *, nice: int
) -> int:
    """Run ``mutmut ARGV`` on module ``name`` alone, against its own tests, in mutants/NAME."""
    payload = json.dumps([name, modules[name], tests[name], argv])
    return subprocess.run(
        [str(python), "-c", MUTMUT_DRIVER, payload], cwd=ROOT, preexec_fn=(lambda: os.nice(nice)) if nice else None
    ).returncode


def report(modules: dict[str, list[str]], chosen: list[str]) -> int:
    """Print each module's score: killed / (mutants - equivalent - pending)."""
    equivalents = equivalent_mutants()
    print()
    print(f"{'module':<24} {'mutants':>7} {'killed':>6} {'equiv.':>6} {'alive':>5} {'pending':>7} {'score':>6}")
    alive: list[str] = []
    known: set[str] = set()
    for name in chosen:
        results = mutant_results(name, modules[name])
        known |= set(results)
        status = {k: mutant_status(v) for k, v in results.items()}
        killed = sum(1 for v in status.values() if v == "killed")
        pending = sum(1 for v in status.values() if v == "pending")
        equivalent = sum(1 for k, v in status.items() if k in equivalents and v not in ("killed", "pending"))
        left = sorted((v, k) for k, v in status.items() if v not in ("killed", "pending") and k not in equivalents)
        scored = killed + len(left)
        score = f"{100.0 * killed / scored:.1f}%" if scored else "-"
        line = f"{name:<24} {len(results):>7} {killed:>6} {equivalent:>6} {len(left):>5} {pending:>7} {score:>6}"
        print(line, flush=True)
        alive += [f"  {v:<10} {k}" for v, k in left]
    if alive:
        print(
            f"\nNot killed and not in {EQUIVALENTS.relative_to(ROOT)} (`dev.py mutate MODULE --show NAME` shows one):"
        )
        print("\n".join(alive))
    prefixes = tuple(f"{name}." for name in chosen if mutant_results(name, modules[name]))  # modules that have run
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
