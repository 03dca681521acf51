"""numpydoc checks shared by the package tests: sections of a docstring, the parameters it documents, the
names of a signature, and the public functions, classes, methods and properties a package exports."""
import functools
import inspect
import re
from types import ModuleType
from typing import Iterator


def sections(doc: str) -> dict[str, list[str]]:
    """numpydoc sections: header -> its lines."""
    lines = doc.splitlines()
    found, current = {}, None
    for i, line in enumerate(lines):
        if i + 1 < len(lines) and line.strip() and re.fullmatch(r"-{3,}", lines[i + 1].strip()) \
                and len(lines[i + 1].strip()) == len(line.strip()):
            current = line.strip()
            found[current] = []
        elif current is not None and not re.fullmatch(r"-{3,}", line.strip()):
            found[current].append(line)
    return found


def documented(lines: list[str]) -> set[str]:
    """The names a Parameters section documents: ``name : type`` lines, ``a, b : type`` for several."""
    names = set()
    for line in lines:
        if m := re.match(r"(\*{0,2}\w+(?:\s*,\s*\*{0,2}\w+)*)\s*(:|$)", line):
            names.update(n.strip() for n in m.group(1).split(","))
    return names


def signature_names(obj) -> list[str]:
    """The parameters of a signature, ``*args`` and ``**kwargs`` with their stars, without self and cls."""
    names = []
    for p in inspect.signature(obj).parameters.values():
        if p.name in ("self", "cls"):
            continue
        names.append({p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "") + p.name)
    return names


def public_api(package: ModuleType, prefix: str = "", properties: bool = False
               ) -> Iterator[tuple[str, object, bool]]:
    """(qualified name, object, is a class) of every public function, class, method and property in
    ``package.__all__``; a submodule listed there is walked through its own ``__all__``. A class's members
    include those it inherits from classes of the same top-level package; a property is its getter, or with
    properties=True the property itself (`docstring_problems` then asks it only for a summary)."""
    for name in package.__all__:
        obj = getattr(package, name)
        qualname = prefix + name
        if inspect.ismodule(obj):
            yield from public_api(obj, f"{qualname}.", properties)
        elif inspect.isclass(obj):
            yield qualname, obj, True
            for attr, member in _members(obj):
                if isinstance(member, property):
                    yield f"{qualname}.{attr}", member if properties else member.fget, False
                elif isinstance(member, functools.cached_property):
                    yield f"{qualname}.{attr}", member if properties else member.func, False
                elif isinstance(member, (classmethod, staticmethod)):
                    yield f"{qualname}.{attr}", member.__func__, False
                elif _is_function(member):
                    yield f"{qualname}.{attr}", member, False
        elif _is_function(obj):
            yield qualname, obj, False


def _is_function(obj) -> bool:
    """A Python function, or a wrapper of one (functools.lru_cache, wraps)."""
    return inspect.isfunction(obj) or (callable(obj) and inspect.isfunction(inspect.unwrap(obj)))


def _members(cls: type) -> Iterator[tuple[str, object]]:
    """Public attributes defined by cls or by its bases of the same top-level package, nearest first."""
    top = cls.__module__.split(".")[0]
    seen = set()
    for klass in cls.__mro__:
        if klass.__module__.split(".")[0] != top:
            continue
        for attr, member in vars(klass).items():
            if not attr.startswith("_") and attr not in seen:
                seen.add(attr)
                yield attr, member


def docstring_problems(qualname: str, obj, is_class: bool) -> list[str]:
    """What a public name's docstring lacks: a one-line summary ending with '.', then a blank line; a
    Parameters section naming every parameter of the signature (a class: of its constructor; an error
    class needs none); a Returns section for a function whose return annotation is not None. A property
    (the property object, not its getter) needs only the summary."""
    is_property = isinstance(obj, (property, functools.cached_property))
    doc = inspect.getdoc(obj.fget if isinstance(obj, property) else obj.func if is_property else obj)
    if not doc:
        return [f"{qualname}: no docstring"]
    problems = []
    lines = doc.splitlines()
    if not (lines[0].strip() and lines[0].rstrip().endswith(".")):
        problems.append(f"{qualname}: one-line summary ending with '.'")
    if len(lines) > 1 and lines[1].strip():
        problems.append(f"{qualname}: blank line after summary")
    if is_class and issubclass(obj, BaseException):
        return problems  # an error's constructor is Exception's
    if is_property:
        return problems
    found = sections(doc)
    try:
        params = signature_names(obj)
    except ValueError:  # no signature (a builtin's)
        params = []
    if params:
        if "Parameters" not in found:
            problems.append(f"{qualname}: no Parameters section")
        else:
            missing = [p for p in params if p not in documented(found["Parameters"])]
            if missing:
                problems.append(f"{qualname}: parameters not documented: {missing}")
    if not is_class:
        returns = inspect.signature(obj).return_annotation
        if returns not in (None, "None") and not found.get("Returns") and not found.get("Yields"):
            problems.append(f"{qualname}: no Returns section")
    return problems

