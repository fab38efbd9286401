"""One backend per target: CasADi (casadi.py, from the program IR) and C (c/)."""
