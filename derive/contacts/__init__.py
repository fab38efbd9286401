"""Contact modes (which wheels roll, which slide) and the explicit and implicit dynamics
of each (dynamics.py), the velocity reset, the kinematics and the energy (resets.py)."""
