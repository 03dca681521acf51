"""Sampling from factor-like objects (duck typing): uniform rows, SALib problems, size checks."""
from dataclasses import dataclass
from types import SimpleNamespace

import pytest

from analysis import AnalysisError, salib_problem, uniform_samples


@dataclass(frozen=True)
class Range:
    name: str
    low: float
    high: float
    unit: str = "-"  # extra attributes are ignored


FACTORS = (Range("k", 0.5, 2.0), SimpleNamespace(name="angle", low=-0.01, high=0.01))


def test_any_object_with_name_low_high_is_a_factor():
    assert salib_problem(FACTORS) == {"num_vars": 2, "names": ["k", "angle"],
                                      "bounds": [[0.5, 2.0], [-0.01, 0.01]]}
    x = uniform_samples(FACTORS, 500, 3)
    assert x.shape == (500, 2)
    for j, f in enumerate(FACTORS):
        assert f.low <= x[:, j].min() and x[:, j].max() < f.high
        assert x[:, j].max() - x[:, j].min() > 0.9 * (f.high - f.low)  # spread over the whole range


def test_uniform_samples_are_seeded():
    a, b, c = (uniform_samples(FACTORS, 50, s) for s in (5, 5, 6))
    assert (a == b).all() and not (a == c).all()


@pytest.mark.parametrize("factors, message", [
    ((), "at least one factor"),
    ((Range("k", 2.0, 1.0),), r"factors\[0\] \(k\): need finite low < high"),
    ((Range("k", 0.0, float("inf")),), "finite"),
    ((Range("k", 0.0, 1.0), Range("k", 0.0, 2.0)), "distinct"),
    ((SimpleNamespace(name="k", low=0.0),), r"factors\[0\]: need .name"),
])
def test_malformed_factors_are_refused_naming_the_factor(factors, message):
    with pytest.raises(AnalysisError, match=message):
        uniform_samples(factors, 10, 0)


@pytest.mark.parametrize("n", [0, -3, 2.5, True])
def test_sample_size_must_be_a_positive_integer(n):
    with pytest.raises(AnalysisError, match="n: must be an integer ≥ 1"):
        uniform_samples(FACTORS, n, 0)
