"""The hybrid automaton of a model, as generated data and functions: the contact modes,
the guards with their roles and dimensionless scales, the thresholds, the resets and
the mode selection (spec.py: the data; functions.py: the CasADi functions every
simulation route and the C core call)."""
