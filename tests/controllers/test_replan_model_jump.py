"""A re-plan on an estimate far from the bridge its plan was made on (a stiffer, lighter span than the design's, as
the filter finds within a second on some sites): the plan's states, evaluated on the estimate, put the cable slack,
where IPOPT cannot leave; the planner's second run starts from the plan's drum accelerations simulated on the
estimate instead, and its plan holds on the bridge when re-simulated."""
import numpy as np
import pytest

from controllers.nmpc import Plan
from controllers.replan import ShrinkingHorizonPlanner
from dynamics.drive import SpeedTable
from dynamics.model import STATE_INDEX
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator, Tolerances
from ocp import MinimumTimeLowering

#: The bridge the estimate jumps to: the cable 30 % stiffer and the span 10 % lighter than the design's (the study's
#: failing runs' filters read k_c 1.3-1.5 and span mass 0.9 by their first re-plan).
STIFF = DEFAULT.replace(k_c=1.3 * DEFAULT.k_c, m_b=0.9 * DEFAULT.m_b, J_b=0.9 * DEFAULT.J_b)
#: When the re-plan takes over [s]: the first one's (the design's plan followed until then).
START_S = 2.0
SPEED = STATE_INDEX["drum_speed_rad_s"]


def _speed_table(solution) -> SpeedTable:
    """A plan's drum speed as the simulator's table: its piecewise-constant accelerations integrated exactly."""
    t = solution.t_nodes_s
    return SpeedTable(t, solution.x_nodes[:, SPEED])


@pytest.fixture(scope="module", params=["ipopt", "fatrop"])
def jump(nominal_optimum, request):
    """The stiff bridge's state after the design's plan for START_S, and the planner that re-plans it (IPOPT on the
    full-space NLP, FATROP on the condensed one)."""
    design = nominal_optimum[1].collocation
    t = np.linspace(0.0, START_S + 0.5, 400)
    run = Simulator(STIFF).run(SpeedTable(t, design.sample(t)[:, SPEED]), t_max_s=START_S, events=())
    formulation = "condensed" if request.param == "fatrop" else "full-space"
    planner = ShrinkingHorizonPlanner(MinimumTimeLowering(DEFAULT, intervals=30), formulation=formulation,
                                      solver=request.param)
    plan = Plan(0.0, design)
    planner.prepare(plan)
    return planner, plan, run.states[-1]


def test_a_replan_on_a_stiffer_lighter_estimate_converges_and_its_plan_holds_on_the_bridge(jump):
    """Before the second run's own guess, it stopped at 60 iterations, its collocation equations off by ~350 (scaled)."""
    planner, plan, x = jump
    bridge = MinimumTimeLowering(STIFF)
    replan = planner.solve(START_S, x, bridge.p_vec, STIFF.transmission_ratio, plan)
    assert replan.success and planner.acceptable(replan)
    caps = (planner.first_iterations or 0) + planner.iteration_cap(True) + planner.iteration_cap(False)
    assert replan.iterations <= caps
    # the plan re-simulated on the bridge at tight tolerance, from the same start
    tight = Simulator(STIFF, tolerances=Tolerances(rtol=1e-9, atol=1e-11))
    run = tight.run(_speed_table(replan), t_max_s=replan.final_time_s, initial_state=x, events=())
    limits = bridge.limits
    assert run.tension_N.min() > limits.slack_threshold_N
    assert run.tension_N.max() < limits.tension_max_N
    end = float(bridge.model.end_function(run.states[-1], bridge.p_vec))
    assert abs(end) < np.radians(0.1)  # the automation's landing requirement


def test_the_simulated_guess_is_the_bridge_s_motion_under_the_plan(jump):
    """The guess's node states are the estimate's own motion under the plan's accelerations: a tight DOP853 run of
    the same drum speed agrees to a small fraction of each state's scale (the filter's RK4 at 5 ms, linearly
    interpolated between ticks)."""
    planner, plan, x = jump
    bridge = MinimumTimeLowering(STIFF)
    inputs = planner.inputs(START_S, x, bridge.p_vec, STIFF.transmission_ratio, plan)
    old, offset, remaining = planner._shifted(START_S, plan)
    guess = planner.simulated_guess(inputs.problem, old, offset, remaining)
    nx, _, N, _ = planner.transcription.shape
    nodes = guess[1:1 + nx * (N + 1)].reshape(N + 1, nx) * inputs.problem.x_scale
    t_nodes = remaining * np.concatenate([[0.0], np.cumsum(planner.transcription.fractions)])
    breaks = old.t_nodes_s - offset  # the plan's accelerations change at its own nodes
    breaks = np.concatenate([[0.0], breaks[(breaks > 0.0) & (breaks < remaining)], [remaining]])
    middles = 0.5 * (breaks[:-1] + breaks[1:]) + offset
    speeds = x[SPEED] + np.concatenate([[0.0], np.cumsum(old.control(middles)[:, 0] * np.diff(breaks))])
    tight = Simulator(STIFF, tolerances=Tolerances(rtol=1e-9, atol=1e-11))
    run = tight.run(SpeedTable(breaks, speeds), t_max_s=remaining, initial_state=x, events=())
    reference = np.column_stack([np.interp(t_nodes, run.t_s, run.states[:, k]) for k in range(nx)])
    np.testing.assert_allclose(nodes / inputs.problem.x_scale, reference / inputs.problem.x_scale, atol=2e-2)


def test_a_first_attempt_that_fails_short_of_its_cap_goes_to_the_simulated_guess(jump, monkeypatch):
    """FATROP's first attempt on the jumped estimate ends without inner roots, not at its cap: a run to the cap from
    the same guess would fail the same way, so the re-plan goes straight to its simulated guess, as IPOPT's one
    attempt does."""
    planner, plan, x = jump
    calls, solve = [], planner._solve_nlp

    def spy(guess, problem, multipliers, cap=None):
        answer = solve(guess, problem, multipliers, cap)
        calls.append((cap, multipliers is not None, answer.status))
        return answer

    monkeypatch.setattr(planner, "_solve_nlp", spy)
    bridge = MinimumTimeLowering(STIFF)
    replan = planner.solve(START_S, x, bridge.p_vec, STIFF.transmission_ratio, plan)
    assert [call[:2] for call in calls] == [(planner.first_iterations, True), (None, False)] and replan.success
    if planner.first_iterations is not None:
        assert calls[0][2] != "Maximum_Iterations_Exceeded"
