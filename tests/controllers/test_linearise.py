"""Linear models against the nonlinear model, the modal table against the model notes, the signals by name,
and the design path's lowest angle against the bridge's end of lowering."""
import control
import numpy as np
import pytest

from controllers import (LINEAR_STATES, OUTPUTS, DesignError, DesignFailure, Linearizer, design_path_rad,
                         lowest_design_angle_rad, schedule_angles_rad)
from dynamics import DEFAULT, DEFAULT_VARIANT, STATE_NAMES, InputError, SpeedTable, Simulator, end_state, state


@pytest.fixture(scope="module")
def linearizer():
    return Linearizer(DEFAULT)


def test_small_drum_step_linear_matches_nonlinear(linearizer):
    """From rest at ω = 1.0, a 0.02 rad/s drum step (2 % of the 1400-rpm speed): tension and span angle agree
    within a few percent."""
    point = linearizer.at(1.0, 0.0)
    step = 0.02
    trajectory = linearizer.simulator.run(SpeedTable.constant(step), t_max_s=3.0, initial_state=point.state)
    t = trajectory.t_s
    response = control.forced_response(point.system, t, np.full(t.size, step))
    tension_lin = response.outputs[point.system.output_index["tension_N"]]
    tension_nl = trajectory["tension_N"] - trajectory["tension_N"][0]
    tension_lin = tension_lin - tension_lin[0]
    assert np.ptp(tension_nl) > 200.0  # a real response
    assert np.max(np.abs(tension_nl - tension_lin)) < 0.03 * np.max(np.abs(tension_lin))
    omega_lin = response.outputs[point.system.output_index["span_angle_rad"]]
    omega_nl = trajectory["omega_rad"] - state(point.state, "omega_rad")
    omega_lin = omega_lin - omega_lin[0]
    assert np.ptp(omega_nl) > 0.0
    assert np.max(np.abs(omega_nl - omega_lin)) < 0.03 * np.max(np.abs(omega_lin))


def test_linear_model_signals_are_named(linearizer):
    """The StateSpace carries the names it is read by: input, states and outputs."""
    system = linearizer.at(1.0, 1.0).system
    assert system.input_labels == ["drum_speed_rad_s"]
    assert system.state_labels == list(LINEAR_STATES) == [n for n in STATE_NAMES if n != "drum_speed_rad_s"]
    assert system.output_labels == list(OUTPUTS)
    by_name = system["span_rate_rad_s", "drum_speed_rad_s"]
    # the hinge encoder's rate is the state omega_rate_rad_s itself
    expected = np.zeros(len(LINEAR_STATES))
    expected[LINEAR_STATES.index("omega_rate_rad_s")] = 1.0
    np.testing.assert_array_equal(by_name.C[0], expected)


def test_modal_table_matches_the_notes_for_axle_and_outrigger(linearizer):
    modes = {m.mode: m for m in linearizer.modes(linearizer.at(1.0, 1.0))}
    assert set(modes) == {"span/cable", "chassis pitch", "front axle", "rear outrigger"}
    assert 5.0 < modes["front axle"].frequency_hz < 6.0 and 0.3 < modes["front axle"].damping_ratio < 0.5
    assert 13.0 < modes["rear outrigger"].frequency_hz < 17.0 and modes["rear outrigger"].damping_ratio < 0.03


def test_span_cable_mode_stiffens_as_the_span_lowers(linearizer):
    """Near dead centre the cable barely holds the span (lever 0.45 m); lower down it is 4-7 Hz."""
    start = linearizer.mode_of(linearizer.at(1.5, 1.0), "span/cable")
    end = linearizer.mode_of(linearizer.at(0.3, 1.0), "span/cable")
    assert start.frequency_hz < 1.0 and 4.0 < end.frequency_hz < 7.0


def test_modes_read_the_plant_states_by_name_not_position(linearizer):
    """The same model with its states listed in reverse gives the same modes; unnamed states are refused."""
    point = linearizer.at(1.0, 1.0)
    s = point.system
    order = list(range(s.nstates))[::-1]
    T = np.eye(s.nstates)[order]
    reversed_states = control.ss(T @ s.A @ T.T, T @ s.B, s.C @ T.T, s.D,
                                 states=[s.state_labels[i] for i in order])
    expected = linearizer.modes(point)
    got = linearizer.modes(point, reversed_states)
    assert [m.mode for m in got] == [m.mode for m in expected]
    np.testing.assert_allclose([m.frequency_hz for m in got], [m.frequency_hz for m in expected], rtol=1e-9)
    np.testing.assert_allclose([m.damping_ratio for m in got], [m.damping_ratio for m in expected], rtol=1e-9)
    with pytest.raises(DesignError, match="by name"):
        linearizer.modes(point, control.ss(s.A, s.B, s.C, s.D))


def test_mode_as_dict_has_the_summary_keys(linearizer):
    mode = linearizer.mode_of(linearizer.at(1.0, 1.0), "front axle")
    assert mode.as_dict() == {"omega_rad": 1.0, "mode": "front axle", "frequency_hz": mode.frequency_hz,
                              "damping_ratio": mode.damping_ratio, "energy_share": mode.energy_share}


@pytest.mark.parametrize("changes", [{}, {"end_centroid_angle_rad": 0.1}, {"gamma5": DEFAULT.gamma5 + 0.05}])
def test_lowest_design_angle_follows_the_end_of_lowering(changes):
    """The lowest design angle is the end state's span angle rounded down to 0.01 rad: 0.19 for the default
    bridge (end at 0.1925), and it moves with the end condition and with the geometry."""
    params = DEFAULT.replace(**changes)
    sim = Simulator(params, DEFAULT_VARIANT)
    end = state(end_state(sim.model, sim.start), "omega_rad")
    lowest = lowest_design_angle_rad(sim)
    assert lowest <= end < lowest + 0.01
    assert round(lowest, 2) == lowest
    assert design_path_rad(sim, 5)[0] == lowest and design_path_rad(sim, 5)[-1] == params.omega0_rad
    if not changes:
        assert lowest == 0.19
    else:
        assert lowest > 0.19 + 0.04  # both changes raise the end by ≥ 0.05 rad


def test_schedule_starts_at_the_lowest_design_angle():
    linearizer = Linearizer(DEFAULT.replace(end_centroid_angle_rad=0.1))
    angles = schedule_angles_rad(linearizer)
    assert angles[0] == lowest_design_angle_rad(linearizer.simulator) == pytest.approx(0.29)


def test_schedule_tops_out_a_fixed_margin_below_the_start():
    """1.4 rad on Table 1's bridge (ω0 = 1.5); another start angle moves the top with it."""
    assert schedule_angles_rad(Linearizer(DEFAULT))[-1] == 1.4
    assert schedule_angles_rad(Linearizer(DEFAULT.replace(omega0_rad=1.45)))[-1] == pytest.approx(1.35)


def test_bad_input_raises_toolkit_errors_that_name_the_parameter(linearizer):
    with pytest.raises(DesignError, match=r"omega_rad \[rad\], allowed \[0, pi\]") as info:
        linearizer.at(4.0, 1.0)
    assert isinstance(info.value, InputError) and isinstance(info.value, ValueError)
    with pytest.raises(DesignError, match=r"drum_speed_rad_s \[rad/s\]"):
        linearizer.at(1.0, -1.0)
    with pytest.raises(DesignError, match="span-cable"):
        linearizer.mode_of(linearizer.at(1.0, 1.0), "span-cable")
    with pytest.raises(DesignFailure, match="chassis heave") as info:
        linearizer.mode_of(linearizer.at(1.0, 1.0), "chassis heave")
    assert isinstance(info.value, RuntimeError)
