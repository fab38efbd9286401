"""Human-readable reports of a derivation: the equations (equations.py)."""
