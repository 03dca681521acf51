"""The NMPC's re-plan: a primal-dual warm start from the plan shifted in time finds the primal start's optimum in
fewer iterations, the compiled derivatives give the interpreted ones' iterates, and a plan is taken over only if
IPOPT converged or stopped on a feasible plan."""
import dataclasses

import numpy as np
import pytest

from controllers.errors import DesignError
from controllers.nmpc import Plan
from controllers.replan import PLAN_FEASIBILITY_TOL, ShrinkingHorizonPlanner
from dynamics import compiled
from dynamics.parameters import DEFAULT
from ocp import MinimumTimeLowering

ODD = DEFAULT.replace(transmission_ratio=0.99 * DEFAULT.transmission_ratio, k_c=0.7 * DEFAULT.k_c)


@pytest.fixture(scope="module")
def design(nominal_optimum):
    return nominal_optimum[1]


def _planner(**options) -> ShrinkingHorizonPlanner:
    """IPOPT on the full-space NLP (its primal-dual start, its derivatives), unless told otherwise."""
    return ShrinkingHorizonPlanner(MinimumTimeLowering(DEFAULT, intervals=30), **{"formulation": "full-space",
                                                                                 **options})


def _first_plan(design, planner) -> Plan:
    """The plan a controller follows after its first re-plan: the optimum re-planned on the coarse mesh at 1 s."""
    x1 = design.collocation.sample(np.array([1.0]))[0]
    solution = planner.solve(1.0, x1, design.parameter_vector, DEFAULT.transmission_ratio,
                             Plan(0.0, design.collocation))
    assert solution.success
    return Plan(1.0, solution)


@pytest.fixture(scope="module")
def first_plan(design):
    return _first_plan(design, _planner(compiled=False))


def _replan_arguments(plan: Plan, t_s: float, bridge=ODD) -> tuple:
    """A re-plan's arguments at t_s: the plan's state there, nudged (an estimate is never the plan), an odd bridge."""
    x = plan.collocation.sample(np.array([t_s - plan.start_s]))[0] * (1.0 + 1e-4)
    return t_s, x, MinimumTimeLowering(bridge).p_vec, bridge.transmission_ratio, plan


def _replan_at(planner, plan: Plan, t_s: float, bridge=ODD):
    """A re-plan at t_s (`_replan_arguments`)."""
    return planner.solve(*_replan_arguments(plan, t_s, bridge))


@pytest.mark.parametrize("t_s", [6.0, 30.0])
def test_a_primal_dual_start_finds_the_primal_start_s_optimum_in_fewer_iterations(first_plan, t_s):
    """Re-planned a period after the plan it replaces (as the controller does)."""
    previous = Plan(t_s - 1.0, _replan_at(_planner(compiled=False), first_plan, t_s - 1.0))
    primal = _replan_at(_planner(compiled=False, warm_start="primal"), previous, t_s)
    both = _replan_at(_planner(compiled=False), previous, t_s)
    assert primal.success and both.success
    assert both.final_time_s == pytest.approx(primal.final_time_s, abs=1e-5)
    np.testing.assert_allclose(both.u, primal.u, atol=1e-4 * np.abs(primal.u).max())
    assert both.iterations < primal.iterations


@pytest.mark.skipif(not compiled.available(), reason="no C compiler: the derivatives run interpreted")
def test_compiled_derivatives_take_the_interpreted_iterates(first_plan):
    interpreted = _replan_at(_planner(compiled=False), first_plan, 12.0)
    native = _replan_at(_planner(compiled=True), first_plan, 12.0)
    assert native.iterations == interpreted.iterations
    assert native.final_time_s == pytest.approx(interpreted.final_time_s, abs=1e-9)
    np.testing.assert_allclose(native.w, interpreted.w, atol=1e-7)


def _recorded(when: str, design, planner, first_plan):
    """A re-plan as the controller makes them, `when` it is made: "first" (from the design's optimum on its own mesh,
    at 1 s, on the design bridge), or at "<t> s" or "5 s before the end" (a period after a plan, on the odd bridge):
    the plan it replaces, its time [s] and its bridge."""
    if when == "first":
        return Plan(0.0, design.collocation), 1.0, DEFAULT
    t_s = first_plan.end_s - 5.0 if when.endswith("end") else float(when.split()[0])
    return Plan(t_s - 1.0, _replan_at(planner, first_plan, t_s - 1.0)), t_s, ODD


def _reference(planner, t_s, x, bridge, previous):
    """The same re-plan solved as the design problems are: from the same guess, IPOPT's design options (no warm
    start, 800 iterations, the Lagrangian's gradient as the multipliers)."""
    inputs = planner.inputs(t_s, x, MinimumTimeLowering(bridge).p_vec, bridge.transmission_ratio, previous)
    return planner.transcription.solve(inputs.guess, inputs.problem)


@pytest.mark.parametrize("when", ["first", "6 s", "30 s", "5 s before the end"])
def test_a_replan_ends_where_the_design_options_solve_of_it_does(design, first_plan, when):
    """The re-plan's solver (its receding warm-start options, IPOPT's bound multipliers) finds the optimum the design
    problems' solver finds from the same guess: final time within 1e-6 s, controls within 1e-5 of their largest;
    on the first re-plan (a primal start from the design's optimum on its own mesh), and a period after a plan."""
    planner = _planner(compiled=False)
    previous, t_s, bridge = _recorded(when, design, planner, first_plan)
    x = previous.collocation.sample(np.array([t_s - previous.start_s]))[0] * (1.0 + 1e-4)
    replan = planner.solve(t_s, x, MinimumTimeLowering(bridge).p_vec, bridge.transmission_ratio, previous)
    reference = _reference(planner, t_s, x, bridge, previous)
    assert replan.success and reference.success
    assert replan.warm_started == (when != "first")
    assert replan.final_time_s == pytest.approx(reference.final_time_s, abs=1e-6)
    np.testing.assert_allclose(replan.u, reference.u, atol=1e-5 * np.abs(reference.u).max())


def test_a_prepared_planner_s_first_replan_starts_primal_dual_and_ends_where_the_cold_one_does(design):
    """`prepare` solves the re-plans' problem from the design optimum's start on the re-plans' mesh before the run:
    the first re-plan from the design optimum (on its own mesh) then starts from that stand-in's variables and
    multipliers, in fewer iterations, at the cold start's optimum; a second `prepare` of the same plan solves
    nothing."""
    start = Plan(0.0, design.collocation)
    cold, prepared = _planner(compiled=False), _planner(compiled=False)
    prepared.prepare(start)
    stand_in = prepared._stand_in[1]
    assert stand_in.success and stand_in.fractions.size == prepared.design.intervals
    prepared.prepare(start)
    assert prepared._stand_in[1] is stand_in
    x1 = design.collocation.sample(np.array([1.0]))[0] * (1.0 + 1e-4)
    first = [p.solve(1.0, x1, MinimumTimeLowering(ODD).p_vec, ODD.transmission_ratio, start) for p in (cold, prepared)]
    assert not first[0].warm_started and first[1].warm_started
    assert first[0].success and first[1].success and first[1].iterations < first[0].iterations
    assert first[1].final_time_s == pytest.approx(first[0].final_time_s, abs=1e-6)
    np.testing.assert_allclose(first[1].u, first[0].u, atol=1e-5 * np.abs(first[0].u).max())


def test_a_plan_is_taken_over_if_converged_or_stopped_feasible(first_plan):
    planner = _planner(compiled=False, max_iterations=2)
    stopped = _replan_at(planner, first_plan, 6.0)
    assert not stopped.success and stopped.status == "Maximum_Iterations_Exceeded"
    feasible = dataclasses.replace(stopped, constraint_violation=0.5 * PLAN_FEASIBILITY_TOL)
    infeasible = dataclasses.replace(stopped, constraint_violation=2.0 * PLAN_FEASIBILITY_TOL)
    late = dataclasses.replace(feasible, status="Maximum_WallTime_Exceeded")
    assert planner.acceptable(feasible) and not planner.acceptable(infeasible) and not planner.acceptable(late)
    assert planner.acceptable(_replan_at(_planner(compiled=False), first_plan, 6.0))


def test_an_unknown_warm_start_is_refused_by_name():
    with pytest.raises(DesignError, match="warm_start: one of"):
        _planner(warm_start="dual")


def test_multipliers_shifted_by_nothing_are_the_plan_s_own(first_plan):
    """No shift, the same length: every interval keeps its own multipliers (T's bound gets none); shifted by
    half the horizon, the first interval takes those of the interval at the plan's middle."""
    transcription = _planner(compiled=False).transcription
    plan = first_plan.collocation
    own = transcription.shifted_multipliers(plan, 0.0, plan.final_time_s)
    np.testing.assert_array_equal(own.lam_g, plan.multipliers.lam_g)
    np.testing.assert_array_equal(own.lam_x[1:], plan.multipliers.lam_x[1:])
    assert own.lam_x[0] == 0.0
    half = 0.5 * plan.final_time_s
    moved = transcription.shifted_multipliers(plan, half, half)
    middle = np.searchsorted(plan.t_nodes_s, half + 0.5 * half * transcription.fractions[0], side="right") - 1
    nx, d = plan.x_nodes.shape[1], transcription.degree
    np.testing.assert_array_equal(moved.lam_g[:d * nx], plan.multipliers.lam_g[middle * d * nx:(middle + 1) * d * nx])
