"""Gaussian streams: a seeded standard-normal record held as a state a Markov chain can move by small steps.

A stream is ``((seed, weight), ...)`` with Σ weight² = 1. Its record is Σ weight · N(seed), where N(seed) is the
standard-normal sequence numpy's default generator draws from that seed. A unit-norm sum of independent
standard-normal sequences is a standard-normal sequence, so every stream has the law of one seed's record, and a
one-term stream ``((s, 1.0),)`` is exactly seed s's record.

`moved_stream` is the conditional-sampling step (Papaioannou et al. 2015) on a record: the weights scaled by ρ and
a fresh seed added with weight √(1 − ρ²), so that the record moves to ρ x + √(1 − ρ²) ξ, as a standard-normal
coordinate does, and the step leaves the record's law invariant.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import AnalysisError

__all__ = ["NEGLIGIBLE_WEIGHT", "SEED_SPAN", "STREAM_TERMS", "check_stream", "moved_stream", "stream_normals"]

#: The most terms a stream keeps: a chain adds one a move, and five levels of ten steps add at most 50.
STREAM_TERMS = 96
#: A term whose weight falls below this is dropped and the rest renormalised: its share of the record's variance,
#: 1e-16, is below double precision's rounding of a unit-variance value.
NEGLIGIBLE_WEIGHT = 1e-8
#: Seeds are drawn in [0, SEED_SPAN): the span of the rare-failure space's seed coordinates.
SEED_SPAN = 2**31
_NORM_TOLERANCE = 1e-9  # |Σ w² − 1| allowed: the rounding of a renormalised sum of up to STREAM_TERMS squares


def check_stream(stream: object, name: str = "stream") -> tuple[tuple[int, float], ...]:
    """A stream, checked: 1 to `STREAM_TERMS` pairs (seed, weight), seeds whole numbers in [0, 2^32), Σ w² = 1.

    Parameters
    ----------
    stream : object
        The stream given (any sequence of pairs, such as a JSON list of lists).
    name : str
        Its name, for the error.

    Returns
    -------
    tuple of (int, float)
        The stream as a tuple; an AnalysisError names it, its unit (-) and what is allowed otherwise.
    """
    allowed = (f"{name} [-]: 1 to {STREAM_TERMS} pairs (seed, weight), each seed a whole number in [0, 2^32), "
               f"the weights' squares summing to 1")
    try:
        terms = tuple((seed, weight) for seed, weight in stream)
    except (TypeError, ValueError):
        raise AnalysisError(f"{allowed}, got {stream!r}") from None
    if not 1 <= len(terms) <= STREAM_TERMS or not all(
            isinstance(s, (int, np.integer)) and not isinstance(s, bool) and 0 <= s < 2**32
            and isinstance(w, (int, float, np.floating)) and not isinstance(w, bool) and math.isfinite(w)
            for s, w in terms):
        raise AnalysisError(f"{allowed}, got {stream!r}")
    if abs(math.fsum(float(w) ** 2 for _, w in terms) - 1.0) > _NORM_TOLERANCE:
        raise AnalysisError(f"{allowed}, got weights whose squares sum to "
                            f"{math.fsum(float(w) ** 2 for _, w in terms)!r}")
    return tuple((int(s), float(w)) for s, w in terms)


def stream_normals(stream, count: int) -> np.ndarray:
    """The stream's first `count` standard normals: Σ weight · (seed's standard normals).

    Parameters
    ----------
    stream : sequence of (int, float)
        A checked stream (`check_stream`).
    count : int
        Normals wanted, ≥ 0.

    Returns
    -------
    numpy.ndarray
        (count,) values; a one-term stream of weight 1 gives its seed's draws bit for bit.
    """
    (seed, weight), *rest = stream
    record = np.random.default_rng(seed).standard_normal(count)
    if not rest and weight == 1.0:
        return record
    record *= weight
    for seed, weight in rest:
        record += weight * np.random.default_rng(seed).standard_normal(count)
    return record


def moved_stream(stream, rho: float, seed: int) -> tuple[tuple[int, float], ...]:
    """One conditional-sampling step of a stream: its weights times ρ, then `seed` with weight √(1 − ρ²).

    Terms that fall below `NEGLIGIBLE_WEIGHT`, and the smallest beyond `STREAM_TERMS`, are dropped and the rest
    renormalised: a unit-norm sum, so the record keeps its law.

    Parameters
    ----------
    stream : sequence of (int, float)
        A checked stream.
    rho : float
        The step's correlation, in (0, 1).
    seed : int
        The fresh seed, in [0, 2^32).

    Returns
    -------
    tuple of (int, float)
        The moved stream.
    """
    terms = [(s, rho * w) for s, w in stream if abs(rho * w) >= NEGLIGIBLE_WEIGHT]
    terms.append((int(seed), math.sqrt(1.0 - rho * rho)))
    while len(terms) > STREAM_TERMS:
        terms.pop(min(range(len(terms)), key=lambda k: abs(terms[k][1])))
    norm = math.sqrt(math.fsum(w * w for _, w in terms))
    return tuple((s, w / norm) for s, w in terms)
