"""The package API: every public name is exported and documented numpydoc-style, parameters included."""
import inspect
import re

import controllers as ctl


def _section(doc: str, title: str) -> str | None:
    match = re.search(rf"^{title}\n-{{{len(title)}}}\n(.*?)(?=^\S[^\n]*\n-+\n|\Z)", doc, re.M | re.S)
    return match.group(1) if match else None


def _documented(doc: str) -> set[str]:
    section = _section(doc, "Parameters") or ""
    return {name.strip() for line in section.splitlines() if re.match(r"^\S", line)
            for name in line.split(":")[0].split(",")}


def _check(obj, where: str, signature_of, problems: list[str]) -> None:
    doc = inspect.getdoc(obj) or ""
    if not doc.strip():
        problems.append(f"{where}: no docstring")
        return
    lines = doc.splitlines()
    if not lines[0].rstrip().endswith(".") or (len(lines) > 1 and lines[1].strip()):
        problems.append(f"{where}: a one-line summary ending with '.', then a blank line")
    params = [p for p in inspect.signature(signature_of).parameters if p not in ("self", "cls")]
    missing = [p for p in params if p not in _documented(doc)]
    if missing:
        problems.append(f"{where}: parameters not documented: {missing}")
    returns = inspect.signature(signature_of).return_annotation
    gives = returns not in (None, "None", inspect.Signature.empty)
    if inspect.isfunction(obj) and gives and not _section(doc, "Returns"):
        problems.append(f"{where}: no Returns section")


def test_every_public_name_is_exported_and_documented():
    problems: list[str] = []
    for name in ctl.__all__:
        obj = getattr(ctl, name)  # an AttributeError here is a name in __all__ that is not exported
        if inspect.isclass(obj) and not issubclass(obj, Exception):
            _check(obj, name, obj, problems)
            for method_name, method in vars(obj).items():
                if inspect.isfunction(method) and not method_name.startswith("_"):
                    _check(method, f"{name}.{method_name}", method, problems)
        elif inspect.isfunction(obj):
            _check(obj, name, obj, problems)
    assert not problems, "\n".join(problems)
    assert len(set(ctl.__all__)) == len(ctl.__all__)
