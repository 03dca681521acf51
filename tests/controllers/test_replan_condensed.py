"""The NMPC's re-plan on the condensed NLP (`formulation="condensed"`): the same plans as the full-space NLP (final time,
controls, its collocation states those of today's collocation equations), an answer of the same shape with the
full-space multipliers for the next shift, and a failing re-plan refused as today's."""
import numpy as np
import pytest

from controllers.errors import DesignError
from controllers.nmpc import Plan
from controllers.replan import PLAN_FEASIBILITY_TOL, ShrinkingHorizonPlanner
from dynamics import compiled
from dynamics.parameters import DEFAULT
from ocp import MinimumTimeLowering

from .test_replan import _first_plan, _recorded, _replan_at

pytestmark = pytest.mark.skipif(not compiled.available(), reason="no C compiler: the condensed intervals are C")


def _planner(**options) -> ShrinkingHorizonPlanner:
    return ShrinkingHorizonPlanner(MinimumTimeLowering(DEFAULT, intervals=30), **options)


@pytest.fixture(scope="module")
def planners():
    """Today's planner (full-space, interpreted derivatives: the reference) and the condensed one."""
    return _planner(compiled=False), _planner(formulation="condensed")


@pytest.fixture(scope="module")
def first_plan(nominal_optimum, planners):
    return _first_plan(nominal_optimum[1], planners[0])


@pytest.mark.slow  # the formulation is not the planner's default: `make test-all`
@pytest.mark.parametrize("when", ["first", "30 s", "5 s before the end"])
def test_a_condensed_replan_is_today_s(nominal_optimum, planners, first_plan, when):
    """The first re-plan (from the design's optimum on its own mesh, a primal start), a mid one and one near the end
    (each a period after a plan, primal-dual): final time within 1e-6 s, controls within 1e-5 of their largest; the
    condensed answer's collocation states satisfy today's collocation equations (its full-space constraint
    violation), its multipliers are the full-space NLP's, of the same shape."""
    full, condensed = planners
    previous, t_s, bridge = _recorded(when, nominal_optimum[1], full, first_plan)
    today = _replan_at(full, previous, t_s, bridge)
    replan = _replan_at(condensed, previous, t_s, bridge)
    assert today.success and replan.success
    assert replan.warm_started == today.warm_started == (when != "first")
    assert replan.final_time_s == pytest.approx(today.final_time_s, abs=1e-6)
    np.testing.assert_allclose(replan.u, today.u, atol=1e-5 * np.abs(today.u).max())
    assert replan.constraint_violation <= 1e-7
    assert replan.x_colloc.shape == today.x_colloc.shape and replan.w.shape == today.w.shape
    np.testing.assert_allclose(replan.x_colloc, today.x_colloc, atol=1e-4 * np.abs(today.x_colloc).max())
    for mine, theirs in ((replan.multipliers.lam_g, today.multipliers.lam_g),
                         (replan.multipliers.lam_x, today.multipliers.lam_x)):
        assert mine.shape == theirs.shape
        np.testing.assert_allclose(mine, theirs, atol=1e-3 * np.abs(theirs).max())


@pytest.mark.slow  # the formulation is not the planner's default: `make test-all`
def test_the_next_condensed_replan_starts_from_its_shifted_multipliers(planners, first_plan):
    """A condensed plan is followed like today's: the next re-plan starts primal-dual from it, in few iterations."""
    condensed = planners[1]
    plan = Plan(6.0, _replan_at(condensed, first_plan, 6.0))
    following = _replan_at(condensed, plan, 7.0)
    assert following.success and following.warm_started and following.iterations <= 12


@pytest.mark.slow  # the formulation is not the planner's default: `make test-all`
def test_a_failing_condensed_replan_is_refused_as_today_s(first_plan):
    """Capped at one iteration (and two for the run again from the simulated guess), neither converges: both end at
    their caps and neither plan is taken (the controller drops and logs it "not converged")."""
    replans = [_replan_at(_planner(max_iterations=1, **options), first_plan, 6.0)
               for options in ({"compiled": False}, {"formulation": "condensed"})]
    for replan in replans:
        assert not replan.success and replan.status == "Maximum_Iterations_Exceeded"
        assert replan.iterations == 3
        assert replan.constraint_violation > PLAN_FEASIBILITY_TOL
        assert not ShrinkingHorizonPlanner.acceptable(replan)


def test_an_unknown_formulation_is_refused_by_name():
    with pytest.raises(DesignError, match="formulation: one of"):
        _planner(formulation="sparse")
