"""A small builder of FMI 2.0 co-simulation FMUs: a modelDescription.xml and a C table from a list of variables,
compiled with the system C compiler (`dynamics.ccache`) and zipped with its sources.

An FMU is a `Spec`: its variables (`Variable`: name, type, causality, variability, unit, start, range,
description), its C sources (compiled) and the files they include. `build` writes the zip: modelDescription.xml,
sources/ (everything needed to compile it again: the C files, the headers, the generated variable table) and
binaries/linux64/<model identifier>.so. The generated header `<model identifier>_variables.h` gives the C shell
(native/fmi2_shell.c) each variable's value reference, start value, range, role and the message that names it.
"""
from __future__ import annotations

import hashlib
import math
import re
import shutil
import uuid
import zipfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from xml.sax.saxutils import quoteattr

from dynamics import ccache

__all__ = ["CAUSALITIES", "TYPES", "Spec", "Variable", "build", "fmi2_headers", "model_description",
           "native_source", "variable_header"]

TYPES: tuple[str, ...] = ("Real", "Integer", "Boolean")
CAUSALITIES: tuple[str, ...] = ("parameter", "calculatedParameter", "input", "output", "local")
#: The role letter the C shell reads: what may be set, and when.
_ROLES = {("parameter", "fixed"): "p", ("parameter", "tunable"): "t", ("input", "continuous"): "i",
          ("input", "discrete"): "i", ("calculatedParameter", "fixed"): "c", ("output", "continuous"): "o",
          ("output", "discrete"): "o", ("local", "continuous"): "l", ("local", "discrete"): "l"}
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?")  # an array's entries: name[1], name[2], ...
_FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


@dataclass(frozen=True)
class Variable:
    """One FMI 2.0 scalar variable.

    Parameters
    ----------
    name : str
        Its name: a C identifier, or one with an index for an array's entry (name[1]; the C table names it
        VR_name_1).
    type : {"Real", "Integer", "Boolean"}
        Its base type.
    causality : {"parameter", "calculatedParameter", "input", "output", "local"}
        FMI's causality.
    variability : {"fixed", "tunable", "continuous", "discrete"}
        FMI's variability.
    description : str
        What it is, with its source.
    unit : str or None
        Its unit (None: dimensionless, or not a Real).
    start : float or None
        The start value of a parameter or an input (None for what the FMU calculates).
    low, high : float
        The allowed range (an infinite bound: none); a value outside is refused with a message naming it.
    low_open : bool
        The range excludes low.
    infinite : bool
        ±inf is a value it may take (a limit that is not there), within the range.
    """

    name: str
    type: str
    causality: str
    variability: str
    description: str
    unit: str | None = None
    start: float | None = None
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    infinite: bool = False

    def __post_init__(self) -> None:
        if not _NAME.fullmatch(self.name):
            raise ValueError(f"name: a C identifier, or one with an index as name[1], got {self.name!r}")
        if self.type not in TYPES:
            raise ValueError(f"{self.name}: type one of {TYPES}, got {self.type!r}")
        if (self.causality, self.variability) not in _ROLES:
            raise ValueError(f"{self.name}: causality {self.causality!r} with variability {self.variability!r} "
                             f"is not one of {sorted(_ROLES)}")
        settable = self.causality in ("parameter", "input")
        if settable != (self.start is not None):
            raise ValueError(f"{self.name}: a parameter or an input has a start value, nothing else has")

    @property
    def c_name(self) -> str:
        """The name in C (the generated header's VR_<c_name>): name[3] is name_3."""
        return self.name.replace("[", "_").replace("]", "")

    @property
    def role(self) -> str:
        """The C shell's role letter: p fixed parameter, t tunable, i input, c calculated, o output, l local."""
        return _ROLES[(self.causality, self.variability)]

    @property
    def allowed(self) -> str:
        """'name [unit], allowed (low, high]': what a refused value's message says (as `dynamics.validated`)."""
        left = "(" if self.low_open or (math.isinf(self.low) and not self.infinite) else "["
        right = ")" if math.isinf(self.high) and not self.infinite else "]"
        unit = self.unit or "-"
        return f"{self.name} [{unit}], allowed {left}{self.low}, {self.high}{right}"


@dataclass(frozen=True)
class Spec:
    """What an FMU is made of.

    Parameters
    ----------
    model_identifier : str
        The FMU's model identifier (its binary's and its C files' stem).
    description : str
        One line on what it is.
    variables : tuple of Variable
        Its variables, in the order of modelDescription.xml.
    sources : dict of str to str
        C files compiled into its binary, name to text.
    headers : dict of str to str
        Files the sources include (the FMI 2.0 headers are added), name to text.
    defines : dict of str to (int or float or str)
        Extra constants of the generated header (`#define NAME value`): work-array sizes, tolerances, the names of
        generated functions.
    step_size_s : float
        The default experiment's communication step [s].
    stop_time_s : float
        The default experiment's stop time [s].
    start_time_s : float
        The default experiment's start time [s].
    variable_step : bool
        Any communication step is taken (canHandleVariableCommunicationStepSize); False for an FMU that steps
        at one fixed step only, as a PLC at its tick.
    interpolates_inputs : bool
        The Real inputs' first derivatives are used over a step (canInterpolateInputs); False for an FMU that
        samples its inputs at the communication point.
    """

    model_identifier: str
    description: str
    variables: tuple[Variable, ...]
    sources: dict[str, str]
    headers: dict[str, str] = field(default_factory=dict)
    defines: dict[str, int | float | str] = field(default_factory=dict)
    step_size_s: float = 0.01
    stop_time_s: float = 100.0
    start_time_s: float = 0.0
    variable_step: bool = True
    interpolates_inputs: bool = True

    def __post_init__(self) -> None:
        names = [v.name for v in self.variables]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"variables: names given twice: {repeated}")
        # structured naming: name[k] is an entry of the array name, which an importer builds (a Modelica array)
        both = sorted({n.split("[")[0] for n in names if "[" in n} & set(names))
        if both:
            raise ValueError(f"variables: names both a scalar and an array (name and name[k]): {both}")

    def of_type(self, type_: str) -> list[Variable]:
        """The variables of one base type, in order: their index is their value reference.

        Parameters
        ----------
        type_ : str
            "Real", "Integer" or "Boolean".

        Returns
        -------
        list of Variable
            The variables.
        """
        return [v for v in self.variables if v.type == type_]


def native_source(name: str) -> str:
    """The text of a file of fmu/native/ (the C shell, the FMUs' C, the FMI 2.0 headers).

    Parameters
    ----------
    name : str
        The file's name.

    Returns
    -------
    str
        Its text.
    """
    return (resources.files("fmu") / "native" / name).read_text()


def fmi2_headers() -> dict[str, str]:
    """The FMI 2.0 headers (fmu/native/: the Modelica Association's, 2-clause BSD), name to text.

    Returns
    -------
    dict of str to str
        The three headers.
    """
    return {name: native_source(name) for name in _FMI2_HEADERS}


def _number(value: float, type_: str) -> str:
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Integer":
        return str(int(value))
    if math.isinf(value):
        return "INF" if value > 0 else "-INF"  # xs:double's spelling
    return repr(float(value))


def model_description(spec: Spec, guid: str) -> str:
    """The modelDescription.xml of an FMU (FMI 2.0, co-simulation).

    Parameters
    ----------
    spec : Spec
        The FMU.
    guid : str
        Its GUID (the C code checks it at instantiation).

    Returns
    -------
    str
        The XML text.
    """
    units = sorted({v.unit for v in spec.variables if v.unit})
    flag = {True: "true", False: "false"}
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<fmiModelDescription fmiVersion="2.0" modelName="{spec.model_identifier}" guid="{guid}"',
             f'  description={quoteattr(spec.description)} generationTool="tmm3m-lowering fmu.builder"',
             '  variableNamingConvention="structured" numberOfEventIndicators="0">',
             f'  <CoSimulation modelIdentifier="{spec.model_identifier}"'
             f' canHandleVariableCommunicationStepSize="{flag[spec.variable_step]}"',
             f'    canInterpolateInputs="{flag[spec.interpolates_inputs]}" maxOutputDerivativeOrder="0"'
             ' canGetAndSetFMUstate="true"',
             '    canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true">',
             '    <SourceFiles>', *(f'      <File name="{name}"/>' for name in spec.sources), '    </SourceFiles>',
             '  </CoSimulation>', '  <UnitDefinitions>', *(f'    <Unit name={quoteattr(u)}/>' for u in units),
             '  </UnitDefinitions>',
             f'  <DefaultExperiment startTime="{spec.start_time_s!r}" stopTime="{spec.stop_time_s!r}"'
             f' stepSize="{spec.step_size_s!r}"/>',
             '  <ModelVariables>']
    reference = {}
    for type_ in TYPES:
        reference.update({v.name: i for i, v in enumerate(spec.of_type(type_))})
    for index, v in enumerate(spec.variables, start=1):
        initial = {"p": "exact", "t": "exact", "c": "calculated", "o": "calculated", "l": "calculated"}.get(v.role)
        attributes = [f'name="{v.name}"', f'valueReference="{reference[v.name]}"', f'causality="{v.causality}"',
                      f'variability="{v.variability}"'] + ([f'initial="{initial}"'] if initial else [])
        typed = []
        if v.unit and v.type == "Real":
            typed.append(f"unit={quoteattr(v.unit)}")
        if v.start is not None:
            typed.append(f'start="{_number(v.start, v.type)}"')
        if v.type != "Boolean":
            typed += [f'{key}="{_number(bound, v.type)}"' for key, bound in (("min", v.low), ("max", v.high))
                      if math.isfinite(bound)]
        lines += [f'    <!-- {index} --><ScalarVariable {" ".join(attributes)}',
                  f'      description={quoteattr(v.description)}>', f'      <{v.type} {" ".join(typed)}/>',
                  '    </ScalarVariable>']
    outputs = [i for i, v in enumerate(spec.variables, start=1) if v.causality == "output"]
    initial = [i for i, v in enumerate(spec.variables, start=1) if v.role in ("o", "c")]
    lines += ['  </ModelVariables>', '  <ModelStructure>', '    <Outputs>',
              *(f'      <Unknown index="{i}"/>' for i in outputs), '    </Outputs>', '    <InitialUnknowns>',
              *(f'      <Unknown index="{i}"/>' for i in initial), '    </InitialUnknowns>', '  </ModelStructure>',
              '</fmiModelDescription>', '']
    return "\n".join(lines)


def _c_number(value: float) -> str:
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return repr(float(value))


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def variable_header(spec: Spec, guid: str) -> str:
    """The generated C header of an FMU's variables, which the C shell (native/fmi2_shell.c) reads.

    Per base type: N_<TYPE>, VR_<name> (the value reference), <TYPE>_START, _LOW, _HIGH, _LOW_OPEN, _INFINITE (±inf
    allowed), _ROLE (what may be set when) and _ALLOWED (the message naming the variable, its unit and range);
    MODEL_IDENTIFIER, MODEL_GUID and the spec's extra defines.

    Parameters
    ----------
    spec : Spec
        The FMU.
    guid : str
        Its GUID.

    Returns
    -------
    str
        The header's text.
    """
    out = [f"/* {spec.model_identifier}_variables.h: generated by fmu.builder from the FMU's variables. */",
           "#include <math.h>", f"#define MODEL_IDENTIFIER {_c_string(spec.model_identifier)}",
           f"#define MODEL_GUID {_c_string(guid)}",
           *(f"#define {name} {value!r}" if isinstance(value, float) else f"#define {name} {value}"
             for name, value in spec.defines.items())]
    for type_ in TYPES:
        group = spec.of_type(type_)
        upper = type_.upper()
        out.append(f"#define N_{upper} {len(group)}")
        out += [f"#define VR_{v.c_name} {i}" for i, v in enumerate(group)]
        if not group:
            continue
        rows = {"START": ("double", [_c_number(v.start or 0.0) for v in group]),
                "LOW": ("double", [_c_number(v.low) for v in group]),
                "HIGH": ("double", [_c_number(v.high) for v in group]),
                "LOW_OPEN": ("char", [str(int(v.low_open)) for v in group]),
                "INFINITE": ("char", [str(int(v.infinite)) for v in group]),
                "ROLE": ("char", [f"'{v.role}'" for v in group]),
                "ALLOWED": ("char *const", [_c_string(v.allowed) for v in group])}
        for key, (c_type, values) in rows.items():
            out.append(f"static const {c_type} {upper}_{key}[N_{upper}] = {{{', '.join(values)}}};")
    return "\n".join(out) + "\n"


def _guid(spec: Spec) -> str:
    """A GUID from everything the FMU is made of: the same files give the same GUID."""
    digest = hashlib.sha256(model_description(spec, "").encode())
    for name, text in {**spec.sources, **spec.headers}.items():
        digest.update(f"\0{name}\0{text}".encode())
    return "{" + str(uuid.UUID(digest.hexdigest()[:32])) + "}"


def build(spec: Spec, out: Path) -> Path:
    """Compile an FMU with the system C compiler and write it as <out>/<model identifier>.fmu.

    Parameters
    ----------
    spec : Spec
        The FMU.
    out : Path
        The folder written to (created if missing).

    Returns
    -------
    Path
        The .fmu file.

    Raises
    ------
    dynamics.errors.SimulationError
        If no C compiler is found (and the binary is not in the compile cache) or the compile fails.
    """
    guid = _guid(spec)
    headers = {**fmi2_headers(), **spec.headers, f"{spec.model_identifier}_variables.h": variable_header(spec, guid)}
    binary = ccache.library(spec.model_identifier, spec.sources, headers)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{spec.model_identifier}.fmu"
    scratch = out / f".{spec.model_identifier}.fmu.part"
    with zipfile.ZipFile(scratch, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", model_description(spec, guid))
        for name, text in {**headers, **spec.sources}.items():
            z.writestr(f"sources/{name}", text)
        z.write(binary, f"binaries/linux64/{spec.model_identifier}.so")
    shutil.move(scratch, target)
    return target
