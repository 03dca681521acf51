"""Monte Carlo robustness: how often a case breaks the tension limit, goes slack or overruns its time.

Samples are independent and uniform over the factor ranges of `studies.analysis.ranges` (a seeded numpy
Generator), run as one batch. Probabilities carry Wilson score intervals (exact enough at 0 or n events,
where the normal approximation collapses to zero width).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .batch import Runner, SweepResult, Task, run_batch
from .cases import OVERRUN_FACTOR
from .ranges import Factor, item_maker

CONF_LEVEL = 0.95
_Z = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(events: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion."""
    if n == 0:
        return 0.0, 1.0
    p = events / n
    centre = (p + _Z**2 / (2 * n)) / (1 + _Z**2 / n)
    half = _Z * math.sqrt(p * (1 - p) / n + _Z**2 / (4 * n * n)) / (1 + _Z**2 / n)
    low = 0.0 if events == 0 else max(0.0, centre - half)
    high = 1.0 if events == n else min(1.0, centre + half)
    return low, high


def probability(events: int, n: int) -> dict:
    low, high = wilson_interval(events, n)
    return {"p": events / n if n else None, "ci_low": low, "ci_high": high, "events": int(events)}


def uniform_samples(factors: tuple[Factor, ...], n: int, seed: int) -> np.ndarray:
    """n independent rows, each factor uniform over its range."""
    rng = np.random.default_rng(seed)
    low = np.array([f.low for f in factors])
    high = np.array([f.high for f in factors])
    return low + (high - low) * rng.random((n, len(factors)))


@dataclass
class RobustnessResult:
    summary: dict
    sweep: SweepResult
    samples: np.ndarray


def robustness(sweep: SweepResult, nominal_lowering_time_s: float, tension_max_N: float) -> dict:
    """Event probabilities over the runs that completed; failed runs are counted and listed, not dropped."""
    ok = [r.outputs for r in sweep.records if r.ok]
    n = len(ok)
    threshold = OVERRUN_FACTOR * nominal_lowering_time_s
    exceeded = sum(o["peak_tension_N"] > tension_max_N for o in ok)
    slack = sum(bool(o["slack"]) for o in ok)
    not_reached = sum(o["lowering_time_s"] is None for o in ok)
    overrun = sum(o["lowering_time_s"] is None or o["lowering_time_s"] > threshold for o in ok)
    return {
        "samples": len(sweep.records), "completed": n, "failed": len(sweep.records) - n,
        "p_tension_exceeded": probability(exceeded, n), "p_slack": probability(slack, n),
        "p_overrun": probability(overrun, n), "p_end_not_reached": probability(not_reached, n),
        "tension_max_N": tension_max_N, "overrun_threshold_s": threshold,
        "nominal_lowering_time_s": nominal_lowering_time_s, "conf_level": CONF_LEVEL,
        "peak_tension_N": _quantiles([o["peak_tension_N"] for o in ok]),
        "lowering_time_s": _quantiles([o["lowering_time_s"] for o in ok if o["lowering_time_s"] is not None]),
    }


def _quantiles(values: list[float]) -> dict:
    if not values:
        return {}
    v = np.asarray(values, dtype=float)
    return {"mean": float(v.mean()), "p05": float(np.quantile(v, 0.05)), "p50": float(np.quantile(v, 0.5)),
            "p95": float(np.quantile(v, 0.95)), "min": float(v.min()), "max": float(v.max())}


def run_monte_carlo(runner: Runner, name: str, task: Task, factors: tuple[Factor, ...], base, n: int, seed: int,
                    nominal_lowering_time_s: float, tension_max_N: float, *, checkpoint: Path | None = None,
                    context: object = None, progress=None) -> RobustnessResult:
    """Sample, run the batch, count the events."""
    x = uniform_samples(factors, n, seed)
    make = item_maker(factors, base)
    sweep = run_batch(runner, name, task, [make(row) for row in x], context={"seed": seed, "context": context},
                      checkpoint=checkpoint, progress=progress)
    summary = robustness(sweep, nominal_lowering_time_s, tension_max_N)
    summary["seed"] = seed
    return RobustnessResult(summary, sweep, x)
