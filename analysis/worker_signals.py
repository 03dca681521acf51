"""Dask's worker preload (``distributed.worker.preload``): each worker process of a local cluster ignores SIGINT.

Ctrl-C reaches every process of the terminal's group; the study's own process is interrupted and closes the
cluster, instead of every worker printing its own traceback. The change is made by Dask's ``dask_setup`` hook,
not on import, so that importing this module (a test, a docs tool) leaves the importing process's Ctrl-C alone.
"""
import signal
import threading

__all__: list[str] = []


def dask_setup(worker) -> None:
    """Ignore SIGINT in the worker's process (only its main thread can set a handler; elsewhere nothing changes)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
