"""The NMPC's re-plan as a program that runs without Python: IPOPT on the re-plan's NLP, as CasADi-generated C.

`build_replan_program` writes the C of a `ShrinkingHorizonPlanner`'s IPOPT solver (CasADi's code generation of
its nlpsol: the NLP, its exact derivatives and IPOPT's options, iteration cap and wall-time budget included)
next to the driver controllers/native/replan_main.c and compiles them into one program linked to the IPOPT
library of the casadi package (the same IPOPT and MUMPS the Python path calls, so the same iterates). The
program reads one re-plan's NLP inputs from a file, solves and writes IPOPT's answer to another:

    <folder>/replan inputs.bin outputs.bin

`write_replan_inputs` stores exactly what the planner's solve gives IPOPT (the planner computes them:
`ShrinkingHorizonPlanner.inputs`), `read_replan_outputs` turns the program's answer into the `CollocationSolution`
the planner's solve returns. The file formats are described in replan_main.c. The solver is generated from the
planner's NLP with CasADi's SX blocks (compiled block derivatives are external functions, which cannot be
generated): the same NLP, the same IPOPT iterates to the last bit on the tested re-plans. A compiled program is kept in the cache of dynamics/ccache.py under a hash of its sources, flags,
compiler and the casadi package's folder (its IPOPT library is found there at run time), so it is compiled once
(~15 s) and found again by tests and later sessions.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from dynamics import ccache
from dynamics.errors import SimulationError
from ocp.collocation import CollocationSolution, Multipliers, NlpData

from .errors import DesignError
from .replan import ShrinkingHorizonPlanner

__all__ = ["PROGRAM_NAME", "NlpInputs", "build_replan_program", "read_replan_inputs", "read_replan_outputs",
           "run_replan_program", "write_replan_inputs"]

#: The program's file name in its folder.
PROGRAM_NAME = "replan"
#: The generated solver's file name (replan_main.c includes it).
_SOLVER_SOURCE = "replan_solver.c"
_DRIVER_SOURCE = "replan_main.c"
_CFLAGS = ("-O2", "-fno-math-errno")
_INPUTS_MAGIC, _OUTPUTS_MAGIC, _VERSION = b"TMM3MRPI", b"TMM3MRPO", 2
_STATUS_NAME_BYTES = 48
_WORD_BYTES = 8


@dataclass(frozen=True)
class NlpInputs:
    """One re-plan's NLP inputs: what the planner's solve gives IPOPT.

    Parameters
    ----------
    guess : ndarray
        The scaled variable vector IPOPT starts from (CasADi's x0).
    data : NlpData
        The NLP parameters and bounds.
    lam_x0, lam_g0 : ndarray or None
        The multipliers of a primal-dual warm start; None: a cold start.
    """

    guess: np.ndarray
    data: NlpData
    lam_x0: np.ndarray | None = None
    lam_g0: np.ndarray | None = None

    @property
    def warm(self) -> bool:
        """A primal-dual warm start (multipliers given)."""
        return self.lam_x0 is not None


def _casadi_folder() -> Path:
    """The casadi package's folder (its include/ and IPOPT library)."""
    import casadi

    return Path(casadi.__file__).resolve().parent


def _ipopt_parts(folder: Path) -> tuple[Path, Path]:
    """The folder of IPOPT's C header and of its library in the casadi package, or a SimulationError naming what
    is missing."""
    header = folder / "include" / "coin-or" / "IpStdCInterface.h"
    if not header.is_file():
        raise SimulationError(f"the re-plan program needs IPOPT's C header {header}, which the casadi package "
                              "does not ship here")
    libraries = sorted(folder.glob("libipopt.so*")) + sorted(folder.glob("libipopt*.dylib"))
    if not libraries:
        raise SimulationError(f"the re-plan program needs IPOPT's library (libipopt.so) in {folder}, which the "
                              "casadi package does not ship here")
    return folder / "include", folder


def _solver(planner: ShrinkingHorizonPlanner, warm: bool):
    """The IPOPT solver of the planner's re-plans (its mesh, iteration cap and budget) on a transcription whose
    blocks are CasADi's SX (the planner's own may call compiled derivatives, which cannot be generated)."""
    transcription = planner.design.transcription(planner.transcription.fractions, False)
    return transcription.solver_for(warm, planner.iteration_cap(warm), planner.budget_s, receding=True)


def build_replan_program(planner: ShrinkingHorizonPlanner, folder: str | os.PathLike,
                         warm: bool | None = None) -> Path:
    """The re-plan program of a planner: its IPOPT solver as generated C with the driver, compiled (or cached).

    Parameters
    ----------
    planner : ShrinkingHorizonPlanner
        The planner whose re-plans it solves: its NLP, mesh, iteration cap and budget.
    folder : str or PathLike
        Where the program and its two C sources are put (created if missing): a PLC engineer's copy, runnable
        while the casadi package's IPOPT library stays where it is.
    warm : bool or None
        For inputs with multipliers (a primal-dual warm start, IPOPT with `WARM_START_OPTIONS`) or without;
        None: the planner's kind (its warm_start). A program takes only its own kind of inputs.

    Returns
    -------
    Path
        The program's file, ``folder/replan``.

    Raises
    ------
    SimulationError
        If IPOPT's header or library is missing from the casadi package, no C compiler is found (and no program
        was built earlier for these sources) or the compile fails.
    DesignError
        If the planner's re-plans are not IPOPT's on the full-space NLP in one attempt (the program's).
    """
    import casadi as ca

    if (planner.formulation, planner.solver) != ("full-space", "ipopt"):
        raise DesignError(f"planner: the re-plan program is IPOPT on the full-space NLP, this planner solves the "
                          f"{planner.formulation} NLP by {planner.solver}: build it from ShrinkingHorizonPlanner("
                          "..., formulation='full-space', solver='ipopt')")
    if planner.first_iterations is not None:
        raise DesignError(f"planner: the re-plan program solves a re-plan in one attempt, this planner makes a first "
                          f"one of {planner.first_iterations} iterations: build it with first_iterations=None")
    include, library = _ipopt_parts(_casadi_folder())
    warm = planner.warm_start == "primal-dual" if warm is None else bool(warm)
    solver = _solver(planner, warm)
    gen = ca.CodeGenerator(_SOLVER_SOURCE, {"casadi_int": "long long int", "casadi_real": "double"})
    gen.add(solver)
    sources = {_SOLVER_SOURCE: gen.dump(),
               _DRIVER_SOURCE: (resources.files("controllers") / "native" / _DRIVER_SOURCE).read_text()}
    flags = [*_CFLAGS, f"-DREPLAN_FUNCTION={solver.name()}", f"-DREPLAN_WARM={int(warm)}", f"-I{include}", "-I."]
    libraries = [f"-L{library}", "-lipopt", f"-Wl,-rpath,{library}", "-lm"]
    program = _cached_program(sources, flags, libraries)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    for name, text in sources.items():
        (out / name).write_text(text)
    target = out / PROGRAM_NAME
    shutil.copy2(program, target)
    return target


def _cached_program(sources: dict[str, str], flags: list[str], libraries: list[str]) -> Path:
    """The program compiled from the sources (the driver last, which includes the solver), from the cache of
    dynamics/ccache.py or built into it (`ccache.cached_build`: the same rules as the libraries)."""

    def build(compiler, scratch: Path) -> Path:
        for name, text in sources.items():
            (scratch / name).write_text(text)
        cmd = [compiler.path, *flags, _DRIVER_SOURCE, "-o", PROGRAM_NAME, *libraries]
        result = subprocess.run(cmd, cwd=scratch, capture_output=True, text=True, check=False)
        if result.returncode != 0:
            raise SimulationError(f"compiling the re-plan program failed ({' '.join(cmd)}):\n{result.stderr[-2000:]}")
        return scratch / PROGRAM_NAME

    key = [*flags, *libraries, *(f"{n}\0{t}" for n, t in sources.items())]
    return ccache.cached_build("tmm3m_replan", key, ".program", build)


def write_replan_inputs(path: str | os.PathLike, planner: ShrinkingHorizonPlanner, start_s: float, x0: np.ndarray,
                        parameter_vector: np.ndarray, transmission_ratio: float, previous) -> NlpInputs:
    """Store one re-plan's NLP inputs for the program: exactly what ``planner.solve`` gives IPOPT.

    The planner computes them (`ShrinkingHorizonPlanner.inputs`: the problem, the guess, the multipliers), its
    transcription turns the problem into the NLP's parameters and bounds, as its solve does.

    Parameters
    ----------
    path : str or PathLike
        The inputs file to write (format: controllers/native/replan_main.c).
    planner : ShrinkingHorizonPlanner
        The planner.
    start_s : float
        When the plan takes over [s].
    x0 : ndarray
        The (predicted) state then.
    parameter_vector : ndarray
        The estimated bridge (`controllers.estimation.bridge_parameters`).
    transmission_ratio : float
        Its estimated ratio [-].
    previous : controllers.nmpc.Plan
        The plan being followed (the warm start).

    Returns
    -------
    NlpInputs
        The stored inputs (`read_replan_outputs` reads the answer against them).
    """
    replan = planner.inputs(start_s, x0, parameter_vector, transmission_ratio, previous)
    lam = replan.multipliers
    inputs = NlpInputs(np.asarray(replan.guess, dtype=float), planner.transcription.data(replan.problem),
                       None if lam is None else lam.lam_x, None if lam is None else lam.lam_g)
    data = inputs.data
    arrays = [inputs.guess, data.p, data.lbx, data.ubx, data.lbg, data.ubg]
    if inputs.warm:
        arrays += [inputs.lam_x0, inputs.lam_g0]
    header = np.array([_VERSION, data.lbx.size, data.lbg.size, data.p.size, int(inputs.warm)], dtype="<i8")
    Path(path).write_bytes(_INPUTS_MAGIC + header.tobytes() + np.concatenate(arrays).astype("<f8").tobytes())
    return inputs


def _words(raw: bytes, start: int, count: int, dtype: str, path) -> np.ndarray:
    """count little-endian 8-byte words of raw from byte start, or a SimulationError naming the short file."""
    end = start + count * _WORD_BYTES
    if len(raw) < end:
        raise SimulationError(f"{path}: shorter than its header's sizes say")
    return np.frombuffer(raw, dtype=dtype, count=count, offset=start).copy()


def read_replan_inputs(path: str | os.PathLike) -> NlpInputs:
    """A re-plan's inputs file read back (as `write_replan_inputs` wrote it).

    Parameters
    ----------
    path : str or PathLike
        The inputs file.

    Returns
    -------
    NlpInputs
        Its contents.

    Raises
    ------
    SimulationError
        If the file is missing, of another format or version, or of other length than its header says.
    """
    raw = _read(path)
    if raw[:8] != _INPUTS_MAGIC:
        raise SimulationError(f"{path}: not a re-plan inputs file (no TMM3MRPI header)")
    version, nx, ng, n_p, warm = _words(raw, 8, 5, "<i8", path)
    _check_version(version, path)
    sizes = [nx, n_p, nx, nx, ng, ng] + ([nx, ng] if warm else [])
    values = _words(raw, 48, int(sum(sizes)), "<f8", path)
    if len(raw) != 48 + values.size * _WORD_BYTES:
        raise SimulationError(f"{path}: longer than its header's sizes say")
    guess, p, lbx, ubx, lbg, ubg, *lam = np.split(values, np.cumsum(sizes)[:-1])
    return NlpInputs(guess, NlpData(p, lbx, ubx, lbg, ubg), *lam)


def run_replan_program(program: str | os.PathLike, inputs_path: str | os.PathLike,
                       outputs_path: str | os.PathLike, timeout_s: float = 120.0) -> str:
    """Run the program on an inputs file, as a PLC would: a subprocess, no Python in it.

    Parameters
    ----------
    program : str or PathLike
        The program (`build_replan_program`).
    inputs_path, outputs_path : str or PathLike
        Its inputs file and the outputs file it writes.
    timeout_s : float
        How long it may take [s].

    Returns
    -------
    str
        Its one-line report (IPOPT's status, iterations, solve time, final time).

    Raises
    ------
    SimulationError
        If it exits with an error (its message: bad inputs, an unwritable output, a failing solver).
    """
    run = subprocess.run([str(program), str(inputs_path), str(outputs_path)], capture_output=True, text=True,
                         timeout=timeout_s, check=False)
    if run.returncode != 0:
        raise SimulationError(f"the re-plan program exited with status {run.returncode}: {run.stderr.strip()}")
    return run.stdout.strip()


def read_replan_outputs(path: str | os.PathLike, planner: ShrinkingHorizonPlanner,
                        inputs: NlpInputs) -> CollocationSolution:
    """The program's answer as the `CollocationSolution` the planner's solve returns for the same inputs.

    Parameters
    ----------
    path : str or PathLike
        The outputs file (format: controllers/native/replan_main.c).
    planner : ShrinkingHorizonPlanner
        The planner (its mesh, sizes and path constraints).
    inputs : NlpInputs
        The inputs it was solved from (`write_replan_inputs`, `read_replan_inputs`): the scales and bounds.

    Returns
    -------
    CollocationSolution
        The plan; its solve time is the program's wall time of the solver call.

    Raises
    ------
    SimulationError
        If the file is missing, of another format or version, or not of these inputs' sizes.
    """
    transcription = planner.transcription
    data = inputs.data
    raw = _read(path)
    if raw[:8] != _OUTPUTS_MAGIC:
        raise SimulationError(f"{path}: not a re-plan outputs file (no TMM3MRPO header)")
    version, n_w, ng, n_p, _status, iterations, success = _words(raw, 8, 7, "<i8", path)
    _check_version(version, path)
    if (n_w, ng, n_p) != (data.lbx.size, data.lbg.size, data.p.size):
        raise SimulationError(f"{path}: sizes nx={n_w} ng={ng} np={n_p}, not its inputs' {data.lbx.size}, "
                              f"{data.lbg.size}, {data.p.size}")
    start = 64 + _STATUS_NAME_BYTES
    name = raw[64:start].split(b"\0", 1)[0].decode("ascii", "replace")
    solve_time_s = float(_words(raw, start, 1, "<f8", path)[0])
    sizes = [n_w, 1, ng, n_w, ng]
    w, f, g, lam_x, lam_g = np.split(_words(raw, start + _WORD_BYTES, int(sum(sizes)), "<f8", path),
                                     np.cumsum(sizes)[:-1])
    multipliers = Multipliers(lam_x, lam_g, np.full(n_p, np.nan))  # no lam_p: a re-plan computes none
    return transcription.solution(w, g, float(f[0]), multipliers, data, bool(success), name, int(iterations),
                                  solve_time_s, inputs.warm)


def _read(path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as error:
        raise SimulationError(f"{path}: cannot be read ({error.strerror})") from None


def _check_version(version, path) -> None:
    if version != _VERSION:
        raise SimulationError(f"{path}: format version {version}, not this toolkit's {_VERSION}")
