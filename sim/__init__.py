"""Simulation side of the toolkit: MuJoCo evaluator, terrains, genotypes, RevDE, evolution,
storage, analysis and export. Needs the ``[sim]`` extra (MuJoCo, NumPy)."""
