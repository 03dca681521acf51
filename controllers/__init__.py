"""Linearisation and damping-controller design."""
