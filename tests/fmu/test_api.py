"""The fmu package's public API is documented numpydoc-style, as the other packages' (tests/test_api.py)."""
import fmu
import fmu.bridge
import fmu.builder
import fmu.cosim
import fmu.plc

from ..docstrings import docstring_problems, public_api


def test_the_public_api_has_numpydoc_docstrings():
    problems = [problem for module in (fmu, fmu.bridge, fmu.builder, fmu.cosim, fmu.plc)
                for qualname, obj, is_class in public_api(module, properties=True)
                for problem in docstring_problems(qualname, obj, is_class)]
    assert not problems, "\n".join(problems)
