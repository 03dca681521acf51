"""Optimal control of the span lowering (minimum-time rpm schedules)."""
