"""Loaded first in every worker process of a local cluster (Dask's worker preload): the worker ignores SIGINT.

Ctrl-C reaches every process of the terminal's group; the study's own process is interrupted and closes the
cluster, instead of every worker printing its own traceback.
"""
import signal
import threading

__all__: list[str] = []

if threading.current_thread() is threading.main_thread():
    signal.signal(signal.SIGINT, signal.SIG_IGN)
