"""The fidelity study (``python -m sim.studies.bench --fidelity``): which cheaper physics settings rank
robots as the reference does.

Evolution and RevDE only compare fitnesses, so a setting is good enough when it orders robots,
and the candidates of one RevDE iteration, as the reference does and gives the same
distribution of fitness and targets reached. The criterion, written down before the study was
run, is in docs/physics.md ("Fidelity study"); :func:`passes` implements it.

Samples (fixed seeds): ``robots`` random generation-0 robots (``random_body_genotype`` with at
least 2 hinges, brain genotype uniform in [-1, 1]); on the first ``bodies`` of them, the 30
candidates of one RevDE iteration (initial population scored with the reference on flat ground,
told, one ``ask``). Flat ground, and rugged ground on terrain seeds 0-4: robot ``i`` on seed
``i % 5``, the iteration of body ``b`` on seed ``b % 5`` (every candidate of an iteration on one
terrain, as in evolution).

Every (setting, sample, terrain) result goes into a JSON-lines cache with a stamp of what it was
computed from, so an interrupted study resumes where it stopped, a changed setting is recomputed,
and a rerun skips every row already measured. The cache is committed, :data:`CACHE_PATH`
(``data/physics/fidelity.jsonl``), so rows accumulate across sessions; it is rewritten whole,
sorted, through a temporary file and a rename (never half written), at most every
:data:`CACHE_WRITE_INTERVAL_S` seconds while a study runs and when it ends. CPU and wall seconds
are measured around the evaluation in the worker process (the compile is not counted); speed
ratios are taken against the reference rows of the same cache, and compare only rows measured
under the same load.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
import time
from collections.abc import Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from shared_cpg import BrainParameters, Robot, robot_from_dict, robot_to_dict
from shared_cpg.files import write_text_atomic
from sim.genome import brain_genotype as bg
from sim.genome.body_genotype import develop, random_body_genotype
from sim.learning import revde
from sim.physics.evaluator import SIM_PROTOCOL, BodyEvaluator, Protocol
from sim.physics.model import LEGACY_PHYSICS, STAGE1_PHYSICS, PhysicsSettings, ServoModel
from sim.physics.parallel import process_pool
from sim.physics.terrain import Terrain

RUGGED_SEEDS = 5
PERTURBATION = 1e-9
#: The criterion of docs/physics.md.
RHO_ROBOTS = 0.95
RHO_ITERATION = 0.90
TARGETS_AGREEMENT = 0.95
MEAN_SHIFT_IN_SD = 0.1


@dataclass(frozen=True)
class Candidate:
    """One row of the study. ``eligible`` is False for rows that cannot become the default
    (the perturbed reference; a terrain that is not SPEC 6's)."""

    label: str
    physics: PhysicsSettings
    perturbation: float = 0.0
    eligible: bool = True
    terrains: tuple[str, ...] = ("flat", "rugged")


def candidates() -> tuple[Candidate, ...]:
    """The rows, in the order they are computed (the ones the decision hinges on first)."""
    ref = LEGACY_PHYSICS
    at2 = dataclasses.replace(ref, timestep_s=0.002)

    def two(**changes) -> PhysicsSettings:
        return dataclasses.replace(at2, **changes)

    def at(timestep_s: float, **changes) -> PhysicsSettings:
        return dataclasses.replace(ref, timestep_s=timestep_s, **changes)

    cheap = {"islands": False, "hinge_frame_contacts": False}
    # The stage-1 default (a fixed constant, so that a later default changes no row).
    default = STAGE1_PHYSICS
    merged, excluded = {"merged_collision_boxes": True}, {"exclude_unreachable_pairs": True}
    return (
        # Stage 1: what the decision rests on: timesteps, the chaos floor, cheaper contacts.
        # (Reordered after the 2.5 ms row failed on rugged ground: 2 ms and the floor first.)
        Candidate("reference (implicitfast 1 ms)", ref),
        Candidate("2.5 ms", at(0.0025)),
        Candidate("2 ms", at2),
        # Added after 2 ms and 2.5 ms failed on rugged ground (and passed on flat): longer flat
        # steps, flat only (for a timestep by terrain, PhysicsSettings.flat_timestep_s), then the
        # cheaper contacts at 1 ms and the chaos floor.
        Candidate("4.17 ms (12 steps per tick)", at(0.05 / 12), terrains=("flat",)),
        Candidate("2.5 ms, no islands, no frame contacts", at(0.0025, **cheap), terrains=("flat",)),
        Candidate("4.17 ms, no islands, no frame contacts", at(0.05 / 12, **cheap), terrains=("flat",)),
        Candidate("1 ms, no islands, no frame contacts", at(0.001, **cheap), terrains=("rugged",)),
        Candidate("reference, one weight +1e-9", ref, PERTURBATION, eligible=False),
        Candidate("1 ms, no islands", at(0.001, islands=False)),
        Candidate("2 ms, no islands, no frame contacts", two(**cheap)),
        # Stage 2: one change at a time from 2 ms.
        Candidate("2 ms, no islands", two(islands=False)),
        Candidate("2 ms, no hinge-frame contacts", two(hinge_frame_contacts=False)),
        Candidate("2 ms, no self-contacts", two(self_contacts=False)),
        Candidate(
            "2 ms, Newton 10 / 5 iterations, tolerance 1e-5", two(iterations=10, ls_iterations=5, tolerance=1e-5)
        ),
        Candidate("2 ms, euler", two(integrator="euler")),
        Candidate("2 ms, CG", two(solver="cg")),
        Candidate("2 ms, PGS", two(solver="pgs")),
        Candidate("2 ms, elliptic cones", two(cone="elliptic")),
        Candidate("2 ms, condim 6 (torsional + rolling)", two(condim=6)),
        Candidate("2 ms, height field 40 x 40 (not SPEC 6)", two(terrain_stride=2), eligible=False),
        # Stage 3, added after the decision on rows 1-7 (rugged stayed at 1 ms, 1.09x): cheaper
        # rugged steps and contacts, rugged only (flat keeps its 2.5 ms rows). MuJoCo's
        # convex-collision settings (what the height field's narrow phase runs), intermediate
        # steps between the passing 1 ms and the failing 2 ms, and a looser Newton tolerance.
        Candidate(
            "1.67 ms (30 steps per tick), no islands, no frame contacts", at(0.05 / 30, **cheap), terrains=("rugged",)
        ),
        Candidate(
            "1 ms, no islands, no frame contacts, ccd tolerance 1e-4, 10 iterations",
            at(0.001, **cheap, ccd_tolerance=1e-4, ccd_iterations=10),
            terrains=("rugged",),
        ),
        Candidate(
            "1.25 ms (40 steps per tick), no islands, no frame contacts", at(0.05 / 40, **cheap), terrains=("rugged",)
        ),
        Candidate(
            "1 ms, no islands, no frame contacts, Newton tolerance 1e-5",
            at(0.001, **cheap, tolerance=1e-5),
            terrains=("rugged",),
        ),
        # Stage 4, added after the stage-3 decision: the collision-geometry candidates
        # (sim.collision), each alone and together, at the default (rugged 1 ms, flat 2.5 ms).
        Candidate("default, merged collision boxes", dataclasses.replace(default, **merged)),
        Candidate("default, unreachable pairs excluded", dataclasses.replace(default, **excluded)),
        Candidate(
            "default, merged boxes, unreachable pairs excluded", dataclasses.replace(default, **merged, **excluded)
        ),
        # Stage 5, added after every row above had run on an idle machine under MuJoCo 4.1.0 (where
        # 2 ms rugged passes): the stage-4 options on the 2 ms rugged step (flat: row 27's).
        Candidate(
            "2 ms, no islands, no frame contacts, merged boxes, unreachable pairs excluded",
            at(0.002, **cheap, **merged, **excluded),
            terrains=("rugged",),
        ),
    )


@dataclass(frozen=True)
class Sample:
    """One robot of the study: ``group`` is ``robots`` or ``iteration-<b>``."""

    key: str
    group: str
    robot: Robot
    rugged_seed: int


def _random_robots(count: int, seed: int) -> list[tuple[Robot, np.ndarray]]:
    """Generation-0 robots with at least 2 hinges, each with its brain parameter vector."""
    rng = np.random.default_rng(seed)
    robots: list[tuple[Robot, np.ndarray]] = []
    while len(robots) < count:
        body = develop(random_body_genotype(rng))
        genotype = bg.random_brain_genotype(rng)
        if len(body.hinges) >= 2:
            vector = bg.brain_vector(genotype, bg.gene_slots(body))
            robots.append(
                (
                    _with_vector(
                        Robot(id="", body=body, brain=BrainParameters((), ())), vector, f"robot-{len(robots)}"
                    ),
                    vector,
                )
            )
    return robots


def _with_vector(robot: Robot, vector: np.ndarray, name: str) -> Robot:
    brain = bg.brain_parameters(bg.gene_slots(robot.body), vector)
    return Robot(id=name, body=robot.body, brain=brain)


def _perturbed(robot: Robot, delta: float) -> Robot:
    if not delta:
        return robot
    brain = robot.brain
    weights = (brain.hinge_weights[0] + delta, *brain.hinge_weights[1:])
    return dataclasses.replace(robot, brain=BrainParameters(weights, brain.connections))


def _cpu_wall_evaluation(document: dict, terrain: Terrain, protocol: Protocol, physics: PhysicsSettings) -> dict:
    """One evaluation in a worker: the result and the CPU / wall seconds of the run alone."""
    robot = robot_from_dict(document)
    evaluator = BodyEvaluator(robot.body, terrain=terrain, protocol=protocol, physics=physics)
    wall, cpu = time.perf_counter(), time.process_time()
    result = evaluator.evaluate(robot.brain, control_hz=robot.control_hz)
    return {
        "fitness": result.fitness,
        "targets_reached": result.targets_reached,
        "unstable": result.unstable,
        "cpu_s": time.process_time() - cpu,
        "wall_s": time.perf_counter() - wall,
    }


#: The study's committed cache (rows accumulate across sessions; see the module docstring).
CACHE_PATH = Path(__file__).resolve().parents[2] / "data" / "physics" / "fidelity.jsonl"
CACHE_WRITE_INTERVAL_S = 30.0


class Cache:
    """The study's JSON-lines file: one line per finished evaluation, ``{"key", "stamp",
    "result"}``, sorted; written atomically (a temporary file renamed over it)."""

    def __init__(self, path: Path, *, write_interval_s: float = CACHE_WRITE_INTERVAL_S):
        self.path = path
        self.write_interval_s = write_interval_s
        self.results: dict[tuple[str, str], dict] = {}  # (key, stamp) -> result
        self._dirty = False
        self._written = time.monotonic()
        if path.exists():
            lines = path.read_text(encoding="utf-8").splitlines()
            for number, line in enumerate(lines, 1):
                try:
                    entry = json.loads(line)
                    self.results[(entry["key"], entry["stamp"])] = entry["result"]
                except (json.JSONDecodeError, KeyError, TypeError):
                    if number < len(lines):
                        raise ValueError(f"{path}: line {number}: expected a fidelity-study cache line") from None
                    # A run killed mid-write (before writes were atomic) left a partial last line.

    def get(self, key: str, stamp: str) -> dict | None:
        return self.results.get((key, stamp))

    def put(self, key: str, stamp: str, result: dict) -> None:
        self.results[(key, stamp)] = result
        self._dirty = True
        if time.monotonic() - self._written >= self.write_interval_s:
            self.write()

    def write(self) -> None:
        """Write every result, sorted, to a temporary file beside the cache and rename it over."""
        if not self._dirty:
            return
        text = "".join(
            json.dumps({"key": key, "stamp": stamp, "result": self.results[(key, stamp)]}) + "\n"
            for key, stamp in sorted(self.results)
        )
        write_text_atomic(self.path, text)
        self._dirty = False
        self._written = time.monotonic()

    def close(self) -> None:
        self.write()


#: Fields added after the study's first results, with the value every earlier result ran with
#: (left out of a stamp when they have it, so those results stay valid).
_NEUTRAL = {
    "servo": dataclasses.asdict(ServoModel()),
    "latency_ticks": 0,
    "ccd_tolerance": 1e-6,
    "ccd_iterations": 35,
    "nativeccd": True,
    "merged_collision_boxes": False,
    "exclude_unreachable_pairs": False,
    "mass_scale": 1.0,
    "servo_strength": (),
}


def _stamp(physics: PhysicsSettings, perturbation: float, terrain: Terrain, protocol: Protocol, robot: Robot) -> str:
    """What a cached result was computed from (a digest: the same inputs give the same stamp)."""
    # The settings as that terrain runs them; fields added since with their neutral value are
    # left out, so results computed before a field existed keep their stamp.
    resolved = dataclasses.asdict(physics.for_terrain(terrain.kind))
    del resolved["flat_timestep_s"]
    for field, neutral in _NEUTRAL.items():
        if resolved[field] == neutral:
            del resolved[field]
    inputs = {
        "physics": resolved,
        "perturbation": perturbation,
        "terrain": terrain.name,
        "protocol": dataclasses.asdict(protocol),
        "robot": robot_to_dict(robot),
    }
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:16]


class _Runner:
    """Evaluates what the cache lacks on a process pool, with a progress line."""

    def __init__(self, cache: Cache, workers: int, protocol: Protocol):
        self.cache, self.workers, self.protocol = cache, workers, protocol

    def run(self, tasks: list[tuple[str, Robot, Terrain, PhysicsSettings, float]], what: str) -> dict[str, dict]:
        out: dict[str, dict] = {}
        todo = []
        for key, robot, terrain, physics, delta in tasks:
            stamp = _stamp(physics, delta, terrain, self.protocol, robot)
            cached = self.cache.get(key, stamp)
            if cached is None:
                todo.append((key, stamp, robot, terrain, physics))
            else:
                out[key] = cached
        if not todo:
            return out
        print(f"{what}: {len(todo)} evaluations to run ({len(tasks) - len(todo)} cached)", file=sys.stderr, flush=True)
        started = time.monotonic()
        with process_pool(self.workers) as pool:
            futures = {
                pool.submit(_cpu_wall_evaluation, robot_to_dict(robot), terrain, self.protocol, physics): (key, stamp)
                for key, stamp, robot, terrain, physics in todo
            }
            for done, future in enumerate(as_completed(futures), 1):
                key, stamp = futures[future]
                result = future.result()
                self.cache.put(key, stamp, result)
                out[key] = result
                if done % 25 == 0 or done == len(todo):
                    elapsed = time.monotonic() - started
                    eta = elapsed / done * (len(todo) - done)
                    print(f"  {done}/{len(todo)} in {elapsed / 60:.1f} min ({done / elapsed:.2f} eval/s), "
                          f"ETA {eta / 60:.1f} min; last: {key}", file=sys.stderr, flush=True)  # fmt: skip
        return out


def build_samples(
    runner: _Runner, *, robots: int, bodies: int, seed: int, learning: revde.RevDEParameters
) -> list[Sample]:
    """The random robots and the candidates of one RevDE iteration on the first ``bodies``."""
    population = _random_robots(robots, seed)
    samples = [Sample(f"robot-{i}", "robots", r, i % RUGGED_SEEDS) for i, (r, _) in enumerate(population)]
    flat = Terrain("flat")
    states = []
    for b in range(bodies):
        robot, x0 = population[b]
        rng = np.random.default_rng([seed, b])
        state, initial = revde.ask(revde.init(x0, params=learning), rng)
        states.append((robot, state, initial, rng))
    tasks = [
        (
            f"init-{b}-{k}|{LEGACY_PHYSICS.timestep_s}",
            _with_vector(robot, v, f"init-{b}-{k}"),
            flat,
            LEGACY_PHYSICS,
            0.0,
        )
        for b, (robot, _, initial, _) in enumerate(states)
        for k, v in enumerate(initial)
    ]
    scores = runner.run(tasks, "RevDE initial populations (reference, flat)")
    for b, (robot, state, initial, rng) in enumerate(states):
        rewards = [scores[f"init-{b}-{k}|{LEGACY_PHYSICS.timestep_s}"]["fitness"] for k in range(len(initial))]
        state, batch = revde.ask(revde.tell(state, np.asarray(rewards)), rng)
        samples += [
            Sample(
                f"iteration-{b}-{k}", f"iteration-{b}", _with_vector(robot, v, f"iteration-{b}-{k}"), b % RUGGED_SEEDS
            )
            for k, v in enumerate(batch)
        ]
    return samples


def _terrain(kind: str, sample: Sample) -> Terrain:
    return Terrain("flat") if kind == "flat" else Terrain("rugged", seed=sample.rugged_seed)


@dataclass(frozen=True)
class Row:
    """A candidate's measures on one terrain."""

    rho_robots: float
    rho_iteration: float
    rho_iteration_min: float
    targets_agreement: float
    mean: float
    quantiles: tuple[float, float, float]
    unstable: int
    cpu_s: float
    wall_s: float
    mean_shift_sd: float


def measure(results: dict[str, dict], reference: dict[str, dict], samples: Sequence[Sample]) -> Row:
    """The measures of one candidate on one terrain (``results``/``reference`` keyed by sample)."""
    robots = [s.key for s in samples if s.group == "robots"]
    got = np.array([results[k]["fitness"] for k in robots])
    ref = np.array([reference[k]["fitness"] for k in robots])
    groups = sorted({s.group for s in samples if s.group != "robots"})
    rhos = []
    for group in groups:
        keys = [s.key for s in samples if s.group == group]
        rhos.append(_spearman([results[k]["fitness"] for k in keys], [reference[k]["fitness"] for k in keys]))
    keys = [s.key for s in samples]
    agree = np.mean([results[k]["targets_reached"] == reference[k]["targets_reached"] for k in keys])
    sd = float(np.std(ref, ddof=1)) if len(ref) > 1 else 0.0
    return Row(
        rho_robots=_spearman(got, ref),
        rho_iteration=float(np.mean(rhos)) if rhos else math.nan,
        rho_iteration_min=float(np.min(rhos)) if rhos else math.nan,
        targets_agreement=float(agree),
        mean=float(np.mean(got)),
        quantiles=tuple(float(q) for q in np.quantile(got, (0.1, 0.5, 0.9))),
        unstable=int(sum(results[k]["unstable"] for k in keys)),
        cpu_s=float(np.mean([results[k]["cpu_s"] for k in keys])),
        wall_s=float(np.mean([results[k]["wall_s"] for k in keys])),
        mean_shift_sd=abs(float(np.mean(got)) - float(np.mean(ref))) / sd if sd > 0 else math.inf,
    )


def _spearman(a: Sequence[float], b: Sequence[float]) -> float:
    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return math.nan
    return float(spearmanr(a, b).statistic)


def passes(row: Row, reference: Row) -> bool:
    """The criterion of docs/physics.md, on one terrain (NaN fails)."""
    return (
        row.rho_robots >= RHO_ROBOTS
        and row.rho_iteration >= RHO_ITERATION
        and row.targets_agreement >= TARGETS_AGREEMENT
        and row.unstable <= reference.unstable
        and row.mean_shift_sd <= MEAN_SHIFT_IN_SD
    )


def study(
    *,
    cache_path: Path,
    robots: int = 60,
    bodies: int = 3,
    workers: int = 2,
    duration_s: float = 60.0,
    seed: int = 0,
    learning: revde.RevDEParameters | None = None,
    rows: Sequence[Candidate] | None = None,
) -> tuple[str, PhysicsSettings | None]:
    """Run (or resume) the study; returns the printed report and the chosen settings."""
    protocol = Protocol(duration_s, SIM_PROTOCOL.targets)
    learning = learning or revde.RevDEParameters()
    cache = Cache(cache_path)
    runner = _Runner(cache, workers, protocol)
    rows = tuple(rows if rows is not None else candidates())
    try:
        samples = build_samples(runner, robots=robots, bodies=bodies, seed=seed, learning=learning)
        results: dict[tuple[int, str], dict[str, dict]] = {}
        for r, candidate in enumerate(rows):
            for kind in candidate.terrains:
                tasks = [
                    (f"{candidate.label}|{kind}|{s.key}", _perturbed(s.robot, candidate.perturbation),
                     _terrain(kind, s), candidate.physics, candidate.perturbation)
                    for s in samples
                ]  # fmt: skip
                done = runner.run(tasks, f"[{r + 1}/{len(rows)}] {candidate.label}, {kind}")
                results[(r, kind)] = {s.key: done[f"{candidate.label}|{kind}|{s.key}"] for s in samples}
    finally:
        cache.close()
    return report(rows, results, samples, robots=robots, bodies=bodies, duration_s=duration_s)


def report(
    rows: Sequence[Candidate],
    results: dict[tuple[int, str], dict[str, dict]],
    samples: Sequence[Sample],
    *,
    robots: int,
    bodies: int,
    duration_s: float,
) -> tuple[str, PhysicsSettings | None]:
    """The table, the settings that pass, and the fastest of them.

    Besides each row, a setting may take its timestep from one row on rugged ground and from
    another on flat ground (``PhysicsSettings.flat_timestep_s``) when the two rows differ in
    nothing else: it passes when the rugged row passes on rugged and the flat row on flat, and
    costs the rugged row's rugged evaluations plus the flat row's flat ones.
    """
    n_iteration = sum(s.group != "robots" for s in samples)
    lines = [
        f"{robots} random robots + {n_iteration} RevDE candidates on {bodies} bodies, {duration_s:g} s each; "
        f"flat, and rugged on seeds 0-{RUGGED_SEEDS - 1}; reference: {rows[0].label}",
        "",
        "| setting | terrain | rho robots | rho iteration (mean / min) | targets agree | mean fitness | "
        "q10 / q50 / q90 | mean shift (SD) | unstable | CPU s / eval | wall s / eval | speed-up (CPU) | passes |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    # A terrain is reported only where the reference ran on it (a study may run one terrain).
    measured = {
        (r, kind): measure(results[(r, kind)], results[(0, kind)], samples)
        for r, kind in results
        if (0, kind) in results
    }
    ok = {key: passes(m, measured[(0, key[1])]) for key, m in measured.items()}
    for r, candidate in enumerate(rows):
        for kind in ("flat", "rugged"):
            if (r, kind) not in measured:
                continue
            m, ref = measured[(r, kind)], measured[(0, kind)]
            verdict = ("yes" if ok[(r, kind)] else "no") if candidate.eligible else "(not eligible)"
            q = " / ".join(f"{v:.3f}" for v in m.quantiles)
            lines.append(
                f"| {candidate.label} | {kind} | {m.rho_robots:.3f} | {m.rho_iteration:.3f} / {m.rho_iteration_min:.3f} | "
                f"{m.targets_agreement:.0%} | {m.mean:.4f} | {q} | {m.mean_shift_sd:.3f} | {m.unstable} | "
                f"{m.cpu_s:.3f} | {m.wall_s:.3f} | {ref.cpu_s / m.cpu_s:.2f}x | {verdict} |"
            )
    # Settings that pass on both terrains: (CPU seconds, label, physics, rugged row, flat row).
    passing: list[tuple[float, str, PhysicsSettings, int, int]] = []
    for a, rugged_row in enumerate(rows):
        for b, flat_row in enumerate(rows):
            if not (rugged_row.eligible and flat_row.eligible and ok.get((a, "rugged")) and ok.get((b, "flat"))):
                continue
            if a == b:
                physics, label = rugged_row.physics, rugged_row.label
            elif dataclasses.replace(flat_row.physics, timestep_s=rugged_row.physics.timestep_s) == rugged_row.physics:
                physics = dataclasses.replace(rugged_row.physics, flat_timestep_s=flat_row.physics.timestep_s)
                label = f"rugged: {rugged_row.label}; flat: {flat_row.label}"
            else:
                continue
            cost = measured[(a, "rugged")].cpu_s + measured[(b, "flat")].cpu_s
            passing.append((cost, label, physics, a, b))
    lines += ["", "settings that pass on both terrains (CPU s per flat + rugged evaluation, speed-up per terrain):"]
    if not passing:
        lines += ["  (none measured on both terrains)"]
        return "\n".join(lines), None
    reference_cost = measured[(0, "flat")].cpu_s + measured[(0, "rugged")].cpu_s
    for cost, label, _, a, b in sorted(passing):
        flat_up = measured[(0, "flat")].cpu_s / measured[(b, "flat")].cpu_s
        rugged_up = measured[(0, "rugged")].cpu_s / measured[(a, "rugged")].cpu_s
        lines.append(
            f"  {label}: {cost:.3f} s ({reference_cost / cost:.2f}x); flat {flat_up:.2f}x, rugged {rugged_up:.2f}x"
        )
    best = min(((c, label, p) for c, label, p, a, b in passing if (a, b) != (0, 0)), default=None, key=lambda t: t[0])
    lines.append("")
    if best is None:
        lines.append("no candidate passes on both terrains: the default stays")
        return "\n".join(lines), None
    lines.append(f"fastest setting that passes: {best[1]}")
    lines.append(f"  {best[2]}")
    return "\n".join(lines), best[2]


def main(args) -> int:
    """``python -m sim.studies.bench --fidelity`` (options parsed by :mod:`sim.studies.bench`)."""
    quick = args.quick
    cache_path = Path(args.cache) if args.cache else Path("fidelity-quick.jsonl") if quick else CACHE_PATH
    rows = candidates()[:3] if quick else candidates()
    if args.first_rows is not None:
        rows = rows[: args.first_rows]
    if getattr(args, "rows", None):
        if args.rows[-1] > len(rows):
            print(f"python -m sim.studies.bench: error: --rows: expected row numbers 1..{len(rows)}, got {args.rows[-1]}",
                  file=sys.stderr)  # fmt: skip
            return 2
        rows = tuple(rows[i - 1] for i in sorted({1, *args.rows}))
    try:
        text, _ = study(
            cache_path=cache_path,
            robots=4 if quick else args.robots,
            bodies=1 if quick else 3,
            workers=args.workers,
            duration_s=4.0 if quick else args.duration,
            learning=revde.RevDEParameters(population_size=3) if quick else revde.RevDEParameters(),
            rows=rows,
        )
    except (ValueError, OSError) as error:
        print(f"python -m sim.studies.bench: error: --cache {cache_path}: {error}", file=sys.stderr)
        return 2
    print(text)
    return 0
