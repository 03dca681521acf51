"""The damping design: poles where the design put them, the loop on the named signal, shapers that cancel,
the nonlinear check, and toolkit errors for bad input."""
import warnings

import control
import numpy as np
import pytest

import controllers as ctl
from controllers import ENGINE, HYDRAULIC, DampedDrive, Linearizer, case_row, design_point, design_schedule
from controllers import zv_shaper, zvd_shaper
from dynamics import DEFAULT, STATE_INDEX, InputError, SpeedTable, drum_speed_from_engine_rpm

SPEED_1400 = drum_speed_from_engine_rpm(1400.0, DEFAULT)
warnings.filterwarnings("ignore", category=RuntimeWarning, module="control")


@pytest.fixture(scope="module")
def linearizer():
    return Linearizer(DEFAULT)


@pytest.fixture(scope="module")
def designs(linearizer):
    return {omega: design_point(linearizer, omega, SPEED_1400, HYDRAULIC) for omega in (0.4, 1.0, 1.3)}


@pytest.mark.parametrize("omega", [0.4, 1.0, 1.3])
def test_closed_loop_poles_are_where_the_design_put_them(linearizer, designs, omega):
    """The loop closed by hand (plant, actuator lag, washout) has the design's poles."""
    design = designs[omega]
    point = linearizer.at(omega, SPEED_1400)
    A, B = point.system.A, point.system.B
    feedback = point.system["dynamic_tension_N", "drum_speed_rad_s"]
    C, D = feedback.C[0], float(feedback.D[0, 0])
    tau, k, w = HYDRAULIC.time_constant_s, design.gain_rad_s_per_N, design.washout_rad_s
    n = A.shape[0]
    # states: plant x, actuator output a (drum speed), washout z; y = C x + D a; u_cmd = k (y - w z)
    closed = np.zeros((n + 2, n + 2))
    closed[:n, :n] = A
    closed[:n, n] = B[:, 0]
    closed[n, :n] = k * C / tau
    closed[n, n] = (k * D - 1) / tau
    closed[n, n + 1] = -k * w / tau
    closed[n + 1, :n] = C
    closed[n + 1, n] = D
    closed[n + 1, n + 1] = -w
    by_hand = np.sort_complex(np.linalg.eigvals(closed))
    np.testing.assert_allclose(by_hand, np.sort_complex(design.closed_loop_poles), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("omega", [0.4, 1.0, 1.3])
def test_design_keeps_the_phase_margin_and_at_least_doubles_the_span_damping(designs, omega):
    design = designs[omega]
    assert design.phase_margin_deg >= ctl.MIN_PHASE_MARGIN_DEG - 1e-6
    assert np.max(design.closed_loop_poles.real) < 1e-9  # stable (the drum angle's pole at 0 allowed)
    assert design.closed_loop_span.damping_ratio > 2 * design.open_loop_span.damping_ratio


def test_plant_feeds_back_the_dynamic_tension_picked_by_name(linearizer):
    """The plant's output is the load pin less the static tension: its C row on the model's states equals the
    nonlinear model's derivative of T − T_static (and not that of T, which differs in the angles)."""
    point = linearizer.at(1.0, SPEED_1400)
    plant = ctl.plant(point, HYDRAULIC)
    assert plant.output_labels == ["dynamic_tension_N"] and plant.input_labels == ["drum_speed_command_rad_s"]
    model, p = linearizer.simulator.model, linearizer.simulator.start.parameter_vector

    def derivative(signal):
        out = []
        for name in ctl.LINEAR_STATES:
            h = 1e-6
            up, down = point.state.copy(), point.state.copy()
            up[STATE_INDEX[name]] += h
            down[STATE_INDEX[name]] -= h
            y_up, y_down = model.output_expressions(up, 0.0, p), model.output_expressions(down, 0.0, p)
            out.append(float(signal(y_up) - signal(y_down)) / (2 * h))
        return np.array(out)

    C = plant.C[0, [plant.state_labels.index(name) for name in ctl.LINEAR_STATES]]
    dynamic = derivative(lambda y: y["tension_N"] - y["static_tension_N"])
    total = derivative(lambda y: y["tension_N"])
    scale = np.max(np.abs(dynamic))
    np.testing.assert_allclose(C, dynamic, rtol=1e-4, atol=1e-6 * scale)
    assert np.max(np.abs(total - dynamic)) > 1e-3 * scale


def test_zv_and_zvd_cancel_the_design_mode_and_zvd_is_robust():
    for shaper in (zv_shaper(0.6, 0.05), zvd_shaper(0.6, 0.05)):
        assert shaper.amplitudes.sum() == pytest.approx(1.0)
        assert shaper.residual_vibration(0.6, 0.05) < 1e-12
    assert zvd_shaper(0.6, 0.05).residual_vibration(0.66, 0.05) < zv_shaper(0.6, 0.05).residual_vibration(0.66, 0.05)


def test_shaped_step_leaves_no_residual_vibration_in_the_linear_model(linearizer):
    """Drive the linear model at the start with a shaped drum-speed step: after the last impulse the
    span/cable mode's free oscillation (its modal coordinate less its forced value) is ~0."""
    point = linearizer.at(1.5, SPEED_1400)
    mode = linearizer.mode_of(point, "span/cable")
    shaper = zvd_shaper(mode.frequency_hz, mode.damping_ratio)
    target = 2 * np.pi * mode.frequency_hz * complex(-mode.damping_ratio, np.sqrt(1 - mode.damping_ratio**2))
    eigenvalues, left = np.linalg.eig(point.system.A.T)
    k = int(np.argmin(np.abs(eigenvalues - target)))
    w, lam = left[:, k], eigenvalues[k]
    forced = -(w @ point.system.B[:, 0]) / lam  # the modal coordinate's value under a unit, steady input
    t = np.linspace(0.0, shaper.times_s[-1] + 0.5, 5001)
    residual = {}
    for name, u in (("step", np.ones_like(t)), ("shaped", np.array([shaper.step(ti, 1.0) for ti in t]))):
        states = control.forced_response(point.system, t, u, return_x=True).states
        residual[name] = abs(w @ states[:, -1] - forced)
    assert residual["step"] > 0.0
    assert residual["shaped"] < 0.02 * residual["step"]


def test_hydraulic_damping_at_1400_rpm_meets_the_targets(linearizer):
    """Decay ≤ 3 s (open loop ≈13 s), ≤ 2 % added time, never slack, first-15-s swing at least halved."""
    sim = linearizer.simulator
    open_loop = case_row(sim.run(SpeedTable.constant(SPEED_1400)))
    schedule, _ = design_schedule(linearizer, SPEED_1400, HYDRAULIC)
    damped = case_row(sim.run(DampedDrive(sim, HYDRAULIC, lambda t: SPEED_1400, schedule).feedback_law()))
    assert open_loop["decay_time_s"] > 10.0
    assert damped["decay_time_s"] <= 3.0
    assert damped["lowering_time_s"] <= 1.02 * open_loop["lowering_time_s"]
    assert not damped["slack"] and damped["min_tension_N"] > 5e3
    assert damped["tension_swing_15s_N"] <= 0.5 * open_loop["tension_swing_15s_N"]


def test_engine_path_cannot_follow_the_span_mode(linearizer):
    """With a 0.35 s lag the engine's best gain at ω = 1.0 adds almost no damping (the honest answer)."""
    design = design_point(linearizer, 1.0, SPEED_1400, ENGINE)
    assert design.open_loop_span.damping_ratio < 0.05
    assert design.closed_loop_span.damping_ratio < 0.05


def test_bad_design_input_raises_toolkit_errors_that_name_the_parameter(linearizer):
    sim = linearizer.simulator
    cases = [
        (lambda: zvd_shaper(0.0, 0.05), r"frequency_hz \[Hz\], allowed \(0, inf\)"),
        (lambda: zv_shaper(0.6, 1.0), r"damping_ratio \[-\], allowed \[0, 1\)"),
        (lambda: ctl.drive_for(sim, SPEED_1400, "pid"), "controller: must be one of"),
        (lambda: ctl.drive_for(sim, SPEED_1400, "feedback"), "actuator"),
        (lambda: ctl.drive_for(sim, SPEED_1400, "zvd"), "shaper"),
        (lambda: ctl.Actuator("x", 0.0, "no lag", drum_accel_max_rad_s2=1.0), r"time_constant_s \[s\]"),
        (lambda: ctl.Actuator("x", 0.1, "no limit"), "exactly one of"),
        (lambda: ctl.GainSchedule(np.array([1.0, 0.5]), np.ones(2), np.ones(2)), "strictly increasing"),
        (lambda: ctl.robustness_case(DEFAULT, {"k_x": 1.2}, SPEED_1400, HYDRAULIC, None), "unknown parameters"),
    ]
    for call, message in cases:
        with pytest.raises(ctl.DesignError, match=message) as info:
            call()
        assert isinstance(info.value, InputError) and isinstance(info.value, ValueError)
