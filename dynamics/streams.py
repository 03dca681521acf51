"""Gaussian streams: a random record given as a weighted sum of seeded records, so that a sampler can move it.

A stream is ``((seed, weight), ...)`` with Σ weight² = 1. Its record is Σ weight · N(seed), N(seed) the standard
normals numpy's default generator draws from the seed (from ``SeedSequence([seed, *key])`` for a sub-stream
`key`, as the pre-start window's noise). A unit-norm sum of independent standard-normal records is a standard-normal
record, so every stream has the law of one seed's record, and a one-term stream of weight 1 is that seed's record
exactly. `analysis.conditional_sampling` moves streams by small steps (`analysis.streams.moved_stream`); here they
are checked and turned into records: the instruments' noise (`noise_generator`) and the gusts' phases
(`dynamics.wind.turbulent_wind`).
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError

__all__ = ["StreamGenerator", "check_noise_seed", "check_stream", "is_stream", "noise_generator", "noise_normals",
           "stream_normals"]

_NORM_TOLERANCE = 1e-9  # |Σ w² − 1| allowed: the rounding of a renormalised sum of ~100 squares


def is_stream(seed: object) -> bool:
    """Whether a seed is given as a stream (a sequence of pairs) rather than a whole number.

    Parameters
    ----------
    seed : object
        A seed or a stream.

    Returns
    -------
    bool
        True for a list or tuple (its terms are checked by `check_stream`).
    """
    return isinstance(seed, (list, tuple))


def check_stream(stream: object, name: str = "seed") -> tuple[tuple[int, float], ...]:
    """A stream, checked: pairs (seed, weight), seeds whole numbers in [0, 2^32), weights finite, Σ w² = 1.

    Parameters
    ----------
    stream : object
        The stream given (any sequence of pairs, such as a JSON list of lists).
    name : str
        Its name, for the error.

    Returns
    -------
    tuple of (int, float)
        The stream; an InputError names it, its unit (-) and what is allowed otherwise.
    """
    allowed = (f"{name} [-]: a stream, at least one pair (seed, weight), each seed a whole number in [0, 2^32), the "
               f"weights' squares summing to 1")
    try:
        terms = tuple((seed, weight) for seed, weight in stream)
    except (TypeError, ValueError):
        raise InputError(f"{allowed}, got {stream!r}") from None
    if not terms or not all(isinstance(s, (int, np.integer)) and not isinstance(s, (bool, np.bool_)) and 0 <= s < 2**32
                            and isinstance(w, (int, float, np.floating)) and not isinstance(w, (bool, np.bool_))
                            and math.isfinite(w) for s, w in terms):
        raise InputError(f"{allowed}, got {stream!r}")
    total = math.fsum(float(w) ** 2 for _, w in terms)
    if abs(total - 1.0) > _NORM_TOLERANCE:
        raise InputError(f"{allowed}, got weights whose squares sum to {total!r}")
    if len({s for s, _ in terms}) != len(terms):
        raise InputError(f"{allowed}, each seed once (a repeated seed adds to its own record), got {stream!r}")
    return tuple((int(s), float(w)) for s, w in terms)


def check_noise_seed(seed: object, name: str = "seed") -> int | tuple[tuple[int, float], ...]:
    """A noise seed, checked: a whole number ≥ 0, or a stream (`check_stream`).

    Parameters
    ----------
    seed : object
        The seed given.
    name : str
        Its name, for the error.

    Returns
    -------
    int or tuple of (int, float)
        The seed; an InputError names it otherwise.
    """
    if is_stream(seed):
        return check_stream(seed, name)
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"{name} [-]: a whole number ≥ 0 or a stream of pairs (seed, weight), got {seed!r}")
    return int(seed)


def _generator(seed: int, key: tuple[int, ...]) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, *key]) if key else seed)


def stream_normals(stream, count: int, key: tuple[int, ...] = ()) -> np.ndarray:
    """The stream's first `count` standard normals: Σ weight · (its seed's standard normals).

    Parameters
    ----------
    stream : sequence of (int, float)
        A checked stream.
    count : int
        Normals wanted, ≥ 0.
    key : tuple of int
        A sub-stream: each seed's normals are drawn from ``SeedSequence([seed, *key])``.

    Returns
    -------
    numpy.ndarray
        (count,) values; a one-term stream of weight 1 gives its seed's draws bit for bit.
    """
    (seed, weight), *rest = stream
    record = _generator(seed, key).standard_normal(count)
    if not rest and weight == 1.0:
        return record
    record *= weight
    for seed, weight in rest:
        record += weight * _generator(seed, key).standard_normal(count)
    return record


class StreamGenerator:
    """A stream's normals drawn one at a time, as a numpy Generator's `normal` draws them (the Python loop's noise).

    Parameters
    ----------
    stream : sequence of (int, float)
        A checked stream.
    key : tuple of int
        Its sub-stream (`stream_normals`).
    """

    def __init__(self, stream, key: tuple[int, ...] = ()) -> None:
        self.terms = [(_generator(seed, key), weight) for seed, weight in stream]

    def normal(self, loc: float, scale: float) -> float:
        """The next normal of mean `loc` and standard deviation `scale`, the stream's draws in order.

        Parameters
        ----------
        loc : float
            Mean.
        scale : float
            Standard deviation.

        Returns
        -------
        float
            loc + scale · (the stream's next standard normal), as `stream_normals` sums it.
        """
        (first, weight), *rest = self.terms
        value = first.standard_normal() * weight
        for generator, weight in rest:
            value += weight * generator.standard_normal()
        return loc + scale * value


def noise_generator(seed, key: tuple[int, ...] = ()):
    """The instruments' noise source for a seed or a stream: a numpy Generator, or a `StreamGenerator`.

    Parameters
    ----------
    seed : int or sequence of (int, float)
        A checked noise seed (`check_noise_seed`).
    key : tuple of int
        A sub-stream: ``SeedSequence([seed, *key])`` for each seed.

    Returns
    -------
    numpy.random.Generator or StreamGenerator
        What `controllers.Instrument` draws its noise from.
    """
    return StreamGenerator(seed, key) if is_stream(seed) else _generator(seed, key)


def noise_normals(seed, count: int, key: tuple[int, ...] = ()) -> np.ndarray:
    """The first `count` standard normals of a seed's or a stream's noise, at once (the C loop's pre-drawn normals).

    Parameters
    ----------
    seed : int or sequence of (int, float)
        A checked noise seed.
    count : int
        Normals wanted, ≥ 0.
    key : tuple of int
        A sub-stream (`noise_generator`).

    Returns
    -------
    numpy.ndarray
        (count,) the normals `noise_generator(seed, key)` draws one at a time, in order.
    """
    return stream_normals(seed, count, key) if is_stream(seed) else _generator(seed, key).standard_normal(count)
