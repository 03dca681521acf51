"""Physics-free analysis machinery: batches on Dask, sampling, sensitivity, Monte Carlo, falsification, rare events.

It runs whatever picklable task a study hands it (item dict -> outputs dict) and imports nothing of the
project (not dynamics, ocp, controllers or studies): a factor is any object with ``.name``, ``.low`` and
``.high``; nominal values are a mapping or an object with attributes. Every error it raises is an
`AnalysisError` (a ValueError), raised before any work is done.

>>> from types import SimpleNamespace
>>> import analysis
>>> factors = [SimpleNamespace(name="a", low=0.0, high=1.0), SimpleNamespace(name="b", low=0.0, high=1.0)]
>>> with analysis.Runner("serial") as runner:
...     mc = analysis.run_monte_carlo(runner, "demo", lambda item: {"y": item["a"] + item["b"]}, factors,
...                                   lambda row: {"a": float(row[0]), "b": float(row[1])}, n=200, seed=1)
>>> analysis.event_probabilities(mc.sweep, {"y_above_1.5": lambda o: o["y"] > 1.5})["y_above_1.5"]["events"]
20
"""
from .batch import (CHECKPOINT_MARKER, DEFAULT_CHUNK, DEFAULT_WORKERS, MAX_WORKERS_PER_CORE, SCHEDULER_TIMEOUT_S,
                    SERIAL, Pending, Record, Runner, SweepResult, Task, check_scheduler, checked_checkpoint,
                    code_version, fingerprint, max_workers, remove_checkpoint, run_batch)
from .errors import AnalysisError, RunnerStateError
from .falsification import (FALSIFICATION_METHODS, MIN_BUDGET, PENALTY_STEP, FalsificationResult, falsify,
                            monte_carlo_worst)
from .global_sensitivity import CONF_LEVEL, METHODS, RESAMPLES, GlobalResult, morris_indices, run_global, sobol_indices
from .local import central_elasticities, normaliser, step_items, top
from .monte_carlo import (MonteCarloResult, event_probabilities, probability, quantiles, run_monte_carlo,
                          wilson_interval)
from .rare_events import (COUNT_CONSISTENCY_LEVEL, MIN_CHAINS, MIN_PER_LEVEL, RareEventResult, counts_consistent,
                          crude_monte_carlo, intervals_agree, level_moves, lognormal_interval, subset_cov,
                          subset_simulation)
from .series_system import SAMPLERS, SeriesResult, screening_per_level, series_subset_simulation
from .conditional_sampling import (ACCEPTANCE_TARGET, FLOOR_SLACK_LEVELS, INITIAL_SCALE, StreamPoints,
                                   check_stream_names, conditional_subset_simulation)
from .streams import NEGLIGIBLE_WEIGHT, STREAM_SEED_SPAN, STREAM_TERMS, moved_stream
from .sampling import MORRIS_LEVELS, check_problem, morris_samples, salib_problem, sobol_samples, uniform_samples

__all__ = [
    "ACCEPTANCE_TARGET", "FLOOR_SLACK_LEVELS", "INITIAL_SCALE", "NEGLIGIBLE_WEIGHT", "SAMPLERS", "STREAM_SEED_SPAN",
    "STREAM_TERMS", "StreamPoints", "check_stream_names", "conditional_subset_simulation", "level_moves",
    "moved_stream",
    "AnalysisError", "CHECKPOINT_MARKER", "CONF_LEVEL", "COUNT_CONSISTENCY_LEVEL", "DEFAULT_CHUNK", "DEFAULT_WORKERS", "FALSIFICATION_METHODS",
    "FalsificationResult", "GlobalResult", "MAX_WORKERS_PER_CORE", "METHODS", "MIN_BUDGET", "MIN_CHAINS", "MIN_PER_LEVEL",
    "MORRIS_LEVELS", "MonteCarloResult", "PENALTY_STEP", "Pending", "RESAMPLES", "RareEventResult", "Record",
    "Runner", "RunnerStateError", "SCHEDULER_TIMEOUT_S", "SERIAL", "SweepResult", "Task", "central_elasticities",
    "check_problem", "check_scheduler", "checked_checkpoint", "code_version", "counts_consistent", "crude_monte_carlo",
    "event_probabilities", "falsify", "fingerprint", "intervals_agree", "lognormal_interval", "max_workers",
    "monte_carlo_worst", "morris_indices", "morris_samples", "normaliser", "probability", "quantiles",
    "remove_checkpoint", "run_batch", "run_global", "run_monte_carlo", "salib_problem", "sobol_indices",
    "screening_per_level", "series_subset_simulation", "SeriesResult", "sobol_samples", "step_items", "subset_cov", "subset_simulation", "top", "uniform_samples", "wilson_interval",
]
