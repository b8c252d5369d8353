"""The simulator: a robot description becomes a MuJoCo model (``model``, ``collision``) on a
terrain (``terrain``), is run under a protocol with its controller (``evaluator``, with the
machine-independent arithmetic of ``exact``), in parallel (``parallel``), rendered (``render``);
the physical parameters a lab calibrates are ``robot_physics``.

Imports: ``shared_cpg`` only (and MuJoCo, NumPy); nothing else of ``sim``.
"""
