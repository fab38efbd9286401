"""Friction laws at the wheel-ground contacts, one module per law."""
