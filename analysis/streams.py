"""Gaussian streams as a Markov chain's state: a seeded standard-normal record moved by small steps.

A stream is ``((seed, weight), ...)`` with Σ weight² = 1; the task realises it as the record Σ weight · N(seed),
N(seed) the standard normals drawn from the seed (in this project `dynamics.streams`). A unit-norm sum of
independent standard-normal records is a standard-normal record, so every stream has the law of one seed's record,
and a one-term stream of weight 1 is that seed's record.

`moved_stream` is the conditional-sampling step (Papaioannou et al. 2015) on a record: the weights scaled by ρ and
a fresh seed added with weight √(1 − ρ²), so that the record moves to ρ x + √(1 − ρ²) ξ, as a standard-normal
coordinate does, and the step leaves the record's law invariant.
"""
from __future__ import annotations

import math

__all__ = ["NEGLIGIBLE_WEIGHT", "STREAM_SEED_SPAN", "STREAM_TERMS", "moved_stream"]

#: The most terms a stream keeps: a chain adds one a move, and five levels of ten steps add at most 50.
STREAM_TERMS = 96
#: A term whose weight falls below this is dropped and the rest renormalised: its share of the record's variance,
#: 1e-16, is below double precision's rounding of a unit-variance value.
NEGLIGIBLE_WEIGHT = 1e-8
#: Fresh seeds are drawn in [0, STREAM_SEED_SPAN).
STREAM_SEED_SPAN = 2**31


def moved_stream(stream, rho: float, seed: int) -> tuple[tuple[int, float], ...]:
    """One conditional-sampling step of a stream: its weights times ρ, then `seed` with weight √(1 − ρ²).

    Terms that fall below `NEGLIGIBLE_WEIGHT`, and the smallest beyond `STREAM_TERMS`, are dropped and the rest
    renormalised: a unit-norm sum, so the record keeps its law.

    Parameters
    ----------
    stream : sequence of (int, float)
        A stream.
    rho : float
        The step's correlation, in (0, 1).
    seed : int
        The fresh seed, in [0, 2^32), not among the stream's.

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
