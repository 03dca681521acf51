"""The compiled DOP853 integrator (dynamics/native/dop853.c) and the model functions it calls, through ctypes.

`driver()` loads the driver library; `compiled_model(variant)` the CasADi-generated right-hand side and
outputs of a model variant, `compiled_events(variant, events)` the values of events that are not affine
in the state. Each is compiled once into the disk cache (`dynamics.ccache`) and loaded once per process.
`integrate` runs one call of the driver over numpy arrays.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Callable

import casadi as ca
import numpy as np

from . import ccache, codegen
from .compiled import load_library as _load
from .errors import SimulationError
from .model import N_STATE, ModelVariant, model_for
from .parameters import SITE_FIELDS

MAX_STEPS = 1_000_000  # step attempts allowed in one call of the driver
_c_double_p = ctypes.POINTER(ctypes.c_double)
_c_int_p = ctypes.POINTER(ctypes.c_longlong)


class _Function(ctypes.Structure):
    _fields_ = [("eval", ctypes.c_void_p), ("iw", _c_int_p), ("w", _c_double_p)]


class _Model(ctypes.Structure):
    _fields_ = [("rhs", _Function), ("outputs", _Function), ("events", _Function), ("n_state", ctypes.c_int),
                ("n_outputs", ctypes.c_int), ("p", _c_double_p)]


class _Rows(ctypes.Structure):
    _fields_ = [("capacity", ctypes.c_long), ("written", ctypes.c_long), ("t", ctypes.c_void_p),
                ("u", ctypes.c_void_p), ("x", ctypes.c_void_p), ("y", ctypes.c_void_p)]


class Stepper(ctypes.Structure):
    """The step-size controller's state (the C struct `stepper`): what a continued run carries over.

    Fields: h (the next step size to try [s]; 0 at a run's start: the driver's choice), h_previous and
    err_previous (the last accepted step's size and error norm), after_rejection.
    """

    _fields_ = [("h", ctypes.c_double), ("h_previous", ctypes.c_double), ("err_previous", ctypes.c_double),
                ("after_rejection", ctypes.c_int)]


class _Options(ctypes.Structure):
    _fields_ = [("rtol", ctypes.c_double), ("atol", ctypes.c_double), ("start", Stepper),
                ("max_steps", ctypes.c_long)]


class Result(ctypes.Structure):
    """What one call of the driver did (the C struct `result`).

    Fields: n_written (rows), event (index of the event that ended the call, -1: none), t_end (the time
    reached), next (the `Stepper` to continue with), steps, rejected (steps), rhs_evaluations.
    """

    _fields_ = [("n_written", ctypes.c_long), ("event", ctypes.c_int), ("t_end", ctypes.c_double),
                ("next", Stepper), ("steps", ctypes.c_long), ("rejected", ctypes.c_long),
                ("rhs_evaluations", ctypes.c_long)]


ROWS_FULL = 5  # the driver's status when the rows given are full (the run continues with another call)
_FAILURES = {1: f"more than {MAX_STEPS} steps", 2: "the step size fell below round-off",
             3: "the model's right-hand side or outputs are not finite", 4: "bad arguments (a bug)"}


@dataclass(frozen=True)
class CompiledFunction:
    """A CasADi-generated C function in a loaded library: its address and work-array sizes.

    Parameters
    ----------
    library : ctypes.CDLL
        The loaded library (kept alive with the function).
    address : int
        The function's address.
    sz_iw, sz_w : int
        Sizes of its integer and real work arrays.
    """

    library: ctypes.CDLL
    address: int
    sz_iw: int
    sz_w: int


def _function(lib: ctypes.CDLL, name: str, n_in: int) -> CompiledFunction:
    sizes = [ctypes.c_longlong() for _ in range(4)]
    getattr(lib, f"{name}_work")(*(ctypes.byref(s) for s in sizes))
    sz_arg, sz_res, sz_iw, sz_w = (int(s.value) for s in sizes)
    if sz_arg > n_in or sz_res > 1:
        raise SimulationError(f"{name}: unexpected CasADi signature ({sz_arg} inputs, {sz_res} outputs)")
    return CompiledFunction(lib, ctypes.cast(getattr(lib, name), ctypes.c_void_p).value, sz_iw, sz_w)


@lru_cache(maxsize=1)
def driver() -> ctypes.CDLL:
    """The DOP853 driver, compiled (or found in the cache) and loaded once per process.

    Returns
    -------
    ctypes.CDLL
        The library, its `tmm3m_dop853` function's signature declared.

    Raises
    ------
    SimulationError
        If it is not cached and cannot be compiled.
    """
    source = (resources.files("dynamics") / "native" / "dop853.c").read_text()
    lib = _load(ccache.library("tmm3m_dop853", {"dop853.c": source}))
    lib.tmm3m_dop853.restype = ctypes.c_int
    lib.tmm3m_dop853.argtypes = [ctypes.POINTER(_Model), ctypes.POINTER(_Options), ctypes.c_double,
                                 ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long,
                                 ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int,
                                 ctypes.POINTER(_Rows), ctypes.c_void_p, ctypes.POINTER(Result)]
    return lib


_CASADI_EVAL = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_void_p),
                                _c_int_p, _c_double_p, ctypes.c_int)


@dataclass(frozen=True)
class CompiledModel:
    """A model variant's right-hand side (x, u, P) -> xdot and outputs (x, u, P) -> y as compiled C.

    P is the extended parameter vector [p; e]: the parameters p, then their parameter-only subexpressions
    e = parametric(p), which the model functions read instead of computing them at every call
    (`dynamics.codegen.hoist_parametric`); `extend` builds it.

    Parameters
    ----------
    rhs : CompiledFunction
        The right-hand side.
    outputs : CompiledFunction
        The outputs, `LoweringModel.output_names` in order.
    n_outputs : int
        Number of outputs.
    parametric : CompiledFunction or None
        p -> e; None: the functions take p itself.
    n_parametric : int
        Entries of e.
    """

    rhs: CompiledFunction
    outputs: CompiledFunction
    n_outputs: int
    parametric: CompiledFunction | None = None
    n_parametric: int = 0

    def extend(self, p: np.ndarray) -> np.ndarray:
        """The extended parameter vector the model functions take.

        Parameters
        ----------
        p : ndarray
            The parameter vector (`StartState.parameter_vector`).

        Returns
        -------
        ndarray
            [p; parametric(p)], a new array.
        """
        extended = np.empty(p.size + self.n_parametric)
        extended[:p.size] = p
        self.update(extended, p.size)
        return extended

    def update(self, extended: np.ndarray, n_p: int) -> None:
        """Recompute the parametric part of an extended parameter vector in place, from its first n_p entries.

        Parameters
        ----------
        extended : ndarray
            [p; e] (float64, contiguous); e is overwritten.
        n_p : int
            Entries of p.
        """
        self.updater(extended, n_p)()

    def updater(self, extended: np.ndarray, n_p: int) -> Callable[[], None]:
        """`update` of one extended parameter vector as a call without arguments, its work arrays its own (a
        wind that changes every interval recomputes e without building the call again).

        Parameters
        ----------
        extended : ndarray
            [p; e] (float64, contiguous), kept by reference.
        n_p : int
            Entries of p.

        Returns
        -------
        callable
            () -> None, recomputing e in place.
        """
        if self.parametric is None:
            return lambda: None
        f = self.parametric
        arg = (ctypes.c_void_p * 1)(extended.ctypes.data)
        res = (ctypes.c_void_p * 1)(extended.ctypes.data + n_p * extended.itemsize)
        iw, w = np.empty(max(f.sz_iw, 1), dtype=np.int64), np.empty(max(f.sz_w, 1))
        call, iw_p, w_p = _CASADI_EVAL(f.address), iw.ctypes.data_as(_c_int_p), w.ctypes.data_as(_c_double_p)

        def update() -> None:
            if call(arg, res, iw_p, w_p, 0) != 0:
                raise SimulationError("the model's parametric subexpressions could not be evaluated")

        update.keep = (extended, iw, w)  # the pointers' arrays live as long as the call
        return update


def _prefix(variant: ModelVariant) -> str:
    return f"tmm3m_{variant.cable}_{'unilateral' if variant.unilateral else 'bilateral'}"


@lru_cache(maxsize=8)
def compiled_model(variant: ModelVariant, paper_site: bool = False) -> CompiledModel:
    """The variant's right-hand side and outputs in C, compiled (or found in the cache) and loaded once.

    Parameters
    ----------
    variant : ModelVariant
        The model variant.
    paper_site : bool
        Specialise on the paper's level, rigid, windless site: the `SITE_FIELDS` entries of p are taken as 0
        (their terms fold away: the same numbers, a fifth fewer operations); the functions still take all of p.

    Returns
    -------
    CompiledModel
        The loaded functions.

    Raises
    ------
    SimulationError
        If the library is not cached and cannot be compiled.
    """
    prefix = _prefix(variant) + ("_paper_site" if paper_site else "")
    rhs, outputs, parametric = model_functions(variant, paper_site)
    lib = _load(ccache.casadi_library(prefix, [rhs, outputs, parametric]))
    return CompiledModel(_function(lib, rhs.name(), 3), _function(lib, outputs.name(), 3), outputs.size1_out(0),
                         _function(lib, parametric.name(), 1), parametric.size1_out(0))


def model_functions(variant: ModelVariant, paper_site: bool = False) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The CasADi functions `compiled_model` compiles: the right-hand side, the outputs and the parametric part.

    Parameters
    ----------
    variant : ModelVariant
        The model variant.
    paper_site : bool
        Specialise on the paper's level, rigid, windless site (`compiled_model`).

    Returns
    -------
    tuple of casadi.Function
        rhs (x, u, P) -> xdot, outputs (x, u, P) -> y (`LoweringModel.output_names`) and parametric p -> e, P being
        the extended parameter vector [p; e] (`CompiledModel.extend`).
    """
    m = model_for(variant)
    prefix = _prefix(variant) + ("_paper_site" if paper_site else "")
    xdot, y = m.xdot_expr, m.outputs(m.x_sym, m.u_sym, m.p_sym)
    if paper_site:
        site = ca.vertcat(*(getattr(m.parameters, name) for name in SITE_FIELDS))
        xdot, y = ca.substitute([xdot, y], [site], [ca.DM.zeros(len(SITE_FIELDS))])
    # the sines and cosines of angle sums in those of the two angles; ca.cse merges the repeated
    # subexpressions; what depends on p only is computed once per parameter set (bench/README.md)
    xdot, y = codegen.expand_angle_sums([ca.cse(xdot), ca.cse(y)], m.x_sym, m.p_sym, (m.u_sym,))
    hoisted = codegen.hoist_parametric([ca.cse(xdot), ca.cse(y)], m.p_sym)
    xdot, y = hoisted.expressions
    rhs = ca.Function(f"{prefix}_rhs", [m.x_sym, m.u_sym, hoisted.extended], [ca.cse(xdot)])
    outputs = ca.Function(f"{prefix}_outputs", [m.x_sym, m.u_sym, hoisted.extended], [ca.cse(y)])
    parametric = ca.Function(f"{prefix}_parametric", [m.p_sym], [hoisted.parametric])
    return rhs, outputs, parametric


@lru_cache(maxsize=16)
def compiled_events(variant: ModelVariant, events: tuple) -> CompiledFunction:
    """The values of terminal events that are not affine in the state, (x, p) -> g, as compiled C.

    Parameters
    ----------
    variant : ModelVariant
        The model variant.
    events : tuple of Event
        The events (`dynamics.Event`: their `value(model)` is an expression in `x_sym` and `p_sym`).

    Returns
    -------
    CompiledFunction
        One entry of g per event, in order; compiled (or found in the cache) and loaded once.

    Raises
    ------
    SimulationError
        If the library is not cached and cannot be compiled.
    """
    m = model_for(variant)
    stem = f"{_prefix(variant)}_events"
    f = ca.Function(stem, [m.x_sym, m.p_sym], [ca.cse(ca.vertcat(*(e.value(m) for e in events)))])
    lib = _load(ccache.casadi_library(stem, [f]))
    return _function(lib, stem, 2)


def _work(f: CompiledFunction | None) -> tuple[_Function, list]:
    """The driver's view of a function with its own work arrays (one set per Integrator: thread-safe)."""
    if f is None:
        return _Function(None, None, None), []
    iw = np.empty(max(f.sz_iw, 1), dtype=np.int64)
    w = np.empty(max(f.sz_w, 1))
    return _Function(f.address, iw.ctypes.data_as(_c_int_p), w.ctypes.data_as(_c_double_p)), [iw, w]


class Rows:
    """A block of output rows the driver appends to: times, drum accelerations, states and outputs.

    Parameters
    ----------
    capacity : int
        Rows (at least 2).
    n_outputs : int
        Outputs per row.
    """

    def __init__(self, capacity: int, n_outputs: int) -> None:
        capacity = max(int(capacity), 2)
        self.t_s, self.u = np.empty(capacity), np.empty(capacity)
        self.states, self.outputs = np.empty((capacity, N_STATE)), np.empty((n_outputs, capacity))
        self.c = _Rows(capacity, 0, self.t_s.ctypes.data, self.u.ctypes.data, self.states.ctypes.data,
                       self.outputs.ctypes.data)

    @property
    def written(self) -> int:
        """Rows written so far."""
        return int(self.c.written)

    @property
    def free(self) -> int:
        """Rows still free."""
        return int(self.c.capacity - self.c.written)


class Integrator:
    """The driver bound to one compiled model, parameter vector, tolerances and events.

    Parameters
    ----------
    model : CompiledModel
        The variant's compiled functions.
    p : ndarray
        The parameter vector (`StartState.parameter_vector`).
    rtol, atol : float
        Error tolerances [-] and [SI units of the states].
    affine : tuple of ndarray
        (c, g0): rows c_i and offsets g0_i of the affine events g_i = g0_i + c_i.x.
    general : CompiledFunction or None
        The values of the other events, after the affine ones.
    n_general : int
        How many events `general` computes.
    """

    def __init__(self, model: CompiledModel, p: np.ndarray, rtol: float, atol: float,
                 affine: tuple[np.ndarray, np.ndarray], general: CompiledFunction | None, n_general: int) -> None:
        self._p = model.extend(np.ascontiguousarray(p, dtype=float))  # its own copy: set_parameter changes it
        self._update = model.updater(self._p, np.size(p))
        rhs, keep_rhs = _work(model.rhs)
        outputs, keep_outputs = _work(model.outputs)
        events, keep_events = _work(general)
        self._keep = keep_rhs + keep_outputs + keep_events
        self._model = _Model(rhs, outputs, events, N_STATE, model.n_outputs, self._p.ctypes.data_as(_c_double_p))
        self._options = _Options(rtol, atol, Stepper(), MAX_STEPS)
        self._c = np.ascontiguousarray(affine[0], dtype=float).reshape(-1, N_STATE)
        self._g0 = np.ascontiguousarray(affine[1], dtype=float).ravel()
        self._n_general = n_general
        self.n_outputs = model.n_outputs
        self.x_end = np.empty(N_STATE)
        self._run = driver().tmm3m_dop853

    def set_parameter(self, index: int, value: float) -> None:
        """Change one entry of the parameter vector the driver reads (between calls: a time-varying wind).

        Parameters
        ----------
        index : int
            The entry (`PARAMETER_NAMES` order).
        value : float
            Its new value, in the parameter's unit.
        """
        self._p[index] = value
        self._update()

    def integrate(self, t0: float, x0: np.ndarray, piece_end: np.ndarray, piece_u: np.ndarray, t_out: np.ndarray,
                  rows: Rows, stepper: Stepper | None = None) -> Result:
        """One call of the driver: from (t0, x0) over the pieces, appending rows at the output times.

        Parameters
        ----------
        t0 : float
            Start time [s].
        x0 : ndarray
            Start state (float64, contiguous).
        piece_end, piece_u : ndarray
            End time [s] and drum acceleration [rad/s²] of each piece (float64, contiguous).
        t_out : ndarray
            Output times [s], increasing, from t0 (float64, contiguous).
        rows : Rows
            The block the rows are appended to.
        stepper : Stepper or None
            The controller's state to start with: a continued run's previous `Result.next`; None: a new run.

        Returns
        -------
        Result
            Rows written, the event that ended the call and the time reached (the state there: `x_end`);
            `full` when the rows ran out first (continue from there with another block).

        Raises
        ------
        SimulationError
            If the integration failed.
        """
        self._options.start = Stepper() if stepper is None else stepper
        result = Result()
        status = self._run(ctypes.byref(self._model), ctypes.byref(self._options), t0, x0.ctypes.data,
                           piece_end.size, piece_end.ctypes.data, piece_u.ctypes.data, t_out.size, t_out.ctypes.data,
                           self._g0.size, self._c.ctypes.data, self._g0.ctypes.data, self._n_general,
                           ctypes.byref(rows.c), self.x_end.ctypes.data, ctypes.byref(result))
        if status not in (0, ROWS_FULL):
            raise SimulationError(f"the integrator failed: DOP853 stopped at t = {result.t_end:.6g} s, "
                                  f"{_FAILURES.get(status, f'status {status}')}")
        result.full = status == ROWS_FULL
        return result


@dataclass
class Path:
    """The rows a run wrote: times, states, drum accelerations and outputs, and the event that ended it.

    Parameters
    ----------
    t_s : ndarray
        Times [s], (n,).
    states : ndarray
        States, (n, 10).
    drum_acceleration_rad_s2 : ndarray
        The drum acceleration of each row [rad/s²], (n,).
    outputs : ndarray
        Outputs, (n_outputs, n).
    event : int
        Index of the event that ended the run; -1: none.
    """

    t_s: np.ndarray
    states: np.ndarray
    drum_acceleration_rad_s2: np.ndarray
    outputs: np.ndarray
    event: int

    @classmethod
    def of(cls, blocks: list[Rows], event: int) -> "Path":
        """The rows written to blocks (views of a single block's arrays, no copy).

        Parameters
        ----------
        blocks : list of Rows
            The blocks, in order.
        event : int
            The event that ended the run (-1: none).

        Returns
        -------
        Path
            The joined rows.
        """
        parts = [(b.t_s[:b.written], b.states[:b.written], b.u[:b.written], b.outputs[:, :b.written])
                 for b in blocks]
        if len(parts) == 1:
            return cls(*parts[0], event)
        t, x, u, y = zip(*parts)
        return cls(np.concatenate(t), np.vstack(x), np.concatenate(u), np.hstack(y), event)


#: Rows of the first block of a table run: 163 s on the default 0.01 s grid, longer than a lowering; a
#: longer run goes on in a second block. The trajectory's arrays are views of the blocks, so a block is
#: not much larger than the run (the grid to the 400 s default horizon has 40001 rows).
FIRST_BLOCK_ROWS = 16384


@lru_cache(maxsize=32)
def _output_grid(edges: bytes, dt: float) -> np.ndarray:
    ends = np.frombuffer(edges)
    lengths = np.diff(ends)
    n_full = np.floor(lengths / dt + 1e-9).astype(np.int64)
    counts = n_full + (lengths - n_full * dt > 1e-9)
    piece = np.repeat(np.arange(lengths.size), counts)
    k = np.arange(piece.size) - np.repeat(np.cumsum(counts) - counts, counts) + 1
    t = np.r_[ends[0], np.minimum(ends[:-1][piece] + k * dt, ends[1:][piece])]
    t.flags.writeable = False
    return t


def output_grid(edges: np.ndarray, dt: float) -> np.ndarray:
    """The output times of pieces [edges[j], edges[j+1]]: the simulator's grid.

    Each piece has the times ta + k·dt (k ≥ 1) up to its end, and its end itself when that is more than
    1e-9 s past the last (the grid `Simulator` writes with CVODES too, up to round-off); edges[0] first.

    Parameters
    ----------
    edges : ndarray
        Piece boundaries [s], increasing.
    dt : float
        Output spacing [s].

    Returns
    -------
    ndarray
        The times [s] (read-only: cached per edges and dt).
    """
    return _output_grid(np.ascontiguousarray(edges, dtype=float).tobytes(), float(dt))


def follow_table(integrator: Integrator, x0: np.ndarray, edges: np.ndarray, piece_u: np.ndarray,
                 dt: float) -> Path:
    """Integrate over pieces of constant drum acceleration: one call of the driver (two for a long run).

    Parameters
    ----------
    integrator : Integrator
        The bound driver.
    x0 : ndarray
        The state at edges[0].
    edges : ndarray
        Piece boundaries [s], increasing (the first is the start time, the last the horizon).
    piece_u : ndarray
        The drum acceleration on each piece [rad/s²], len(edges) - 1.
    dt : float
        Output spacing [s].

    Returns
    -------
    Path
        The rows up to the horizon or the first event.
    """
    t_out = output_grid(edges, dt)
    ends = np.ascontiguousarray(edges[1:], dtype=float)
    piece_u = np.ascontiguousarray(piece_u, dtype=float)
    t, x, stepper, done = float(edges[0]), np.ascontiguousarray(x0, dtype=float), None, 0
    blocks = [Rows(min(t_out.size + 1, FIRST_BLOCK_ROWS), integrator.n_outputs)]
    while True:  # a run longer than the block goes on, exactly as in one call, in the next one
        result = integrator.integrate(t, x, ends, piece_u, t_out[done:], blocks[-1], stepper)
        if not result.full:
            return Path.of(blocks, result.event)
        done += result.n_written
        t, x, stepper = result.t_end, integrator.x_end.copy(), result.next
        blocks.append(Rows(t_out.size - done + 1, integrator.n_outputs))


_COINCIDENT_S = 1e-12  # relative: a wind sample this close to a table edge is on it


def follow_table_in_wind(integrator: Integrator, x0: np.ndarray, edges: np.ndarray, piece_u: np.ndarray,
                         wind_t_s: np.ndarray, wind_m_s: np.ndarray, wind_index: int, dt: float) -> Path:
    """Integrate a table in a wind that changes: one driver call per interval of the wind series, the wind entry
    of p held at the interval's mean (of the series, linear between its samples), the controller's state carried.

    Parameters
    ----------
    integrator : Integrator
        The bound driver (of the general model: the wind is not folded away).
    x0 : ndarray
        The state at edges[0].
    edges : ndarray
        The table's piece boundaries [s] up to the horizon.
    piece_u : ndarray
        The drum acceleration [rad/s²] on each table piece.
    wind_t_s, wind_m_s : ndarray
        The wind series' sample times [s] and speeds [m/s] (held after its last sample).
    wind_index : int
        The wind's entry of the parameter vector.
    dt : float
        Output spacing [s].

    Returns
    -------
    Path
        The rows up to the horizon or the first event.
    """
    inner = wind_t_s[(wind_t_s > edges[0]) & (wind_t_s < edges[-1])]
    # a wind sample a rounding error away from a table edge is taken on the edge: no sliver of a piece
    nearest = edges[np.clip(np.searchsorted(edges, inner), 1, edges.size - 1) - np.array([[1], [0]])]
    closest = nearest[np.argmin(np.abs(nearest - inner), axis=0), np.arange(inner.size)]
    inner = np.where(np.abs(closest - inner) <= _COINCIDENT_S * np.maximum(1.0, np.abs(inner)), closest, inner)
    bounds = np.union1d(edges[[0, -1]], inner)  # the wind's intervals
    cuts = np.union1d(edges, inner)  # pieces of constant drum acceleration and wind
    cut_u = np.ascontiguousarray(piece_u[np.clip(np.searchsorted(edges, cuts[:-1], side="right") - 1, 0,
                                                 piece_u.size - 1)])
    grid = output_grid(cuts, dt)
    ends = np.ascontiguousarray(cuts[1:])
    # interval k: the pieces first_piece[k]:first_piece[k + 1] (the bounds are among the cuts), the output times
    # first_out[k]:first_out[k + 1] (those after its start, the first interval's from its start), its mean wind
    first_piece = np.searchsorted(cuts[:-1], bounds)
    first_out = np.searchsorted(grid, bounds, side="right")
    first_out[0] = 0
    winds = np.interp(bounds, wind_t_s, wind_m_s)
    mean_wind = 0.5 * (winds[:-1] + winds[1:])
    blocks = [Rows(FIRST_BLOCK_ROWS, integrator.n_outputs)]
    x, stepper = np.ascontiguousarray(x0, dtype=float), None
    for k, a in enumerate(bounds[:-1]):
        integrator.set_parameter(wind_index, float(mean_wind[k]))
        pieces, t_out = slice(first_piece[k], first_piece[k + 1]), grid[first_out[k]:first_out[k + 1]]
        if blocks[-1].free < t_out.size:
            blocks.append(Rows(max(FIRST_BLOCK_ROWS, t_out.size), integrator.n_outputs))
        result = integrator.integrate(float(a), x, ends[pieces], cut_u[pieces], t_out, blocks[-1], stepper)
        if result.event >= 0:
            return Path.of(blocks, result.event)
        x, stepper = integrator.x_end.copy(), result.next
    return Path.of(blocks, -1)


def follow_law(integrator: Integrator, x0: np.ndarray, law, sample_time_s: float, t_max_s: float,
               dt: float, wind: tuple[np.ndarray, np.ndarray, int] | None = None, finished=None) -> Path:
    """Integrate a sampled feedback law: one call of the driver per sample, the controller's state carried over;
    in a changing wind, its entry of p held over each sample at the series' exact mean over the sample.

    Parameters
    ----------
    integrator : Integrator
        The bound driver.
    x0 : ndarray
        The state at t = 0.
    law : callable
        (t [s], state) -> drum acceleration [rad/s²], held over one sample.
    sample_time_s : float
        The law's sample time [s].
    t_max_s : float
        The horizon [s].
    dt : float
        Output spacing [s].
    wind : tuple or None
        (sample times [s], speeds [m/s], the wind's entry of p) of a wind series (linear between its samples,
        held after the last); None: p's own wind.
    finished : callable or None
        (t [s], state) at the end of each sample -> whether the run ends there (`FeedbackLaw.finished`); None: it
        runs to the horizon.

    Returns
    -------
    Path
        The rows up to the horizon, the first event or the sample the run finished at.
    """
    if wind is not None:  # the series' integral, for its mean over each sample
        wind_t, wind_v, wind_index = wind
        knots = np.concatenate([wind_t, [max(t_max_s, float(wind_t[-1])) + 1.0]])
        values = np.concatenate([wind_v, wind_v[-1:]])
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * np.diff(knots))])
    blocks = [Rows(_LAW_BLOCK_ROWS, integrator.n_outputs)]
    x, t, stepper = np.ascontiguousarray(x0, dtype=float), 0.0, None
    end, u = np.empty(1), np.empty(1)  # the sample's piece, filled in place (a call per sample: keep it lean)
    offsets = output_grid(np.array([0.0, sample_time_s]), dt)  # a whole sample's grid, from its start
    while t < t_max_s - 1e-12:
        t_next = min(t + sample_time_s, t_max_s)
        u[0] = law(t, x.copy())
        end[0] = t_next
        if wind is not None:
            integrator.set_parameter(wind_index, float(np.interp(t_next, knots, integral)
                                                       - np.interp(t, knots, integral)) / (t_next - t))
        t_out = t + offsets if t_next == t + sample_time_s else output_grid(np.array([t, t_next]), dt)
        if t > 0.0:  # the sample's start is the previous one's last row
            t_out = t_out[1:]
        if blocks[-1].free < t_out.size + 1:
            blocks.append(Rows(max(_LAW_BLOCK_ROWS, t_out.size + 1), integrator.n_outputs))
        result = integrator.integrate(t, x, end, u, t_out, blocks[-1], stepper)
        if result.event >= 0:
            return Path.of(blocks, result.event)
        x, t, stepper = integrator.x_end.copy(), t_next, result.next
        if finished is not None and finished(t, x):
            break
    return Path.of(blocks, -1)


_LAW_BLOCK_ROWS = 4096  # rows per block of a feedback run (its length is not known beforehand)
