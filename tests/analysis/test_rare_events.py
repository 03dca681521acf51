"""Rare events: subset simulation and crude Monte Carlo against closed forms (a linear limit state in standard
normal space, the four-branch series system), their intervals, a resume that replays without running, refusals
counted as safe, a spent budget reported as not converged, and bad arguments refused before any run."""
import functools
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.stats import norm

from analysis import (COUNT_CONSISTENCY_LEVEL, AnalysisError, RareEventResult, Runner, counts_consistent,
                      crude_monte_carlo, falsify, intervals_agree,
                      subset_simulation)
from analysis.rare_events import lognormal_interval, subset_cov


def to_item(u):
    return {"u": [float(v) for v in u]}


def linear(item, beta, calls=None):
    """g(u) = β − Σ Φ⁻¹(u_i)/√d: a hyperplane at distance β in standard normal space; P(g < 0) = Φ(−β)."""
    if calls is not None:
        calls.append(item)
    z = norm.ppf(np.array(item["u"]))
    return {"margin": float(beta - z.sum() / math.sqrt(len(z)))}


def four_branch(item, k=7.0):
    """The four-branch series system (Waarts 2000; Echard, Gayton & Lemaire 2011, Structural Safety 33)."""
    x1, x2 = norm.ppf(np.array(item["u"]))
    return {"margin": float(min(3.0 + 0.1 * (x1 - x2) ** 2 - (x1 + x2) / math.sqrt(2.0),
                                3.0 + 0.1 * (x1 - x2) ** 2 + (x1 + x2) / math.sqrt(2.0),
                                (x1 - x2) + k / math.sqrt(2.0), (x2 - x1) + k / math.sqrt(2.0)))}


def four_branch_probability(k=7.0):
    """Its failure probability as a 1-D integral: with s = (x1 + x2)/√2 and t = (x1 − x2)/√2 independent standard
    normals, it fails iff |t| > k/2 or |s| > 3 + 0.2 t² (Echard et al. 2011 give 2.233e-3 for k = 7 by 1e6 runs)."""
    inner, _ = quad(lambda t: norm.pdf(t) * 2.0 * norm.sf(3.0 + 0.2 * t * t), -k / 2, k / 2, epsabs=1e-14)
    return 2.0 * norm.sf(k / 2) + inner


def half_refused(item, beta):
    """Refused for u0 < 0.5; elsewhere the linear limit state of the other coordinates: P = Φ(−β)/2."""
    if item["u"][0] < 0.5:
        return {"margin": None, "refused": True}
    return linear({"u": item["u"][1:]}, beta)


def within_its_cov(result, exact):
    return abs(math.log(result.probability / exact)) <= 3.0 * result.cov


@pytest.mark.parametrize("p, dimension, n_per_level", [(1e-3, 2, 1000), (1e-5, 10, 2000)])
def test_subset_simulation_meets_the_linear_closed_form(p, dimension, n_per_level):
    with Runner("serial") as runner:
        result = subset_simulation(runner, "ss", functools.partial(linear, beta=norm.isf(p)), dimension, to_item,
                                   n_per_level=n_per_level, seed=2)
    assert result.method == "subset_simulation" and result.converged
    assert within_its_cov(result, p) and result.cov <= 0.3 and result.simulations <= 20000
    assert result.ci95[0] < p < result.ci95[1]
    assert result.levels[-1] == 0.0 and all(a > b for a, b in zip(result.levels, result.levels[1:]))
    assert result.samples.shape == (result.simulations, dimension) and (result.samples < 1.0).all()
    exact = np.array([linear(to_item(u), norm.isf(p))["margin"] for u in result.samples[:50]])
    np.testing.assert_allclose(result.values[:50], exact)  # each value is its own sample's
    assert result.worst_value == np.nanmin(result.values) < 0.0


@pytest.mark.slow
@pytest.mark.parametrize("p, dimension, n_per_level", [(1e-3, 10, 1000), (1e-5, 2, 2000)])
def test_subset_simulation_meets_the_linear_closed_form_in_the_other_dimensions(p, dimension, n_per_level):
    test_subset_simulation_meets_the_linear_closed_form(p, dimension, n_per_level)


@pytest.mark.slow
def test_the_spread_of_log_p_over_seeds_matches_the_reported_cov():
    p, seeds = 1e-4, range(40)
    with Runner("serial") as runner:
        results = [subset_simulation(runner, "ss", functools.partial(linear, beta=norm.isf(p)), 4, to_item,
                                     n_per_level=500, seed=s) for s in seeds]
    logs = np.log([r.probability for r in results])
    reported = np.sqrt(np.log1p(np.array([r.cov for r in results]) ** 2))  # σ of log p̂ the c.o.v. implies
    spread = logs.std(ddof=1)
    # 40 seeds: the sample σ is within ±25 % of the true σ at ~95 %; Au & Beck's c.o.v. neglects the
    # correlation between levels, so it may underestimate the spread somewhat (0.6 ≤ ratio ≤ 1.6)
    assert 0.6 <= spread / reported.mean() <= 1.6
    assert abs(logs.mean() - math.log(p)) <= 3.0 * spread / math.sqrt(len(logs)) + 0.5 * spread**2  # bias ≤ noise


def test_subset_simulation_meets_the_four_branch_series_system():
    exact = four_branch_probability()
    assert exact == pytest.approx(2.233e-3, rel=0.02)  # the literature's Monte Carlo value
    with Runner("serial") as runner:
        result = subset_simulation(runner, "fb", four_branch, 2, to_item, n_per_level=1000, seed=0)
    assert result.converged and within_its_cov(result, exact) and result.cov <= 0.3


def test_crude_monte_carlo_holds_the_closed_form_in_its_wilson_interval():
    p = 1e-2
    with Runner("serial") as runner:
        result = crude_monte_carlo(runner, "mc", functools.partial(linear, beta=norm.isf(p)), 3, to_item, n=4000,
                                   seed=1)
    failures = int(np.sum(result.values < 0.0))
    assert result.method == "monte_carlo" and result.simulations == 4000 and result.converged
    assert result.probability == failures / 4000 and result.ci95[0] < p < result.ci95[1]
    assert result.cov == pytest.approx(math.sqrt((1 - result.probability) / (4000 * result.probability)))
    with Runner("serial") as runner:
        none = crude_monte_carlo(runner, "mc0", functools.partial(linear, beta=8.0), 3, to_item, n=100, seed=1)
    assert none.probability == 0.0 and none.cov == math.inf and none.ci95 == (0.0, pytest.approx(0.037, abs=1e-3))


def test_the_two_methods_agree_where_both_run_and_intervals_agree_can_fail():
    with Runner("serial") as runner:
        mc = crude_monte_carlo(runner, "mc", functools.partial(linear, beta=norm.isf(1e-2)), 3, to_item, n=4000,
                               seed=3)
        ss = subset_simulation(runner, "ss", functools.partial(linear, beta=norm.isf(1e-2)), 3, to_item,
                               n_per_level=500, seed=3)
        rarer = subset_simulation(runner, "ss3", functools.partial(linear, beta=norm.isf(1e-3)), 3, to_item,
                                  n_per_level=500, seed=3)
    assert intervals_agree(mc, ss) and intervals_agree(ss, mc)
    assert not intervals_agree(mc, rarer)  # a tenfold smaller probability is told apart


def test_a_checkpointed_estimate_resumes_after_an_interruption_and_replays_without_running(tmp_path):
    class Interrupt(BaseException):
        """Raised like Ctrl-C: run_batch keeps the chunks written so far."""

    def interrupted(item, calls, after):
        if len(calls) >= after:
            raise Interrupt()
        return linear(item, norm.isf(1e-4), calls)

    kwargs = {"n_per_level": 200, "seed": 7}
    with Runner("serial") as runner:
        reference = subset_simulation(runner, "ss", functools.partial(linear, beta=norm.isf(1e-4)), 3, to_item,
                                      **kwargs)
        with pytest.raises(Interrupt):
            subset_simulation(runner, "ss", functools.partial(interrupted, calls=[], after=450), 3, to_item,
                              checkpoint=tmp_path, **kwargs)
        resumed_calls, replay_calls = [], []
        resumed = subset_simulation(runner, "ss", functools.partial(linear, beta=norm.isf(1e-4), calls=resumed_calls),
                                    3, to_item, checkpoint=tmp_path, **kwargs)
        replay = subset_simulation(runner, "ss", functools.partial(linear, beta=norm.isf(1e-4), calls=replay_calls),
                                   3, to_item, checkpoint=tmp_path, **kwargs)
    # 20 chains: batches of 20; the batch interrupted midway is run again whole (its chunk was never written); a
    # point OpenTURNS asks for again (a chain's seed) is read back, not run
    written = 450 // 20 * 20
    seen = {u.tobytes() for u in reference.samples[:written]}
    assert len(resumed_calls) == len({u.tobytes() for u in reference.samples[written:]} - seen) and replay_calls == []
    for result in (resumed, replay):
        np.testing.assert_array_equal(result.samples, reference.samples)
        assert (result.probability, result.cov, result.levels) == (reference.probability, reference.cov,
                                                                   reference.levels)


@pytest.mark.slow
def test_on_a_local_dask_cluster_the_search_and_the_estimate_are_the_serial_ones():
    task = functools.partial(linear, beta=norm.isf(1e-3))
    results = {}
    for scheduler in ("serial", None):
        with Runner(scheduler) as runner:
            results[scheduler] = (subset_simulation(runner, "ss", task, 3, to_item, n_per_level=200, seed=4),
                                  falsify(runner, "de", task, 3, to_item, budget=100, seed=4))
    for serial, cluster in zip(results["serial"], results[None]):
        np.testing.assert_array_equal(serial.samples, cluster.samples)
        np.testing.assert_array_equal(serial.values, cluster.values)
    assert results["serial"][0].probability == results[None][0].probability


def test_a_damaged_checkpoint_is_an_analysis_error(tmp_path):
    task = functools.partial(linear, beta=norm.isf(1e-3))
    with Runner("serial") as runner:
        subset_simulation(runner, "ss", task, 2, to_item, n_per_level=100, seed=1, checkpoint=tmp_path)
        path = tmp_path / "ss_b12.jsonl"
        path.write_text(path.read_text().replace('"margin": ', '"margin": 1', 1))
        with pytest.raises(AnalysisError, match="ss_b12.jsonl: line 2"):
            subset_simulation(runner, "ss", task, 2, to_item, n_per_level=100, seed=1, checkpoint=tmp_path)


def test_refusals_count_as_safe_and_the_probability_is_of_the_whole_space():
    beta = norm.isf(2e-3)
    with Runner("serial") as runner:
        result = subset_simulation(runner, "half", functools.partial(half_refused, beta=beta), 4, to_item, seed=5)
        mc = crude_monte_carlo(runner, "half_mc", functools.partial(half_refused, beta=beta), 4, to_item, n=500,
                               seed=5)
    refused = result.samples[:, 0] < 0.5
    assert result.refusals == refused.sum() > 0 and np.isnan(result.values[refused]).all()
    assert result.errors == 0 and within_its_cov(result, 1e-3)
    assert mc.refusals == int(np.sum(mc.samples[:, 0] < 0.5)) and mc.probability == np.mean(mc.values < 0.0)


def test_errors_are_counted_kept_and_taken_as_failures():
    def fragile(item):
        if item["u"][0] > 0.98:
            raise RuntimeError("solver diverged")
        return {"margin": 1.0}

    with Runner("serial") as runner:
        result = crude_monte_carlo(runner, "err", fragile, 2, to_item, n=2000, seed=4)
    raised = result.samples[:, 0] > 0.98
    assert result.errors == raised.sum() > 0 and len(result.error_messages) == result.errors
    assert all("RuntimeError: solver diverged" in m for m in result.error_messages)
    assert result.probability == raised.mean() and result.ci95[0] < 0.02 < result.ci95[1]


def test_a_spent_budget_is_reported_as_not_converged_with_an_upper_bound():
    p = 1e-6
    with Runner("serial") as runner:
        result = subset_simulation(runner, "short", functools.partial(linear, beta=norm.isf(p)), 2, to_item,
                                   n_per_level=200, max_simulations=700, seed=1)
    assert not result.converged and result.simulations == 600  # a fourth level would exceed 700
    assert len(result.levels) == 3 and result.levels[-1] > 0.0
    assert result.probability == pytest.approx(norm.sf(norm.isf(p) - result.levels[-1]), rel=1.0)  # P(g < level)
    assert result.probability > p and result.ci95[0] == 0.0 and result.ci95[1] > result.probability


def test_cov_and_interval_formulas():
    assert subset_cov([0.1], [0.0], 1000) == pytest.approx(math.sqrt(0.9 / 100))  # crude Monte Carlo's
    assert subset_cov([0.1, 0.1], [0.0, 3.0], 1000) == pytest.approx(math.sqrt(0.009 + 4 * 0.009))
    assert subset_cov([0.1, 0.0], [0.0, 1.0], 1000) == math.inf
    low, high = lognormal_interval(1e-4, 0.3)
    assert math.log(high / 1e-4) == pytest.approx(-math.log(low / 1e-4))
    assert math.log(high / low) == pytest.approx(2 * 1.959964 * math.sqrt(math.log(1.09)), rel=1e-6)
    assert lognormal_interval(0.0, 0.3) == (0.0, 1.0)


@pytest.mark.parametrize("change, match", [
    ({"p0": 0.0}, "p0"), ({"p0": 0.6}, "p0"), ({"p0": 0.3}, "p0"), ({"n_per_level": 5}, "n_per_level"),
    ({"n_per_level": 50}, "at least 10 .*chains"),
    ({"max_simulations": 500}, "max_simulations"), ({"seed": 1.0}, "seed"), ({"seed": "1"}, "seed"),
    ({"threshold": math.nan}, "threshold"), ({"dimension": 0}, "dimension"),
])
def test_bad_arguments_are_refused_before_any_run(change, match):
    calls = []
    arguments = {"dimension": 2, "n_per_level": 1000, "p0": 0.1, "max_simulations": 20000, "seed": 0, **change}
    with Runner("serial") as runner, pytest.raises(AnalysisError, match=match):
        subset_simulation(runner, "bad", functools.partial(linear, beta=3.0, calls=calls), arguments.pop("dimension"),
                          to_item, **arguments)
    with Runner("serial") as runner, pytest.raises(AnalysisError, match="n"):
        crude_monte_carlo(runner, "bad", functools.partial(linear, beta=3.0, calls=calls), 2, to_item, n=0, seed=0)
    assert calls == []
    assert isinstance(RareEventResult, type)


def test_levels_stalled_on_a_floor_above_the_threshold_are_not_convergence():
    """Values with a floor above 0 (a start refused above its limit keeps the margin ≥ 0.011) never fail: the
    levels creep down to the floor and OpenTURNS stops; that is no estimate of P(value < 0), only a bound."""
    def floored(item):
        u = item["u"]
        return {"margin": None if u[2] < 0.23 else 0.011 + u[0] ** 3 * u[1]}

    with Runner("serial") as runner:
        for seed in range(4):
            result = subset_simulation(runner, "floor", floored, 3, to_item, n_per_level=150, max_simulations=750,
                                       seed=seed)
            assert not result.converged and np.nanmin(result.values) >= 0.011
            assert result.levels[-1] >= 0.011 and result.ci95[0] == 0.0


def _tail(p, k, n):
    """P(at least k of n) for a binomial, summed by hand."""
    return 1.0 - sum(math.comb(n, j) * p ** j * (1 - p) ** (n - j) for j in range(k))


@pytest.mark.parametrize("p, k, n", [(9.05e-11, 1, 3161), (3.69e-4, 1, 3161), (3.69e-4, 6, 3161), (3.69e-4, 7, 3161),
                                     (0.02, 3, 100), (0.5, 0, 10)])
def test_a_count_contradicts_an_estimate_when_its_binomial_tail_is_below_the_level(p, k, n):
    """The verdict is the hand-summed binomial tail against the level: one failure in ~3000 runs contradicts 9e-11
    and not 3.7e-4; six do not contradict 3.7e-4 (tail 1.3e-3), seven do (2.1e-4); no failure contradicts nothing."""
    assert counts_consistent(p, k, n) == (k == 0 or _tail(p, k, n) >= COUNT_CONSISTENCY_LEVEL)
    assert not counts_consistent(9.05e-11, 1, 3161) and counts_consistent(3.69e-4, 6, 3161)
    assert not counts_consistent(3.69e-4, 7, 3161)


@pytest.mark.parametrize("args, match", [((1.5, 1, 10), "probability in"), ((0.1, 11, 10), "failures"),
                                         ((0.1, -1, 10), "failures"), ((0.1, 1, 10, 0.0), "level in")])
def test_bad_counts_are_refused_by_name(args, match):
    with pytest.raises(AnalysisError, match=match):
        counts_consistent(*args)


def lottery(item, beta):
    """A seed's coordinate: u picks a seed, the seed an unrelated standard normal; P(value < 0) = Φ(−β)."""
    seed = int(item["u"][0] * 2**31)
    return {"margin": float(beta - np.random.default_rng(seed).standard_normal())}


def test_level_moves_show_chains_that_mix_and_chains_that_repeat_a_seed():
    # a chain on a seed's coordinate moves only to a fresh draw that falls below the last threshold, which the
    # k-th Markov-chain level's does with P(value < its threshold) = 0.1^k: at most 0.1, then at most 0.01
    p, n = 1e-3, 1000
    with Runner("serial") as runner:
        smooth = subset_simulation(runner, "smooth", functools.partial(linear, beta=norm.isf(p)), 1, to_item,
                                   n_per_level=n, seed=3)
        seeded = subset_simulation(runner, "seeded", functools.partial(lottery, beta=norm.isf(p)), 1, to_item,
                                   n_per_level=n, seed=3, max_simulations=3 * n)
    assert len(smooth.moves) == len(smooth.levels) - 1 and min(smooth.moves) > 0.25
    assert len(seeded.moves) == 2 and seeded.moves[0] < 0.13 and seeded.moves[1] < 0.025
    points = {row.tobytes() for row in seeded.samples}
    assert len(points) >= n + round(sum(seeded.moves) * n)  # each move is a point not evaluated before
