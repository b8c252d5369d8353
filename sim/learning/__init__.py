"""Lifetime learning: RevDE (``revde``, ask/tell) and the other learners behind one interface
(``learners``).

Imports: NumPy and ``shared_cpg`` only.
"""
