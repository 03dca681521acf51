"""Subset simulation by adaptive conditional sampling, with Gaussian streams among the inputs.

Why a second sampler beside OpenTURNS' modified Metropolis: where a seed's coordinate drives a tail (the noise
record behind a landing error, a gust record), every move of that coordinate is a fresh record, accepted with the
small probability of the region the chain is in. The chains repeat a few points, and the estimate at the floor
comes out biased low, by a factor of 3 to 20 on a closed form (docs/rare_event_methods.md). Here such an input is
a stream (`analysis.streams`; realised by the task, `dynamics.streams`), and each step moves it by a small step,
like every other input.

The inputs are `dimension` coordinates of the unit cube, sampled as standard normals z with u = Φ(z), and the
streams named in `streams`. Level 0 is N plain draws: z standard normal, each stream one fresh seed. Each later
level's threshold b is its (p0·N)-th lowest value, its region {value ≤ b} (≤, so that a chain's repeated states
tied at b stay in it), and p0·N chains of 1/p0 steps start from its p0·N lowest values. A step proposes, for every
input at once, the conditional-sampling candidate (Papaioannou, Betz, Zwirglmaier & Straub 2015, "MCMC algorithms for
subset simulation", Probabilistic Engineering Mechanics 41, alg. 4):

    z'_j = ρ_j z_j + √(1 − ρ_j²) ξ_j,   ρ_j = √(1 − σ_j²),   σ_j = min(1, λ σ̂_j),

with σ̂_j the standard deviation of the seeds' z_j (1 for a stream, moved by `moved_stream` with the ρ of
σ = min(1, λ)). The candidate keeps the standard-normal law invariant, so it is accepted when it lies below the
level's threshold. λ starts at 0.6 and, after each step of all chains, moves towards an acceptance of 0.44 by the
paper's rule, log λ ← log λ + (acceptance − 0.44)/√i at the level's i-th step: their groups of chains, run one
after the other, are here the steps of all chains, each step one batch that runs in parallel. A chain's kernel thus
depends on the acceptance of the step before, its own among p0·N chains': each step leaves the conditional law
invariant, and the dependence adds a bias of the order of 1/(p0·N), which 40 seeds' mean of log P does not show
(`tests/analysis/test_conditional_sampling.py`).

The estimate, its c.o.v. (Au & Beck 2001, eqs. 28-29, the chains' correlation factor from the chains' states),
the stops (threshold, floor, stalled, budget) and the result are those of `subset_simulation`'s; the last level
near the floor is this sampler's own (`FLOOR_SLACK_LEVELS`).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.stats import norm

from .batch import Runner, Task
from .errors import AnalysisError
from .falsification import UnitCubeEvaluations
from .rare_events import (FLOOR_RELATIVE_TOLERANCE, RareEventResult, _level_values, _U_MAX, check_subset_arguments,
                          subset_result)
from .streams import STREAM_SEED_SPAN, STREAM_TERMS, moved_stream

__all__ = ["ACCEPTANCE_TARGET", "FLOOR_SLACK_LEVELS", "INITIAL_SCALE", "StreamPoints", "check_stream_names",
           "conditional_subset_simulation"]

#: The acceptance the proposal's scale λ is moved towards (Papaioannou et al. 2015: 0.44, near optimal for
#: component-wise proposals, Roberts & Rosenthal 2001).
ACCEPTANCE_TARGET = 0.44
#: λ at the first Markov-chain level (Papaioannou et al. 2015's initial value).
INITIAL_SCALE = 0.6
#: A level within this fraction of a level of the probability floor is the last: its threshold is lowered to the
#: value at which its estimate is at the floor (`_next_level`). The chains' repeated states tie at the levels'
#: thresholds, so each estimate counts a few % over p0, and five levels of p0 = 0.1 would end just above a floor
#: of 1e-5 and pay a sixth; a quarter of a level (p0^0.25 = 0.56 at p0 = 0.1) absorbs that.
FLOOR_SLACK_LEVELS = 0.25


class StreamPoints:
    """Points of the sampler's space as rows: the unit-cube coordinates, then each stream's seeds and weights.

    A row holds `dimension` numbers of [0, 1), then, for each stream, `STREAM_TERMS` seeds and `STREAM_TERMS`
    weights (zero beyond its terms), so that a point is one array of fixed length, its bytes its identity in the
    evaluations' records.

    Parameters
    ----------
    dimension : int
        Unit-cube coordinates, ≥ 1.
    streams : tuple of str
        The streams' names, in order.
    """

    def __init__(self, dimension: int, streams: tuple[str, ...]) -> None:
        self.dimension, self.streams = dimension, tuple(streams)
        self.size = dimension + 2 * STREAM_TERMS * len(self.streams)

    def encode(self, u: np.ndarray, states: list[list[tuple]]) -> np.ndarray:
        """Rows of points from unit-cube coordinates and each point's streams.

        Parameters
        ----------
        u : numpy.ndarray
            (m, dimension) coordinates.
        states : list of list of stream
            One list a point, one stream a name, in `streams` order.

        Returns
        -------
        numpy.ndarray
            (m, size) rows.
        """
        if any(len(stream) > STREAM_TERMS for point in states for stream in point):
            raise AnalysisError(f"states: each stream at most STREAM_TERMS = {STREAM_TERMS} terms (a row's columns)")
        rows = np.zeros((len(u), self.size))
        rows[:, :self.dimension] = np.minimum(u, _U_MAX)
        for i, point in enumerate(states):
            for k, stream in enumerate(point):
                start = self.dimension + 2 * STREAM_TERMS * k
                rows[i, start:start + len(stream)] = [s for s, _ in stream]
                rows[i, start + STREAM_TERMS:start + STREAM_TERMS + len(stream)] = [w for _, w in stream]
        return rows

    def decode(self, row: np.ndarray) -> tuple[np.ndarray, dict[str, tuple[tuple[int, float], ...]]]:
        """A row's unit-cube coordinates and its streams by name.

        Parameters
        ----------
        row : numpy.ndarray
            (size,) one point.

        Returns
        -------
        tuple
            (u, {stream name: ((seed, weight), ...)}).
        """
        streams = {}
        for k, name in enumerate(self.streams):
            start = self.dimension + 2 * STREAM_TERMS * k
            seeds, weights = row[start:start + STREAM_TERMS], row[start + STREAM_TERMS:start + 2 * STREAM_TERMS]
            streams[name] = tuple((int(s), float(w)) for s, w in zip(seeds, weights) if w != 0.0)
        return np.array(row[:self.dimension]), streams


class _Items:
    """A point's task item: the caller's ``to_item(u, streams)`` on its decoded row (picklable)."""

    def __init__(self, to_item: Callable, points: StreamPoints) -> None:
        self.to_item, self.points = to_item, points

    def __call__(self, row: np.ndarray) -> dict:
        return self.to_item(*self.points.decode(row))


def _chain_gamma(failed: np.ndarray) -> float:
    """Au & Beck's (2001, eq. 29) correlation factor of one level's indicators, (chains, steps) along each chain."""
    p = failed.mean()
    variance = p * (1.0 - p)
    if variance == 0.0:
        return 0.0
    steps = failed.shape[1]
    return 2.0 * sum((1.0 - k / steps) * (np.mean(failed[:, :-k] * failed[:, k:]) - p * p) / variance
                     for k in range(1, steps))


def conditional_subset_simulation(runner: Runner, name: str, task: Task, dimension: int, to_item: Callable,
                                  streams=(), *, n_per_level: int = 1000, p0: float = 0.1,
                                  max_simulations: int = 20000, seed: int, key: str = "margin",
                                  threshold: float = 0.0, probability_floor: float = 0.0,
                                  checkpoint: Path | None = None, progress: Callable[[str], None] | None = None,
                                  context: object = None) -> RareEventResult:
    """P(task(to_item(u, streams))[key] < threshold) by conditional sampling, u uniform, the streams Gaussian.

    Parameters
    ----------
    runner : Runner
        Where the batches run.
    name : str
        The estimate's name; its batches are ``<name>_b<k>`` (one step of every chain each).
    task : callable
        item -> dict of outputs, picklable; ``outputs[key]`` None means a refused start (counted as safe).
    dimension : int
        Unit-cube coordinates, ≥ 1.
    to_item : callable
        (u, {stream name: stream}) -> the task's item (JSON-able dict), picklable.
    streams : sequence of str
        The streams' names (none: the unit-cube coordinates alone).
    n_per_level : int
        Samples per level N; p0 · N chains, at least `MIN_CHAINS`, must divide it.
    p0 : float
        The levels' conditional probability, in (0, 0.5].
    max_simulations : int
        Task evaluations allowed, ≥ n_per_level; a level that would exceed it is not started.
    seed : int
        Seed of the draws, in [0, 2^32 − 1]: the same seed draws the same points.
    key : str
        The output compared with the threshold.
    threshold : float
        A failure is value < threshold [the key's unit].
    probability_floor : float
        In [0, 1): the levels stop once their estimate of P(value < the level's threshold) is at or below it.
    checkpoint : Path, optional
        Folder of the batches' checkpoints: a re-run with the same arguments reads them back.
    progress : callable, optional
        Called with lines of progress text.
    context : object, optional
        Whatever else the task's outputs depend on, for the checkpoints' fingerprints.

    Returns
    -------
    RareEventResult
        Method ``"subset_simulation"``; its samples are `StreamPoints` rows.
    """
    dimension, threshold, chains, max_simulations = check_subset_arguments(
        task, dimension, to_item, seed, key, threshold, n_per_level, p0, max_simulations, probability_floor)
    points = StreamPoints(dimension, check_stream_names(streams))
    runs = UnitCubeEvaluations(runner, name, task, _Items(to_item, points), key, context, checkpoint, progress)
    return run_conditional_subset_simulation(runs, points, n_per_level, chains, max_simulations, seed, threshold,
                                             probability_floor)


def check_stream_names(streams: object) -> tuple[str, ...]:
    """The streams' names, checked: distinct non-empty strings.

    Parameters
    ----------
    streams : object
        A sequence of names (may be empty).

    Returns
    -------
    tuple of str
        The names; an AnalysisError names the argument otherwise.
    """
    if isinstance(streams, str) or not all(isinstance(s, str) and s for s in streams) \
            or len(set(streams)) != len(tuple(streams)):
        raise AnalysisError(f"streams: the Gaussian streams' names, distinct non-empty strings, got {streams!r}")
    return tuple(streams)


def run_conditional_subset_simulation(runs: UnitCubeEvaluations, points: StreamPoints, n_per_level: int,
                                      chains: int, max_simulations: int, seed: int, threshold: float,
                                      probability_floor: float) -> RareEventResult:
    """Conditional sampling on evaluations already set up (`conditional_subset_simulation` is the front end).

    Parameters
    ----------
    runs : UnitCubeEvaluations
        The task's evaluations, their ``to_item`` taking `points`' rows.
    points : StreamPoints
        The rows' layout.
    n_per_level : int
        Samples per level.
    chains : int
        Markov chains per level (p0 · n_per_level).
    max_simulations : int
        Evaluations allowed, those read back from ``runs.shared`` included.
    seed : int
        Seed of the draws: the same seed (and n_per_level, chains) draws the same first level.
    threshold : float
        A failure is value < threshold.
    probability_floor : float
        The levels stop once their estimate is at or below it (0: no floor).

    Returns
    -------
    RareEventResult
        Method ``"subset_simulation"``.
    """
    # the first level's coordinates, its seeds and the chains' moves from three generators, so that a larger first
    # level from the same seed starts with a smaller one's points (a series system's refinement shares them)
    first, first_seeds, rng = (np.random.default_rng([seed, k]) for k in range(3))
    steps, d, n_streams = n_per_level // chains, points.dimension, len(points.streams)
    z = first.standard_normal((n_per_level, d))
    states = [[((int(s), 1.0),) for s in row]
              for row in first_seeds.integers(0, STREAM_SEED_SPAN, (n_per_level, n_streams))]
    values = np.concatenate([_run(runs, k, points.encode(norm.cdf(z[k * chains:(k + 1) * chains]),
                                                         states[k * chains:(k + 1) * chains]))
                             for k in range(steps)])
    block, scale = steps, INITIAL_SCALE
    probability, conditional, gammas, levels, failed_along = 1.0, [], [], [], None
    while True:
        level = _next_level(values, chains, probability, probability_floor)
        if level <= threshold or not math.isfinite(level) or (levels and level >= levels[-1]):
            reached = level <= threshold
            if reached:
                fraction = float(np.mean(values < threshold))
                probability *= fraction
                conditional.append(fraction)
                gammas.append(0.0 if failed_along is None else _chain_gamma(failed_along(threshold)))
                levels.append(threshold)
            stop = "threshold" if reached else "stalled"
            break
        conditional.append(float(np.mean(values <= level)))
        probability *= conditional[-1]
        gammas.append(0.0 if failed_along is None else _chain_gamma(failed_along(level, inclusive=True)))
        levels.append(level)
        if probability <= probability_floor * (1.0 + FLOOR_RELATIVE_TOLERANCE):
            stop = "floor"
            break
        if runs.count + n_per_level > max_simulations:
            stop = "budget"
            break
        seeds = np.argsort(values, kind="stable")[:chains]
        z, states, values = z[seeds], [states[i] for i in seeds], values[seeds]
        spread = np.maximum(z.std(axis=0), 1e-12)
        chain_z, chain_states, chain_values = [], [], []
        for step in range(steps):
            sigma = np.minimum(1.0, scale * spread)
            rho, rho_stream = np.sqrt(1.0 - sigma ** 2), math.sqrt(1.0 - min(1.0, scale) ** 2)
            candidate = rho * z + np.sqrt(1.0 - rho ** 2) * rng.standard_normal(z.shape)
            fresh = rng.integers(0, STREAM_SEED_SPAN, (chains, n_streams))
            moved = [[moved_stream(s, rho_stream, _unused(f, s, rng)) if rho_stream > 0.0 else ((int(f), 1.0),)
                      for s, f in zip(point, row)] for point, row in zip(states, fresh)]
            tried = _run(runs, block, points.encode(norm.cdf(candidate), moved))
            block += 1
            take = tried <= level
            scale *= math.exp((float(take.mean()) - ACCEPTANCE_TARGET) / math.sqrt(step + 1))
            z = np.where(take[:, None], candidate, z)
            states = [m if t else s for m, s, t in zip(moved, states, take)]
            values = np.where(take, tried, values)
            chain_z.append(z)
            chain_states.append(states)
            chain_values.append(values)
        along = np.array(chain_values).T  # (chains, steps): each chain's states in order

        def failed_along(bound, inclusive=False, along=along):
            return along <= bound if inclusive else along < bound

        z = np.concatenate(chain_z)
        states = [s for step in chain_states for s in step]
        values = np.concatenate(chain_values)
    return subset_result(runs, points.size, n_per_level, probability, conditional, gammas, levels, stop,
                         probability_floor)


def _next_level(values: np.ndarray, chains: int, probability: float, probability_floor: float) -> float:
    """A level's threshold: its `chains`-th lowest value, or, within `FLOOR_SLACK_LEVELS` of the floor, the highest
    value with at most floor / probability of the values at or below it (so that its estimate is at the floor
    although the chains' repeated states tie at the quantile). That value can lie below the event's threshold when
    more values fail than the floor allows: the caller then estimates the event there."""
    level = float(np.sort(values)[chains - 1])
    p0 = chains / len(values)
    if probability_floor <= 0.0 or probability * p0 ** (1.0 + FLOOR_SLACK_LEVELS) > probability_floor:
        return level
    limit = probability_floor * (1.0 + FLOOR_RELATIVE_TOLERANCE) / probability * len(values)
    distinct, counts = np.unique(values[values <= level], return_counts=True)
    fits = np.cumsum(counts) <= limit
    return float(distinct[fits][-1]) if fits.any() else level


def _unused(seed: int, stream, rng: np.random.Generator) -> int:
    """A fresh seed not already among the stream's: a repeated seed would add to its own record, not an independent
    one, and break the unit variance."""
    taken = {s for s, _ in stream}
    while seed in taken:
        seed = int(rng.integers(0, STREAM_SEED_SPAN))
    return int(seed)


def _run(runs: UnitCubeEvaluations, block: int, rows: np.ndarray) -> np.ndarray:
    """One block's level values (refused +inf, failed −inf)."""
    start = runs.count
    values = runs.run(f"{runs.name}_b{block}", rows)
    return _level_values(runs, values, start)
