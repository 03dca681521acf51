"""Conditional sampling with Gaussian streams: a stream's step against its definition (its law and correlation are
tests/dynamics/test_streams.py's), the estimate against closed forms (a linear limit state, the four-branch system,
a tail a stream drives, where the modified Metropolis on a seed's coordinate is biased low), the level near the
floor, a resume that replays, refusals and errors, bad arguments."""
import functools
import math

import numpy as np
import pytest
from scipy.stats import norm

from analysis import AnalysisError, Runner, subset_simulation
from analysis.conditional_sampling import StreamPoints, _next_level, conditional_subset_simulation
from analysis.streams import NEGLIGIBLE_WEIGHT, STREAM_TERMS, moved_stream

from .test_rare_events import four_branch, four_branch_probability, half_refused, linear, within_its_cov


def stream_normals(stream, count):
    """A stream's record by its definition, Σ weight · (seed's standard normals): the task's side, written here."""
    return sum(w * np.random.default_rng(s).standard_normal(count) for s, w in stream)


def to_item(u, streams):
    return {"u": [float(v) for v in u], "streams": {k: [list(t) for t in s] for k, s in streams.items()}}


def streamed(item, beta, share=0.6, sample=37):
    """g = β − (a z + √(1 − a²) x): z from the unit cube, x one sample of a stream's record; g's law is β − N(0, 1)."""
    record = stream_normals(item["streams"]["noise"], sample + 1)
    return {"margin": float(beta - (share * norm.ppf(item["u"][0]) + math.sqrt(1 - share ** 2) * record[sample]))}


def seeded(item, beta, share=0.6, sample=37):
    """The same with the record from a seed's coordinate: the modified Metropolis's view of a stream."""
    record = np.random.default_rng(int(item["u"][1] * 2**31)).standard_normal(sample + 1)
    return {"margin": float(beta - (share * norm.ppf(item["u"][0]) + math.sqrt(1 - share ** 2) * record[sample]))}


def test_a_step_drops_negligible_terms_and_keeps_at_most_the_cap():
    stream = ((1, 1.0),)
    for seed in range(2, 200):
        stream = moved_stream(stream, 0.999, seed)
    assert len(stream) == STREAM_TERMS and math.fsum(w * w for _, w in stream) == pytest.approx(1.0, abs=1e-12)
    faded = moved_stream(((1, 1e-9), (2, math.sqrt(1 - 1e-18))), 0.5, 3)
    assert [s for s, _ in faded] == [2, 3] and all(abs(w) >= NEGLIGIBLE_WEIGHT for _, w in faded)


def test_points_carry_their_streams_through_a_row():
    points = StreamPoints(2, ("noise", "gusts"))
    states = [[((3, 0.6), (4, 0.8)), ((5, 1.0),)]]
    (row,) = points.encode(np.array([[0.25, 0.5]]), states)
    u, streams = points.decode(row)
    assert row.shape == (points.size,) and list(u) == [0.25, 0.5]
    assert streams == {"noise": ((3, 0.6), (4, 0.8)), "gusts": ((5, 1.0),)}


@pytest.mark.parametrize("p, dimension, n_per_level", [(1e-3, 2, 1000), (1e-5, 10, 1000)])
def test_the_estimate_meets_the_linear_closed_form(p, dimension, n_per_level):
    with Runner("serial") as runner:
        result = conditional_subset_simulation(runner, "cs", functools.partial(linear, beta=norm.isf(p)), dimension,
                                               to_item, n_per_level=n_per_level, seed=2)
    assert result.converged and within_its_cov(result, p) and result.cov <= 0.4
    assert result.levels[-1] == 0.0 and all(a > b for a, b in zip(result.levels, result.levels[1:]))
    assert all(m > 0.2 for m in result.moves)  # the chains move: each level's acceptance, every candidate new


@pytest.mark.slow
def test_the_spread_of_log_p_over_seeds_matches_the_reported_cov_and_the_bias_is_within_it():
    p = 1e-4
    with Runner("serial") as runner:
        results = [conditional_subset_simulation(runner, "cs", functools.partial(linear, beta=norm.isf(p)), 4,
                                                 to_item, n_per_level=500, seed=s) for s in range(40)]
    logs = np.log([r.probability for r in results])
    reported = np.sqrt(np.log1p(np.array([r.cov for r in results]) ** 2))
    spread = logs.std(ddof=1)
    assert 0.6 <= spread / reported.mean() <= 1.6  # as for the modified Metropolis (test_rare_events)
    assert abs(logs.mean() - math.log(p)) <= 3.0 * spread / math.sqrt(len(logs)) + 0.5 * spread**2


def test_a_level_lowered_to_the_floor_can_fall_below_the_threshold_and_then_the_event_is_estimated():
    """60 of 800 values fail at a level whose product so far is 1.5e-4: the floor (1e-5) allows 53, so the level
    lowered to it lies below 0, where P(value ≤ it) does not bound P(value < 0) = 1.5e-4 · 60/800; the caller's
    reached-threshold branch estimates the event instead (its test: the level ≤ the threshold)."""
    values = np.concatenate([np.linspace(-1.0, -0.01, 60), np.linspace(0.01, 5.0, 740)])
    level = _next_level(values, 80, 1.5e-4, 1e-5)
    assert level < 0.0 and np.sum(values <= level) <= 53
    assert _next_level(values, 80, 1e-3, 1e-5) == np.sort(values)[79]  # far from the floor: the quantile
    tied = np.repeat(np.linspace(0.1, 1.0, 100), 8)  # every value 8 times, as chains repeat their states
    assert np.sum(tied <= _next_level(tied, 80, 1e-4 * 1.02, 1e-5)) * 1.02e-4 / 800 <= 1e-5 * (1 + 1e-9)


def test_the_estimate_meets_the_four_branch_series_system():
    with Runner("serial") as runner:
        result = conditional_subset_simulation(runner, "fb", four_branch, 2, to_item, n_per_level=1000, seed=0)
    assert result.converged and within_its_cov(result, four_branch_probability()) and result.cov <= 0.3
    assert all(m > 0.3 for m in result.moves)  # the proposal's scale follows the four regions' spread


def _bounds(method, seeds):
    """Each seed's estimate at the floor over its truth, P(g < its last level) = Φ(−(β − level))."""
    beta, ratios = norm.isf(1e-7), []
    with Runner("serial") as runner:
        for seed in seeds:
            if method == "conditional":
                result = conditional_subset_simulation(runner, "cs", functools.partial(streamed, beta=beta), 1,
                                                       to_item, ("noise",), n_per_level=800, seed=seed,
                                                       probability_floor=1e-5)
            else:
                result = subset_simulation(runner, "mm", functools.partial(seeded, beta=beta), 2,
                                           lambda u: {"u": [float(v) for v in u]}, n_per_level=800, seed=seed,
                                           probability_floor=1e-5)
            assert result.stop == "floor"
            ratios.append((result.probability / norm.sf(beta - result.levels[-1]), result.cov))
    return ratios


def test_a_tail_a_stream_drives_is_bounded_within_its_cov():
    for ratio, cov in _bounds("conditional", range(3)):
        assert abs(math.log(ratio)) <= 3.0 * math.sqrt(math.log1p(cov * cov)) and cov < 0.5


@pytest.mark.slow
def test_on_a_seed_coordinate_the_modified_metropolis_bound_is_biased_low_and_streams_are_not():
    conditional, metropolis = _bounds("conditional", range(8)), _bounds("modified_metropolis", range(8))
    assert 0.5 < np.median([r for r, _ in conditional]) < 2.0
    assert np.median([r for r, _ in metropolis]) < 0.5  # 3 to 20 times below the truth


def test_a_checkpointed_estimate_replays_without_running(tmp_path):
    calls = []
    kwargs = {"n_per_level": 200, "seed": 7, "checkpoint": tmp_path}
    with Runner("serial") as runner:
        first = conditional_subset_simulation(runner, "cs", functools.partial(linear, beta=norm.isf(1e-4)), 3,
                                              to_item, **kwargs)
        replay = conditional_subset_simulation(runner, "cs",
                                               functools.partial(linear, beta=norm.isf(1e-4), calls=calls), 3,
                                               to_item, **kwargs)
    assert calls == [] and np.array_equal(first.samples, replay.samples)
    assert (first.probability, first.cov, first.levels) == (replay.probability, replay.cov, replay.levels)


def test_refusals_are_safe_errors_are_failures_and_a_floor_above_zero_stalls():
    beta = norm.isf(2e-3)

    def fragile(item):  # the linear limit state, whose failures all raise
        outputs = linear(item, beta)
        if outputs["margin"] < 0.0:
            raise RuntimeError("solver diverged")
        return outputs

    def floored(item):
        u = item["u"]
        return {"margin": None if u[2] < 0.23 else 0.011 + u[0] ** 3 * u[1]}

    with Runner("serial") as runner:
        half = conditional_subset_simulation(runner, "half", functools.partial(half_refused, beta=beta), 4, to_item,
                                             seed=5)
        broken = conditional_subset_simulation(runner, "err", fragile, 2, to_item, seed=4)
        stalled = conditional_subset_simulation(runner, "floor", floored, 3, to_item, n_per_level=150,
                                                max_simulations=750, seed=1)
    assert half.refusals == int(np.sum(half.samples[:, 0] < 0.5)) > 0 and within_its_cov(half, 1e-3)
    assert broken.errors > 0 and broken.converged and within_its_cov(broken, 2e-3)
    assert stalled.stop in ("stalled", "budget") and stalled.levels[-1] >= 0.011 and stalled.ci95[0] == 0.0


@pytest.mark.parametrize("change, match", [({"streams": "noise"}, "streams"), ({"streams": ("a", "a")}, "streams"),
                                           ({"p0": 0.6}, "p0"), ({"seed": -1}, "seed"),
                                           ({"max_simulations": 10}, "max_simulations")])
def test_bad_arguments_are_refused_before_any_run(change, match):
    calls = []
    with Runner("serial") as runner, pytest.raises(AnalysisError, match=match):
        conditional_subset_simulation(runner, "bad", functools.partial(linear, beta=3.0, calls=calls), 2, to_item,
                                      **{"seed": 0, "n_per_level": 100, **change})
    assert calls == []


def test_a_larger_first_level_from_the_same_seed_starts_with_the_smaller_ones_points():
    with Runner("serial") as runner:
        small, large = (conditional_subset_simulation(runner, f"n{n}", functools.partial(streamed, beta=3.0), 1,
                                                      to_item, ("noise",), n_per_level=n, seed=3, max_simulations=n)
                        for n in (100, 300))
    np.testing.assert_array_equal(large.samples[:100], small.samples)
