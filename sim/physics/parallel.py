"""Spreading evaluations over workers through any :class:`concurrent.futures.Executor`.

What travels to a worker is plain data: the robot as its ``robot.json`` document (a dict) and
the frozen :class:`~sim.physics.terrain.Terrain`, :class:`~sim.physics.evaluator.Protocol` and
:class:`~sim.physics.model.PhysicsSettings`; never a compiled model. Each worker process keeps a small
cache of :class:`~sim.physics.evaluator.BodyEvaluator` keyed by (body, terrain, protocol, physics), so
the 280 evaluations of one RevDE run compile the body once per worker, and of placed bodies keyed
by the body document, so they place it once (the rest of each document is read as always).
Results come back as :class:`~sim.physics.evaluator.EvaluationResult`, in the order of the jobs.

Executors that work: ``None`` (in this process, one after the other), a
``ProcessPoolExecutor`` (:func:`process_pool`), and dask's ``Client(...).get_executor()`` on a
local or remote cluster. Threads (``ThreadPoolExecutor``) also work: every thread gets its own
cache, since a MuJoCo ``MjData`` must not be shared between threads.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass

from shared_cpg import Body, BrainParameters, Robot, robot_from_dict, robot_to_dict
from shared_cpg.protocol import DEFAULT_CONTROL_HZ
from sim.physics.evaluator import SIM_PROTOCOL, BodyEvaluator, EvaluationResult, Protocol
from sim.physics.model import PhysicsSettings
from sim.physics.terrain import FLAT, Terrain

#: Bodies kept compiled per worker: a generation learns up to 25 offspring in lock-step, their
#: candidates interleaved on the workers, so keep them all (a few MB each, mostly untouched arena).
CACHE_SIZE = 32


@dataclass(frozen=True)
class Job:
    """One evaluation: a robot on a terrain (its ``seed`` picks the rugged bumps) under a protocol."""

    robot: Robot
    terrain: Terrain = FLAT
    protocol: Protocol = SIM_PROTOCOL
    physics: PhysicsSettings | None = None


_local = threading.local()


def _cache() -> OrderedDict:
    cache = getattr(_local, "cache", None)
    if cache is None:
        cache = _local.cache = OrderedDict()
    return cache


def _bodies() -> OrderedDict:
    bodies = getattr(_local, "bodies", None)
    if bodies is None:
        bodies = _local.bodies = OrderedDict()
    return bodies


def _robot(robot_document: dict) -> Robot:
    """:func:`robot_from_dict`, with each body placed once per worker: RevDE's candidates share
    their body, and placing it (pure Python) cost more than the rest of a job's bookkeeping."""
    key = json.dumps(robot_document.get("body"), sort_keys=True)
    bodies = _bodies()
    robot = robot_from_dict(robot_document, source=f"<job {robot_document.get('id', '?')}>", body=bodies.get(key))
    bodies[key] = robot.body
    bodies.move_to_end(key)
    while len(bodies) > CACHE_SIZE:
        bodies.popitem(last=False)
    return robot


def _body_evaluator(
    body_document: dict, body: Body, terrain: Terrain, protocol: Protocol, physics: PhysicsSettings | None
) -> BodyEvaluator:
    key = (json.dumps(body_document, sort_keys=True), terrain, protocol, physics or PhysicsSettings())
    cache = _cache()
    evaluator = cache.get(key)
    if evaluator is None:
        evaluator = BodyEvaluator(body, terrain=terrain, protocol=protocol, physics=physics)
        cache[key] = evaluator
        while len(cache) > CACHE_SIZE:
            cache.popitem(last=False)
    else:
        cache.move_to_end(key)
    return evaluator


def evaluate_payload(
    robot_document: dict, terrain: Terrain, protocol: Protocol, physics: PhysicsSettings | None
) -> EvaluationResult:
    """Worker side of one job: rebuild the robot from its ``robot.json`` dict and evaluate it
    with the worker's cached :class:`BodyEvaluator` for that body."""
    robot = _robot(robot_document)
    evaluator = _body_evaluator(robot_document["body"], robot.body, terrain, protocol, physics)
    return evaluator.evaluate(robot.brain, control_hz=robot.control_hz)


def evaluate_jobs(jobs: Iterable[Job], *, executor: Executor | None = None) -> list[EvaluationResult]:
    """Evaluate jobs, in order, on ``executor`` (None: here, serially)."""
    payloads = [(robot_to_dict(job.robot), job.terrain, job.protocol, job.physics) for job in jobs]
    if executor is None:
        return [evaluate_payload(*payload) for payload in payloads]
    futures = [executor.submit(evaluate_payload, *payload) for payload in payloads]
    return [future.result() for future in futures]


def evaluate_robots(
    robots: Sequence[Robot],
    *,
    terrain: Terrain = FLAT,
    protocol: Protocol = SIM_PROTOCOL,
    physics: PhysicsSettings | None = None,
    executor: Executor | None = None,
) -> list[EvaluationResult]:
    """Evaluate whole robots (each with its own body and control rate) on one terrain."""
    return evaluate_jobs((Job(robot, terrain, protocol, physics) for robot in robots), executor=executor)


def evaluate_brains(
    body: Body,
    brains: Sequence[BrainParameters],
    *,
    terrain: Terrain = FLAT,
    protocol: Protocol = SIM_PROTOCOL,
    control_hz: float = DEFAULT_CONTROL_HZ,
    physics: PhysicsSettings | None = None,
    executor: Executor | None = None,
    threads: int = 1,
) -> list[EvaluationResult]:
    """Evaluate many brains on one body (RevDE's candidates), in order.

    With no executor and ``threads > 1`` the brains run together in this process on MuJoCo's
    batch threads (:meth:`BodyEvaluator.evaluate_many`), with the same results.
    """
    if executor is None and threads > 1:
        robot = Robot(id="candidates", body=body, brain=brains[0], control_hz=control_hz) if brains else None
        if robot is None:
            return []
        document = robot_to_dict(robot)["body"]
        evaluator = _body_evaluator(document, body, terrain, protocol, physics)
        return evaluator.evaluate_many(brains, control_hz=control_hz, nthread=threads)
    robots = [
        Robot(id=f"candidate-{i}", body=body, brain=brain, control_hz=control_hz) for i, brain in enumerate(brains)
    ]
    return evaluate_robots(robots, terrain=terrain, protocol=protocol, physics=physics, executor=executor)


def _die_with_parent(parent_pid: int) -> None:
    """Worker initializer: end this worker as soon as the process that started it is gone.

    A ``kill -9`` of the parent gives it no chance to stop its pool; without this the workers
    (and, through them, multiprocessing's resource tracker, which waits for every holder of its
    pipe) would live on, reparented to init. A daemon thread polls the parent id (portable:
    Linux and macOS); ``prctl(PR_SET_PDEATHSIG)`` is not used because it fires when the parent
    *thread* that started the worker ends, and the pool may start workers from any thread.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    if os.getppid() != parent_pid:  # the parent died while this worker started
        os._exit(1)
    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


#: How often a pool worker checks that its parent is alive (seconds).
PARENT_POLL_S = 0.25


def process_pool(workers: int | None = None, *, start_method: str | None = "spawn") -> ProcessPoolExecutor:
    """The toolkit's process pool: ``workers`` processes (default: one per CPU core) that die
    with the process that made the pool, even after a ``kill -9`` of it.

    ``spawn`` (the default) starts each worker from a fresh interpreter: no inherited threads
    or MuJoCo state, and the same behaviour on Linux and macOS.
    """
    context = multiprocessing.get_context(start_method) if start_method else None
    return ProcessPoolExecutor(
        max_workers=workers or os.cpu_count() or 1,
        mp_context=context,
        initializer=_die_with_parent,
        initargs=(os.getpid(),),
    )
