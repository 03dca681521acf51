"""The analysis package as a library: it imports nothing of the project, documents every public name
(numpydoc), raises only its own errors and keeps no module-level mutable state."""
import ast
import inspect
import subprocess
import sys
from pathlib import Path

import pytest

import analysis
from analysis import errors

from ..docstrings import documented as _documented
from ..docstrings import public_api
from ..docstrings import sections as _sections
from ..docstrings import signature_names as _signature_names

PACKAGE = Path(analysis.__file__).parent
MODULES = sorted(p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__")
PROJECT = ("dynamics", "ocp", "controllers", "studies", "robustness", "bench", "tests")


def test_importing_analysis_loads_nothing_of_the_project():
    code = ("import sys, analysis\n"
            + "".join(f"import analysis.{m}\n" for m in MODULES)
            + f"print(sorted(m for m in sys.modules if m.split('.')[0] in {PROJECT!r}))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


def test_no_module_names_a_project_package_in_its_imports():
    for module in MODULES + ["__init__"]:
        for node in ast.walk(ast.parse((PACKAGE / f"{module}.py").read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            assert not [n for n in names if n.split(".")[0] in PROJECT], (module, names)


API = list(public_api(analysis))


def test_every_public_name_is_listed_and_importable():
    assert len(set(analysis.__all__)) == len(analysis.__all__)
    for module in MODULES:
        mod = __import__(f"analysis.{module}", fromlist=["__all__"])
        assert set(mod.__all__) <= set(analysis.__all__) | {"Task"}, module


@pytest.mark.parametrize("qualname, obj, is_class", API, ids=[a[0] for a in API])
def test_public_name_has_a_numpydoc_docstring(qualname, obj, is_class):
    doc = inspect.getdoc(obj)
    assert doc, f"{qualname}: no docstring"
    summary = doc.splitlines()[0]
    assert summary.strip() and summary.rstrip().endswith("."), f"{qualname}: one-line summary ending with '.'"
    assert len(doc.splitlines()) == 1 or not doc.splitlines()[1].strip(), f"{qualname}: blank line after summary"
    sections = _sections(doc)
    if is_class and issubclass(obj, Exception):
        return  # an error's constructor is Exception's
    params = _signature_names(obj)
    if params:
        assert "Parameters" in sections, f"{qualname}: no Parameters section"
        missing = set(params) - _documented(sections["Parameters"])
        assert not missing, f"{qualname}: parameters not documented: {sorted(missing)}"
    if not is_class:
        returns = inspect.signature(obj).return_annotation
        if returns not in (None, "None"):
            assert sections.get("Returns"), f"{qualname}: no Returns section"


def test_the_docstring_check_sees_a_missing_parameter():
    def f(a, b):
        """Summary.

        Parameters
        ----------
        a : int
            One.

        Returns
        -------
        int
            Sum.
        """
    assert set(_signature_names(f)) - _documented(_sections(inspect.getdoc(f))["Parameters"]) == {"b"}


ERRORS = {name for name, obj in vars(errors).items() if inspect.isclass(obj) and issubclass(obj, errors.AnalysisError)}


def test_every_raise_uses_the_package_errors():
    assert issubclass(errors.AnalysisError, ValueError)
    for module in MODULES:
        for node in ast.walk(ast.parse((PACKAGE / f"{module}.py").read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
                assert isinstance(exc, ast.Name) and exc.id in ERRORS, (module, node.lineno, ast.unparse(node.exc))


@pytest.mark.parametrize("module", MODULES)
def test_no_module_level_mutable_state(module):
    mod = __import__(f"analysis.{module}", fromlist=["__name__"])
    mutable = {name: type(value).__name__ for name, value in vars(mod).items()
               if not name.startswith("__") and isinstance(value, (list, dict, set, bytearray))}
    assert not mutable, f"analysis.{module}: module-level mutable values {mutable}"
