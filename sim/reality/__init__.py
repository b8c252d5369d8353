"""The simulator against tracked runs on a real floor: trajectory errors (``trajectory_error``),
the fit of the physical parameters (``calibrate``, the code of ``python -m sim.calibrate``) and
the reality gap (``gap``, the code of ``python -m sim.gap``).

Imports: ``shared_cpg``, ``sim.physics``, ``sim.genome``; never evolution or the report.
"""
