"""Simulation side of the toolkit; needs the ``[sim]`` extra (MuJoCo, NumPy).

The top level holds the commands (``python -m sim.evolve``, ``sim.evaluate``, ``sim.export``,
``sim.calibrate``, ``sim.gap``; ``sim.report`` is a package). The library is in rooms, each one
job, importing only the rooms below it (tests/test_import_graph.py):

    physics     the simulator: model, terrain, evaluator, parallel runs, rendering, physical parameters
    genome      body and brain genotypes, morphology
    learning    RevDE and the other learners
    reality     trajectory errors, calibration of the physics, the reality gap
    evolution   the evolution loop, environments, its database (storage)
    report      statistics, figures, the paper's claims (reproduction), report.html
    studies     benchmarks and studies that use the library (nothing imports them)
"""
