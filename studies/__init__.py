"""Runnable studies, one script each, and their shared plotting."""
