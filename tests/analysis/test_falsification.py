"""Falsification: the global search beats a plain Monte Carlo of the same budget on functions of known minimum,
it resumes from its checkpoint without running anything again, refusals and errors are counted and do not stop
it, and bad arguments are refused before any evaluation."""
import functools

import numpy as np
import pytest

from analysis import AnalysisError, FalsificationResult, Runner, falsify, monte_carlo_worst

#: The minimum's location, shared by the test functions (away from the cube's centre and corners).
CENTRE = np.array([0.3, 0.7, 0.55, 0.2, 0.8, 0.4])
#: Width of the narrow well [unit cube]: the region below 0 (radius 1.18 · width) holds 2.3e-4 of the 4-cube,
#: so 1200 uniform draws miss it with probability 0.76.
WELL_WIDTH = 0.07


def to_item(u):
    return {"u": [float(v) for v in u]}


def well(item, calls=None):
    """Depth −1 at CENTRE, 1 far from it: margin = 1 − 2 exp(−r² / (2 w²))."""
    if calls is not None:
        calls.append(item)
    u = np.array(item["u"])
    r2 = float(np.sum((u - CENTRE[:len(u)]) ** 2))
    return {"margin": 1.0 - 2.0 * np.exp(-r2 / (2.0 * WELL_WIDTH**2)), "r2": r2}


def rastrigin(item):
    """Rastrigin's function over [−5.12, 5.12]^d, shifted so that its minimum 0 lies at CENTRE."""
    x = (np.array(item["u"]) - CENTRE[:len(item["u"])]) * 10.24
    return {"margin": float(10.0 * len(x) + np.sum(x**2 - 10.0 * np.cos(2.0 * np.pi * x)))}


def refusing_well(item):
    """The well, refused for u0 < 0.2 and raising for u1 > 0.95 (the well lies in neither)."""
    u = item["u"]
    if u[0] < 0.2:
        return {"margin": None, "refused": True}
    if u[1] > 0.95:
        raise RuntimeError("solver diverged")
    return well(item)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_differential_evolution_finds_the_narrow_well_that_monte_carlo_misses(seed):
    with Runner("serial") as runner:
        de = falsify(runner, "de", well, 4, to_item, budget=1200, seed=seed)
        mc = monte_carlo_worst(runner, "mc", well, 4, to_item, n=1200, seed=seed)
    assert de.method == "differential_evolution" and mc.method == "monte_carlo"
    assert de.evaluations <= 1200 and mc.evaluations == 1200
    assert de.best_value < mc.best_value
    assert de.best_value <= -1.0 + 0.1  # the known minimum, within the stated tolerance
    np.testing.assert_allclose(de.best_u, CENTRE[:4], atol=0.05)
    assert well(to_item(de.best_u))["margin"] == pytest.approx(de.best_value, abs=1e-12)  # re-evaluated
    assert de.best_outputs == well(to_item(de.best_u))
    running = de.running_minimum()
    assert running.shape == (de.evaluations,) and np.all(np.diff(running) <= 0) and running[-1] == de.best_value
    assert running[de.found_after - 1] == de.best_value and (de.found_after == 1 or running[de.found_after - 2]
                                                              > de.best_value)


@pytest.mark.parametrize("seed", [0, 1])
def test_dual_annealing_finds_the_shifted_rastrigin_minimum(seed):
    with Runner("serial") as runner:
        da = falsify(runner, "da", rastrigin, 2, to_item, budget=400, seed=seed, method="dual_annealing")
        mc = monte_carlo_worst(runner, "mc", rastrigin, 2, to_item, n=400, seed=seed)
    assert da.method == "dual_annealing" and da.evaluations == 400  # it stops at the budget, local search or not
    assert da.best_value < mc.best_value
    assert da.best_value <= 1e-6  # the global minimum is 0; the nearest local minima are ≈ 1
    np.testing.assert_allclose(da.best_u, CENTRE[:2], atol=1e-4)


def test_a_checkpointed_search_resumes_after_an_interruption_and_replays_without_running(tmp_path):
    class Interrupt(BaseException):
        """Raised like Ctrl-C: run_batch keeps the chunks written so far."""

    def interrupted(item, calls, after):
        if len(calls) >= after:
            raise Interrupt()
        return well(item, calls)

    with Runner("serial") as runner:
        reference = falsify(runner, "s", well, 4, to_item, budget=300, seed=5)
        first = []
        with pytest.raises(Interrupt):
            falsify(runner, "s", functools.partial(interrupted, calls=first, after=130), 4, to_item, budget=300,
                    seed=5, checkpoint=tmp_path)
        resumed_calls = []
        resumed = falsify(runner, "s", functools.partial(well, calls=resumed_calls), 4, to_item, budget=300,
                          seed=5, checkpoint=tmp_path)
        replay_calls = []
        replay = falsify(runner, "s", functools.partial(well, calls=replay_calls), 4, to_item, budget=300, seed=5,
                         checkpoint=tmp_path)
    assert 0 < len(resumed_calls) < reference.evaluations  # what the interrupted run wrote is read back
    assert replay_calls == []
    for result in (resumed, replay):
        np.testing.assert_array_equal(result.samples, reference.samples)
        np.testing.assert_array_equal(result.values, reference.values)
        assert (result.best_value, result.found_after) == (reference.best_value, reference.found_after)


@pytest.mark.parametrize("method, damaged", [("differential_evolution", "s_g3"), ("dual_annealing", "s_e7")])
def test_a_damaged_checkpoint_is_an_analysis_error(tmp_path, method, damaged):
    with Runner("serial") as runner:
        falsify(runner, "s", well, 2, to_item, budget=100, seed=2, method=method, checkpoint=tmp_path)
        path = tmp_path / f"{damaged}.jsonl"
        path.write_text(path.read_text().replace('"margin": ', '"margin": 1', 1))
        with pytest.raises(AnalysisError, match=f"{damaged}.jsonl: line 2"):
            falsify(runner, "s", well, 2, to_item, budget=100, seed=2, method=method, checkpoint=tmp_path)


@pytest.mark.parametrize("method, budget", [("differential_evolution", 1200), ("dual_annealing", 400)])
def test_refusals_and_errors_are_counted_kept_and_do_not_stop_the_search(method, budget):
    with Runner("serial") as runner:
        result = falsify(runner, "r", refusing_well, 4, to_item, budget=budget, seed=1, method=method)
    u = result.samples
    refused = u[:, 0] < 0.2
    raised = ~refused & (u[:, 1] > 0.95)
    assert result.refusals == refused.sum() > 0 and result.errors == raised.sum() > 0
    assert len(result.error_messages) == result.errors
    assert all("RuntimeError: solver diverged" in m for m in result.error_messages)
    assert np.isnan(result.values[refused | raised]).all() and np.isfinite(result.values[~(refused | raised)]).all()
    assert result.best_value <= -0.9 and result.best_u[0] >= 0.2  # the search went on past them


def test_monte_carlo_worst_is_the_least_of_its_draws():
    with Runner("serial") as runner:
        mc = monte_carlo_worst(runner, "mc", well, 3, to_item, n=50, seed=9)
    direct = np.array([well(to_item(u))["margin"] for u in mc.samples])
    np.testing.assert_array_equal(mc.values, direct)
    assert mc.best_value == direct.min() and mc.found_after == int(np.argmin(direct)) + 1
    assert isinstance(mc, FalsificationResult) and mc.budget == 50 and mc.samples.shape == (50, 3)


@pytest.mark.parametrize("change, match", [
    ({"budget": 0}, "budget"), ({"budget": 9}, "budget"), ({"dimension": 0}, "dimension"),
    ({"method": "nelder_mead"}, "method"), ({"seed": 1.5}, "seed"), ({"seed": True}, "seed"),
    ({"seed": -1}, "seed"), ({"key": ""}, "key"), ({"to_item": None}, "to_item"), ({"task": None}, "task"),
])
def test_bad_arguments_are_refused_before_any_evaluation(change, match):
    calls = []
    arguments = {"task": functools.partial(well, calls=calls), "dimension": 4, "to_item": to_item, "budget": 100,
                 "seed": 0, "method": "differential_evolution", "key": "margin", **change}
    with Runner("serial") as runner, pytest.raises(AnalysisError, match=match):
        falsify(runner, "bad", arguments.pop("task"), arguments.pop("dimension"), arguments.pop("to_item"),
                **arguments)
    with Runner("serial") as runner, pytest.raises(AnalysisError, match="n"):
        monte_carlo_worst(runner, "bad", well, 4, to_item, n=0, seed=0)
    assert calls == []
