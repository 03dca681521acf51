"""Samples of uncertain factors: independent uniform rows, and SALib's Saltelli (Sobol) and Morris designs.

A factor is any object with a ``name`` (str) and a range ``low`` < ``high`` (floats): duck typing, so
this module knows nothing of what a factor moves. Every size is checked when the sample is requested,
before anything is drawn.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from SALib.sample import morris as morris_sample
from SALib.sample import sobol as sobol_sample

from .errors import AnalysisError

__all__ = ["MORRIS_LEVELS", "check_problem", "morris_samples", "salib_problem", "sobol_samples", "uniform_samples"]

MORRIS_LEVELS = 4


def _count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise AnalysisError(f"{name}: must be an integer ≥ {minimum}, got {value!r}")
    return int(value)


def _bounds(factors: Sequence[Any]) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Names, lows and highs of factor-like objects, checked."""
    if len(factors) == 0:
        raise AnalysisError("factors: need at least one factor (an object with .name, .low, .high)")
    names, lows, highs = [], [], []
    for k, factor in enumerate(factors):
        try:
            name, low, high = factor.name, float(factor.low), float(factor.high)
        except (AttributeError, TypeError, ValueError) as exc:
            raise AnalysisError(f"factors[{k}]: need .name, and numbers .low < .high ({exc})") from None
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise AnalysisError(f"factors[{k}] ({name}): need finite low < high, got {low}, {high}")
        names.append(str(name))
        lows.append(low)
        highs.append(high)
    if len(set(names)) != len(names):
        raise AnalysisError(f"factors: names must be distinct, got {names}")
    return names, np.array(lows), np.array(highs)


def check_problem(problem: dict) -> dict:
    """Check that a SALib problem's names, bounds and num_vars agree.

    Parameters
    ----------
    problem : dict
        ``{"num_vars": D, "names": [...], "bounds": [[low, high], ...]}``.

    Returns
    -------
    dict
        The same problem; an `AnalysisError` names what disagrees.
    """
    try:
        names, bounds, d = list(problem["names"]), [list(map(float, b)) for b in problem["bounds"]], problem["num_vars"]
    except (KeyError, TypeError, ValueError) as exc:
        raise AnalysisError(f"problem: need 'num_vars', 'names' and 'bounds' [[low, high], ...] ({exc!r})") from None
    if not (d == len(names) == len(bounds) >= 1):
        raise AnalysisError(f"problem: num_vars ({d}), names ({len(names)}) and bounds ({len(bounds)}) "
                            "must agree, ≥ 1")
    for name, b in zip(names, bounds):
        if len(b) != 2 or not b[0] < b[1]:
            raise AnalysisError(f"problem: bounds of {name} must be [low, high] with low < high, got {b}")
    return problem


def uniform_samples(factors: Sequence[Any], n: int, seed: int) -> np.ndarray:
    """Independent rows, each factor uniform over its range (a seeded numpy Generator).

    Parameters
    ----------
    factors : sequence of factor-like objects
        Each with ``.name`` and ``.low`` < ``.high``.
    n : int
        Number of rows, ≥ 1.
    seed : int
        Seed of ``numpy.random.default_rng``: the same seed gives the same rows.

    Returns
    -------
    numpy.ndarray
        (n, len(factors)) array; column j lies in [factors[j].low, factors[j].high).
    """
    _, low, high = _bounds(factors)
    n = _count("n", n, 1)
    rng = np.random.default_rng(seed)
    return low + (high - low) * rng.random((n, len(low)))


def salib_problem(factors: Sequence[Any]) -> dict:
    """SALib's problem description of factor-like objects.

    Parameters
    ----------
    factors : sequence of factor-like objects
        Each with ``.name`` and ``.low`` < ``.high``.

    Returns
    -------
    dict
        ``{"num_vars": D, "names": [...], "bounds": [[low, high], ...]}``.
    """
    names, low, high = _bounds(factors)
    return {"num_vars": len(names), "names": names, "bounds": [[float(a), float(b)] for a, b in zip(low, high)]}


def sobol_samples(problem: dict, n: int, seed: int) -> np.ndarray:
    """Saltelli's scheme on a scrambled Sobol sequence, for first-order and total indices.

    Parameters
    ----------
    problem : dict
        SALib problem (`salib_problem`).
    n : int
        Base sample: a power of 2, ≥ 2 (the Sobol sequence's balance properties need it).
    seed : int
        Seed of the scrambling.

    Returns
    -------
    numpy.ndarray
        (n·(D + 2), D) array of rows, D = problem["num_vars"].
    """
    check_problem(problem)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2 or n & (n - 1):
        nearest = ""
        if isinstance(n, (int, np.integer)) and n > 2:
            below = 1 << (int(n).bit_length() - 1)
            nearest = f"; nearest: {below} or {2 * below}"
        raise AnalysisError(f"n (the Sobol base sample) must be a power of 2 (2, 4, 8, 16, ...), got {n!r}{nearest}")
    return sobol_sample.sample(problem, int(n), calc_second_order=False, scramble=True, seed=seed)


def morris_samples(problem: dict, trajectories: int, seed: int) -> np.ndarray:
    """Morris one-at-a-time trajectories on a MORRIS_LEVELS-level grid.

    Parameters
    ----------
    problem : dict
        SALib problem (`salib_problem`).
    trajectories : int
        Number of trajectories, ≥ 2 (the spread sigma of the elementary effects needs two).
    seed : int
        Seed of the trajectories.

    Returns
    -------
    numpy.ndarray
        (trajectories·(D + 1), D) array of rows.
    """
    check_problem(problem)
    trajectories = _count("trajectories (Morris)", trajectories, 2)
    return morris_sample.sample(problem, trajectories, num_levels=MORRIS_LEVELS, seed=seed)
