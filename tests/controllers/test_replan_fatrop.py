"""The NMPC's re-plan by FATROP on the condensed NLP (`solver="fatrop"`): the plans of IPOPT on the full-space NLP
(final time, controls, the collocation states of today's collocation equations, the constraints' multipliers for the
next shift), and the guard of today's re-plan: its iteration cap, its wall-time budget, a failed re-plan not taken."""
import numpy as np
import pytest

from controllers.errors import DesignError
from controllers.nmpc import Plan
from controllers.replan import FIRST_ITERATIONS, NMPC_MAX_ITERATIONS, PLAN_FEASIBILITY_TOL, ShrinkingHorizonPlanner
from controllers.replan_program import build_replan_program
from dynamics import ccache, compiled
from dynamics.parameters import DEFAULT
from ocp import MinimumTimeLowering
from ocp import condensed
from ocp.condensed_fatrop import LATE

from .test_replan import ODD, _first_plan, _recorded, _replan_arguments, _replan_at

pytestmark = pytest.mark.skipif(not compiled.available(), reason="no C compiler: the condensed intervals are C")


def _planner(**options) -> ShrinkingHorizonPlanner:
    return ShrinkingHorizonPlanner(MinimumTimeLowering(DEFAULT, intervals=30), **options)


def _fatrop(**options) -> ShrinkingHorizonPlanner:
    return _planner(formulation="condensed", solver="fatrop", **options)


@pytest.fixture(scope="module")
def planners():
    """IPOPT on the full-space NLP with interpreted derivatives (the reference) and FATROP on the condensed one, each
    re-plan solved to convergence (no first attempt)."""
    return (_planner(formulation="full-space", solver="ipopt", compiled=False),
            _fatrop(first_iterations=NMPC_MAX_ITERATIONS))


@pytest.fixture(scope="module")
def first_plan(nominal_optimum, planners):
    return _first_plan(nominal_optimum[1], planners[0])


@pytest.mark.parametrize("when", ["first", "30 s", "5 s before the end"])
def test_a_fatrop_replan_is_ipopt_s(nominal_optimum, planners, first_plan, when):
    """The first re-plan (from the design's optimum on its own mesh), a mid one and one near the end (each a period
    after a plan): final time within 1e-6 s, controls within 1e-5 of their largest, its collocation states satisfy
    today's collocation equations (the full-space constraint violation); the constraints' multipliers are the
    full-space NLP's (the bounds' are not unique where a bounded end state is also a terminal condition)."""
    full, fatrop = planners
    previous, t_s, bridge = _recorded(when, nominal_optimum[1], full, first_plan)
    today = _replan_at(full, previous, t_s, bridge)
    replan = _replan_at(fatrop, previous, t_s, bridge)
    assert today.success and replan.success and replan.status == "Solve_Succeeded"
    assert replan.warm_started == today.warm_started == (when != "first")
    assert replan.final_time_s == pytest.approx(today.final_time_s, abs=1e-6)
    np.testing.assert_allclose(replan.u, today.u, atol=1e-5 * np.abs(today.u).max())
    assert replan.constraint_violation <= 1e-7
    assert replan.w.shape == today.w.shape and replan.multipliers.lam_x.shape == today.multipliers.lam_x.shape
    np.testing.assert_allclose(replan.x_colloc, today.x_colloc, atol=1e-4 * np.abs(today.x_colloc).max())
    theirs = today.multipliers.lam_g
    np.testing.assert_allclose(replan.multipliers.lam_g, theirs, atol=1e-3 * np.abs(theirs).max())


def test_the_next_fatrop_replan_starts_from_its_plan(planners, first_plan):
    """A FATROP plan is followed like today's: the next re-plan starts from it shifted (the multipliers too, for a
    solver that takes them) and converges within the primal-dual start's cap."""
    fatrop = planners[1]
    plan = Plan(6.0, _replan_at(fatrop, first_plan, 6.0))
    following = _replan_at(fatrop, plan, 7.0)
    assert following.success and following.warm_started
    assert following.iterations <= fatrop.iteration_cap(True)


def test_a_fatrop_replan_stops_at_the_planner_s_cap(planners, first_plan):
    """FATROP takes one step more than its own max_iter: the planner's cap is what it takes."""
    fatrop = planners[1]
    inputs = fatrop.inputs(6.0, first_plan.collocation.sample(np.array([5.0]))[0] * (1.0 + 1e-4),
                           MinimumTimeLowering(ODD).p_vec, ODD.transmission_ratio, first_plan)
    for cap in (2, 3):
        stopped = fatrop.condensed.solve(inputs.guess, inputs.problem, inputs.multipliers, max_iterations=cap)
        assert (stopped.status, stopped.iterations, stopped.success) == ("Maximum_Iterations_Exceeded", cap, False)


def test_a_failing_fatrop_replan_is_refused_as_ipopt_s(first_plan):
    """Capped at one iteration (and two for the run again from the simulated guess), neither solver converges: both
    end at their caps on an infeasible plan and neither is taken (the controller drops and logs it "not
    converged")."""
    replans = [_replan_at(_planner(max_iterations=1, **options), first_plan, 6.0)
               for options in ({"compiled": False}, {"formulation": "condensed", "solver": "fatrop"})]
    for replan in replans:
        assert not replan.success and replan.status == "Maximum_Iterations_Exceeded"
        assert replan.iterations <= 3
        assert replan.constraint_violation > PLAN_FEASIBILITY_TOL
        assert not ShrinkingHorizonPlanner.acceptable(replan)


def test_a_fatrop_replan_over_its_budget_is_late_and_not_run_again(first_plan):
    """FATROP cannot be stopped on time: a re-plan that took longer than its budget is late (not taken, as IPOPT's
    stopped there) and, late, is not run again from the simulated guess."""
    planner = _fatrop(budget_s=1e-4)
    replan = _replan_at(planner, first_plan, 6.0)
    assert replan.status == LATE and not replan.success and not planner.acceptable(replan)
    assert replan.iterations <= planner.iteration_cap(True)


def test_planners_of_one_structure_share_one_condensed_nlp_and_re_plan_as_a_fresh_one(planners, first_plan):
    """A planner per bridge (each NMPC run's) takes the condensed NLP its structure already has in this process, with
    fresh slots: the same re-plan made again by the next planner is the first one to the bit (a slot's last root of
    the same numbers would start its Newton elsewhere)."""
    first = _fatrop()
    assert first.condensed is planners[1].condensed
    once = _replan_at(first, first_plan, 7.0)
    again = _replan_at(_fatrop(), first_plan, 7.0)
    assert (again.iterations, again.status) == (once.iterations, once.status)
    np.testing.assert_array_equal(again.w, once.w)


def test_fatrop_on_the_full_space_or_an_unknown_solver_is_refused_by_name():
    with pytest.raises(DesignError, match="solver: 'fatrop' solves the condensed formulation only"):
        _planner(formulation="full-space", solver="fatrop")
    with pytest.raises(DesignError, match="solver: one of"):
        _planner(solver="hpipm")


def test_the_default_re_plan_is_fatrop_s_else_ipopt_s_on_the_full_space(monkeypatch, tmp_path):
    """The planner's default (the NMPC's) is FATROP on the condensed NLP; with interpreted derivatives asked for, or
    where its library can be neither built nor found, IPOPT on the full space; the re-plan program, IPOPT's on the
    full space, refuses a FATROP planner by name."""
    default = _planner()
    assert (default.formulation, default.solver) == ("condensed", "fatrop")
    interpreted = _planner(compiled=False)
    assert (interpreted.formulation, interpreted.solver, interpreted.condensed) == ("full-space", "ipopt", None)
    with pytest.raises(DesignError, match="the re-plan program is IPOPT on the full-space NLP"):
        build_replan_program(default, tmp_path / "program")
    monkeypatch.setenv(ccache.CACHE_ENV, str(tmp_path / "empty cache"))
    monkeypatch.setattr(ccache, "find_compiler", lambda: None)
    monkeypatch.setattr(condensed, "_BUILT", type(condensed._BUILT)())  # none built in this process either
    without = _planner()
    assert (without.formulation, without.solver, without.condensed) == ("full-space", "ipopt", None)


def test_fatrop_s_flag_1_short_of_its_cap_is_a_failed_restoration_not_the_cap():
    """FATROP returns 1 at its iteration cap and when its restoration fails: the iterations tell them apart (an
    infeasible problem, x0² + x1² + 1 = 0, ends with flag 1 far below its cap)."""
    import casadi as ca

    from ocp.condensed_fatrop import fatrop_status

    x = ca.MX.sym("x", 2)
    nlp = {"x": x, "f": (x[0] - 1) ** 2 + x[1] ** 2, "g": x[0] ** 2 + x[1] ** 2 + 1.0}
    solver = ca.nlpsol("infeasible", "fatrop", nlp, {
        "structure_detection": "manual", "N": 0, "nx": [2], "nu": [0], "ng": [1], "equality": [True],
        "print_time": False, "fatrop": {"print_level": 0, "max_iter": 500}})
    solver(x0=[0.5, 0.5], lbg=0, ubg=0)
    flag, iterations = int(solver.stats()["return_status"]), int(solver.stats()["iter_count"])
    assert flag == 1 and iterations < 500
    assert fatrop_status(flag, iterations, 501) == "Restoration_Failed"
    assert fatrop_status(1, 500, 501) == "Maximum_Iterations_Exceeded"
    assert fatrop_status(0, 12, None) == "Solve_Succeeded"


def test_fatrop_s_oracle_functions_are_the_nlp_s_derivatives(planners, first_plan):
    """The compiled functions FATROP's oracle is built from, at a re-plan's start in FATROP's stage order: the
    constraints' Jacobian and the Lagrangian's gradient and Hessian against central differences of the compiled
    objective and constraints (and of that gradient) along a few directions; the gradient in the parameters, which
    the inner solves do not give, is NaN (never asked: no lam_p)."""
    condensed = planners[1].condensed
    inputs = planners[1].inputs(6.0, first_plan.collocation.sample(np.array([7.0]))[0],
                                MinimumTimeLowering(ODD).p_vec, ODD.transmission_ratio, first_plan)
    _, data = condensed.data(inputs.problem, inputs.guess)
    x = inputs.guess[condensed.x_from][condensed.from_c]
    p = np.concatenate([data.p, inputs.problem.x0 / inputs.problem.x_scale])
    solver = condensed.solver_for(True, planners[1].iteration_cap(True))
    f, g, jac_g, hess_l, grad = (solver.get_function(name) for name in ("nlp_f", "nlp_g", "nlp_jac_g", "nlp_hess_l",
                                                                          "nlp_grad"))
    lam_g = 1e-2 * np.cos(np.arange(g.size1_out(0)))

    def lagrangian(y):
        return float(f(y, p)) + lam_g @ np.array(g(y, p)).ravel()

    gradient, hessian = (np.array(m) for m in hess_l(x, p, 1.0, lam_g))
    jacobian = np.array(jac_g(x, p)[1])
    h = 1e-6
    for v in np.random.default_rng(3).standard_normal((3, x.size)):
        v /= np.linalg.norm(v)
        dg = (np.array(g(x + h * v, p)) - np.array(g(x - h * v, p))).ravel() / (2 * h)
        np.testing.assert_allclose(jacobian @ v, dg, atol=1e-5 * np.abs(dg).max())
        assert gradient.ravel() @ v == pytest.approx((lagrangian(x + h * v) - lagrangian(x - h * v)) / (2 * h),
                                                     rel=1e-5, abs=1e-7)
        dgrad = (np.array(hess_l(x + h * v, p, 1.0, lam_g)[0]) - np.array(hess_l(x - h * v, p, 1.0, lam_g)[0]))
        np.testing.assert_allclose(hessian @ v, dgrad.ravel() / (2 * h), atol=1e-5 * np.abs(dgrad).max() / (2 * h))
    assert np.all(np.isnan(np.array(grad(x, p, 1.0, lam_g)[3])))


@pytest.fixture(scope="module")
def followed(planners, first_plan):
    """A converged FATROP plan a re-plan replaces a period later."""
    return Plan(6.0, _replan_at(planners[1], first_plan, 6.0))


def test_a_warm_re_plan_takes_its_first_attempt_s_feasible_plan(nominal_optimum, planners, first_plan, followed):
    """FATROP's first iterations from the shifted plan end on a feasible plan near the optimum: taken, stopped at the
    first attempt's cap (3 here: this re-plan converges in 6), within the feasibility tolerance and 1 ms of the
    converged re-plan's final time; a re-plan from a primal start (the first) has no first attempt and converges."""
    assert _fatrop().first_iterations == FIRST_ITERATIONS["fatrop"] < NMPC_MAX_ITERATIONS
    staged = _fatrop(first_iterations=3)
    quick, converged = (_replan_at(planner, followed, 7.0) for planner in (staged, planners[1]))
    assert converged.success and converged.iterations > staged.first_iterations
    assert (quick.status, quick.iterations) == ("Maximum_Iterations_Exceeded", staged.first_iterations)
    assert staged.acceptable(quick) and quick.constraint_violation <= PLAN_FEASIBILITY_TOL
    assert quick.final_time_s == pytest.approx(converged.final_time_s, abs=1e-3)
    previous, t_s, bridge = _recorded("first", nominal_optimum[1], planners[0], first_plan)
    cold = _replan_at(staged, previous, t_s, bridge)
    assert cold.success and not cold.warm_started
    assert cold.iterations == _replan_at(planners[1], previous, t_s, bridge).iterations  # one attempt, as converged
    with pytest.raises(DesignError, match=r"first_iterations \[-\]: .*got 0"):
        _fatrop(first_iterations=0)


def test_a_first_attempt_that_is_not_feasible_is_solved_again_to_the_cap(planners, followed):
    """A first attempt of one iteration (FATROP's one step) is not a feasible plan: the re-plan runs again from the
    same guess to the cap and ends on the converged re-plan (its inner roots start where the first attempt left them:
    equal to rounding), its iterations both attempts'."""
    staged = _fatrop(first_iterations=1)
    first = staged.condensed.solve(*_inputs(staged, followed, 7.0), max_iterations=1, receding=True)
    assert first.constraint_violation > PLAN_FEASIBILITY_TOL and not staged.acceptable(first)
    again, converged = (_replan_at(planner, followed, 7.0) for planner in (staged, planners[1]))
    assert converged.success and again.success
    assert again.iterations == first.iterations + converged.iterations
    assert again.final_time_s == pytest.approx(converged.final_time_s, abs=1e-9)
    np.testing.assert_allclose(again.w, converged.w, atol=1e-8)


def _inputs(planner, plan: Plan, t_s: float) -> tuple:
    """`_replan_at`'s re-plan as its solver's arguments: the guess, the problem, the multipliers."""
    inputs = planner.inputs(*_replan_arguments(plan, t_s))
    return inputs.guess, inputs.problem, inputs.multipliers
