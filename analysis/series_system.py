"""The failure probability of a series system: P(some component's value < threshold), one subset simulation per
component, their first level shared.

A run fails when any of its components does: P(∪ F_r) lies between the largest P(F_r) and their sum. Subset
simulation on the least of the components' values is one estimate of it, but where one component has a floor
just above the threshold (values that crowd near it and never cross), that component fills every level's seeds
and the chains never reach another component's failure region: the estimate is biased low and its c.o.v. does
not show it (Au & Wang 2014, *Engineering Risk Assessment with Subset Simulation*, ch. 5). One subset simulation
per component follows each region on its own.

Two passes over the components, every evaluation carrying every component's value (the outputs' ``key`` is a
dict by component), every point run once (`UnitCubeEvaluations`' shared records):

1. **Screening**, each component at ``screen_per_level`` a level, all from the same seed, so that they share
   their first level (one plain sample). A component's levels end at the threshold (it can fail: estimated), at
   the probability floor (bounded: P(value < that level's threshold) below the floor), stalled (its values have
   a floor above the threshold), or at its share of the budget.
2. **Refinement**: each component whose screening did not end at the floor (it reached the threshold, stalled
   or spent its share) again at ``n_per_level`` a level, the same seed (its first ``screen_per_level`` points
   are the screening's), largest estimate first (it weighs most in the sum), each only if what is left of the
   budget pays as many levels as its screening took (one more if it did not reach the threshold). Its estimate
   replaces the screening's unless it spent the budget. A stall at a small N can be the chains' (a level whose
   chains rarely move, as near a region of refused starts, repeats its values); more chains can pass it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .batch import Runner, Task
from .errors import AnalysisError
from .falsification import UnitCubeEvaluations, _integer, check_search
from .rare_events import (FLOOR_RELATIVE_TOLERANCE, MIN_CHAINS, RareEventResult, _check_threshold, check_levels,
                          check_probability_floor, lognormal_interval, run_subset_simulation)
from .conditional_sampling import StreamPoints, _Items, check_stream_names, run_conditional_subset_simulation

__all__ = ["SAMPLERS", "SeriesResult", "screening_per_level", "series_subset_simulation"]

#: The Markov-chain samplers of the levels: OpenTURNS' modified Metropolis on the unit cube (`subset_simulation`),
#: or conditional sampling with Gaussian streams (`analysis.conditional_sampling`).
SAMPLERS = ("modified_metropolis", "conditional")


@dataclass(frozen=True)
class SeriesResult:
    """P(some component fails) of a series system, with each component's estimate.

    Parameters
    ----------
    components : dict
        Component name -> its `RareEventResult` (the refined one where it replaced the screening's).
    screening : dict
        Component name -> its screening `RareEventResult`.
    refined : tuple of str
        The components whose estimate is the refinement's (it reached the threshold, the floor or stalled).
    probability : float
        The sum of the components' estimates, at most 1: the series system's upper bound (an unconverged
        component counts with its bound).
    probability_low : float
        The largest estimate of a component that reached the threshold: the system's lower bound (0 if none).
    cov : float
        Coefficient of variation of `probability`, the components taken as independent: sqrt(Σ (p_r δ_r)²) / Σ p_r.
        They share their first level and their random stream (one seed), so correlated components' estimates are
        correlated: a lower bound of the sum's c.o.v.
    ci95 : tuple of float
        (low, high): the largest of the components' low ends (the system fails at least as often as each; an
        unconverged component's is 0) and the high end of the sum's lognormal interval; the largest of several
        95 % low ends covers with less than 95 %.
    simulations : int
        Task evaluations run, each point once.
    resolved : bool
        True if every component either reached the threshold or was bounded below the probability floor.
    refusals : int
        Evaluations (each point once) whose ``outputs[key]`` was None: refused starts, counted as safe.
    errors : int
        Evaluations whose task raised or whose outputs lack a number for a component (or a watched one): each
        counted as a failure by the components it leaves without a value.
    worst_u : numpy.ndarray or None
        The point of the least value of any component (None if no evaluation had one): with the conditional
        sampler a `StreamPoints` row.
    worst_value : float or None
        That value: the least of its components'.
    worst_outputs : dict or None
        The task's outputs there.
    watched : dict
        Each watched component (given, not estimated) -> the least value it had in any evaluation (None if none
        had one).
    screen_per_level : int
        The screening's samples a level (given, or sized by `screening_per_level`).
    """

    components: dict[str, RareEventResult]
    screening: dict[str, RareEventResult]
    refined: tuple[str, ...]
    probability: float
    probability_low: float
    cov: float
    ci95: tuple[float, float]
    simulations: int
    resolved: bool
    refusals: int
    errors: int
    worst_u: np.ndarray | None
    worst_value: float | None
    worst_outputs: dict | None
    watched: dict[str, float | None]
    screen_per_level: int


def screening_per_level(components: int, p0: float, probability_floor: float, max_simulations: int) -> int:
    """The largest screening size a level whose levels, every component's down to the floor, fit the budget.

    Each component's screening takes L = ceil(log(floor) / log(p0)) levels of N samples to reach the floor, the
    first shared: N · (1 + components · (L − 1)) ≤ max_simulations, with p0 · N whole chains.

    Parameters
    ----------
    components : int
        Components estimated, ≥ 1.
    p0 : float
        The levels' conditional probability, in (0, 0.5].
    probability_floor : float
        In (0, 1): where each component's levels stop at the latest.
    max_simulations : int
        Task evaluations allowed in all.

    Returns
    -------
    int
        N, a multiple of 1/p0 chains' length; an AnalysisError names the budget if it does not pay the least N.
    """
    components = _integer("components", components, 1, meaning=" (components estimated)")
    max_simulations = _integer("max_simulations", max_simulations, 1, meaning=" (task evaluations in all)")
    if isinstance(p0, bool) or not isinstance(p0, (int, float, np.floating)) or not 0.0 < p0 <= 0.5 \
            or abs(1.0 / p0 - round(1.0 / p0)) > 1e-9:
        raise AnalysisError(f"p0: the levels' conditional probability, in (0, 0.5] with 1/p0 a whole chain length "
                            f"(0.5, 0.2, 0.1, ...), got {p0!r}")
    length = round(1.0 / p0)  # a chain's samples: N is a whole number of chains of this length
    probability_floor = check_probability_floor(probability_floor)
    if probability_floor <= 0.0:
        raise AnalysisError("probability_floor: a screening sized by the budget needs a floor in (0, 1) that ends "
                            "the levels, got 0")
    levels = max(1, math.ceil(math.log(probability_floor * (1.0 + FLOOR_RELATIVE_TOLERANCE)) / math.log(p0)))
    n = int(max_simulations // (1 + components * (levels - 1)) // length * length)
    if round(p0 * n) < MIN_CHAINS:
        raise AnalysisError(f"max_simulations: {components} components' screenings of {levels} levels at p0 = {p0:g} "
                            f"need at least {MIN_CHAINS * length * (1 + components * (levels - 1))} task "
                            f"evaluations, got {max_simulations}")
    return n


def _check_components(components: object, name: str = "components") -> tuple[str, ...]:
    if isinstance(components, str) or not components or \
            not all(isinstance(c, str) and c for c in components) or len(set(components)) != len(components):
        raise AnalysisError(f"{name}: the names of the series system's components (entries of the outputs' "
                            f"key), each once, at least one, got {components!r}")
    return tuple(components)


def _combined(components: dict[str, RareEventResult]) -> tuple[float, float, float, tuple[float, float]]:
    """(sum, largest converged, c.o.v. of the sum, interval) of the components' estimates."""
    total = min(1.0, sum(r.probability for r in components.values()))
    low = max((r.probability for r in components.values() if r.converged), default=0.0)
    variance = sum((r.probability * r.cov) ** 2 for r in components.values() if r.probability > 0.0)
    cov = math.sqrt(variance) / total if total > 0.0 else math.inf
    return total, low, cov, (max((r.ci95[0] for r in components.values()), default=0.0),
                             lognormal_interval(total, cov)[1])


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _with_numbers(shared: dict, key: str, names: tuple[str, ...]):
    """(point, outputs, values) of every evaluation with a number for each of `names` in ``outputs[key]``."""
    for point, (ok, outputs, _) in shared.items():
        values = outputs.get(key) if ok and isinstance(outputs, dict) else None
        if isinstance(values, dict) and all(_number(values.get(c)) for c in names):
            yield point, outputs, values


def _worst(shared: dict, key: str, components: tuple[str, ...]) -> tuple[np.ndarray | None, float | None,
                                                                          dict | None]:
    """The evaluation whose least component value is the least of all (refused and failed ones left out)."""
    best = (None, None, None)
    for point, outputs, values in _with_numbers(shared, key, components):
        value = float(min(values[c] for c in components))
        if best[1] is None or value < best[1]:
            best = (np.frombuffer(point, dtype=float).copy(), value, outputs)
    return best


def _complete(outputs: object, key: str, names: tuple[str, ...]) -> bool:
    """Whether a run's outputs are a refusal (``outputs[key]`` None) or have a number for every name."""
    if not isinstance(outputs, dict) or key not in outputs:
        return False
    values = outputs[key]
    return values is None or isinstance(values, dict) and all(_number(values.get(c)) for c in names)


def _least(shared: dict, key: str, component: str) -> float | None:
    """The least value of one component over every evaluation that has it."""
    values = [values[component] for _, _, values in _with_numbers(shared, key, (component,))]
    return float(min(values)) if values else None


def series_subset_simulation(runner: Runner, name: str, task: Task, dimension: int,
                             to_item: Callable, components, *, key: str = "margins",
                             screen_per_level: int | None = 500, n_per_level: int = 2000, p0: float = 0.1,
                             max_simulations: int = 20000, probability_floor: float = 1e-5, seed: int,
                             threshold: float = 0.0, watched=(), sampler: str = "modified_metropolis",
                             streams=(), checkpoint: Path | None = None,
                             progress: Callable[[str], None] | None = None,
                             context: object = None) -> SeriesResult:
    """P(some component of task(to_item(u))[key] < threshold), u uniform, by one subset simulation a component.

    Parameters
    ----------
    runner : Runner
        Where the batches run.
    name : str
        The estimate's name; a component's batches are ``<name>_<component>_b<k>`` (screening) and
        ``<name>_<component>_refined_b<k>``.
    task : callable
        item -> dict of outputs, picklable; ``outputs[key]`` a dict by component, or None for a refused start
        (counted as safe).
    dimension : int
        Coordinates of the unit hypercube, ≥ 1.
    to_item : callable
        Point u of [0, 1)^dimension -> the task's item; with the conditional sampler (u, {stream name: stream})
        -> the item.
    components : sequence of str
        The components, each an entry of ``outputs[key]``.
    key : str
        The output holding the components' values.
    screen_per_level : int or None
        Samples per level of the screening (`subset_simulation`'s n_per_level, with p0); at most n_per_level.
        None: the largest whose screenings reach the floor within max_simulations (`screening_per_level`).
    n_per_level : int
        Samples per level of the refinement.
    p0 : float
        The levels' conditional probability, in (0, 0.5].
    max_simulations : int
        Task evaluations allowed in all, ≥ screen_per_level (the shared first level; more levels as the
        budget allows, shared equally by the components' screenings).
    probability_floor : float
        In [0, 1): a component's levels stop once their estimate is at or below it (its bound); 0 runs each to the
        threshold or the budget.
    seed : int
        Seed of every component's levels, in [0, 2^32 − 1].
    threshold : float
        A component fails when its value < threshold [the values' unit].
    watched : sequence of str
        Entries of ``outputs[key]`` not estimated (a component the caller knows to be held by construction, whose
        values have no tail for the levels to follow), whose least value over every evaluation is reported.
    sampler : str
        One of `SAMPLERS`: how each level's Markov chains move.
    streams : sequence of str
        With the conditional sampler, the names of the Gaussian streams among the inputs (`analysis.streams`).
    checkpoint : Path, optional
        Folder of the batches' checkpoints.
    progress : callable, optional
        Called with lines of progress text.
    context : object, optional
        Whatever else the outputs depend on, for the checkpoints' fingerprints.

    Returns
    -------
    SeriesResult
        The components' estimates and the system's bounds.
    """
    dimension = check_search(task, dimension, to_item, seed, key)
    components = _check_components(components)
    watched = _check_components(watched, "watched") if watched else ()
    if set(watched) & set(components):
        raise AnalysisError(f"watched: components not estimated, none of them also in components, got "
                            f"{sorted(set(watched) & set(components))} in both")
    threshold = _check_threshold(threshold)
    if screen_per_level is None:
        screen_per_level = screening_per_level(len(components), p0, probability_floor, max_simulations)
    screen_chains = check_levels(screen_per_level, p0, "screen_per_level")
    chains = check_levels(n_per_level, p0)
    if n_per_level < screen_per_level:
        raise AnalysisError(f"n_per_level: the refinement's samples per level, at least the screening's "
                            f"screen_per_level = {screen_per_level}, got {n_per_level}")
    max_simulations = _integer("max_simulations", max_simulations, screen_per_level,
                               meaning=" (task evaluations in all, at least the shared first level)")
    probability_floor = check_probability_floor(probability_floor)
    if sampler not in SAMPLERS:
        raise AnalysisError(f"sampler: one of {', '.join(SAMPLERS)}, got {sampler!r}")
    streams = check_stream_names(streams)
    if streams and sampler != "conditional":
        raise AnalysisError(f"streams: only the conditional sampler moves Gaussian streams, got {streams!r} with "
                            f"sampler {sampler!r}")
    points = StreamPoints(dimension, streams)
    shared: dict = {}

    def evaluations(label: str, component: str) -> UnitCubeEvaluations:
        items = _Items(to_item, points) if sampler == "conditional" else to_item
        return UnitCubeEvaluations(runner, f"{name}_{label}", task, items, key, context, checkpoint, progress,
                                   component, shared)

    def estimate(runs: UnitCubeEvaluations, per_level: int, chains: int, budget: int) -> RareEventResult:
        if sampler == "conditional":
            return run_conditional_subset_simulation(runs, points, per_level, chains, budget, seed, threshold,
                                                     probability_floor)
        return run_subset_simulation(runs, dimension, per_level, chains, budget, seed, threshold, probability_floor)

    spent = 0
    screening = {}
    for k, component in enumerate(components):
        first_level = screen_per_level if k == 0 else 0  # paid once: the later components read it back
        share = (max_simulations - spent - first_level) // (len(components) - k)
        runs = evaluations(component, component)
        screening[component] = estimate(runs, screen_per_level, screen_chains, screen_per_level + share)
        spent += runs.fresh
    estimates = dict(screening)
    refined = []
    candidates = sorted((c for c in components if screening[c].stop != "floor"),
                        key=lambda c: -screening[c].probability)
    for component in candidates:
        levels = len(screening[component].levels) + (0 if screening[component].converged else 1)
        if levels * n_per_level - screen_per_level > max_simulations - spent:  # as many levels as it took, or one more
            continue
        runs = evaluations(f"{component}_refined", component)
        result = estimate(runs, n_per_level, chains, screen_per_level + max_simulations - spent)
        spent += runs.fresh
        if result.stop != "budget":
            estimates[component], refined = result, refined + [component]
    probability, low, cov, ci95 = _combined(estimates)
    resolved = all(r.converged or r.stop == "floor" for r in estimates.values())
    if progress:
        progress(f"{name}: series system of {len(components)}, {spent} runs, P between {low:.3g} and "
                 f"{probability:.3g} (c.o.v. {cov:.3g}), refined: {', '.join(refined) or 'none'}")
    refusals = sum(1 for ok, outputs, _ in shared.values() if ok and isinstance(outputs, dict)
                   and key in outputs and outputs[key] is None)
    errors = sum(1 for ok, outputs, _ in shared.values() if not ok or not _complete(outputs, key, components + watched))
    return SeriesResult(estimates, screening, tuple(refined), probability, low, cov, ci95, spent, resolved,
                        refusals, errors, *_worst(shared, key, components),
                        {c: _least(shared, key, c) for c in watched}, screen_per_level)
