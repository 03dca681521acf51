"""The series-system estimate against a closed form: two independent linear components that can fail and a
"shell" whose values reach down to just above the threshold and never cross it; the first level shared, every
point run once; bad arguments refused before any run."""
import functools
import math

import numpy as np
import pytest
from scipy.stats import norm

from analysis import AnalysisError, Runner, screening_per_level, series_subset_simulation

P_A, P_B = 1e-3, 1e-4
SHELL_FLOOR = 0.01


def to_item(u):
    return {"u": [float(v) for v in u]}


def system(item, calls=None):
    """a fails with P_A (first coordinate), b with P_B (second), the shell never: its values crowd onto 0.01."""
    if calls is not None:
        calls.append(tuple(item["u"]))
    z = norm.ppf(np.array(item["u"]))
    margins = {"a": float(norm.isf(P_A) - z[0]), "b": float(norm.isf(P_B) - z[1]),
               "shell": SHELL_FLOOR + 0.5 * item["u"][2]}
    return {"margins": margins, "margin": min(margins.values())}


def test_the_series_estimate_meets_the_closed_form_and_bounds_the_component_that_cannot_fail():
    exact = 1.0 - (1.0 - P_A) * (1.0 - P_B)  # a and b independent, the shell never fails
    calls = []
    with Runner("serial") as runner:
        result = series_subset_simulation(runner, "sys", functools.partial(system, calls=calls), 3, to_item,
                                          ("a", "b", "shell"), seed=3)
    assert result.components["a"].converged and result.components["b"].converged
    shell = result.components["shell"]
    assert shell.stop == "floor" and shell.probability <= 1e-5 and shell.levels[-1] > 0.0  # a bound, above 0
    # the largest refined first; what is left does not pay the second's levels, whose screening stays
    assert result.resolved and result.refined == ("a",) and result.components["b"] is result.screening["b"]
    assert abs(math.log(result.probability / exact)) <= 3.0 * result.cov and result.cov <= 0.3
    assert result.ci95[0] <= exact <= result.ci95[1]
    assert result.probability_low == max(result.components[c].probability for c in ("a", "b"))
    # every point run once: the first level is shared by the screenings and starts each refinement
    assert len(calls) == len(set(calls)) == result.simulations <= 20000
    assert result.refusals == result.errors == 0
    worst = system(to_item(result.worst_u))
    estimates = list(result.screening.values()) + [result.components["a"]]
    assert result.worst_value == worst["margin"] == min(np.nanmin(r.values) for r in estimates)
    first = result.screening["a"].samples[:500]
    for c in ("b", "shell"):
        np.testing.assert_array_equal(result.screening[c].samples[:500], first)
    np.testing.assert_array_equal(result.components["a"].samples[:500], first)


def test_a_watched_component_is_not_estimated_and_its_least_value_over_every_run_is_reported():
    with Runner("serial") as runner:
        result = series_subset_simulation(runner, "w", system, 3, to_item, ("a",), watched=("shell",),
                                          screen_per_level=100, n_per_level=100, max_simulations=1000, seed=2)
    assert set(result.components) == {"a"} and set(result.watched) == {"shell"}
    runs = [*result.screening.values(), *result.components.values()]
    assert result.watched["shell"] == min(system(to_item(u))["margins"]["shell"] for r in runs for u in r.samples)


def test_a_component_missing_from_the_outputs_is_an_error_counted_as_a_failure_and_a_refusal_is_safe():
    def task(item):
        if item["u"][0] < 0.25:
            return {"margins": None}  # a refused start
        return {"margins": {"a": float(norm.isf(0.2) - norm.ppf(item["u"][1]))}}

    with Runner("serial") as runner:
        result = series_subset_simulation(runner, "r", task, 2, to_item, ("a", "b"), screen_per_level=100,
                                          n_per_level=100, max_simulations=1000, probability_floor=0.0, seed=1)
    a, b = result.components["a"], result.components["b"]
    assert a.refusals == b.refusals == result.refusals > 0 and a.errors == 0
    assert result.errors == result.simulations - result.refusals  # every started run lacks b
    assert b.errors == b.simulations - b.refusals and "has no 'b'" in b.error_messages[0]
    assert abs(a.probability - 0.75 * 0.2) < 0.1


def _levels_to(floor, p0):
    levels, estimate = 0, 1.0
    while estimate > floor * (1.0 + 1e-9):
        estimate, levels = estimate * p0, levels + 1
    return levels


@pytest.mark.parametrize("components, p0, floor, budget", [
    (6, 0.1, 1e-5, 20000), (7, 0.1, 1e-5, 20000), (1, 0.1, 1e-3, 5000), (3, 0.2, 1e-4, 9999), (2, 0.5, 0.01, 700),
])
def test_a_screening_sized_by_the_budget_is_the_largest_whose_levels_reach_the_floor(components, p0, floor, budget):
    n = screening_per_level(components, p0, floor, budget)
    length = round(1 / p0)
    cost = 1 + components * (_levels_to(floor, p0) - 1)  # levels of n: the first shared
    assert n % length == 0 and n * cost <= budget < (n + length) * cost


def test_a_series_estimate_without_a_screening_size_spends_its_budget_on_levels_down_to_the_floor():
    with Runner("serial") as runner:
        result = series_subset_simulation(runner, "auto", system, 3, to_item, ("a", "shell"), screen_per_level=None,
                                          probability_floor=1e-3, max_simulations=2000, seed=4)
    assert result.screen_per_level == 400  # 400 · (1 + 2 components · 2 further levels) = 2000
    shell = result.screening["shell"]
    assert shell.stop == "floor" and len(shell.levels) == 3 and shell.simulations == 1200
    assert result.simulations <= 2000 and result.refined == ()  # nothing left for a refinement


@pytest.mark.parametrize("kwargs, named", [
    ({"screen_per_level": None, "probability_floor": 0.0}, "probability_floor"),
    ({"screen_per_level": None, "max_simulations": 1000}, "max_simulations"),
    ({"screen_per_level": None, "p0": 0.3}, "p0"),
    ({"components": ()}, "components"), ({"components": ("a", "a")}, "components"),
    ({"components": "ab"}, "components"), ({"n_per_level": 200, "screen_per_level": 500}, "n_per_level"),
    ({"max_simulations": 499}, "max_simulations"), ({"probability_floor": 1.0}, "probability_floor"),
    ({"p0": 0.7}, "p0"), ({"watched": ("a",)}, "watched"), ({"watched": "shell"}, "watched"),
    ({"screen_per_level": 7}, "screen_per_level"), ({"key": ""}, "key"), ({"threshold": math.nan}, "threshold"),
])
def test_bad_arguments_are_refused_naming_the_parameter_before_any_run(kwargs, named):
    calls = []
    arguments = {"components": ("a", "b", "shell"), "seed": 1, **kwargs}
    with Runner("serial") as runner, pytest.raises(AnalysisError, match=named):
        series_subset_simulation(runner, "bad", functools.partial(system, calls=calls), 3, to_item, **arguments)
    assert calls == []


def streamed_system(item):
    """The system with b's failure driven by one sample of a Gaussian stream instead of a coordinate."""
    z = norm.ppf(np.array(item["u"]))
    x = sum(w * np.random.default_rng(s).standard_normal(8) for s, w in item["streams"]["noise"])[5]
    margins = {"a": float(norm.isf(P_A) - z[0]), "b": float(norm.isf(P_B) - x),
               "shell": SHELL_FLOOR + 0.5 * item["u"][1]}
    return {"margins": margins, "margin": min(margins.values())}


def test_with_the_conditional_sampler_a_stream_driven_component_meets_the_closed_form_and_points_are_shared():
    exact = 1.0 - (1.0 - P_A) * (1.0 - P_B)

    def to_streamed_item(u, streams):
        return {"u": [float(v) for v in u], "streams": {k: [list(t) for t in s] for k, s in streams.items()}}

    with Runner("serial") as runner:
        result = series_subset_simulation(runner, "cs", streamed_system, 2, to_streamed_item, ("a", "b", "shell"),
                                          sampler="conditional", streams=("noise",), seed=3)
    assert result.components["a"].converged and result.components["b"].converged and result.resolved
    assert result.components["shell"].stop == "floor"
    assert abs(math.log(result.probability / exact)) <= 3.0 * result.cov and result.cov <= 0.3
    first = result.screening["a"].samples[:500]
    for c in ("b", "shell"):
        np.testing.assert_array_equal(result.screening[c].samples[:500], first)
    for c in result.refined:
        np.testing.assert_array_equal(result.components[c].samples[:500], first)


def test_streams_need_the_conditional_sampler_and_the_sampler_is_named():
    with Runner("serial") as runner:
        with pytest.raises(AnalysisError, match="streams: only the conditional sampler"):
            series_subset_simulation(runner, "x", system, 3, to_item, ("a",), streams=("noise",), seed=1)
        with pytest.raises(AnalysisError, match="sampler: one of modified_metropolis, conditional"):
            series_subset_simulation(runner, "x", system, 3, to_item, ("a",), sampler="metropolis", seed=1)
