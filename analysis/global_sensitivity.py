"""Global sensitivity with SALib: Sobol indices (Saltelli sampling, Jansen estimators) and Morris screening.

The pipeline: sample with SALib (`analysis.sampling`), run every sample as a batch on the runner
(`analysis.batch`), analyse with SALib. A task returns a dict of outputs; an output that is None for a
sample is replaced by its `censor` value if one is given (e.g. a run that never ends counts at its
horizon), otherwise the indices of that output are not computed. Indices are never computed from an
incomplete sample: failed runs are reported instead.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from SALib.analyze import morris as morris_analyze
from SALib.analyze import sobol as sobol_analyze

from .batch import Runner, SweepResult, Task, run_batch
from .errors import AnalysisError
from .sampling import MORRIS_LEVELS, check_problem, morris_samples, sobol_samples

__all__ = ["CONF_LEVEL", "METHODS", "RESAMPLES", "GlobalResult", "morris_indices", "run_global", "sobol_indices"]

CONF_LEVEL = 0.95
RESAMPLES = 200
METHODS = ("sobol", "morris")


@dataclass
class GlobalResult:
    """Indices per output (None where they could not be computed, with the reason), and the sweep behind them.

    Parameters
    ----------
    method : str
        ``"sobol"`` or ``"morris"``.
    indices : dict
        {output: {factor: {index name: value}} or None}; see `sobol_indices` and `morris_indices`.
    sweep : SweepResult
        The batch of evaluations.
    samples : numpy.ndarray
        The sampled rows, (runs, D).
    values : dict of str to numpy.ndarray
        Each analysed output over the samples (censored values substituted).
    notes : dict of str to str
        Why an output's indices are None.
    censored : dict of str to int
        How many samples of each analysed output were censored.
    seed : int
        The seed of the sampling and of the bootstrap.
    base_samples : int
        The Sobol base sample, or the number of Morris trajectories.
    """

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


def sobol_indices(problem: dict, y: np.ndarray, seed: int) -> dict[str, dict[str, float]]:
    """First-order and total Sobol indices of one output, with bootstrap confidence half-widths.

    Parameters
    ----------
    problem : dict
        The SALib problem the samples were drawn for.
    y : numpy.ndarray
        The output at each row of `sobol_samples` (same order).
    seed : int
        Seed of the bootstrap.

    Returns
    -------
    dict
        {factor: {"S1", "S1_conf", "ST", "ST_conf"}}; conf: half-width of the interval at CONF_LEVEL.
        A constant output gets zeros (nothing to apportion).
    """
    check_problem(problem)
    y = np.asarray(y, dtype=float)
    d = problem["num_vars"]
    if y.ndim != 1 or y.size == 0 or y.size % (d + 2):
        raise AnalysisError(f"y: must be one value per Sobol sample row, a multiple of D + 2 = {d + 2}, got {y.shape}")
    if np.ptp(y) == 0.0:  # a constant output: nothing to apportion (SALib would divide by zero)
        return {name: {"S1": 0.0, "S1_conf": 0.0, "ST": 0.0, "ST_conf": 0.0} for name in problem["names"]}
    result = sobol_analyze.analyze(problem, y, calc_second_order=False, num_resamples=RESAMPLES,
                                   conf_level=CONF_LEVEL, seed=seed)
    return {name: {key: float(result[key][i]) for key in ("S1", "S1_conf", "ST", "ST_conf")}
            for i, name in enumerate(problem["names"])}


def morris_indices(problem: dict, x: np.ndarray, y: np.ndarray, seed: int) -> dict[str, dict[str, float]]:
    """Morris screening measures of one output.

    Parameters
    ----------
    problem : dict
        The SALib problem the trajectories were drawn for.
    x : numpy.ndarray
        The rows of `morris_samples`.
    y : numpy.ndarray
        The output at each row (same order).
    seed : int
        Seed of the bootstrap.

    Returns
    -------
    dict
        {factor: {"mu_star", "mu_star_conf", "sigma"}} of the elementary effects, in the output's unit.
    """
    check_problem(problem)
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if y.ndim != 1 or x.shape != (y.size, problem["num_vars"]):
        raise AnalysisError(f"x, y: need x of shape (runs, {problem['num_vars']}) and one y per row, "
                            f"got {x.shape} and {y.shape}")
    result = morris_analyze.analyze(problem, x, y, num_resamples=RESAMPLES, conf_level=CONF_LEVEL,
                                    num_levels=MORRIS_LEVELS, seed=seed)
    return {name: {"mu_star": float(result["mu_star"][i]), "mu_star_conf": float(result["mu_star_conf"][i]),
                   "sigma": float(result["sigma"][i])} for i, name in enumerate(problem["names"])}


def run_global(method: str, runner: Runner, name: str, problem: dict, task: Task,
               item_of_row: Callable[[np.ndarray], dict], outputs: tuple[str, ...], n: int, seed: int, *,
               censor: dict[str, float] | None = None, checkpoint: Path | None = None, context: object = None,
               chunk_size: int | None = None, progress: Callable[[str], None] | None = None) -> GlobalResult:
    """Sample, run the batch, analyse every output.

    Parameters
    ----------
    method : str
        ``"sobol"`` (first-order and total indices) or ``"morris"`` (screening).
    runner : Runner
        Where the batch runs.
    name : str
        The sweep's name (its checkpoint file).
    problem : dict
        SALib problem of the factors (`analysis.sampling.salib_problem`).
    task : callable
        item -> dict of outputs, picklable.
    item_of_row : callable
        Sampled row (numpy array, one value per factor) -> the task's item (a JSON-able dict).
    outputs : tuple of str
        The outputs to analyse (keys of the task's dicts), at least one.
    n : int
        Sobol: the base sample (a power of 2); Morris: the number of trajectories (≥ 2).
    seed : int
        Seed of the sampling and of the bootstrap.
    censor : dict of str to float, optional
        Value substituted where an output is None (only for outputs listed here; others get no indices).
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
    GlobalResult
        The indices per output, the notes on those not computed, the sweep and the samples.
    """
    if method not in METHODS:
        raise AnalysisError(f"method: must be one of {METHODS}, got {method!r}")
    outputs = tuple(outputs)
    if not outputs:
        raise AnalysisError("outputs: name at least one output to analyse")
    unknown = sorted(set(censor or {}) - set(outputs))
    if unknown:
        raise AnalysisError(f"censor: {unknown} are not among the outputs {outputs}")
    x = sobol_samples(problem, n, seed) if method == "sobol" else morris_samples(problem, n, seed)
    items = [item_of_row(row) for row in x]
    sweep = run_batch(runner, name, task, items, context={"method": method, "seed": seed, "context": context},
                      checkpoint=checkpoint, chunk_size=chunk_size, progress=progress)
    values, notes, censored = _matrix(sweep, outputs, censor or {})
    indices: dict[str, dict | None] = {out: None for out in outputs}
    for out, y in values.items():
        indices[out] = sobol_indices(problem, y, seed) if method == "sobol" else morris_indices(problem, x, y, seed)
    return GlobalResult(method, indices, sweep, x, values, notes, censored, seed, n)
