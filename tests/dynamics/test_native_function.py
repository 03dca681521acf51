"""A small CasADi function compiled and called through ctypes gives CasADi's own numbers."""
import casadi as ca
import numpy as np
import pytest

from dynamics.ccache import find_compiler
from dynamics.compiled import NativeFunction


@pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")
def test_the_compiled_call_equals_casadis():
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    f = ca.Function("test_native_sines", [x, p], [ca.vertcat(ca.sin(x[0] * p[0]) + x[1] ** 2, ca.sqrt(x[2]) * p[1])])
    native = NativeFunction(f)
    rng = np.random.default_rng(0)
    for _ in range(20):
        xv, pv = rng.uniform(0.1, 2.0, 3), rng.uniform(-1.0, 1.0, 2)
        out = native(xv, pv)
        np.testing.assert_allclose(out, np.array(f(xv, pv)).ravel(), rtol=1e-15, atol=0)
    first = native(xv, pv)
    first[:] = 0.0  # a new array each call: the caller may keep it
    assert np.all(native(xv, pv) != 0.0)
