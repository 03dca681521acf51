"""Compiled code, one policy: a CasADi function runs as generated C where a C compiler is found (or its library is
in the disk cache, `dynamics.ccache`), else through CasADi's own evaluation, with the same inputs and output.

`function(f)` applies the policy; `NativeFunction` is the ctypes call of the generated C; `available()` says
which way this machine goes. The simulator's "auto" integrator and every controller's tick follow it. The
fallback is documented in docs/architecture.md: without a compiler nothing fails, a tick costs ~30 µs more.
"""
from __future__ import annotations

import ctypes
from functools import lru_cache
from typing import Callable

import casadi as ca
import numpy as np

from . import ccache
from .errors import SimulationError

__all__ = ["NativeFunction", "available", "function", "load_library"]

_CASADI_SIGNATURE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_void_p),
                                     ctypes.POINTER(ctypes.c_longlong), ctypes.POINTER(ctypes.c_double), ctypes.c_int)


def load_library(path) -> ctypes.CDLL:
    """Load a compiled library (SimulationError naming it if that fails).

    Parameters
    ----------
    path : str or Path
        The library.

    Returns
    -------
    ctypes.CDLL
        The loaded library.
    """
    try:
        return ctypes.CDLL(str(path))
    except OSError as exc:
        raise SimulationError(f"loading {path} failed: {exc}") from exc


class NativeFunction:
    """A small CasADi function (dense vector inputs, one dense output) compiled to C and called through ctypes:
    a few µs a call where CasADi's own call costs ~30 µs (a controller's tick calls it thousands of times).

    Parameters
    ----------
    function : casadi.Function
        The function; its name names the library in the cache.
    optimisation : str or None
        Its library's optimisation level (`ccache.OPTIMISATIONS`; None: `ccache.FLAGS`' own).

    Raises
    ------
    SimulationError
        If it cannot be compiled (no C compiler and not cached): use the CasADi function then.
    """

    def __init__(self, function, optimisation: str | None = None) -> None:
        name = function.name()
        lib = load_library(ccache.casadi_library(name, [function], optimisation))
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(lib, f"{name}_work")(*(ctypes.byref(v) for v in sizes))
        sz_arg, sz_res, sz_iw, sz_w = (max(int(v.value), 1) for v in sizes)  # the calls inside need scratch
        self._call = _CASADI_SIGNATURE(ctypes.cast(getattr(lib, name), ctypes.c_void_p).value)
        self._inputs = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self._output = np.zeros(function.nnz_out(0))
        self._arg = (ctypes.c_void_p * max(sz_arg, len(self._inputs)))(*(a.ctypes.data for a in self._inputs))
        self._res = (ctypes.c_void_p * max(sz_res, 1))(self._output.ctypes.data)
        self._iw = (ctypes.c_longlong * sz_iw)()
        self._w = (ctypes.c_double * sz_w)()
        self._library, self.name = lib, function.name()

    def __call__(self, *values) -> np.ndarray:
        """The output for the inputs (each a number or a vector of the input's size), a new array."""
        for buffer, value in zip(self._inputs, values):
            buffer[:] = value
        if self._call(self._arg, self._res, self._iw, self._w, 0) != 0:
            raise SimulationError(f"{self.name}: the compiled function failed")
        return self._output.copy()


class _Interpreted:
    """The same call through CasADi's evaluation: the fallback without a compiler."""

    def __init__(self, function: ca.Function) -> None:
        self._function, self.name = function, function.name()

    def __call__(self, *values) -> np.ndarray:
        return np.array(self._function(*values), dtype=float).ravel(order="F")


@lru_cache(maxsize=1)
def available() -> bool:
    """Whether generated C can be compiled here (a C compiler on PATH); a library already cached loads anyway."""
    return ccache.find_compiler() is not None


def function(f: ca.Function, compiled: bool | None = None,
             optimisation: str | None = None) -> Callable[..., np.ndarray]:
    """The function as a fast call with one flat output: the policy of this module.

    Parameters
    ----------
    f : casadi.Function
        Dense vector inputs and outputs (several outputs are stacked into one, in order); its name names the
        compiled library.
    compiled : bool or None
        None: generated C where it can be built or is cached, else CasADi's evaluation; True: generated C or
        SimulationError; False: CasADi's evaluation (the reference the C is tested against).
    optimisation : str or None
        The generated C's optimisation level (`ccache.OPTIMISATIONS`; None: `ccache.FLAGS`' own).

    Returns
    -------
    callable
        (*inputs) -> a new flat ndarray of the (stacked) outputs.
    """
    if f.n_out() != 1:
        args = f.sx_in()
        f = ca.Function(f"{f.name()}_flat", args, [ca.vertcat(*f(*args))])
    if compiled is False:
        return _Interpreted(f)
    try:
        return NativeFunction(f, optimisation)
    except SimulationError:
        if compiled:
            raise
        return _Interpreted(f)
