"""fmu.builder's refusals: a Spec whose names an importer would read as one variable."""
import pytest

from fmu.builder import Spec, Variable


def _real(name, causality="parameter"):
    return Variable(name, "Real", causality, "fixed", "a test variable", "m", 1.0)


def test_a_name_that_is_both_a_scalar_and_an_array_is_refused():
    Spec("a", "a spec", (_real("x_m"), _real("table_x_m[1]"), _real("table_x_m[2]")), {})
    with pytest.raises(ValueError, match=r"both a scalar and an array \(name and name\[k\]\): \['x_m'\]"):
        Spec("a", "a spec", (_real("x_m"), _real("x_m[1]")), {})
    with pytest.raises(ValueError, match="names given twice"):
        Spec("a", "a spec", (_real("x_m"), _real("x_m")), {})
