"""The collocation machinery on problems with known answers."""
import casadi as ca
import numpy as np
import pytest

from ocp.collocation import (MinimumTimeProblem, PathConstraint, RadauTranscription, envelope_derivative,
                             graded_fractions, radau_coefficients)


def double_integrator(distance=2.0, accel=0.5, speed_limit=np.inf, intervals=40):
    """Rest to rest over `distance` (the NLP parameter p) with |u| <= accel."""
    problem = double_integrator_problem(distance, accel, speed_limit)
    return RadauTranscription(problem, graded_fractions(intervals)), problem


def double_integrator_problem(distance=2.0, accel=0.5, speed_limit=np.inf):
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p")
    return MinimumTimeProblem(
        dynamics=ca.Function("f", [x, u, p], [ca.vertcat(x[1], u)]),
        parameters=np.array([distance]),
        x0=np.zeros(2),
        terminal=ca.Function("end", [x, p], [x - ca.vertcat(p, 0.0)]),
        terminal_scale=np.ones(2),
        x_scale=np.array([distance, 1.0]), u_scale=np.array([accel]),
        x_lower=np.array([-np.inf, -speed_limit]), x_upper=np.array([np.inf, speed_limit]),
        u_lower=np.array([-accel]), u_upper=np.array([accel]),
        control_smoothing=0.0,
    )


def _guess(transcription, T, problem=None):
    problem = problem or double_integrator_problem()
    return transcription.guess_from(problem, T, lambda t: np.column_stack([t / T * 2.0, np.full(t.size, 2.0 / T)]),
                                    lambda t: np.zeros((t.size, 1)))


def test_rest_to_rest_double_integrator_is_bang_bang():
    """T = 2 sqrt(d / a) for rest-to-rest in minimum time with |u| <= a."""
    transcription, problem = double_integrator(distance=2.0, accel=0.5)
    solution = transcription.solve(_guess(transcription, 3.0), problem)
    assert solution.success
    assert solution.final_time_s == pytest.approx(2 * np.sqrt(2.0 / 0.5), rel=1e-3)
    first, last = solution.u[: 10, 0], solution.u[-10:, 0]
    assert np.all(first > 0.49) and np.all(last < -0.49)


def test_speed_limited_double_integrator_is_the_trapezoid():
    """With |v| <= v_max the answer is the trapezoid: T = d / v_max + v_max / a."""
    transcription, problem = double_integrator(distance=2.0, accel=0.5, speed_limit=0.5)
    solution = transcription.solve(_guess(transcription, 5.0, problem), problem)
    assert solution.success
    assert solution.final_time_s == pytest.approx(2.0 / 0.5 + 0.5 / 0.5, rel=2e-3)


def test_path_constraint_is_honoured_and_reported():
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p")
    transcription, problem = double_integrator()
    speed = PathConstraint("speed", ca.Function("v", [x, u, p], [x[1]]), -0.4, 0.4, scale=1.0, unit="m/s")
    limited_problem = MinimumTimeProblem(**{**problem.__dict__, "path": (speed,)})
    limited = RadauTranscription(limited_problem, graded_fractions(40))
    solution = limited.solve(_guess(limited, 6.0), limited_problem)
    assert solution.success
    assert solution.path_values["speed"].max() <= 0.4 + 1e-7
    assert solution.final_time_s == pytest.approx(2.0 / 0.4 + 0.4 / 0.5, rel=2e-3)


def test_dense_sampling_reproduces_the_nodes_and_a_polynomial():
    transcription, problem = double_integrator()
    solution = transcription.solve(_guess(transcription, 3.0), problem)
    np.testing.assert_allclose(solution.sample(solution.t_nodes_s), solution.x_nodes, atol=1e-12)
    np.testing.assert_allclose(solution.sample(solution.t_colloc_s.ravel()),
                               solution.x_colloc.reshape(-1, 2), atol=1e-12)


def test_radau_differentiation_is_exact_for_cubics():
    tau, C = radau_coefficients(3)
    points = np.concatenate([[0.0], tau])
    values = points**3 - 2 * points
    np.testing.assert_allclose(values @ C[:, 1:], 3 * tau**2 - 2, atol=1e-12)
    assert tau[-1] == pytest.approx(1.0)


def test_graded_mesh_is_denser_at_the_ends():
    h = graded_fractions(100)
    assert h.sum() == pytest.approx(1.0) and h[0] < 0.5 * h[50] and h[-1] < 0.5 * h[50]


def test_one_nlp_serves_other_parameters_and_bounds():
    """The transcription built for d = 2 solves d = 4.5 and a = 2 from its numbers alone: T = 2 sqrt(d / a)."""
    transcription, _ = double_integrator(distance=2.0, accel=0.5)
    other = double_integrator_problem(distance=4.5, accel=2.0)
    solution = transcription.solve(_guess(transcription, 3.0, other), other)
    assert solution.success
    assert solution.final_time_s == pytest.approx(2 * np.sqrt(4.5 / 2.0), rel=1e-3)


@pytest.mark.parametrize("which", ["distance", "accel", "speed_limit"])
def test_envelope_derivative_matches_resolves_and_the_closed_form(which):
    """dT/dθ from the multipliers, through an NLP parameter (d), the control bounds (a) and the state bounds (v):
    against central differences of re-solved optima (the same discrete problem, 1e-4) and against the closed form
    of the trapezoid T = d/v + v/a (within the discretisation error of 80 intervals, 2 %)."""
    base = {"distance": 2.0, "accel": 0.5, "speed_limit": 0.5}
    transcription, problem = double_integrator(**base, intervals=80)
    solution = transcription.solve(_guess(transcription, 5.0, problem), problem)
    step = 1e-6
    plus, minus = (transcription.data(double_integrator_problem(**{**base, which: base[which] + s}))
                   for s in (step / 2, -step / 2))
    envelope = envelope_derivative(solution, plus, minus, step)
    h = 1e-4
    resolved = [transcription.solve(solution.w, double_integrator_problem(**{**base, which: base[which] + s}))
                for s in (h, -h)]
    assert all(r.success for r in resolved)
    assert envelope == pytest.approx((resolved[0].final_time_s - resolved[1].final_time_s) / (2 * h), rel=1e-4)
    d, a, v = base["distance"], base["accel"], base["speed_limit"]
    exact = {"distance": 1 / v, "accel": -v / a**2, "speed_limit": -d / v**2 + 1 / a}[which]
    assert envelope == pytest.approx(exact, rel=2e-2)
