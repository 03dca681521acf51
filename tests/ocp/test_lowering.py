"""The minimum-time lowering on the default limits: the acceptance figures of the problem, verified."""
import math

import numpy as np
import pytest

from dynamics.drive import RPM_TO_RAD_S
from dynamics.survey import highest_constant_rpm
from dynamics.errors import InputError, SimulationError
from dynamics.model import state
from dynamics import compiled as compiled_code
from dynamics.parameters import DEFAULT
from ocp.feasibility import InfeasibleLimits, SolveFailed
from ocp.limits import LimitError, Limits
from ocp.condensed_fatrop import FatropCondensedTranscription
from ocp.lowering import OPTIMUM_SOLVERS, TRANSCRIPTIONS, MinimumTimeLowering
from ocp.run_check import VERIFY_TOLERANCE
from ocp.schedule import CSV_HEADER, RpmSchedule, ScheduleError


@pytest.fixture(scope="module")
def solved_1800(nominal_optimum):
    """The default limits' ceiling is 1800 rpm: the session's nominal optimum is this problem's."""
    problem, solution = nominal_optimum
    assert problem.limits == Limits(engine_rpm_max=1800.0)
    return problem, solution


@pytest.fixture(scope="module")
def solved_2100():
    problem = MinimumTimeLowering(DEFAULT, Limits(engine_rpm_max=2100.0))
    return problem, problem.solve()


def test_1800_rpm_optimum_is_within_1_percent_of_the_trapezoid_bound_and_never_slack(solved_1800):
    problem, solution = solved_1800
    assert solution.verification.passed
    assert solution.lowering_time_s == pytest.approx(problem.kinematic_bound_s(), rel=0.01)
    tension = solution.verification.trajectory.tension_N
    assert tension.min() >= problem.limits.slack_threshold_N * (1 - VERIFY_TOLERANCE)
    assert not solution.verification.trajectory.slack.any()


def test_2100_rpm_optimum_beats_the_best_constant_rpm_by_15_percent(solved_2100):
    problem, solution = solved_2100
    rpm, trajectory = highest_constant_rpm(DEFAULT, problem.limits.tension_max_N, problem.limits.slack_threshold_N)
    assert 1500 < rpm < 1700  # the paper's range: the start transient drops the tension below 5 kN above it
    assert solution.lowering_time_s <= 0.85 * trajectory.lowering_time_s


def test_resimulated_schedule_meets_every_constraint_within_1_percent(solved_1800):
    problem, solution = solved_1800
    for name, worst in solution.verification.worst.items():
        assert worst.relative_violation <= VERIFY_TOLERANCE, name
    assert set(solution.verification.worst) >= {"tension", "slack", "overload", "braking", "residual_sway",
                                                "end_reached"}
    assert not solution.schedule.limit_breaches()


def test_collocation_and_resimulation_agree(solved_1800):
    """The collocation states at the nodes match the tight-tolerance re-simulation."""
    _, solution = solved_1800
    tr = solution.verification.trajectory
    nodes = solution.collocation.t_nodes_s
    omega = np.interp(nodes, tr.t_s, tr["omega_rad"])
    np.testing.assert_allclose(state(solution.collocation.x_nodes, "omega_rad"), omega, atol=2e-3)


def test_schedule_round_trip_reproduces_the_figures(solved_1800, tmp_path):
    problem, solution = solved_1800
    solution.schedule.to_json(tmp_path / "s.json")
    solution.schedule.to_csv(tmp_path / "s.csv")
    assert (tmp_path / "s.csv").read_text().splitlines()[0] == ",".join(CSV_HEADER)
    for loaded in (RpmSchedule.from_json(tmp_path / "s.json"),
                   RpmSchedule.from_csv(tmp_path / "s.csv", DEFAULT, problem.limits)):
        again = problem.verify(loaded)
        assert again.lowering_time_s == pytest.approx(solution.lowering_time_s, abs=1e-5)
        assert again.trajectory.tension_N.min() == pytest.approx(solution.verification.trajectory.tension_N.min(),
                                                                 rel=1e-4)
    assert RpmSchedule.from_json(tmp_path / "s.json").limits == problem.limits


def test_schedule_marks_the_part_below_idle(solved_1800):
    _, solution = solved_1800
    spans = solution.schedule.below_idle_intervals()
    assert spans[0][0] == 0.0 and 0.5 < spans[0][1] < 2.0  # the ramp from standstill up to idle
    assert spans[-1][1] == pytest.approx(solution.schedule.duration_s)


def test_warm_start_from_the_solution_needs_no_more_iterations_and_finds_the_same_optimum(solved_1800):
    problem, solution = solved_1800
    again = problem.solve(warm_start=solution, refine=0)
    assert again.iterations <= solution.iterations
    assert again.lowering_time_s == pytest.approx(solution.lowering_time_s, rel=1e-6)


def test_tension_limit_below_the_start_is_reported_before_solving():
    problem = MinimumTimeLowering(DEFAULT, Limits(tension_max_N=150e3))
    with pytest.raises(InfeasibleLimits) as info:
        problem.solve()
    (issue,) = info.value.issues
    assert issue.constraint == "tension" and "infeasible from t = 0" in issue.reason
    assert issue.shortfall == pytest.approx(6.18e3, rel=0.01) and "tension_max_N" in issue.relax


def test_slack_threshold_above_the_end_tension_is_reported():
    problem = MinimumTimeLowering(DEFAULT, Limits(slack_threshold_N=50e3))
    issues = problem.precheck()
    assert [i.constraint for i in issues] == ["slack"] and "end" in issues[0].reason


def test_switched_off_constraints_are_not_checked():
    problem = MinimumTimeLowering(DEFAULT, Limits(tension_max_N=150e3), disabled=("tension",))
    assert "tension" not in problem.constraints and not problem.precheck()


def test_bad_limits_and_switches_name_the_problem():
    with pytest.raises(LimitError, match=r"engine_rpm_max \[rpm\], allowed \(0.0, 2100.0\]"):
        Limits(engine_rpm_max=2500.0)
    with pytest.raises(InputError, match="unknown constraint"):
        MinimumTimeLowering(DEFAULT, Limits(), disabled=("wind",))


def test_bad_schedule_file(tmp_path):
    (tmp_path / "x.csv").write_text("time,rpm\n0,1\n")
    with pytest.raises(ScheduleError, match="header"):
        RpmSchedule.from_csv(tmp_path / "x.csv", DEFAULT, Limits())


def test_one_nlp_serves_another_bridge(solved_1800):
    """A problem for other parameters reuses the transcription (the parameters are NLP parameters)."""
    problem, solution = solved_1800
    other = problem.with_params(DEFAULT.replace(k_c=DEFAULT.k_c * 1.1))
    assert other.transcription(solution.collocation.fractions) is problem.transcription(solution.collocation.fractions)


@pytest.mark.parametrize("name", ["transmission_ratio", "k_c"])
def test_envelope_gradient_matches_warm_resolves(solved_1800, name):
    """dT*/dθ from the optimum's multipliers against central differences of re-solved optima on the same mesh,
    through a bound (the ratio sets the drum-speed limit) and through the dynamics (k_c)."""
    problem, solution = solved_1800
    gradient = problem.time_gradient(solution, (name,))[name]
    h = 1e-4 * getattr(DEFAULT, name)
    times = [problem.with_params(DEFAULT.replace(**{name: getattr(DEFAULT, name) + s})).solve(
        warm_start=solution, refine=0, fractions=solution.collocation.fractions).collocation.objective
        for s in (h, -h)]
    assert gradient == pytest.approx((times[0] - times[1]) / (2 * h), rel=1e-3)


def test_solution_samples_states_and_outputs_by_name(solved_1800):
    problem, solution = solved_1800
    t, speed = solution.sample("drum_speed_rad_s")
    np.testing.assert_allclose(t, solution.collocation.t_nodes_s)
    np.testing.assert_allclose(speed, state(solution.collocation.x_nodes, "drum_speed_rad_s"), atol=1e-12)
    t, tension = solution.sample("tension_N", grid=np.array([0.0]))
    assert tension[0] == pytest.approx(solution.verification.trajectory.tension_N[0], rel=1e-6)
    with pytest.raises(InputError, match="neither a state"):
        solution.sample("wind_speed")
    _, accel = solution.sample("drum_acceleration_rad_s2", grid="collocation")  # each point its interval's u
    np.testing.assert_array_equal(accel, np.repeat(solution.collocation.u[:, 0], solution.collocation.tau.size))


def test_transcription_cache_is_bounded_and_keeps_the_most_recent():
    cache = type(TRANSCRIPTIONS)(maxsize=3)  # a cache of its own: the shared one keeps the real NLPs
    for n in range(5):
        cache.get(("test", n), lambda: n)
    cache.get(("test", 2), lambda: "rebuilt")
    assert list(cache._items) == [("test", 3), ("test", 4), ("test", 2)] and cache.get(("test", 2), None) == 2


@pytest.mark.parametrize("name, values", [
    pytest.param("slope_rad", (0.002, -0.002), marks=pytest.mark.slow),  # central, as the k_c case above
    ("outrigger_ground_compliance_m_N", (2e-10, 0.0)),  # the one-sided case: a site parameter's own path
])
def test_envelope_gradient_on_the_site_matches_resolves(solved_1800, name, values):
    """The site's parameters are zero nominally; a compliance cannot go below zero, so its derivative is taken
    one-sided (`_envelope_points`), and it agrees with a forward difference of re-solves."""
    problem, solution = solved_1800
    gradient = problem.time_gradient(solution, (name,))[name]
    times = [problem.with_params(DEFAULT.replace(**{name: v})).solve(
        warm_start=solution, refine=0, fractions=solution.collocation.fractions).collocation.objective for v in values]
    assert abs(gradient) > 0
    assert gradient == pytest.approx((times[0] - times[1]) / (values[0] - values[1]), rel=2e-3)


def test_an_iteration_cap_makes_ipopt_give_up_and_is_validated():
    problem = MinimumTimeLowering(DEFAULT)
    with pytest.raises(SolveFailed) as info:
        problem.solve(refine=0, max_iterations=2)
    assert "Maximum_Iterations_Exceeded" in info.value.status
    with pytest.raises(InputError, match=r"max_iterations \[-\]"):
        problem.solve(max_iterations=0)
    with pytest.raises(InputError, match=r"compiled: True, False or None .*got 'yes'"):
        problem.solve(compiled="yes")
    with pytest.raises(InputError, match=r"solver: one of ipopt, fatrop, got 'snopt'"):
        problem.solve(solver="snopt")
    with pytest.raises(InputError, match=r"compiled: True or None with solver 'fatrop'.*got False"):
        problem.solve(solver="fatrop", compiled=False)


@pytest.mark.skipif(not compiled_code.available(), reason="no C compiler")
def test_the_first_mesh_solved_as_generated_c_is_the_interpreted_optimum(nominal_optimum):
    """The same NLP evaluated by generated C: the same iterations and the optimum to IPOPT's tolerance."""
    problem = nominal_optimum[0]
    interpreted, native = (problem.solve(refine=0, compiled=choice) for choice in (False, True))
    assert problem.transcription(native.collocation.fractions, True).compiled
    assert native.iterations == interpreted.iterations
    assert native.collocation.final_time_s == pytest.approx(interpreted.collocation.final_time_s, abs=1e-6)
    assert native.lowering_time_s == pytest.approx(interpreted.lowering_time_s, abs=1e-6)


def test_the_run_checks_figures_agree_with_its_constraint_reports(nominal_optimum):
    """The same run read two ways: the figures from the trajectory's outputs (`run_figures`) and the named
    constraints' CasADi reports (`RunCheck.verify`): the same peak tension, the landing at the stop."""
    from ocp import SWAY_WINDOW_S, RunCheck, run_figures, run_schedule

    problem, solution = nominal_optimum
    run = run_schedule(problem.simulator, solution.schedule.speed_table(), solution.schedule.duration_s + SWAY_WINDOW_S,
                       problem.x0)
    verification = RunCheck(DEFAULT, problem.limits).verify(run, solution.schedule.duration_s)
    figures = run_figures(run, verification, math.radians(0.1))
    assert figures["landed"] and figures["lowering_time_s"] == run.stop_time_s and not figures["slack"]
    assert figures["peak_tension_N"] == pytest.approx(verification.worst["tension"].worst_value, rel=1e-9)
    assert figures["failed"] == [] and figures["tension_ok"] and figures["braking_ok"]
    assert verification.lowering_time_s == solution.schedule.duration_s


@pytest.mark.skipif(not compiled_code.available(), reason="no C compiler")
def test_in_gusts_the_overload_figure_is_the_limits_t_static_at_the_mean_wind(nominal_optimum):
    """The optimum in a turbulent 4 m/s head wind: the figure overload_N is max |T − T_static| with T_static at the
    site's mean wind (the model's outputs evaluated by hand along the run), which the overload limit and margin
    read; the trajectory's own T_static at each instant's gust gives another figure, which the study does not use."""
    from dynamics.model import DEFAULT_VARIANT, LoweringModel
    from dynamics.simulate import evaluate_rows
    from dynamics.wind import Turbulence, turbulent_wind
    from ocp import SWAY_WINDOW_S, RunCheck, run_figures, run_schedule

    problem, solution = nominal_optimum
    head = DEFAULT.replace(wind_speed_m_s=-4.0)
    check = RunCheck(head, problem.limits)
    horizon = solution.schedule.duration_s + SWAY_WINDOW_S
    wind = turbulent_wind(-4.0, Turbulence(), horizon, seed=5)
    run = run_schedule(check.simulator, solution.schedule.speed_table(), horizon, check.x0, wind=wind)
    figures = run_figures(run, check.verify(run, solution.schedule.duration_s), math.radians(0.1))

    tr = run.trajectory
    model = LoweringModel(DEFAULT_VARIANT)
    outputs = evaluate_rows(model.outputs, tr.states, tr.drum_acceleration_rad_s2, tr.start.parameter_vector)
    static_mean = outputs[:, model.output_names.index("static_tension_N")]
    by_hand = float(np.max(np.abs(tr.tension_N - static_mean)))
    in_the_gust = float(np.max(np.abs(tr.tension_N - tr["static_tension_N"])))
    assert figures["overload_N"] == pytest.approx(by_hand, rel=1e-9)
    assert abs(in_the_gust - by_hand) > 0.02 * by_hand  # the gusts' quasi-static load: the two readings differ


def test_the_run_check_names_a_drum_faster_or_ramping_harder_than_its_drive(nominal_optimum):
    """The optimum's table 15 % faster (2070 rpm, ramps 575 rpm/s), followed exactly: the run check names the
    time the engine passes engine_rpm_max and its ramp engine_rpm_rate_max; a drive with its own, higher limits
    (a hydraulic winch) passes them; the study's figures count the run as failed."""
    from dynamics.drive import SpeedTable
    from ocp import SWAY_WINDOW_S, RunCheck, run_figures, run_schedule

    problem, solution = nominal_optimum
    table = solution.schedule
    fast = SpeedTable(table.t_s, 1.15 * table.drum_speed_rad_s)
    run = run_schedule(problem.simulator, fast, table.duration_s + SWAY_WINDOW_S, problem.x0)
    check = RunCheck(DEFAULT, problem.limits)
    verification = check.verify(run, table.duration_s)
    assert not verification.passed
    speed, ramp = verification.engine_problems
    assert speed.startswith("t = ") and "above engine_rpm_max = 1800 rpm" in speed, speed
    assert ramp.startswith("t = ") and "above engine_rpm_rate_max = 500 rpm/s" in ramp, ramp
    assert "engine" in run_figures(run, verification, math.radians(0.1))["failed"]
    top_rad_s = 1.2 * table.drum_speed_rad_s.max()
    accel_rad_s2 = 1.2 * 1.15 * 500.0 * RPM_TO_RAD_S / DEFAULT.transmission_ratio
    assert check.verify(run, table.duration_s, drive_limits=(top_rad_s, accel_rad_s2)).engine_problems == []
    tight = check.verify(run, table.duration_s, drive_limits=(top_rad_s, 0.5 * accel_rad_s2)).engine_problems
    assert len(tight) == 1 and "above the drive's acceleration limit" in tight[0]


@pytest.fixture(scope="module")
def coarse_optima():
    """The nominal problem on the re-plans' 30-interval mesh (its condensed library is the NMPC planner's), solved
    by each first-mesh solver."""
    problem = MinimumTimeLowering(DEFAULT, intervals=30)
    return problem, {solver: problem.solve(refine=0, compiled=True, solver=solver) for solver in OPTIMUM_SOLVERS}


@pytest.mark.skipif(not compiled_code.available(), reason="no C compiler")
def test_fatrop_on_the_condensed_first_mesh_reaches_ipopt_s_optimum(coarse_optima):
    """Two solvers on two formulations of one NLP: the same optimum, to IPOPT's tolerance in T and the states."""
    problem, solutions = coarse_optima
    ipopt, fatrop = solutions["ipopt"], solutions["fatrop"]
    assert [r.solver for r in ipopt.history] == ["ipopt"] and [r.solver for r in fatrop.history] == ["fatrop"]
    assert fatrop.collocation.final_time_s == pytest.approx(ipopt.collocation.final_time_s, abs=1e-7)
    assert fatrop.lowering_time_s == pytest.approx(ipopt.lowering_time_s, abs=1e-7)
    scale = problem.problem().x_scale
    assert np.max(np.abs(fatrop.collocation.x_nodes - ipopt.collocation.x_nodes) / scale) < 1e-7
    assert fatrop.verification.passed
    with pytest.raises(InputError, match="no parameter gradient.*solver 'ipopt'"):
        problem.time_gradient(fatrop, ("m_b",))


@pytest.mark.skipif(not compiled_code.available(), reason="no C compiler")
def test_a_fatrop_solve_that_fails_hands_the_mesh_to_ipopt(coarse_optima, monkeypatch):
    """FATROP stopped at 3 iterations (far short of its optimum): IPOPT solves the same mesh from the same guess, to
    its own optimum, and the round counts both solvers' iterations."""
    problem, solutions = coarse_optima
    solve = FatropCondensedTranscription.solve
    failed = []

    def capped(self, guess, problem_, multipliers=None, max_iterations=None, max_wall_time_s=None, receding=True):
        failed.append(solve(self, guess, problem_, multipliers, 3, max_wall_time_s, receding))
        return failed[-1]

    monkeypatch.setattr(FatropCondensedTranscription, "solve", capped)
    solution = problem.solve(refine=0, compiled=True, solver="fatrop")
    assert len(failed) == 1 and not failed[0].success
    assert solution.history[0].solver == "ipopt"
    assert solution.collocation.final_time_s == solutions["ipopt"].collocation.final_time_s
    assert solution.iterations == failed[0].iterations + solutions["ipopt"].iterations


def test_without_its_compiled_library_fatrop_s_mesh_is_ipopt_s_or_an_error_as_asked(coarse_optima, monkeypatch):
    """No condensed library (no compiler, none cached): `compiled=None` solves the mesh by IPOPT, `compiled=True`
    says why not; a mesh beyond the inner solves' slots is refused by name before any work."""
    problem, solutions = coarse_optima

    def no_library(full, problem_):
        raise SimulationError("no C compiler found")

    monkeypatch.setattr(FatropCondensedTranscription, "of", staticmethod(no_library))
    solution = problem.solve(refine=0, compiled=None, solver="fatrop")
    assert [r.solver for r in solution.history] == ["ipopt"]
    assert solution.collocation.final_time_s == solutions["ipopt"].collocation.final_time_s
    with pytest.raises(SimulationError, match="no C compiler"):
        problem.solve(refine=0, compiled=True, solver="fatrop")
    with pytest.raises(InputError, match=r"intervals \[-\]: at most 512 with solver 'fatrop'.*got 513"):
        problem.solve(compiled=True, solver="fatrop", fractions=np.full(513, 1.0 / 513))
