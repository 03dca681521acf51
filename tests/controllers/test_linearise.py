"""Linear models against the nonlinear model, and the modal table against the model notes."""
import control
import numpy as np
import pytest

from controllers.linearise import OUTPUTS, Linearizer
from dynamics.drive import SpeedTable
from dynamics.parameters import DEFAULT


@pytest.fixture(scope="module")
def linearizer():
    return Linearizer(DEFAULT)


def test_small_drum_step_linear_matches_nonlinear(linearizer):
    """From rest at ω = 1.0, a 0.02 rad/s drum step (2 % of the 1400-rpm speed): tension and span angle agree within a few percent."""
    point = linearizer.at(1.0, 0.0)
    step = 0.02
    trajectory = linearizer.simulator.run(SpeedTable.constant(step), t_max_s=3.0, initial_state=point.state)
    t = trajectory.t_s
    linear = control.forced_response(point.system, t, np.full(t.size, step)).outputs
    tension_nl = trajectory.tension_N - trajectory.tension_N[0]
    tension_lin = linear[OUTPUTS.index("tension_N")] - linear[OUTPUTS.index("tension_N")][0]
    assert np.ptp(tension_nl) > 200.0  # a real response
    assert np.max(np.abs(tension_nl - tension_lin)) < 0.03 * np.max(np.abs(tension_lin))
    omega_nl = trajectory["omega_rad"] - point.state[3]
    omega_lin = linear[OUTPUTS.index("span_angle_rad")] - linear[OUTPUTS.index("span_angle_rad")][0]
    assert np.max(np.abs(omega_nl - omega_lin)) < 0.03 * np.max(np.abs(omega_lin))


def test_modal_table_matches_the_notes_for_axle_and_outrigger(linearizer):
    modes = {m["mode"]: m for m in linearizer.modes(linearizer.at(1.0, 1.0))}
    assert set(modes) == {"span/cable", "chassis pitch", "front axle", "rear outrigger"}
    assert 5.0 < modes["front axle"]["frequency_hz"] < 6.0 and 0.3 < modes["front axle"]["damping_ratio"] < 0.5
    assert 13.0 < modes["rear outrigger"]["frequency_hz"] < 17.0 and modes["rear outrigger"]["damping_ratio"] < 0.03


def test_span_cable_mode_stiffens_as_the_span_lowers(linearizer):
    """Near dead centre the cable barely holds the span (lever 0.45 m); lower down it is 4-7 Hz."""
    start = linearizer.mode_of(linearizer.at(1.5, 1.0), linearizer.at(1.5, 1.0).system.A, "span/cable")
    end = linearizer.mode_of(linearizer.at(0.3, 1.0), linearizer.at(0.3, 1.0).system.A, "span/cable")
    assert start["frequency_hz"] < 1.0 and 4.0 < end["frequency_hz"] < 7.0
