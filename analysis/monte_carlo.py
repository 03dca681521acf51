"""Monte Carlo: independent uniform samples run as one batch, event probabilities with Wilson intervals.

Samples are independent and uniform over the factors' ranges (`analysis.sampling.uniform_samples`, a
seeded numpy Generator). Probabilities carry Wilson score intervals, which stay meaningful at 0 or n
events, where the normal approximation collapses to zero width. What counts as an event is the caller's:
`event_probabilities` takes predicates on a run's outputs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .batch import Runner, SweepResult, Task, run_batch
from .errors import AnalysisError
from .sampling import uniform_samples

__all__ = ["CONF_LEVEL", "MonteCarloResult", "event_probabilities", "probability", "quantiles", "run_monte_carlo",
           "wilson_interval"]

CONF_LEVEL = 0.95
_Z = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(events: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion.

    Parameters
    ----------
    events : int
        Number of runs in which the event happened, 0 ≤ events ≤ n.
    n : int
        Number of runs, ≥ 0.

    Returns
    -------
    tuple of float
        (low, high); exactly 0 below at 0 events, exactly 1 above at n events, (0, 1) when n = 0.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise AnalysisError(f"n: must be an integer ≥ 0, got {n!r}")
    if isinstance(events, bool) or not isinstance(events, (int, np.integer)) or not 0 <= events <= n:
        raise AnalysisError(f"events: must be an integer in [0, n = {n}], got {events!r}")
    if n == 0:
        return 0.0, 1.0
    p = events / n
    centre = (p + _Z**2 / (2 * n)) / (1 + _Z**2 / n)
    half = _Z * math.sqrt(p * (1 - p) / n + _Z**2 / (4 * n * n)) / (1 + _Z**2 / n)
    low = 0.0 if events == 0 else max(0.0, centre - half)
    high = 1.0 if events == n else min(1.0, centre + half)
    return low, high


def probability(events: int, n: int) -> dict:
    """An event's estimated probability with its 95 % Wilson interval.

    Parameters
    ----------
    events : int
        Number of runs in which the event happened, 0 ≤ events ≤ n.
    n : int
        Number of runs, ≥ 0.

    Returns
    -------
    dict
        ``{"p": events/n (None if n = 0), "ci_low", "ci_high", "events"}``.
    """
    low, high = wilson_interval(events, n)
    return {"p": events / n if n else None, "ci_low": low, "ci_high": high, "events": int(events)}


def quantiles(values: Sequence[float]) -> dict:
    """Mean, 5/50/95 % quantiles and extremes of a sample.

    Parameters
    ----------
    values : sequence of float
        The sample (may be empty).

    Returns
    -------
    dict
        ``{"mean", "p05", "p50", "p95", "min", "max"}``; empty if `values` is.
    """
    if len(values) == 0:
        return {}
    v = np.asarray(values, dtype=float)
    return {"mean": float(v.mean()), "p05": float(np.quantile(v, 0.05)), "p50": float(np.quantile(v, 0.5)),
            "p95": float(np.quantile(v, 0.95)), "min": float(v.min()), "max": float(v.max())}


def event_probabilities(sweep: SweepResult, events: dict[str, Callable[[dict], bool]]) -> dict:
    """Each event's probability over the runs that completed; failed runs are counted apart, not dropped.

    Parameters
    ----------
    sweep : SweepResult
        The Monte Carlo batch.
    events : dict of str to callable
        Event name -> predicate on a completed run's outputs dict.

    Returns
    -------
    dict
        ``{"samples", "completed", "failed", "conf_level"}`` and, per event, its `probability` over the
        completed runs.
    """
    ok = [r.outputs for r in sweep.records if r.ok]
    summary: dict[str, Any] = {"samples": len(sweep.records), "completed": len(ok),
                               "failed": len(sweep.records) - len(ok), "conf_level": CONF_LEVEL}
    for name, happened in events.items():
        summary[name] = probability(sum(bool(happened(o)) for o in ok), len(ok))
    return summary


@dataclass
class MonteCarloResult:
    """A Monte Carlo batch and the samples behind it.

    Parameters
    ----------
    sweep : SweepResult
        One record per sample, in sample order.
    samples : numpy.ndarray
        The sampled rows, (n, len(factors)).
    seed : int
        The seed of the samples.
    """

    sweep: SweepResult
    samples: np.ndarray
    seed: int


def run_monte_carlo(runner: Runner, name: str, task: Task, factors: Sequence[Any],
                    make_item: Callable[[np.ndarray], dict], n: int, seed: int, *, checkpoint: Path | None = None,
                    context: object = None, chunk_size: int | None = None,
                    progress: Callable[[str], None] | None = None) -> MonteCarloResult:
    """Draw n uniform samples of the factors and run them as one batch.

    Parameters
    ----------
    runner : Runner
        Where the batch runs.
    name : str
        The sweep's name (its checkpoint file).
    task : callable
        item -> dict of outputs, picklable.
    factors : sequence of factor-like objects
        Each with ``.name`` and ``.low`` < ``.high``.
    make_item : callable
        Sampled row (numpy array, one value per factor) -> the task's item (a JSON-able dict).
    n : int
        Number of samples, ≥ 1.
    seed : int
        Seed of the samples.
    checkpoint : Path, optional
        Folder of the batch's checkpoint.
    context : object, optional
        Whatever else the results depend on, for the checkpoint's fingerprint.
    chunk_size : int, optional
        Items per Dask task.
    progress : callable, optional
        Called with lines of progress text.

    Returns
    -------
    MonteCarloResult
        The sweep and the samples; count events with `event_probabilities`.
    """
    x = uniform_samples(factors, n, seed)
    sweep = run_batch(runner, name, task, [make_item(row) for row in x], context={"seed": seed, "context": context},
                      checkpoint=checkpoint, chunk_size=chunk_size, progress=progress)
    return MonteCarloResult(sweep, x, seed)
