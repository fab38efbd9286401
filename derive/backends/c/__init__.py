"""The C backend: the dynamics files (dynamics.py, the MX emitter emit_mx.py) and the files
filled from templates/ (the hybrid core); the SX-to-C emitter is wmrgen/base/c_emit.py (the
runtime's estimator exports use it too)."""
