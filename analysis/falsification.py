"""Falsification: a global search of the unit hypercube for the least value of a task's output.

The task's inputs are a point u of [0, 1]^dimension that ``to_item`` maps to a task item (bridge, site, seeds,
fault...); the search minimises ``task(to_item(u))[key]`` (a robustness margin) with a stated budget of task
evaluations, where a plain Monte Carlo would wait for a bad case to turn up. Every evaluation runs through
`run_batch`, so a search runs on Dask and resumes from a checkpoint: the same seed proposes the same points,
whose records are read back instead of run.

- ``"differential_evolution"`` (scipy, ``updating="deferred"``): the whole population of a generation is one
  batch, ``<name>_g<k>`` (k = 0 the Latin-hypercube start, then one per generation).
- ``"dual_annealing"`` (scipy, generalised simulated annealing with its L-BFGS-B local search on finite
  differences): one evaluation after the other, batches of one, ``<name>_e<k>``; it stops when the budget is
  spent, also inside a local search.

A value None is a refusal (the task says the start was refused), not a failure; a task's exception is an
error, kept with its message. Neither stops the search: the optimiser sees a penalty, the largest finite
value seen so far plus `PENALTY_STEP`, so it is steered away from them as from a good case.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Callable

import numpy as np
from scipy.optimize import differential_evolution, dual_annealing
from scipy.stats import qmc

from .batch import Runner, Task, run_batch
from .errors import AnalysisError
from .sampling import uniform_samples

__all__ = ["FALSIFICATION_METHODS", "FalsificationResult", "MIN_BUDGET", "PENALTY_STEP", "falsify", "monte_carlo_worst"]

#: The search methods of `falsify`.
FALSIFICATION_METHODS = ("differential_evolution", "dual_annealing")
#: The least budget of task evaluations: two generations of the smallest population scipy's differential
#: evolution accepts.
MIN_BUDGET = 10
#: The smallest population of differential evolution (scipy needs at least 5 members).
MIN_POPULATION = 5
#: Generations the population is sized for: 15 members per dimension (scipy's default) unless the budget
#: would then allow fewer than this many, which would leave a near-random sample with little to evolve.
MIN_GENERATIONS = 10
#: What a refused or failed evaluation costs the optimiser above the largest finite value seen so far
#: [the key's unit]: worse than every case seen, so the search neither seeks them nor stalls on them.
PENALTY_STEP = 1.0
#: The largest seed (seeds are unsigned 32-bit integers, as OpenTURNS' generator takes them).
MAX_SEED = 2**32 - 1


def _integer(name: str, value: object, low: int, high: int | None = None, meaning: str = "") -> int:
    """An integer parameter checked against its range, or an AnalysisError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low \
            or (high is not None and value > high):
        allowed = f"in [{low}, {high}]" if high is not None else f"≥ {low}"
        raise AnalysisError(f"{name}{meaning}: must be an integer {allowed}, got {value!r}")
    return int(value)


def check_search(task: object, dimension: object, to_item: object, seed: object, key: object) -> int:
    """The arguments every unit-cube search shares, checked before any work.

    Parameters
    ----------
    task : object
        Must be callable (item -> dict of outputs).
    dimension : object
        Must be an integer ≥ 1 (coordinates of the unit hypercube).
    to_item : object
        Must be callable (point of the unit cube -> task item).
    seed : object
        Must be an integer in [0, `MAX_SEED`].
    key : object
        Must be a non-empty str (the output searched).

    Returns
    -------
    int
        The dimension; an AnalysisError names the first argument that is wrong.
    """
    if not callable(task):
        raise AnalysisError(f"task: must be callable (item -> dict of outputs), got {task!r}")
    if not callable(to_item):
        raise AnalysisError(f"to_item: must be callable (point of [0, 1]^dimension -> task item), got {to_item!r}")
    dimension = _integer("dimension", dimension, 1, meaning=" (coordinates of the unit hypercube)")
    _integer("seed", seed, 0, MAX_SEED, " (of the random draws)")
    if not isinstance(key, str) or not key:
        raise AnalysisError(f"key: must be the name of a numeric output of the task, got {key!r}")
    return dimension


class UnitCubeEvaluations:
    """Points of the unit cube run as batches through `run_batch`, every evaluation kept in order.

    Parameters
    ----------
    runner : Runner
        Where the batches run.
    name : str
        The batches' names start with it (their checkpoint files).
    task : callable
        item -> dict of outputs.
    to_item : callable
        Point (numpy array of the unit cube) -> the task's item.
    key : str
        The output read as each evaluation's value.
    context : object
        Whatever else the outputs depend on, for the batches' fingerprints.
    checkpoint : Path or None
        Folder of the checkpoints.
    progress : callable or None
        Called with lines of progress text.
    component : str, optional
        When given, ``outputs[key]`` is a dict (or None for a refusal) and the value is its entry `component`:
        one component of a series system.
    shared : dict, optional
        Records by point (``point.tobytes()`` -> (ok, outputs, error)), read before running a point and filled
        with every point run: evaluations shared between estimates of one task (a series system's components).
    """

    def __init__(self, runner: Runner, name: str, task: Task, to_item: Callable[[np.ndarray], dict], key: str,
                 context: object, checkpoint: Path | None, progress: Callable[[str], None] | None,
                 component: str | None = None, shared: dict | None = None) -> None:
        self.runner, self.name, self.task, self.to_item, self.key = runner, name, task, to_item, key
        self.context, self.checkpoint, self.progress = context, checkpoint, progress
        self.component, self.shared = component, {} if shared is None else shared
        self.fresh = 0  # evaluations run here, not read from `shared`
        self.points: list[np.ndarray] = []
        self.values: list[float] = []
        self.outputs: list[dict | None] = []
        self.refused: list[bool] = []
        self.error_messages: list[str] = []
        self.errored: list[bool] = []

    def run(self, batch: str, points: np.ndarray) -> np.ndarray:
        """Run one batch of points; their values, NaN where refused or failed.

        Parameters
        ----------
        batch : str
            The batch's name (its checkpoint file's stem).
        points : numpy.ndarray
            (m, dimension) points of the unit cube.

        Returns
        -------
        numpy.ndarray
            (m,) values of `key`.
        """
        points = np.atleast_2d(np.asarray(points, dtype=float))
        fresh = [u for u in points if u.tobytes() not in self.shared]
        if fresh:
            sweep = run_batch(self.runner, batch, self.task, [self.to_item(u) for u in fresh],
                              context={"key": self.key, "context": self.context}, checkpoint=self.checkpoint,
                              progress=self.progress)
            self.shared.update((u.tobytes(), (r.ok, r.outputs, r.error)) for u, r in zip(fresh, sweep.records))
            self.fresh += len(fresh)
        values = np.full(len(points), np.nan)
        for k, u in enumerate(points):
            ok, outputs, error = self.shared[u.tobytes()]
            value, why = (None, error) if not ok else self._value(outputs)
            refused = ok and why is None and value is None
            if why is not None:
                self.error_messages.append(why)
            elif not refused:
                values[k] = value
            self.points.append(u)
            self.values.append(values[k])
            self.outputs.append(outputs)
            self.refused.append(refused)
            self.errored.append(why is not None)
        return values

    def _value(self, outputs: dict) -> tuple[float | None, str | None]:
        """(value, None), (None, None) for a refusal, or (None, why) if the outputs have no usable value."""
        if not isinstance(outputs, dict) or self.key not in outputs:
            return None, f"outputs have no {self.key!r}"
        value = outputs[self.key]
        if self.component is not None and value is not None:
            if not isinstance(value, dict) or self.component not in value:
                return None, f"outputs[{self.key!r}] has no {self.component!r}"
            value = value[self.component]
        if value is None:
            return None, None
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                or math.isnan(value):
            return None, f"outputs[{self.key!r}] is not a number: {value!r}"
        return float(value), None

    @property
    def count(self) -> int:
        """Evaluations run so far.

        Returns
        -------
        int
            The number of points evaluated.
        """
        return len(self.values)

    def worst(self) -> tuple[np.ndarray | None, float | None, dict | None, int | None]:
        """The evaluation of least value.

        Returns
        -------
        tuple
            (point, value, outputs, 1-based evaluation count when first reached); all None if no evaluation
            has a value.
        """
        values = np.asarray(self.values, dtype=float)
        if np.isnan(values).all():
            return None, None, None, None
        k = int(np.nanargmin(values))
        return self.points[k].copy(), float(values[k]), self.outputs[k], k + 1

    def sample_array(self, dimension: int) -> np.ndarray:
        """The points evaluated, in evaluation order.

        Parameters
        ----------
        dimension : int
            Columns of the array (for an empty one).

        Returns
        -------
        numpy.ndarray
            (evaluations, dimension).
        """
        return np.array(self.points, dtype=float).reshape(-1, dimension)


@dataclass(frozen=True)
class FalsificationResult:
    """A search for the least value of a task's output over the unit hypercube, with every evaluation.

    Parameters
    ----------
    method : str
        ``"differential_evolution"``, ``"dual_annealing"`` or ``"monte_carlo"``.
    budget : int
        The evaluations allowed.
    evaluations : int
        The evaluations run (≤ budget).
    samples : numpy.ndarray
        (evaluations, dimension) points of the unit cube, in evaluation order.
    values : numpy.ndarray
        (evaluations,) the output's values; NaN for refused and failed evaluations.
    refusals : int
        Evaluations whose value was None (the start was refused).
    errors : int
        Evaluations whose task raised, or whose outputs had no numeric value.
    error_messages : tuple of str
        Their messages, in evaluation order.
    best_u : numpy.ndarray or None
        The point of the least value (None if no evaluation had one).
    best_value : float or None
        The least value.
    best_outputs : dict or None
        The task's outputs there.
    found_after : int or None
        The 1-based evaluation count at which the least value was first reached.
    """

    method: str
    budget: int
    evaluations: int
    samples: np.ndarray
    values: np.ndarray
    refusals: int
    errors: int
    error_messages: tuple[str, ...]
    best_u: np.ndarray | None
    best_value: float | None
    best_outputs: dict | None
    found_after: int | None

    def running_minimum(self) -> np.ndarray:
        """The least value found after each evaluation (the search's progress, for a figure).

        Returns
        -------
        numpy.ndarray
            (evaluations,) non-increasing; NaN until the first evaluation with a value.
        """
        return np.fmin.accumulate(self.values) if len(self.values) else np.array([])


def _result(method: str, budget: int, dimension: int, runs: UnitCubeEvaluations) -> FalsificationResult:
    best_u, best_value, best_outputs, found_after = runs.worst()
    return FalsificationResult(method, budget, runs.count, runs.sample_array(dimension),
                               np.asarray(runs.values, dtype=float), int(sum(runs.refused)), int(sum(runs.errored)),
                               tuple(runs.error_messages), best_u, best_value, best_outputs, found_after)


class _Objective:
    """The optimiser's objective: batches of points evaluated, refusals and errors penalised."""

    def __init__(self, runs: UnitCubeEvaluations, budget: int, prefix: str) -> None:
        self.runs, self.budget, self.prefix = runs, budget, prefix
        self.batches = 0
        self.largest = -math.inf

    def penalty(self) -> float:
        """What a refused or failed evaluation is worth to the optimiser: `PENALTY_STEP` above the largest value."""
        return (self.largest if math.isfinite(self.largest) else 0.0) + PENALTY_STEP

    def penalised(self, points: np.ndarray) -> np.ndarray:
        """The values of a batch, refusals and errors replaced by the penalty; once the budget is spent, the
        penalty without running anything (dual annealing's local search may ask beyond its ``maxfun``)."""
        points = np.clip(np.atleast_2d(points), 0.0, 1.0)
        if self.runs.count + len(points) > self.budget:
            return np.full(len(points), self.penalty())
        values = self.runs.run(f"{self.runs.name}_{self.prefix}{self.batches}", points)
        self.batches += 1
        if np.isfinite(values).any():
            self.largest = max(self.largest, float(np.nanmax(values[np.isfinite(values)])))
        return np.where(np.isnan(values), self.penalty(), values)

    def map(self, func: Callable, rows) -> list[float]:
        """scipy's map-like ``workers``: a generation's members as one batch (`func` is not called).

        Parameters
        ----------
        func : callable
            scipy's wrapped objective (the batch replaces it).
        rows : iterable of numpy.ndarray
            The members.

        Returns
        -------
        list of float
            Their penalised values.
        """
        return self.penalised(np.array(list(rows), dtype=float)).tolist()

    def one(self, u: np.ndarray) -> float:
        """One point's penalised value (a batch of one).

        Parameters
        ----------
        u : numpy.ndarray
            The point.

        Returns
        -------
        float
            Its penalised value.
        """
        return float(self.penalised(u)[0])


def population_size(dimension: int, budget: int) -> int:
    """Members of differential evolution's population for a budget (`MIN_GENERATIONS`, `MIN_POPULATION`).

    Parameters
    ----------
    dimension : int
        Coordinates searched.
    budget : int
        Evaluations allowed.

    Returns
    -------
    int
        15 per dimension, fewer if the budget would not allow `MIN_GENERATIONS`, at least `MIN_POPULATION`.
    """
    return max(MIN_POPULATION, min(15 * dimension, budget // MIN_GENERATIONS))


def falsify(runner: Runner, name: str, task: Task, dimension: int, to_item: Callable[[np.ndarray], dict], *,
            budget: int, seed: int, method: str = "differential_evolution", key: str = "margin",
            checkpoint: Path | None = None, progress: Callable[[str], None] | None = None,
            context: object = None) -> FalsificationResult:
    """Search the unit hypercube for the least ``task(to_item(u))[key]`` within a budget of evaluations.

    Parameters
    ----------
    runner : Runner
        Where the batches run.
    name : str
        The search's name; its batches are ``<name>_g<k>`` (differential evolution) or ``<name>_e<k>``.
    task : callable
        item -> dict of outputs, picklable; ``outputs[key]`` None means a refused start.
    dimension : int
        Coordinates of the unit hypercube, ≥ 1.
    to_item : callable
        Point u of [0, 1]^dimension (numpy array) -> the task's item (JSON-able dict).
    budget : int
        Task evaluations allowed, ≥ `MIN_BUDGET`. Differential evolution runs whole generations of
        `population_size` members, so it may leave up to a population unspent.
    seed : int
        Seed of the search, in [0, `MAX_SEED`]: the same seed proposes the same points.
    method : str
        One of `FALSIFICATION_METHODS`.
    key : str
        The output minimised.
    checkpoint : Path, optional
        Folder of the batches' checkpoints: a re-run with the same arguments reads them back.
    progress : callable, optional
        Called with lines of progress text.
    context : object, optional
        Whatever else the task's outputs depend on, for the checkpoints' fingerprints.

    Returns
    -------
    FalsificationResult
        Every evaluation, the least value, where and when it was found.
    """
    dimension = check_search(task, dimension, to_item, seed, key)
    budget = _integer("budget", budget, MIN_BUDGET, meaning=" (task evaluations)")
    if method not in FALSIFICATION_METHODS:
        raise AnalysisError(f"method: one of {', '.join(FALSIFICATION_METHODS)}, got {method!r}")
    runs = UnitCubeEvaluations(runner, name, task, to_item, key, context, checkpoint, progress)
    bounds = [(0.0, 1.0)] * dimension
    if method == "differential_evolution":
        objective = _Objective(runs, budget, "g")
        members = population_size(dimension, budget)
        start = qmc.LatinHypercube(d=dimension, seed=np.random.default_rng(seed)).random(members)
        try:
            differential_evolution(objective.one, bounds, maxiter=budget // members - 1, init=start, tol=0.0,
                                   polish=False, updating="deferred", workers=objective.map,
                                   seed=np.random.default_rng(seed))
        except RuntimeError as exc:  # scipy's wrapping of a ValueError raised in its map: an AnalysisError of ours
            if not isinstance(exc.__cause__, AnalysisError):
                raise
            raise AnalysisError(str(exc.__cause__)) from exc.__cause__
    else:
        dual_annealing(_Objective(runs, budget, "e").one, bounds, maxfun=budget, seed=np.random.default_rng(seed))
    if progress:
        best = runs.worst()[1]
        progress(f"{name}: {method}, {runs.count} of {budget} evaluations, least {key} {best}")
    return _result(method, budget, dimension, runs)


def unit_cube_samples(dimension: int, n: int, seed: int) -> np.ndarray:
    """Independent uniform points of [0, 1)^dimension (`uniform_samples` on unit ranges).

    Parameters
    ----------
    dimension : int
        Coordinates.
    n : int
        Points, ≥ 1.
    seed : int
        Seed of the draws.

    Returns
    -------
    numpy.ndarray
        (n, dimension).
    """
    unit = [SimpleNamespace(name=f"u{k}", low=0.0, high=1.0) for k in range(dimension)]
    return uniform_samples(unit, n, seed)


def monte_carlo_worst(runner: Runner, name: str, task: Task, dimension: int, to_item: Callable[[np.ndarray], dict],
                      *, n: int, seed: int, key: str = "margin", checkpoint: Path | None = None,
                      progress: Callable[[str], None] | None = None, context: object = None) -> FalsificationResult:
    """The least ``task(to_item(u))[key]`` over n uniform points, as one batch: the search's yardstick.

    Parameters
    ----------
    runner : Runner
        Where the batch runs.
    name : str
        The batch's name (its checkpoint file).
    task : callable
        item -> dict of outputs, picklable; ``outputs[key]`` None means a refused start.
    dimension : int
        Coordinates of the unit hypercube, ≥ 1.
    to_item : callable
        Point u of [0, 1)^dimension -> the task's item.
    n : int
        Points, ≥ 1 (the search's budget, for a comparison).
    seed : int
        Seed of the draws, in [0, `MAX_SEED`].
    key : str
        The output whose least value is sought.
    checkpoint : Path, optional
        Folder of the batch's checkpoint.
    progress : callable, optional
        Called with lines of progress text.
    context : object, optional
        Whatever else the task's outputs depend on, for the checkpoint's fingerprint.

    Returns
    -------
    FalsificationResult
        Method ``"monte_carlo"``, budget n.
    """
    dimension = check_search(task, dimension, to_item, seed, key)
    n = _integer("n", n, 1, meaning=" (uniform draws)")
    runs = UnitCubeEvaluations(runner, name, task, to_item, key, context, checkpoint, progress)
    runs.run(name, unit_cube_samples(dimension, n, seed))
    return _result("monte_carlo", n, dimension, runs)
