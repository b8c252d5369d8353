"""Genotypes and what they develop into: the body's CPPN (``body_genotype``), the brain array
(``brain_genotype``) and the body's traits and distances (``morphology``).

Imports: ``shared_cpg`` only (and NumPy); nothing else of ``sim``.
"""
