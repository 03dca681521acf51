"""Small failure probabilities: subset simulation (OpenTURNS) and crude Monte Carlo over the unit hypercube.

The event is ``task(to_item(u))[key] < threshold`` with u uniform on [0, 1)^dimension. A value None (a
refused start) is no failure: it counts as safe (+inf in the level statistics) and is counted in
`RareEventResult.refusals`, so the probability is of the whole space, refusals included. A task's exception
is counted in `RareEventResult.errors` and counted as a failure (−inf): an unknown outcome is not taken as
safe, so the estimate is conservative.

Subset simulation (Au & Beck 2001) writes P as P(F_1) · P(F_2 | F_1) ··· with intermediate thresholds, each
the p0-quantile of its level's N values, down to `threshold`. It runs OpenTURNS' ``SubsetSampling`` (modified
Metropolis, component-wise, in standard normal space; ``setBlockSize(p0·N)``, so that each block is one step
of all p0·N Markov chains): every block OpenTURNS asks for is one batch ``<name>_b<k>`` of `run_batch`, so it
runs on Dask and a re-run with the same seed replays the checkpointed batches. The estimate's coefficient of
variation is Au & Beck's eq. 28-29, δ² = Σ_i (1 + γ_i)(1 − p_i)/(p_i N) with γ_1 = 0 (`subset_cov`).

Coordinates that the item maps to discrete choices (a seed = floor(u · 2^31), a fault kind) keep the chains
valid (they leave the conditional distribution invariant), but a proposal that moves such a coordinate jumps to
an unrelated case, which is more often rejected. Where the tail depends on it, the chains repeat a few points,
and at a budget's N the estimate comes out biased low (docs/rare_event_methods.md): a seeded record is better
given as a Gaussian stream to `analysis.conditional_subset_simulation`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import openturns as ot

from .batch import Runner, Task
from .errors import AnalysisError
from .falsification import UnitCubeEvaluations, _integer, check_search, unit_cube_samples
from .monte_carlo import _Z, wilson_interval

__all__ = ["COUNT_CONSISTENCY_LEVEL", "MIN_CHAINS", "MIN_PER_LEVEL", "RareEventResult", "counts_consistent",
           "crude_monte_carlo", "intervals_agree", "level_moves", "lognormal_interval", "subset_cov",
           "subset_simulation"]

#: The tail probability below which a count of failures is taken to contradict an estimate (`counts_consistent`):
#: one chance in a thousand that the estimate is right and the runs were that unlucky.
COUNT_CONSISTENCY_LEVEL = 1e-3

#: The relative tolerance of "at or below the probability floor": five levels of p0 = 0.1 give 1e-5 within a few
#: ulps, either side, and must stop at a floor of 1e-5.
FLOOR_RELATIVE_TOLERANCE = 1e-9
#: The least Markov chains a level runs (p0 · N): the chains' correlation factor γ (Au & Beck 2001, eq. 29) is
#: estimated across them, and from one or a few chains it can come out below −1, a negative variance that
#: OpenTURNS refuses mid-run.
MIN_CHAINS = 10
#: The fewest samples per level: `MIN_CHAINS` chains at the largest p0, 0.5.
MIN_PER_LEVEL = 2 * MIN_CHAINS
#: Width of the uniform proposal of each standard-normal coordinate (OpenTURNS' default,
#: ``SubsetSampling-DefaultProposalRange``; Au & Beck 2001 find widths of 1-2 standard deviations efficient).
PROPOSAL_RANGE = 2.0
#: The largest u passed to a task: standard-normal coordinates beyond ±8.3 map to u = 1.0 in double
#: precision, and [0, 1) keeps a mapping such as floor(u · 2^31) in range.
_U_MAX = float(np.nextafter(1.0, 0.0))


@dataclass(frozen=True)
class RareEventResult:
    """An estimate of P(task(to_item(u))[key] < threshold) for uniform u, with every evaluation.

    Parameters
    ----------
    method : str
        ``"subset_simulation"`` or ``"monte_carlo"``.
    probability : float
        The estimate. For subset simulation that did not converge, the product over the levels run so far:
        the estimate of P(value < the last level's threshold), an upper bound of the event's.
    cov : float
        The estimate's coefficient of variation; inf when no sample failed.
    ci95 : tuple of float
        (low, high): Wilson's for Monte Carlo, the lognormal one of `lognormal_interval` for subset
        simulation ((0, its high) when it did not converge).
    simulations : int
        Task evaluations run.
    levels : tuple of float
        The intermediate thresholds, in the key's unit; the last is `threshold` when converged.
    converged : bool
        True if a level reached `threshold` (always True for Monte Carlo); False when the budget was spent or
        the levels stalled (OpenTURNS stops when a level's threshold does not move below the last: the values
        have a floor above `threshold`).
    samples : numpy.ndarray
        (simulations, dimension) points of the unit cube, in evaluation order (`analysis.StreamPoints` rows for
        `conditional_subset_simulation`).
    values : numpy.ndarray
        (simulations,) the output's values; NaN for refused and failed evaluations.
    refusals : int
        Evaluations whose value was None, counted as safe.
    errors : int
        Evaluations whose task raised or whose outputs had no numeric value, counted as failures.
    error_messages : tuple of str
        Their messages, in evaluation order.
    worst_u : numpy.ndarray or None
        The point of the least value (None if no evaluation had one).
    worst_value : float or None
        The least value.
    worst_outputs : dict or None
        The task's outputs there.
    stop : str
        Why the levels ended: ``"threshold"`` (converged), ``"budget"`` (spent), ``"stalled"`` (a level's
        threshold did not move: the values have a floor above `threshold`) or ``"floor"`` (the estimate of
        P(value < the last level's threshold) reached the probability floor asked for: an upper bound).
    moves : tuple of float
        For subset simulation, each Markov-chain level's fraction of its samples that are new points its chains
        moved to (`level_moves`); empty for Monte Carlo and a first level alone.
    """

    method: str
    probability: float
    cov: float
    ci95: tuple[float, float]
    simulations: int
    levels: tuple[float, ...]
    converged: bool
    samples: np.ndarray
    values: np.ndarray
    refusals: int
    errors: int
    error_messages: tuple[str, ...]
    worst_u: np.ndarray | None
    worst_value: float | None
    worst_outputs: dict | None
    stop: str = "threshold"
    moves: tuple[float, ...] = ()


def _result(method: str, probability: float, cov: float, ci95: tuple[float, float], levels: tuple[float, ...],
            stop: str, dimension: int, runs: UnitCubeEvaluations, moves: tuple[float, ...] = ()) -> RareEventResult:
    worst_u, worst_value, worst_outputs, _ = runs.worst()
    return RareEventResult(method, float(probability), float(cov), (float(ci95[0]), float(ci95[1])), runs.count,
                           tuple(float(x) for x in levels), stop == "threshold", runs.sample_array(dimension),
                           np.asarray(runs.values, dtype=float), int(sum(runs.refused)), int(sum(runs.errored)),
                           tuple(runs.error_messages), worst_u, worst_value, worst_outputs, stop, moves)


def level_moves(samples: np.ndarray, values: np.ndarray, thresholds, n_per_level: int) -> tuple[float, ...]:
    """Each Markov-chain level's fraction of new points: how far its chains moved.

    A level's chains sample the region below the previous level's threshold; a candidate there is accepted, one
    outside it is rejected and its chain repeats its point. The fraction of a level's N candidates that were
    accepted and had not been seen before is the level's new points over N: near 1 the chains mix, near 0 they
    repeat a few points, the level's values tie, and the chain-correlation factor behind its c.o.v. is estimated
    from a few distinct states.

    Parameters
    ----------
    samples : numpy.ndarray
        (evaluations, dimension) the points in evaluation order: the first level's N, then each level's N.
    values : numpy.ndarray
        (evaluations,) their level values (refused +inf, failed −inf).
    thresholds : sequence of float
        The levels' thresholds: the k-th level's chains stay below the (k−1)-th.
    n_per_level : int
        Samples per level N.

    Returns
    -------
    tuple of float
        One fraction in [0, 1] per level after the first that ran in full and has a threshold before it.
    """
    samples, values = np.asarray(samples, dtype=float), np.asarray(values, dtype=float)
    levels = min(len(values) // n_per_level - 1, len(thresholds))
    seen = {row.tobytes() for row in samples[:n_per_level]}
    fractions = []
    for k in range(1, levels + 1):
        new = 0
        for row, value in zip(samples[k * n_per_level:(k + 1) * n_per_level],
                              values[k * n_per_level:(k + 1) * n_per_level]):
            point = row.tobytes()
            new += point not in seen and value < thresholds[k - 1]
            seen.add(point)
        fractions.append(float(new) / n_per_level)
    return tuple(fractions)


def _level_values(runs: UnitCubeEvaluations, values: np.ndarray, start: int) -> np.ndarray:
    """The values the level statistics use: refusals +inf (safe), errors −inf (failed)."""
    refused = np.asarray(runs.refused[start:], dtype=bool)
    errored = np.asarray(runs.errored[start:], dtype=bool)
    return np.where(refused, math.inf, np.where(errored, -math.inf, values))


def _check_threshold(threshold: object) -> float:
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float, np.integer, np.floating)) \
            or not math.isfinite(threshold):
        raise AnalysisError(f"threshold: the event's bound on the key's value (a failure is value < threshold, "
                            f"in the key's unit), must be a finite number, got {threshold!r}")
    return float(threshold)


def lognormal_interval(probability: float, cov: float) -> tuple[float, float]:
    """95 % interval of a positive estimate from its coefficient of variation, taken as lognormal.

    Parameters
    ----------
    probability : float
        The estimate, ≥ 0.
    cov : float
        Its coefficient of variation δ, ≥ 0 (inf allowed).

    Returns
    -------
    tuple of float
        p · exp(∓ z σ) with σ² = ln(1 + δ²) and z the two-sided 95 % normal quantile; (0, 1) if p = 0 or δ is
        not finite.
    """
    if probability <= 0.0 or not math.isfinite(cov):
        return 0.0, 1.0
    sigma = math.sqrt(math.log1p(cov * cov))
    return probability * math.exp(-_Z * sigma), min(1.0, probability * math.exp(_Z * sigma))


def subset_cov(conditional: list[float], gammas: list[float], n_per_level: int) -> float:
    """Coefficient of variation of a subset-simulation estimate (Au & Beck 2001, eqs. 28-29).

    Parameters
    ----------
    conditional : list of float
        Each level's probability: P(F_1), then P(F_i | F_i-1).
    gammas : list of float
        Each level's chain-correlation factor γ_i (0 for the first, independent, level).
    n_per_level : int
        Samples per level N.

    Returns
    -------
    float
        sqrt(Σ (1 + γ_i)(1 − p_i)/(p_i N)), upper-bounding the product's c.o.v. as Au & Beck do (the levels'
        estimates are correlated, and taken as uncorrelated); inf if a level's probability is 0.
    """
    if any(p <= 0.0 for p in conditional):
        return math.inf
    return math.sqrt(sum((1.0 + g) * (1.0 - p) / (p * n_per_level) for p, g in zip(conditional, gammas)))


class _Blocks:
    """OpenTURNS' ``func_sample``: each block of points one batch, until the simulation budget is spent."""

    def __init__(self, runs: UnitCubeEvaluations, n_per_level: int, chains: int, max_simulations: int) -> None:
        self.runs, self.n_per_level, self.chains, self.max_simulations = runs, n_per_level, chains, max_simulations
        self.blocks = 0
        self.spent = False

    def __call__(self, points) -> np.ndarray:
        """The level values of a block; nothing is run once a level would exceed the budget."""
        points = np.minimum(np.asarray(points, dtype=float), _U_MAX)
        starts_level = (self.blocks * self.chains) % self.n_per_level == 0
        if self.spent or (starts_level and self.runs.count + self.n_per_level > self.max_simulations):
            self.spent = True
            return np.full((len(points), 1), math.inf)  # never used: the stop callback ends the run first
        state = ot.RandomGenerator.GetState()  # a task run in this process must not move the draws
        try:
            start = self.runs.count
            values = self.runs.run(f"{self.runs.name}_b{self.blocks}", points)
        finally:  # OpenTURNS passes an exception raised here on to the caller of run() unchanged
            ot.RandomGenerator.SetState(state)
        self.blocks += 1
        return _level_values(self.runs, values, start).reshape(-1, 1)

    def stop(self) -> bool:
        """Whether OpenTURNS must stop: the budget is spent.

        Returns
        -------
        bool
            True to stop.
        """
        return self.spent


def subset_simulation(runner: Runner, name: str, task: Task, dimension: int, to_item: Callable[[np.ndarray], dict],
                      *, n_per_level: int = 1000, p0: float = 0.1, max_simulations: int = 20000, seed: int,
                      key: str = "margin", threshold: float = 0.0, probability_floor: float = 0.0,
                      checkpoint: Path | None = None, progress: Callable[[str], None] | None = None,
                      context: object = None) -> RareEventResult:
    """P(task(to_item(u))[key] < threshold), u uniform, by subset simulation (OpenTURNS' ``SubsetSampling``).

    Parameters
    ----------
    runner : Runner
        Where the batches run.
    name : str
        The estimate's name; its batches are ``<name>_b<k>`` (k-th block OpenTURNS asks for).
    task : callable
        item -> dict of outputs, picklable; ``outputs[key]`` None means a refused start (counted as safe).
    dimension : int
        Coordinates of the unit hypercube, ≥ 1.
    to_item : callable
        Point u of [0, 1)^dimension (numpy array) -> the task's item (JSON-able dict).
    n_per_level : int
        Samples per level N, ≥ `MIN_PER_LEVEL`; p0 · N chains, at least `MIN_CHAINS`, must divide it (1000 at p0 = 0.1: 100 chains of
        10 steps, Au & Beck's choice).
    p0 : float
        The levels' conditional probability, in (0, 0.5] (0.1: Au & Beck 2001, Zuev et al. 2012 find
        0.1-0.3 near optimal).
    max_simulations : int
        Task evaluations allowed, ≥ n_per_level; a level that would exceed it is not started, and the
        result says it did not converge.
    seed : int
        Seed of OpenTURNS' generator, in [0, 2^32 − 1]: the same seed draws the same points.
    key : str
        The output compared with the threshold.
    threshold : float
        A failure is value < threshold [the key's unit].
    probability_floor : float
        In [0, 1): the levels stop once their estimate of P(value < the level's threshold) is at or below it
        (an upper bound of the event's; OpenTURNS' minimum probability); 0 runs them to the threshold.
    checkpoint : Path, optional
        Folder of the batches' checkpoints: a re-run with the same arguments reads them back.
    progress : callable, optional
        Called with lines of progress text.
    context : object, optional
        Whatever else the task's outputs depend on, for the checkpoints' fingerprints.

    Returns
    -------
    RareEventResult
        Method ``"subset_simulation"``.
    """
    dimension, threshold, chains, max_simulations = check_subset_arguments(
        task, dimension, to_item, seed, key, threshold, n_per_level, p0, max_simulations, probability_floor)
    runs = UnitCubeEvaluations(runner, name, task, to_item, key, context, checkpoint, progress)
    return run_subset_simulation(runs, dimension, n_per_level, chains, max_simulations, seed, threshold,
                                 probability_floor)


def check_subset_arguments(task, dimension, to_item, seed, key, threshold, n_per_level, p0, max_simulations,
                           probability_floor) -> tuple[int, float, int, int]:
    """A subset simulation's arguments, checked before any run (each named with what is allowed).

    Parameters
    ----------
    task, dimension, to_item, seed, key, threshold, n_per_level, p0, max_simulations, probability_floor
        As `subset_simulation` takes them.

    Returns
    -------
    tuple
        (dimension, threshold, chains a level, max_simulations).
    """
    dimension = check_search(task, dimension, to_item, seed, key)
    threshold = _check_threshold(threshold)
    chains = check_levels(n_per_level, p0)
    max_simulations = _integer("max_simulations", max_simulations, n_per_level,
                               meaning=" (task evaluations, at least one level of n_per_level)")
    check_probability_floor(probability_floor)
    return dimension, threshold, chains, max_simulations


def check_levels(n_per_level: object, p0: object, name: str = "n_per_level") -> int:
    """Subset simulation's samples per level and conditional probability, checked; the number of chains.

    Parameters
    ----------
    n_per_level : object
        Must be an integer ≥ `MIN_PER_LEVEL`.
    p0 : object
        Must be in (0, 0.5], with p0 · n_per_level a whole number ≥ `MIN_CHAINS` of chains dividing it.
    name : str
        The samples-per-level parameter's name, for the error.

    Returns
    -------
    int
        p0 · n_per_level, the Markov chains of a level.
    """
    n_per_level = _integer(name, n_per_level, MIN_PER_LEVEL, meaning=" (samples per level)")
    if isinstance(p0, bool) or not isinstance(p0, (int, float, np.floating)) or not 0.0 < p0 <= 0.5:
        raise AnalysisError(f"p0: the levels' conditional probability, must be in (0, 0.5], got {p0!r}")
    chains = round(p0 * n_per_level)
    if chains < MIN_CHAINS:
        raise AnalysisError(f"{name}: p0 · {name} Markov chains, at least {MIN_CHAINS} (their correlation "
                            f"factor is estimated across chains), got {p0!r} · {n_per_level} = {p0 * n_per_level:g}")
    if abs(p0 * n_per_level - chains) > 1e-9 or n_per_level % chains:
        raise AnalysisError(f"p0: p0 · {name} must be a whole number of Markov chains that divides "
                            f"{name} = {n_per_level} (e.g. p0 = 0.1 with 1000), got p0 = {p0!r}")
    return chains


def check_probability_floor(probability_floor: object) -> float:
    """The probability below which subset simulation's levels stop, checked: a number in [0, 1).

    Parameters
    ----------
    probability_floor : object
        The floor asked for.

    Returns
    -------
    float
        The floor; an AnalysisError names it if it is not a number in [0, 1).
    """
    if isinstance(probability_floor, bool) or not isinstance(probability_floor, (int, float, np.floating)) \
            or not 0.0 <= probability_floor < 1.0:
        raise AnalysisError(f"probability_floor: the estimate below which the levels stop (an upper bound), must "
                            f"be a number in [0, 1), got {probability_floor!r}")
    return float(probability_floor)


def run_subset_simulation(runs: UnitCubeEvaluations, dimension: int, n_per_level: int, chains: int,
                          max_simulations: int, seed: int, threshold: float,
                          probability_floor: float) -> RareEventResult:
    """Subset simulation on evaluations already set up (checked arguments; `subset_simulation` is the front end).

    Parameters
    ----------
    runs : UnitCubeEvaluations
        The task's evaluations: the batches are ``<runs.name>_b<k>``; points in ``runs.shared`` are read back.
    dimension : int
        Coordinates of the unit hypercube.
    n_per_level : int
        Samples per level.
    chains : int
        Markov chains per level (p0 · n_per_level, from `check_levels`).
    max_simulations : int
        Evaluations allowed, those read back from ``runs.shared`` included.
    seed : int
        Seed of OpenTURNS' generator: the same seed (and n_per_level/chains) draws the same first level.
    threshold : float
        A failure is value < threshold.
    probability_floor : float
        The levels stop once their estimate is at or below it (0: no floor).

    Returns
    -------
    RareEventResult
        Method ``"subset_simulation"``.
    """
    blocks = _Blocks(runs, n_per_level, chains, max_simulations)
    function = ot.PythonFunction(dimension, 1, func_sample=blocks)
    unit_cube = ot.JointDistribution([ot.Uniform(0.0, 1.0)] * dimension)
    vector = ot.CompositeRandomVector(function, ot.RandomVector(unit_cube))
    algorithm = ot.SubsetSampling(ot.ThresholdEvent(vector, ot.Less(), threshold), PROPOSAL_RANGE,
                                  float(np.nextafter(chains / n_per_level, 1.0)))  # OpenTURNS truncates p0 · N
    algorithm.setBlockSize(chains)
    algorithm.setMaximumOuterSampling(n_per_level // chains)
    algorithm.setStopCallback(blocks.stop)
    if probability_floor > 0.0:  # OpenTURNS stops below its minimum; a product of p0s lands a few ulps either side
        algorithm.setMinimumProbability(probability_floor * (1.0 + FLOOR_RELATIVE_TOLERANCE))
    ot.RandomGenerator.SetSeed(seed)
    floored = False
    try:
        algorithm.run()
    except RuntimeError:  # "user stopped simulation" (the budget) or "probability estimate too small" (the floor)
        steps = list(algorithm.getProbabilityEstimatePerStep())
        floored = not blocks.spent and bool(steps) and steps[-1] <= probability_floor * (1.0 + FLOOR_RELATIVE_TOLERANCE)
        if not (blocks.spent or floored):
            raise
    steps = list(algorithm.getProbabilityEstimatePerStep())
    levels = list(algorithm.getThresholdPerStep())[:len(steps)]
    converged = not blocks.spent and bool(levels) and levels[-1] == threshold
    if not blocks.spent and not converged and not floored and runs.count == (len(steps) + 1) * n_per_level:
        # OpenTURNS ran a level it did not record: either every sample of it failed (its conditional probability
        # is 1), or its threshold did not move below the last (a floor of the values above `threshold`: stalled)
        start = runs.count - n_per_level
        converged = bool(np.all(_level_values(runs, np.asarray(runs.values[start:], dtype=float), start) < threshold))
        if converged:
            levels.append(threshold)
    stop = "threshold" if converged else "budget" if blocks.spent else "floor" if floored else "stalled"
    conditional = [steps[0]] + [b / a if a > 0 else 0.0 for a, b in zip(steps, steps[1:])]
    gammas = [0.0] + list(algorithm.getGammaPerStep())[1:len(steps)]
    return subset_result(runs, dimension, n_per_level, steps[-1] if steps else 0.0, conditional, gammas, levels, stop,
                         probability_floor)


def subset_result(runs: UnitCubeEvaluations, dimension: int, n_per_level: int, probability: float,
                  conditional: list[float], gammas: list[float], levels: list[float], stop: str,
                  probability_floor: float) -> RareEventResult:
    """A subset simulation's result from its levels: the c.o.v., the interval, the chains' moves, a progress line.

    Parameters
    ----------
    runs : UnitCubeEvaluations
        Its evaluations, in order.
    dimension : int
        The length of a point.
    n_per_level : int
        Samples per level.
    probability : float
        The product of the levels' estimates.
    conditional : list of float
        Each level's estimate: P(F_1), then P(F_i | F_i-1).
    gammas : list of float
        Each level's chain-correlation factor (0 for the first).
    levels : list of float
        The levels' thresholds, the event's threshold last if reached.
    stop : str
        How the levels ended: "threshold", "floor", "stalled" or "budget".
    probability_floor : float
        The floor asked for (for the progress line).

    Returns
    -------
    RareEventResult
        Method ``"subset_simulation"``.
    """
    converged = stop == "threshold"
    cov = subset_cov(conditional, gammas, n_per_level) if conditional else math.inf  # no level: no estimate
    if probability == 0.0 and len(conditional) == 1:  # no value below the first level's threshold: a plain sample's bound
        low, high = wilson_interval(0, n_per_level)
    else:
        low, high = lognormal_interval(probability, cov)
    if not converged:
        low = 0.0
    if runs.progress:
        why = {"budget": "budget spent", "stalled": "levels stalled", "floor": f"below the floor {probability_floor:g}"}
        runs.progress(f"{runs.name}: subset simulation, {runs.count} runs, {len(conditional)} levels, "
                      f"P = {probability:.3g}, c.o.v. {cov:.3g}{'' if converged else ', not converged: ' + why[stop]}")
    moves = level_moves(runs.sample_array(dimension), _level_values(runs, np.asarray(runs.values, dtype=float), 0),
                        levels, n_per_level)
    return _result("subset_simulation", probability, cov, (low, high), tuple(levels), stop, dimension, runs, moves)


def crude_monte_carlo(runner: Runner, name: str, task: Task, dimension: int, to_item: Callable[[np.ndarray], dict],
                      *, n: int, seed: int, key: str = "margin", threshold: float = 0.0,
                      checkpoint: Path | None = None, progress: Callable[[str], None] | None = None,
                      context: object = None) -> RareEventResult:
    """P(task(to_item(u))[key] < threshold), u uniform, by n independent draws run as one batch.

    Parameters
    ----------
    runner : Runner
        Where the batch runs.
    name : str
        The batch's name (its checkpoint file).
    task : callable
        item -> dict of outputs, picklable; ``outputs[key]`` None means a refused start (counted as safe).
    dimension : int
        Coordinates of the unit hypercube, ≥ 1.
    to_item : callable
        Point u of [0, 1)^dimension -> the task's item.
    n : int
        Draws, ≥ 1.
    seed : int
        Seed of the draws, in [0, 2^32 − 1].
    key : str
        The output compared with the threshold.
    threshold : float
        A failure is value < threshold [the key's unit].
    checkpoint : Path, optional
        Folder of the batch's checkpoint.
    progress : callable, optional
        Called with lines of progress text.
    context : object, optional
        Whatever else the task's outputs depend on, for the checkpoint's fingerprint.

    Returns
    -------
    RareEventResult
        Method ``"monte_carlo"``: p = failures / n, c.o.v. sqrt((1 − p)/(n p)), Wilson's 95 % interval.
    """
    dimension = check_search(task, dimension, to_item, seed, key)
    threshold = _check_threshold(threshold)
    n = _integer("n", n, 1, meaning=" (uniform draws)")
    runs = UnitCubeEvaluations(runner, name, task, to_item, key, context, checkpoint, progress)
    values = _level_values(runs, runs.run(name, unit_cube_samples(dimension, n, seed)), 0)
    failures = int(np.sum(values < threshold))
    p = failures / n
    cov = math.sqrt((1.0 - p) / (n * p)) if failures else math.inf
    return _result("monte_carlo", p, cov, wilson_interval(failures, n), (threshold,), "threshold", dimension, runs)


def intervals_agree(a: RareEventResult, b: RareEventResult) -> bool:
    """Whether two estimates' 95 % intervals overlap (a validation of one method by the other).

    Parameters
    ----------
    a, b : RareEventResult or SeriesResult
        The two estimates (anything with a ``ci95`` (low, high)).

    Returns
    -------
    bool
        True if the intervals share a point.
    """
    return a.ci95[0] <= b.ci95[1] and b.ci95[0] <= a.ci95[1]


def counts_consistent(probability: float, failures: int, runs: int,
                      level: float = COUNT_CONSISTENCY_LEVEL) -> bool:
    """Whether `failures` in `runs` plain runs is a plausible count for the estimate `probability` (binomial tail).

    The chance of at least that many failures must be at least `level`. A check of an estimate against plain runs it did not use: subset simulation whose levels followed one region of
    the inputs can miss another that plain Monte Carlo happens to hit, and its own c.o.v. does not show it.

    Parameters
    ----------
    probability : float
        The estimate, in [0, 1].
    failures : int
        Failures counted, 0 to runs.
    runs : int
        Independent runs they were counted in, ≥ 0.
    level : float
        The tail probability below which the count contradicts the estimate, in (0, 1).

    Returns
    -------
    bool
        False when P(at least `failures` | probability) < level.
    """
    from scipy.stats import binom

    if not (0.0 <= probability <= 1.0) or not (0 < level < 1):
        raise AnalysisError(f"probability in [0, 1] and level in (0, 1), got {probability!r} and {level!r}")
    runs = _integer("runs", runs, 0)
    failures = _integer("failures", failures, 0, runs, f" (of {runs} runs)")
    return failures == 0 or float(binom.sf(failures - 1, runs, probability)) >= level
