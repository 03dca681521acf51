"""Global sensitivity with SALib: Sobol indices (Saltelli sampling, Jansen estimators) and Morris screening.

The pipeline is the same for a lowering case and for a test function with known indices: sample with
SALib, run every sample as a batch on the runner (`studies.analysis.batch`), analyse with SALib. A task
returns a dict of outputs; an output that is None for a sample is replaced by its `censor` value if one
is given (a lowering that never ends counts at the simulated horizon), otherwise the indices of that
output are not computed. Indices are never computed from an incomplete sample: failed runs are reported.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from SALib.analyze import morris as morris_analyze
from SALib.analyze import sobol as sobol_analyze
from SALib.sample import morris as morris_sample
from SALib.sample import sobol as sobol_sample

from .batch import Runner, SweepResult, Task, run_batch

CONF_LEVEL = 0.95
RESAMPLES = 200
MORRIS_LEVELS = 4


@dataclass
class GlobalResult:
    """Indices per output (None where they could not be computed, with the reason), and the sweep behind them."""

    method: str
    indices: dict[str, dict[str, dict[str, float]] | None]
    sweep: SweepResult
    samples: np.ndarray
    values: dict[str, np.ndarray]
    notes: dict[str, str] = field(default_factory=dict)
    censored: dict[str, int] = field(default_factory=dict)
    seed: int = 0
    base_samples: int = 0


def _matrix(sweep: SweepResult, outputs: tuple[str, ...], censor: dict[str, float]
            ) -> tuple[dict[str, np.ndarray], dict[str, str], dict[str, int]]:
    """Each output over the samples; a note for outputs that cannot be analysed; the censored counts."""
    values, notes, censored = {}, {}, {}
    failed = sweep.failures
    for name in outputs:
        if failed:
            notes[name] = f"{len(failed)} of {len(sweep.records)} runs failed (listed under failures)"
            continue
        column = [r.outputs.get(name) for r in sweep.records]
        missing = sum(v is None for v in column)
        if missing and name not in censor:
            notes[name] = f"undefined for {missing} of {len(column)} samples"
            continue
        censored[name] = missing
        values[name] = np.array([censor[name] if v is None else v for v in column], dtype=float)
    return values, notes, censored


def sobol_samples(problem: dict, n: int, seed: int) -> np.ndarray:
    """Saltelli's scheme on a scrambled Sobol sequence: n·(D + 2) rows (first-order and total indices)."""
    if n < 2 or n & (n - 1):
        raise ValueError(f"the Sobol base sample must be a power of 2, got {n}")
    return sobol_sample.sample(problem, n, calc_second_order=False, scramble=True, seed=seed)


def sobol_indices(problem: dict, y: np.ndarray, seed: int) -> dict[str, dict[str, float]]:
    """{factor: {S1, S1_conf, ST, ST_conf}} (confidence: half-width of the bootstrap interval at CONF_LEVEL)."""
    if np.ptp(y) == 0.0:  # a constant output: nothing to apportion (SALib would divide by zero)
        return {name: {"S1": 0.0, "S1_conf": 0.0, "ST": 0.0, "ST_conf": 0.0} for name in problem["names"]}
    result = sobol_analyze.analyze(problem, y, calc_second_order=False, num_resamples=RESAMPLES,
                                   conf_level=CONF_LEVEL, seed=seed)
    return {name: {key: float(result[key][i]) for key in ("S1", "S1_conf", "ST", "ST_conf")}
            for i, name in enumerate(problem["names"])}


def morris_samples(problem: dict, trajectories: int, seed: int) -> np.ndarray:
    """Morris one-at-a-time trajectories on a MORRIS_LEVELS-level grid: trajectories·(D + 1) rows."""
    return morris_sample.sample(problem, trajectories, num_levels=MORRIS_LEVELS, seed=seed)


def morris_indices(problem: dict, x: np.ndarray, y: np.ndarray, seed: int) -> dict[str, dict[str, float]]:
    """{factor: {mu_star, mu_star_conf, sigma}} of the elementary effects, in the output's unit per range."""
    result = morris_analyze.analyze(problem, x, y, num_resamples=RESAMPLES, conf_level=CONF_LEVEL,
                                    num_levels=MORRIS_LEVELS, seed=seed)
    return {name: {"mu_star": float(result["mu_star"][i]), "mu_star_conf": float(result["mu_star_conf"][i]),
                   "sigma": float(result["sigma"][i])} for i, name in enumerate(problem["names"])}


def run_global(method: str, runner: Runner, name: str, problem: dict, task: Task,
               item_of_row: Callable[[np.ndarray], dict], outputs: tuple[str, ...], n: int, seed: int, *,
               censor: dict[str, float] | None = None, checkpoint: Path | None = None, context: object = None,
               chunk_size: int | None = None, progress=None) -> GlobalResult:
    """Sample (method "sobol": base sample n; "morris": n trajectories), run the batch, analyse every output."""
    if method == "sobol":
        x = sobol_samples(problem, n, seed)
    elif method == "morris":
        x = morris_samples(problem, n, seed)
    else:
        raise ValueError(f"method must be 'sobol' or 'morris', got {method!r}")
    items = [item_of_row(row) for row in x]
    sweep = run_batch(runner, name, task, items, context={"method": method, "seed": seed, "context": context},
                      checkpoint=checkpoint, chunk_size=chunk_size, progress=progress)
    values, notes, censored = _matrix(sweep, outputs, censor or {})
    indices: dict[str, dict | None] = {out: None for out in outputs}
    for out, y in values.items():
        indices[out] = sobol_indices(problem, y, seed) if method == "sobol" else morris_indices(problem, x, y, seed)
    return GlobalResult(method, indices, sweep, x, values, notes, censored, seed, n)


# --- a test function with known indices, run through the same pipeline ----------------------------------

ISHIGAMI_PROBLEM = {"num_vars": 3, "names": ["x1", "x2", "x3"], "bounds": [[-np.pi, np.pi]] * 3}
ISHIGAMI_S1 = {"x1": 0.3139, "x2": 0.4424, "x3": 0.0}  # a = 7, b = 0.1
ISHIGAMI_ST = {"x1": 0.5576, "x2": 0.4424, "x3": 0.2437}


def ishigami_task(item: dict) -> dict:
    """Ishigami's function y = sin x1 + a sin² x2 + b x3⁴ sin x1 (a = 7, b = 0.1) at item["x"]."""
    x = item["x"]
    x1, x2, x3 = x["x1"], x["x2"], x["x3"]
    return {"y": float(np.sin(x1) + 7.0 * np.sin(x2) ** 2 + 0.1 * x3**4 * np.sin(x1))}


def ishigami_item(row: np.ndarray) -> dict:
    return {"x": {name: float(v) for name, v in zip(ISHIGAMI_PROBLEM["names"], row)}}
