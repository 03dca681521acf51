"""Energy conservation: with every damper off and the drum held, T + Π stays constant."""
import casadi as ca
import numpy as np
import pytest

from dynamics.drive import SpeedTable
from dynamics.model import ModelVariant
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator, Tolerances

UNDAMPED = DEFAULT.replace(b_ft=0.0, b_fs=0.0, b_ro=0.0, b_c=0.0)


def _released(params, cable, t_s, rtol):
    """The span released 0.02 rad below its start with the chassis heaving, drum held."""
    sim = Simulator(params, ModelVariant(cable, unilateral=False), tolerances=Tolerances(rtol=rtol, atol=rtol * 1e-2))
    x0 = sim.start.state.copy()
    x0[3] -= 0.02
    x0[5] = 0.05
    trajectory = sim.run(SpeedTable.constant(0.0), t_max_s=t_s, initial_state=x0)
    energy = np.array(sim.model.energy_function()(trajectory.states.T, sim.start.parameter_vector)).ravel()
    en = sim.model.energies
    kinetic = ca.Function("T", [en.coords, en.rates, sim.model.p_sym], [en.kinetic])
    xs = trajectory.states.T
    kinetic_J = np.array(kinetic(np.vstack([xs[0:4], xs[8]]), np.vstack([xs[4:8], xs[9]]),
                                 sim.start.parameter_vector)).ravel()
    return trajectory, energy, kinetic_J


@pytest.mark.parametrize("cable", ["paper", "consistent"])
def test_energy_is_conserved_without_damping(cable):
    trajectory, energy, kinetic_J = _released(UNDAMPED, cable, 20.0, rtol=1e-11)
    assert trajectory.t_s[-1] == pytest.approx(20.0) and not trajectory.reached_end
    assert np.ptp(trajectory["omega_rad"]) > 0.01  # real motion, not a system at rest
    drift = np.max(np.abs(energy - energy[0]))
    assert drift / abs(energy[0]) < 1e-6
    # stricter: against the energy that sloshes between T and Π
    assert drift / kinetic_J.max() < 1e-6


def test_damping_dissipates():
    """The same release with Table 1 damping loses energy: the check above can tell the difference."""
    _, energy, kinetic_J = _released(DEFAULT, "consistent", 5.0, rtol=1e-10)
    assert energy[0] - energy[-1] > 0.1 * kinetic_J.max()
