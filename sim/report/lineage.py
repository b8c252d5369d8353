"""Lineage and similarity: how like its fitter parent each robot is, in brain and body."""

from __future__ import annotations

import math
import sqlite3

from shared_cpg import Body
from sim.evolution import storage
from sim.genome import morphology
from sim.genome.brain_genotype import gene_slots
from sim.report import analysis

#: What a robot of the initial population gets: the paper counts its similarity as 0.
NO_PARENT = {
    "controller_similarity": 0.0,
    "expressed_similarity": 0.0,
    "descriptor_distance": math.nan,
    "tree_distance": math.nan,
}


def repr_tree(body: Body) -> str:
    """A canonical bracket string of the labelled module tree (a cache key for APTED)."""

    def text(node) -> str:
        return "{" + node.label + "".join(text(c) for c in node.children) + "}"

    return text(morphology.module_tree(body))


class TreeDistances:
    """Tree edit distances between bodies, computed once per pair of module trees (APTED is slow)."""

    def __init__(self) -> None:
        self._cache: dict[tuple[str, str], float] = {}

    def __call__(self, a: Body, b: Body) -> float:
        key = (repr_tree(a), repr_tree(b))
        if key not in self._cache:
            self._cache[key] = morphology.tree_edit_distance(a, b)
        return self._cache[key]


def similarity_to_parent(
    connection: sqlite3.Connection,
    run_id: int,
    child: dict,
    parent: dict,
    child_body: Body,
    parent_body: Body,
    trees: TreeDistances,
) -> dict[str, float]:
    """How like its fitter parent a robot is (SPEC 10).

    ``controller_similarity``: cosine of the learned brain genotypes (the whole 440 x 14 array);
    ``expressed_similarity``: the same over the genes the child's body expresses;
    ``descriptor_distance``: between the morphological descriptors; ``tree_distance``: APTED
    between the module trees. ``child`` and ``parent`` are rows of ``sim.evolution.storage.robots``.
    """
    child_brain = storage.learned_brain(
        connection, run_id, child["robot_id"], before_generation=child["generation"] + 1
    )
    parent_brain = storage.learned_brain(connection, run_id, parent["robot_id"], before_generation=child["generation"])
    genes = gene_slots(child_body).rows_cols()
    return {
        "controller_similarity": analysis.cosine_similarity(child_brain, parent_brain),
        "expressed_similarity": (
            analysis.cosine_similarity(child_brain[genes], parent_brain[genes]) if genes[0].size else math.nan
        ),
        "descriptor_distance": morphology.descriptor_distance(
            [child[n] for n in morphology.DESCRIPTOR_NAMES], [parent[n] for n in morphology.DESCRIPTOR_NAMES]
        ),
        "tree_distance": trees(child_body, parent_body),
    }
