"""The body genotype of SPEC 2: a CPPN varied with NEAT operators, developed breadth first.

A :class:`BodyGenotype` is a feed-forward CPPN (Stanley 2007) with five inputs (the candidate
module's grid coordinates x, y, z, its tree distance d to the core, and a bias of 1) and five
outputs (brick, hinge, empty, rotation 0, rotation 90). :func:`develop` grows a body from it:
starting at the core, breadth first over open faces (faces in
:data:`shared_cpg.body.FACE_ORDER`), it asks the CPPN what goes on each face whose grid cell is
still free; the module type is the argmax of (brick, hinge, empty) and the rotation the argmax of
(rotation 0, rotation 90), ties going to the first. Growth stops when no open face is left or
:data:`shared_cpg.MAX_MODULES` modules exist. A module whose cell is taken is simply not placed.

Variation follows NEAT (Stanley and Miikkulainen 2002) with the MultiNEAT settings the authors
published (SPEC 2): one structural or parametric operator per mutation, picked by roulette over
add node 0.01, add connection 0.08, remove connection 0.02, weight mutation 0.9 and activation
change 0.03; weights are perturbed by U(-0.2, 0.2) or, one time in ten, replaced by U(-1, 1), and
clipped to +-8. Crossover aligns connection genes by innovation number: the child has the fitter
parent's structure, and each gene both parents carry takes its weight (and its node's activation)
from either parent with equal chance.

Innovation numbers are not drawn from a mutable registry: a connection's innovation number is a
hash of its (source, target) node ids, and a hidden node's id is a hash of the connection it
split and how many times that connection has been split in this lineage. The same structural
change therefore gets the same number in every genome, in every run, and after a resume, which is
all a NEAT registry is for. Pure Python plus NumPy: it installs wherever NumPy does.
"""

from __future__ import annotations

import hashlib
import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from shared_cpg import BRICK, CORE, FACES, HINGE, MAX_MODULES, Body, ModuleSpec, PlacedModule, build_body
from shared_cpg.body import FACE_ORDER, child_frame, core_module

INPUT_NAMES = ("x", "y", "z", "d", "bias")
OUTPUT_NAMES = ("brick", "hinge", "empty", "rotation_0", "rotation_90")
INPUT_IDS = tuple(range(len(INPUT_NAMES)))  # 0..4
OUTPUT_IDS = tuple(range(len(INPUT_NAMES), len(INPUT_NAMES) + len(OUTPUT_NAMES)))  # 5..9
ACTIVATIONS = ("tanh", "signed_step", "signed_gauss", "signed_sine", "linear")
MODULE_TYPES = (BRICK, HINGE, None)  # argmax over (brick, hinge, empty)
ROTATIONS = (0, 90)


@dataclass(frozen=True)
class NeatParameters:
    """Mutation settings (SPEC 2, the published MultiNEAT values). Operator probabilities are
    roulette weights: one operator is applied per mutation."""

    add_node: float = 0.01
    add_connection: float = 0.08
    remove_connection: float = 0.02
    weight_mutation: float = 0.9
    activation_change: float = 0.03
    weight_mutation_power: float = 0.2
    weight_replacement_probability: float = 0.1
    weight_replacement_power: float = 1.0
    max_weight: float = 8.0
    initial_mutations: int = 10


DEFAULT_NEAT = NeatParameters()


@dataclass(frozen=True)
class NodeGene:
    """A CPPN node: ``kind`` is input, output or hidden; inputs have no activation."""

    id: int
    kind: str
    activation: str | None = None


@dataclass(frozen=True)
class ConnectionGene:
    """A weighted link ``source -> target``; ``innovation`` aligns genes in crossover."""

    innovation: int
    source: int
    target: int
    weight: float
    enabled: bool = True


@dataclass(frozen=True)
class BodyGenotype:
    """A CPPN: nodes sorted by id, connections sorted by innovation number."""

    nodes: tuple[NodeGene, ...]
    connections: tuple[ConnectionGene, ...]


def _hash_id(text: str) -> int:
    # 52 bits: exact in a JSON number read by any language (doubles).
    return int.from_bytes(hashlib.blake2b(text.encode(), digest_size=8).digest(), "little") >> 12


def innovation_number(source: int, target: int) -> int:
    """The innovation number of the connection ``source -> target`` (same in every genome)."""
    return _hash_id(f"connection:{source}->{target}")


def split_node_id(connection: ConnectionGene, nth: int) -> int:
    """Id of the hidden node made by the ``nth`` split (0-based) of ``connection``."""
    return _hash_id(f"node:{connection.innovation}:{nth}")


def _sorted(nodes: list[NodeGene] | tuple[NodeGene, ...], connections) -> BodyGenotype:
    return BodyGenotype(
        tuple(sorted(nodes, key=lambda n: n.id)), tuple(sorted(connections, key=lambda c: c.innovation))
    )


def _connection(source: int, target: int, weight: float, enabled: bool = True) -> ConnectionGene:
    return ConnectionGene(innovation_number(source, target), source, target, float(weight), enabled)


def random_body_genotype(rng: np.random.Generator, *, neat: NeatParameters = DEFAULT_NEAT) -> BodyGenotype:
    """A fresh CPPN: every input linked to every output with a U(-1, 1) weight, random output
    activations, then ``neat.initial_mutations`` mutations (as MultiNEAT seeds its population)."""
    nodes = [NodeGene(i, "input") for i in INPUT_IDS]
    nodes += [NodeGene(o, "output", ACTIVATIONS[int(rng.integers(len(ACTIVATIONS)))]) for o in OUTPUT_IDS]
    connections = [_connection(i, o, rng.uniform(-1.0, 1.0)) for i in INPUT_IDS for o in OUTPUT_IDS]
    genotype = _sorted(nodes, connections)
    for _ in range(neat.initial_mutations):
        genotype = _mutate_once(genotype, rng, neat)
    return genotype


# --- evaluation ------------------------------------------------------------------------------


def activate(name: str, x: float) -> float:
    """The CPPN activation functions of SPEC 2, all with outputs in [-1, 1] except linear."""
    if name == "tanh":
        return math.tanh(x)
    if name == "signed_step":
        return 1.0 if x > 0.0 else -1.0
    if name == "signed_gauss":
        return 2.0 * math.exp(-2.5 * x * x) - 1.0
    if name == "signed_sine":
        return math.sin(math.pi * x)
    if name == "linear":
        return x
    raise ValueError(f"unknown activation {name!r}; expected one of {', '.join(ACTIVATIONS)}")


def _topological_order(genotype: BodyGenotype) -> list[NodeGene]:
    incoming: dict[int, int] = {n.id: 0 for n in genotype.nodes}
    outgoing: dict[int, list[int]] = {n.id: [] for n in genotype.nodes}
    for c in genotype.connections:
        incoming[c.target] += 1
        outgoing[c.source].append(c.target)
    by_id = {n.id: n for n in genotype.nodes}
    ready = deque(sorted(i for i, k in incoming.items() if k == 0))
    order = []
    while ready:
        node = ready.popleft()
        order.append(by_id[node])
        for target in outgoing[node]:
            incoming[target] -= 1
            if incoming[target] == 0:
                ready.append(target)
    if len(order) != len(genotype.nodes):
        raise ValueError("the CPPN has a cycle; expected a feed-forward network")
    return order


class Cppn:
    """A genotype prepared for repeated queries (one per face during development)."""

    def __init__(self, genotype: BodyGenotype):
        self.order = [n for n in _topological_order(genotype) if n.kind != "input"]
        self.incoming: dict[int, list[tuple[int, float]]] = {n.id: [] for n in genotype.nodes}
        for c in genotype.connections:
            if c.enabled:
                self.incoming[c.target].append((c.source, c.weight))

    def __call__(self, x: float, y: float, z: float, d: float) -> tuple[float, ...]:
        values: dict[int, float] = dict(zip(INPUT_IDS, (x, y, z, d, 1.0), strict=True))
        for node in self.order:
            total = math.fsum(values[s] * w for s, w in self.incoming[node.id])
            values[node.id] = activate(node.activation, total)
        return tuple(values[o] for o in OUTPUT_IDS)


def _argmax(values: tuple[float, ...]) -> int:
    best = 0
    for i, v in enumerate(values):
        if v > values[best]:
            best = i
    return best


def develop_specs(genotype: BodyGenotype, *, max_modules: int = MAX_MODULES) -> list[ModuleSpec]:
    """The module list the genotype grows into (ids 0.. in placement order, the core is 0)."""
    cppn = Cppn(genotype)
    core = core_module(0)
    specs = [ModuleSpec(0, CORE)]
    occupied = {core.position}
    queue = deque([core])
    while queue and len(specs) < max_modules:
        parent = queue.popleft()
        for face in FACE_ORDER:
            if face not in FACES[parent.type] or len(specs) >= max_modules:
                continue
            position, _ = child_frame(parent, face, 0)  # the roll does not move the cell
            if position in occupied:
                continue
            outputs = cppn(*(float(p) for p in position), float(parent.depth + 1))
            module_type = MODULE_TYPES[_argmax(outputs[:3])]
            if module_type is None:
                continue
            rotation = ROTATIONS[_argmax(outputs[3:])]
            position, orientation = child_frame(parent, face, rotation)
            module = PlacedModule(
                len(specs), module_type, parent.id, face, rotation, position, orientation, parent.depth + 1
            )
            specs.append(ModuleSpec(module.id, module_type, parent.id, face, rotation))
            occupied.add(position)
            queue.append(module)
    return specs


def develop(genotype: BodyGenotype, *, max_modules: int = MAX_MODULES) -> Body:
    """Genotype -> placed body (SPEC 2 development)."""
    return build_body(develop_specs(genotype, max_modules=max_modules))


# --- variation -------------------------------------------------------------------------------


def _creates_cycle(genotype: BodyGenotype, source: int, target: int) -> bool:
    """Whether adding ``source -> target`` would close a loop (is source reachable from target)."""
    outgoing: dict[int, list[int]] = {}
    for c in genotype.connections:
        outgoing.setdefault(c.source, []).append(c.target)
    stack, seen = [target], set()
    while stack:
        node = stack.pop()
        if node == source:
            return True
        if node in seen:
            continue
        seen.add(node)
        stack.extend(outgoing.get(node, ()))
    return False


def _mutate_weights(genotype: BodyGenotype, rng: np.random.Generator, neat: NeatParameters) -> BodyGenotype:
    connections = []
    for c in genotype.connections:
        if rng.random() < neat.weight_replacement_probability:
            weight = rng.uniform(-neat.weight_replacement_power, neat.weight_replacement_power)
        else:
            weight = c.weight + rng.uniform(-neat.weight_mutation_power, neat.weight_mutation_power)
        connections.append(replace(c, weight=float(np.clip(weight, -neat.max_weight, neat.max_weight))))
    return BodyGenotype(genotype.nodes, tuple(connections))


def _add_connection(genotype: BodyGenotype, rng: np.random.Generator) -> BodyGenotype:
    existing = {(c.source, c.target) for c in genotype.connections}
    sources = [n.id for n in genotype.nodes if n.kind != "output"]
    targets = [n.id for n in genotype.nodes if n.kind != "input"]
    candidates = [
        (s, t)
        for s in sources
        for t in targets
        if s != t and (s, t) not in existing and not _creates_cycle(genotype, s, t)
    ]
    if not candidates:
        return genotype
    s, t = candidates[int(rng.integers(len(candidates)))]
    return _sorted(genotype.nodes, genotype.connections + (_connection(s, t, rng.uniform(-1.0, 1.0)),))


def _remove_connection(genotype: BodyGenotype, rng: np.random.Generator) -> BodyGenotype:
    if len(genotype.connections) <= 1:
        return genotype
    drop = int(rng.integers(len(genotype.connections)))
    kept = [c for i, c in enumerate(genotype.connections) if i != drop]
    # Hidden nodes left without any connection are removed with it.
    used = {c.source for c in kept} | {c.target for c in kept}
    nodes = [n for n in genotype.nodes if n.kind != "hidden" or n.id in used]
    return _sorted(nodes, kept)


def _add_node(genotype: BodyGenotype, rng: np.random.Generator) -> BodyGenotype:
    enabled = [c for c in genotype.connections if c.enabled]
    if not enabled:
        return genotype
    split = enabled[int(rng.integers(len(enabled)))]
    ids = {n.id for n in genotype.nodes}
    nth = 0
    while split_node_id(split, nth) in ids:
        nth += 1
    node = NodeGene(split_node_id(split, nth), "hidden", ACTIVATIONS[int(rng.integers(len(ACTIVATIONS)))])
    connections = [c if c is not split else replace(c, enabled=False) for c in genotype.connections]
    # NEAT: the incoming link gets weight 1, the outgoing one the old weight.
    connections += [_connection(split.source, node.id, 1.0), _connection(node.id, split.target, split.weight)]
    return _sorted(genotype.nodes + (node,), connections)


def _change_activation(genotype: BodyGenotype, rng: np.random.Generator) -> BodyGenotype:
    mutable = [i for i, n in enumerate(genotype.nodes) if n.kind != "input"]
    i = mutable[int(rng.integers(len(mutable)))]
    nodes = list(genotype.nodes)
    nodes[i] = replace(nodes[i], activation=ACTIVATIONS[int(rng.integers(len(ACTIVATIONS)))])
    return BodyGenotype(tuple(nodes), genotype.connections)


def _mutate_once(genotype: BodyGenotype, rng: np.random.Generator, neat: NeatParameters) -> BodyGenotype:
    weights = np.array(
        [neat.add_node, neat.add_connection, neat.remove_connection, neat.weight_mutation, neat.activation_change]
    )
    operator = int(rng.choice(len(weights), p=weights / weights.sum()))
    if operator == 0:
        return _add_node(genotype, rng)
    if operator == 1:
        return _add_connection(genotype, rng)
    if operator == 2:
        return _remove_connection(genotype, rng)
    if operator == 3:
        return _mutate_weights(genotype, rng, neat)
    return _change_activation(genotype, rng)


def mutate(genotype: BodyGenotype, rng: np.random.Generator, *, neat: NeatParameters = DEFAULT_NEAT) -> BodyGenotype:
    """One NEAT mutation, its operator picked by roulette over ``neat``'s probabilities."""
    return _mutate_once(genotype, rng, neat)


def crossover(fitter: BodyGenotype, other: BodyGenotype, rng: np.random.Generator) -> BodyGenotype:
    """NEAT crossover aligned by innovation number.

    The child keeps the fitter parent's structure (its disjoint and excess genes, as NEAT does
    for unequal fitness), so it stays feed-forward. A gene both parents carry takes its weight
    from either with equal chance; a gene disabled in either parent stays disabled with
    probability 0.75. Nodes both carry take their activation from either parent.
    """
    other_connections = {c.innovation: c for c in other.connections}
    connections = []
    for c in fitter.connections:
        match = other_connections.get(c.innovation)
        if match is None:
            connections.append(c)
            continue
        weight = c.weight if rng.random() < 0.5 else match.weight
        enabled = True
        if not (c.enabled and match.enabled):
            enabled = not (rng.random() < 0.75)
        connections.append(replace(c, weight=weight, enabled=enabled))
    other_nodes = {n.id: n for n in other.nodes}
    nodes = []
    for n in fitter.nodes:
        match = other_nodes.get(n.id)
        if n.kind != "input" and match is not None and rng.random() < 0.5:
            n = replace(n, activation=match.activation)
        nodes.append(n)
    return BodyGenotype(tuple(nodes), tuple(connections))


# --- JSON ------------------------------------------------------------------------------------


def genotype_to_dict(genotype: BodyGenotype) -> dict[str, Any]:
    """A JSON-ready document (weights as JSON numbers: exact round trip of float64)."""
    return {
        "format": "cppn",
        "version": 1,
        "nodes": [{"id": n.id, "kind": n.kind, "activation": n.activation} for n in genotype.nodes],
        "connections": [
            {
                "innovation": c.innovation,
                "source": c.source,
                "target": c.target,
                "weight": c.weight,
                "enabled": c.enabled,
            }
            for c in genotype.connections
        ],
    }


class BodyGenotypeError(ValueError):
    """A body genotype document that is not a valid CPPN; the message is one line."""


def genotype_from_dict(data: Any) -> BodyGenotype:
    """Read a document written by :func:`genotype_to_dict`, checking it is a valid CPPN."""
    if not isinstance(data, dict):
        raise BodyGenotypeError("body genotype: expected a JSON object with format 'cppn'")
    try:
        if data.get("format") != "cppn" or data.get("version") != 1:
            raise BodyGenotypeError("body genotype: expected format 'cppn', version 1")
        nodes = tuple(NodeGene(int(n["id"]), str(n["kind"]), n["activation"]) for n in data["nodes"])
        connections = tuple(
            ConnectionGene(
                int(c["innovation"]), int(c["source"]), int(c["target"]), float(c["weight"]), bool(c["enabled"])
            )
            for c in data["connections"]
        )
    except (AttributeError, KeyError, TypeError, ValueError) as error:
        if isinstance(error, BodyGenotypeError):
            raise
        raise BodyGenotypeError(
            f"body genotype: expected nodes and connections ({error.__class__.__name__}: {error})"
        ) from None
    ids = {n.id for n in nodes}
    for n in nodes:
        if n.kind not in ("input", "output", "hidden"):
            raise BodyGenotypeError(
                f"body genotype: node {n.id}.kind: expected input, output or hidden, got {n.kind!r}"
            )
        if n.kind != "input" and n.activation not in ACTIVATIONS:
            raise BodyGenotypeError(f"body genotype: node {n.id}.activation: expected one of {', '.join(ACTIVATIONS)}")
    if not set(INPUT_IDS) | set(OUTPUT_IDS) <= ids:
        raise BodyGenotypeError("body genotype: nodes: expected the 5 input and 5 output nodes")
    for c in connections:
        if c.source not in ids or c.target not in ids:
            raise BodyGenotypeError(
                f"body genotype: connection {c.innovation}: expected existing source and target nodes"
            )
    genotype = _sorted(nodes, connections)
    try:
        _topological_order(genotype)
    except ValueError as error:
        raise BodyGenotypeError(f"body genotype: connections: {error}") from None
    return genotype
