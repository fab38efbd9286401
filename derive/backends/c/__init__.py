"""The C backend: the SX-to-C emitter (emit.py), the dynamics files (dynamics.py) and the
files filled from templates/ (the hybrid core)."""
