"""The project's API and layout: each package's __all__ is real and documented numpydoc-style (every
parameter of every public function, class, method), nothing outside the studies imports them, no file
edits sys.path, the packages import each other one way only, and the studies stay thin."""
import ast
import importlib
import inspect
from pathlib import Path

import pytest

from .docstrings import docstring_problems, public_api

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dynamics", "ocp", "controllers", "analysis", "robustness", "fmu")
PROJECT = PACKAGES + ("studies", "bench", "tests")
#: who may import whom (top-level packages): dynamics ← ocp ← controllers ← robustness ← studies; analysis
#: imports none of the project and only robustness and the studies use it; fmu packs dynamics and controllers
#: into FMUs for the studies.
ALLOWED = {
    "dynamics": set(),
    "analysis": set(),
    "ocp": {"dynamics"},
    "controllers": {"dynamics", "ocp"},
    "robustness": {"dynamics", "ocp", "controllers", "analysis"},
    "fmu": {"dynamics", "ocp", "controllers"},
    "studies": {"dynamics", "ocp", "controllers", "analysis", "robustness", "fmu"},
}
STUDY_MAX_LINES = 200


def _project_files(*tops: str) -> list[Path]:
    """The .py files under the given top-level folders of the project (all of it if none are given)."""
    roots = [ROOT / t for t in tops] if tops else [ROOT]
    files = []
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            parts = path.relative_to(ROOT).parts
            if not any(p.startswith(".") or p in ("build", "results") or p.endswith(".egg-info") for p in parts):
                files.append(path)
    return files


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(source: str, module: str, is_package: bool = False) -> set[str]:
    """Absolute names of the modules a source imports (relative imports resolved against ``module``,
    ``importlib.import_module("...")`` with a literal name included), wherever the import statement is."""
    names = set()
    package = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1] if node.level <= len(package) else []
                names.add(".".join(base + ([node.module] if node.module else [])))
            else:
                names.add(node.module)
        elif isinstance(node, ast.Call) and isinstance(node.func, (ast.Attribute, ast.Name)) \
                and getattr(node.func, "attr", getattr(node.func, "id", None)) in ("import_module", "__import__") \
                and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            names.add(node.args[0].value)
    return {n for n in names if n}


def _imports_of(path: Path) -> set[str]:
    return imported_modules(path.read_text(), _module_name(path), path.name == "__init__.py")


def sys_path_edits(source: str) -> list[int]:
    """Lines of a source that change the import path: sys.path assigned, indexed, or called a method on
    (insert, append, ...), ``from sys import path``, site.addsitedir."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module == "sys" and any(a.name == "path" for a in node.names):
            lines.append(node.lineno)
        elif isinstance(node, ast.Attribute) and node.attr == "addsitedir":
            lines.append(node.lineno)
        elif isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign, ast.Call, ast.Delete)):
            targets = (node.targets if isinstance(node, (ast.Assign, ast.Delete))
                       else [node.func] if isinstance(node, ast.Call) else [node.target])
            for target in targets:
                while isinstance(target, (ast.Attribute, ast.Subscript)):
                    if _is_sys_path(target):
                        lines.append(node.lineno)
                        break
                    target = target.value
    return sorted(set(lines))


def _is_sys_path(node: ast.AST) -> bool:
    return isinstance(node, ast.Attribute) and node.attr == "path" and isinstance(node.value, ast.Name) \
        and node.value.id == "sys"


def package_graph(files: list[Path]) -> dict[str, set[str]]:
    """Top-level package -> the other top-level project packages its modules import."""
    graph: dict[str, set[str]] = {}
    for path in files:
        top = path.relative_to(ROOT).parts[0]
        targets = {name.split(".")[0] for name in _imports_of(path)}
        graph.setdefault(top, set()).update(t for t in targets if t in PROJECT and t != top)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of the graph as a path [a, b, ..., a], or None."""
    state: dict[str, str] = {}

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return path[path.index(nxt):] + [nxt] if nxt in path else path + [nxt]
            if nxt not in state and (cycle := visit(nxt, path + [nxt])):
                return cycle
        state[node] = "done"
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start, [start])):
            return cycle
    return None


# --- (a) __all__ ---
@pytest.mark.parametrize("package", PACKAGES)
def test_all_names_exist_without_duplicates(package):
    module = importlib.import_module(package)
    assert len(set(module.__all__)) == len(module.__all__), \
        f"{package}.__all__ duplicates: {sorted({n for n in module.__all__ if module.__all__.count(n) > 1})}"
    missing = [name for name in module.__all__ if not hasattr(module, name)]
    assert not missing, f"{package}.__all__ names that {package} does not define: {missing}"


def test_robustness_exports_its_modules_public_names():
    import robustness
    for name in ("cases", "local", "monte_carlo", "optimum", "ranges"):
        module = importlib.import_module(f"robustness.{name}")
        if name in robustness.__all__:
            assert inspect.ismodule(getattr(robustness, name)), f"robustness.{name} is not the submodule"
            continue
        missing = sorted(set(module.__all__) - set(robustness.__all__))
        assert not missing, f"robustness.{name} names not exported by robustness: {missing}"
    assert inspect.ismodule(robustness.optimum), "robustness.optimum must stay the submodule"


# --- (b) docstrings ---
@pytest.mark.parametrize("package", PACKAGES)
def test_public_api_has_numpydoc_docstrings(package):
    api = list(public_api(importlib.import_module(package), properties=True))
    assert api, f"{package}: no public functions or classes"
    problems = [problem for qualname, obj, is_class in api for problem in docstring_problems(qualname, obj, is_class)]
    assert not problems, f"{package}: {len(problems)} docstring problems:\n" + "\n".join(problems)


def test_the_docstring_check_sees_what_is_missing():
    def f(a, b, *args, **kwargs) -> int:
        """Summary.

        Parameters
        ----------
        a, args : int
            One.
        **kwargs
            More.
        """

    class C:
        """Summary without a full stop"""

        def __init__(self, x):
            self.x = x

        @property
        def y(self) -> int:
            """Only a summary: enough for a property."""
            return 1

    assert docstring_problems("f", f, False) == ["f: parameters not documented: ['b', '*args']",
                                                 "f: no Returns section"]
    assert docstring_problems("C", C, True) == ["C: one-line summary ending with '.'", "C: no Parameters section"]
    assert docstring_problems("C.y", C.y, False) == []
    assert docstring_problems("C.y", C.y.fget, False) == ["C.y: no Returns section"]  # a getter is a function


# --- (c) nothing but the studies (and their tests) imports the studies ---
def test_only_studies_import_studies():
    offenders = []
    for path in _project_files(*(p for p in PROJECT if p != "studies")):
        if path.relative_to(ROOT).parts[:2] == ("tests", "studies"):
            continue
        bad = sorted(n for n in _imports_of(path) if n.split(".")[0] == "studies")
        if bad:
            offenders.append(f"{path.relative_to(ROOT)}: {bad}")
    assert not offenders, "modules outside studies/ that import studies:\n" + "\n".join(offenders)


def test_the_import_check_sees_every_form():
    source = ("import studies.common\nfrom studies import plotting\ndef f():\n    from studies.reports import x\n"
              "importlib.import_module('studies.min_time')\nfrom . import sibling\nfrom ..up import y\n")
    assert imported_modules(source, "tests.analysis.mod") == {
        "studies.common", "studies", "studies.reports", "studies.min_time", "tests.analysis", "tests.up"}
    assert imported_modules("from .errors import E\n", "ocp", is_package=True) == {"ocp.errors"}


# --- (d) no sys.path edits ---
def test_no_file_edits_sys_path():
    offenders = [f"{path.relative_to(ROOT)}:{line}" for path in _project_files()
                 for line in sys_path_edits(path.read_text())]
    assert not offenders, "sys.path edits (install the project instead):\n" + "\n".join(offenders)


def test_the_sys_path_check_sees_every_form():
    source = ("import sys, site\nsys.path.insert(0, 'x')\nsys.path.append('y')\nsys.path[:0] = ['z']\n"
              "sys.path = []\nsys.path += ['w']\nfrom sys import path\nsite.addsitedir('v')\n"
              "print(sys.path)\nn = len(sys.path)\n")
    assert sys_path_edits(source) == [2, 3, 4, 5, 6, 7, 8]


# --- (e) the packages import each other one way ---
def test_packages_import_each_other_one_way():
    graph = package_graph(_project_files(*ALLOWED))
    assert find_cycle(graph) is None, f"import cycle between packages: {' -> '.join(find_cycle(graph))}"
    wrong = {package: sorted(graph.get(package, set()) - allowed) for package, allowed in ALLOWED.items()}
    wrong = {p: w for p, w in wrong.items() if w}
    assert not wrong, ("imports against the layering dynamics <- ocp <- controllers <- robustness <- studies "
                       f"(analysis imports none of the project): {wrong}")


def test_the_layering_check_sees_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


# --- (f) the studies are thin ---
def test_study_files_are_short():
    long = {str(path.relative_to(ROOT)): n for path in sorted((ROOT / "studies").glob("*.py"))
            + sorted((ROOT / "studies" / "reports").glob("*.py"))
            if (n := len(path.read_text().splitlines())) > STUDY_MAX_LINES}
    assert not long, f"study files over {STUDY_MAX_LINES} lines (move logic into a package): {long}"


#: Inside controllers: the closed loop's parts import downwards only (the runner knows no controller, the safety
#: layer no controller, estimator or runner, the instruments nothing of the loop).
CLOSED_LOOP_LAYERS = {
    "instruments": {"errors"},
    "faults": {"errors"},
    "redundancy": {"errors", "instruments"},
    "safety": {"errors", "faults", "instruments", "redundancy"},
    "loop": {"actuators", "errors", "faults", "instruments", "safety"},
    "plc": {"angle_schedule", "damping", "safety"},
}


def test_the_closed_loops_parts_import_downwards_only():
    import ast

    root = Path(__file__).resolve().parents[1] / "controllers"
    wrong = {}
    for module, allowed in CLOSED_LOOP_LAYERS.items():
        tree = ast.parse((root / f"{module}.py").read_text())
        used = {node.module.split(".")[0] for node in ast.walk(tree)
                if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module}
        if used - allowed:
            wrong[module] = sorted(used - allowed)
    assert not wrong, wrong
