"""Checks of the derivation: against the paper's printed equations (paper.py is the paper
verbatim, compare.py the entry-by-entry comparison and its report, descriptor.py the
printed matrices as functions), and against an independent derivation with
sympy.physics.mechanics (independent_route.py)."""
