"""The static start: solved, balanced where the model allows it, and matching the independent fsolve."""
import numpy as np
import pytest

from dynamics.equilibrium import start_state
from dynamics.model import LoweringModel
from dynamics.model import PAPER_VARIANT, ModelVariant, state
from dynamics.parameters import DEFAULT
from dynamics import paper_equations as printed


@pytest.mark.parametrize("unilateral", [False, True])
def test_consistent_start_is_a_static_equilibrium(unilateral):
    start = start_state(LoweringModel(ModelVariant("consistent", unilateral)), DEFAULT)
    weight_N = DEFAULT.m_b * DEFAULT.gravity_m_s2
    assert np.max(np.abs(start.static_residual[:3])) < 1e-9 * weight_N
    assert abs(start.static_residual[3]) < 1e-9 * weight_N * DEFAULT.l5
    assert 0.05 < start.prestretch_m < 0.08  # ≈ 156 kN / k_c


def test_paper_start_leaves_the_span_unbalanced():
    """Eq. (5)'s state-dependent static stretch: the chassis balances, the span row does not (≈5.6e5 N·m)."""
    start = start_state(LoweringModel(PAPER_VARIANT), DEFAULT)
    assert np.max(np.abs(start.static_residual[:3])) < 1e-9 * DEFAULT.m_b * DEFAULT.gravity_m_s2
    assert start.static_residual[3] == pytest.approx(-5.649e5, rel=1e-3)
    np.testing.assert_allclose(start.state[:3], printed.static_equilibrium(DEFAULT), rtol=1e-8, atol=1e-12)


def test_front_tyre_lifts_at_the_start():
    """Model notes: with Table 1 the front tyre is in tension at the start (q0 > 0), a lift-off."""
    model = LoweringModel(ModelVariant(unilateral=False))
    start = start_state(model, DEFAULT)
    y = model.output_expressions(start.state, 0.0, start.parameter_vector)
    assert state(start.state, "q_m") > 0 and float(y["front_tyre_force_N"]) < 0
