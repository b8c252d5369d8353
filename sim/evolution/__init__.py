"""The evolution loop of SPEC 8: (mu + lambda) evolution of bodies and brains with RevDE learning.

One *run* evolves ``population_size`` (mu) robots for ``generations`` generations in one
environment (:mod:`sim.evolution.environments`) under one *system*:

* generation 0: mu random robots (a random CPPN with 10 NEAT mutations, a uniform random brain
  genotype) are born;
* every later generation: 2 x lambda binary tournaments with replacement on the fitness after
  learning pick lambda parent pairs; the child's body is the NEAT crossover of the pair (fitter
  parent first) with probability 0.8, else a copy of the fitter parent's, then mutated with
  probability 0.8; its brain genotype is the fitter parent's heritable brain genotype with every
  gene, with probability 0.8, getting N(0, 0.5) added (asexual, SPEC 3);
* every newborn learns: RevDE (:mod:`sim.learning.revde`) searches its brain parameter vector starting
  from the inherited one; fitness before learning = the inherited vector's score, fitness after
  = the best found;
* Lamarckian: the learned vector is written back into the genotype (inverse map), which is
  what the robot passes on; Darwinian: the robot passes on the genotype it inherited. Nothing
  else differs, and both systems start from the same generation 0 for the same seed;
* the best mu - lambda of the previous generation survive beside the lambda children; when the
  terrain of a generation differs from the previous one, every survivor learns again in the new
  terrain from its heritable genotype (Lamarckian survivors then pass on the re-learned
  genotype), and both fitnesses are stored.

Determinism and resume: every random choice comes from a generator derived from
``(seed, environment, run, generation, slot, purpose)`` with ``numpy.random.SeedSequence``, and
MuJoCo evaluations are deterministic, so results never depend on how evaluations are scheduled
over workers, and a run resumed from its last committed generation re-derives exactly the
generators an uninterrupted run would have used. The systems share the derivation (no system in
the key), so Lamarckian and Darwinian runs with the same seed start from identical populations.

Learning runs in lock-step: all learners of a generation (the children and, at a terrain
change, the survivors) ask RevDE for their candidates, every candidate of every learner is
evaluated concurrently through :func:`sim.physics.parallel.evaluate_brains`, and each learner is told
its rewards. A body without hinges has nothing to learn: it is evaluated once and that fitness
stands for every assessment of its budget.

The package, one job per module: :mod:`~sim.evolution.config` (the configuration and presets),
:mod:`~sim.evolution.environments` (the six environments and their schedules),
:mod:`~sim.evolution.streams` (the random streams), :mod:`~sim.evolution.learning` (lock-step
RevDE), :mod:`~sim.evolution.variation` (selection and variation),
:mod:`~sim.evolution.inheritance` (Lamarckian and Darwinian as one strategy object each),
:mod:`~sim.evolution.step` (one generation as ``ask`` and ``tell`` on plain state, returning a
record), :mod:`~sim.evolution.records` (a record as database rows) and
:mod:`~sim.evolution.loop` (:class:`Run`: ask, learn, tell, store, resume); every SQL statement
is in :mod:`~sim.evolution.storage`.
"""

from sim.evolution.config import (
    PRESETS,
    SYSTEMS,
    ConfigError,
    EvolutionConfig,
    config_from_dict,
    config_to_dict,
    database_path,
    planned_evaluations,
    recorded_physics,
)
from sim.evolution.learning import LearningJob, LearningOutcome, learn_all
from sim.evolution.loop import GenerationReport, Run, check_resumable
from sim.evolution.streams import child_streams, stream
from sim.evolution.variation import Individual, make_child_genotypes, select_parents, select_survivors

__all__ = [
    "PRESETS",
    "SYSTEMS",
    "ConfigError",
    "EvolutionConfig",
    "GenerationReport",
    "Individual",
    "LearningJob",
    "LearningOutcome",
    "Run",
    "check_resumable",
    "child_streams",
    "config_from_dict",
    "config_to_dict",
    "recorded_physics",
    "database_path",
    "learn_all",
    "make_child_genotypes",
    "planned_evaluations",
    "select_parents",
    "select_survivors",
    "stream",
]
