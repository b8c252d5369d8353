"""Evaluations spread over executors give the results of in-process evaluation, in order."""

from __future__ import annotations

import dataclasses
import json
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import distributed
import numpy as np
import pytest

from shared_cpg import BrainParameters, Connection, RobotFileError, load_robot, robot_json, robot_to_dict
from sim.physics import parallel
from sim.physics.evaluator import BodyEvaluator, Protocol, evaluate
from sim.physics.parallel import Job, evaluate_brains, evaluate_jobs, evaluate_payload, evaluate_robots
from sim.physics.terrain import Terrain

VECTORS = Path(__file__).resolve().parents[1] / "vectors"
SHORT = Protocol(2.0, ((1.0, -1.0), (0.0, -2.0)))


def robot(name: str):
    return load_robot(VECTORS / f"{name}.robot.json")


def brains_for(base, count: int, seed: int = 0) -> list[BrainParameters]:
    rng = np.random.default_rng(seed)
    return [
        BrainParameters(
            tuple(float(w + rng.normal(0, 0.5)) for w in base.brain.hinge_weights),
            tuple(Connection(c.a, c.b, float(c.weight + rng.normal(0, 0.5))) for c in base.brain.connections),
        )
        for _ in range(count)
    ]


def test_process_pool_gives_the_in_process_results_in_order():
    spider = robot("spider")
    brains = brains_for(spider, 4)
    serial = [BodyEvaluator(spider.body, terrain=Terrain("flat"), protocol=SHORT).evaluate(b) for b in brains]
    with ProcessPoolExecutor(2) as pool:
        pooled = evaluate_brains(spider.body, brains, terrain=Terrain("flat"), protocol=SHORT, executor=pool)
        mixed = evaluate_robots(
            [robot(n) for n in ("snake", "plus", "stacked")],
            terrain=Terrain("rugged", 1),
            protocol=SHORT,
            executor=pool,
        )
    assert pooled == serial
    assert len({r.fitness for r in pooled}) == 4
    assert mixed == [
        evaluate(robot(n), terrain=Terrain("rugged", 1), protocol=SHORT) for n in ("snake", "plus", "stacked")
    ]


def test_dask_executor_gives_the_same_results():
    snake = robot("snake")
    brains = brains_for(snake, 3, seed=1)
    expected = evaluate_brains(snake.body, brains, terrain=Terrain("flat"), protocol=SHORT)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        with distributed.Client(cluster) as client:
            results = evaluate_brains(
                snake.body, brains, terrain=Terrain("flat"), protocol=SHORT, executor=client.get_executor()
            )
    assert results == expected


def test_threads_keep_separate_caches_and_agree():
    plus = robot("plus")
    brains = brains_for(plus, 4, seed=2)
    expected = evaluate_brains(plus.body, brains, terrain=Terrain("flat"), protocol=SHORT)
    with ThreadPoolExecutor(2) as pool:
        assert evaluate_brains(plus.body, brains, terrain=Terrain("flat"), protocol=SHORT, executor=pool) == expected


def test_compiled_body_is_reused_across_evaluations():
    spider = robot("spider")
    parallel._cache().clear()
    evaluate_brains(spider.body, brains_for(spider, 3), terrain=Terrain("flat"), protocol=SHORT)
    assert len(parallel._cache()) == 1
    (evaluator,) = parallel._cache().values()
    evaluate_brains(spider.body, brains_for(spider, 2, seed=5), terrain=Terrain("flat"), protocol=SHORT)
    assert list(parallel._cache().values()) == [evaluator]  # the same compiled model
    evaluate_brains(spider.body, brains_for(spider, 1), terrain=Terrain("rugged"), protocol=SHORT)
    assert len(parallel._cache()) == 2  # another terrain is another model


def test_a_body_is_placed_once_per_body_document(monkeypatch):
    spider, snake = robot("spider"), robot("snake")
    parallel._bodies().clear()
    placed = []
    build_body = robot_json.build_body
    monkeypatch.setattr(robot_json, "build_body", lambda specs: placed.append(len(specs)) or build_body(specs))
    candidates = brains_for(spider, 3)
    assert evaluate_brains(spider.body, candidates, terrain=Terrain("flat"), protocol=SHORT) == [
        BodyEvaluator(spider.body, terrain=Terrain("flat"), protocol=SHORT).evaluate(b) for b in candidates
    ]
    evaluate_brains(spider.body, candidates, terrain=Terrain("rugged", 2), protocol=SHORT)
    assert placed == [len(spider.body.modules)]  # one body document, placed once for both terrains
    assert parallel._robot(robot_to_dict(snake)) == snake  # another body is read and placed
    assert placed == [len(spider.body.modules), len(snake.body.modules)]
    # The rest of each document is still read in full.
    bad = robot_to_dict(dataclasses.replace(spider, brain=candidates[0]))
    bad["brain"]["hinges"][0]["weight"] = 1e9
    with pytest.raises(RobotFileError, match="brain.hinges"):
        parallel._robot(bad)


def test_payload_is_plain_json_data():
    snake = robot("snake")
    document = json.loads(json.dumps(robot_to_dict(snake)))  # what any transport can carry
    assert evaluate_payload(document, Terrain("flat"), SHORT, None) == evaluate(snake, protocol=SHORT)
    jobs = [Job(snake, Terrain("flat"), SHORT), Job(snake, Terrain("rugged", 4), SHORT)]
    assert evaluate_jobs(jobs) == [evaluate(snake, terrain=j.terrain, protocol=SHORT) for j in jobs]


def test_batch_threads_in_process_give_the_same_results():
    spider = robot("spider")
    brains = brains_for(spider, 3, seed=7)
    expected = evaluate_brains(spider.body, brains, terrain=Terrain("rugged"), protocol=SHORT)
    assert evaluate_brains(spider.body, brains, terrain=Terrain("rugged"), protocol=SHORT, threads=2) == expected
    assert evaluate_brains(spider.body, [], terrain=Terrain("rugged"), protocol=SHORT, threads=2) == []
