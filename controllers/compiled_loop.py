"""The closed loop ticked in C (controllers/native/closed_loop.c): the same run as `ClosedLoop.run`'s Python ticks,
bit for bit, ~10x faster: DOP853 over each 5 ms sample (one step, 13 evaluations of the model) is then ~80 % of
the time (bench/closed_loop.py).

Everything of a tick runs in C: the plant's true signals, the instruments (sample clocks, noise, quantisation,
faults, delay queues), the readings, the estimator's step (optional: the EKF of `controllers.nmpc.FilterInTheLoop`),
the controller's law (`controllers.plc.AngleScheduleController`'s, or `controllers.nmpc.NmpcController`'s tracking
law), the safety layer and its log, the drive and DOP853 over the sample (dynamics/native/dop853.c, compiled into
the same library). The generated functions are the very
libraries the Python runner calls (`dynamics.compiled`), the instruments' noise is the same numbers (pre-drawn from
the same seeded generators: the instruments sample on clocks that do not depend on the state), so the run, the
tick record and the log are the Python runner's.

`CompiledLoop` runs a `ClosedLoop` in segments: `begin` (the pre-start window, in C, and the interlock's decision),
`advance` (the lowering's ticks up to a time; the state stays in its structures, so Python may act between two
segments), `finish` (the `LoopResult`); `run` does the three. The NMPC acts between segments: its rules (takeover,
drop, handover, whether a re-plan is due) run in Python at each tick they act at, before the tick, on the safety
latches and mode the last tick left (a tick that sets a latch or leaves the nominal mode ends a segment); its
re-plan after the tick, on the estimate after the tick's update; between, C ticks its tracking law (a generated
function (t, readings, memory, config) -> (command, done, memory') in the law's slot) with its plan's values at each
tick as the law's config rows (`NmpcController`'s `begin_tick`, `replan`, `acts_at`, `law_config`: the Python
runner's step is the same four), or once its fallback has taken over, the fallback's law with its one config, the
command then turned into rpm with the design's ratio. The run stops at the
horizon (a refused start: the sway window), or once settled, at the tick the Python runner's `SettledEnd` ends it
(`finished`). `CompiledRunner` is it as a `ClosedLoop`'s runner, by `dynamics.compiled`'s policy (`AutomationDrive`
and `NmpcDrive` set it: C by default where it can run).
"""
from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import casadi as ca
import numpy as np

from dynamics import ccache, compiled, dop853
from dynamics.compiled import NativeFunction, load_library
from dynamics.drive import RPM_TO_RAD_S
from dynamics.errors import SimulationError, ValidationError
from dynamics.model import N_STATE, PARAMETER_NAMES, STATE_INDEX, STATE_NAMES
from dynamics.simulate import Trajectory
from dynamics.streams import noise_normals
from dynamics.wind import WindSeries
from ocp.evaluation import _AT_REST, SWAY_WINDOW_S, ScheduleRun

from .actuators import BRAKE_ENGAGE_RAD_S
from .errors import check_flag
from .estimation import ESTIMATED, INSTRUMENTS
from .faults import FaultEvent
from .instruments import signal_function
from .loop import ClosedLoop, LoopResult, Prestart, log_wind
from .plc import AngleScheduleController
from .safety import (
    _FLAGS,
    _INDEX,
    INTERLOCK_RULES,
    MODE_EVENTS,
    PRESTART_INSTRUMENTS,
    READING_INSTRUMENTS,
    STOP_EVENTS,
    SUPERVISED,
    SafetyLayer,
    safety_function,
    supervisor_function,
)

__all__ = ["CompiledLoop", "CompiledRunner", "unsupported"]

_MAX_ARGS, _MAX_FAULTS, _QUEUE, _MAX_INSTRUMENTS, _MAX_MEASURED = 32, 8, 64, 16, 16  # as closed_loop.c
_MAX_STATE = 32  # as dop853.c
_MAX_LATCHES = 4  # as closed_loop.c
#: The safety layer's latches after which a run may settle (SafetyLayer.landed, tripped).
_END_LATCHES = ("landed", "tripped")
#: The safety layer's memory entries whose rise ends an NMPC's segment, for its rules to read: its end latches and
#: its mode (a degraded one's code is ≥ 1, never back to nominal's 0: the fallback's handover).
_LATCHES = _END_LATCHES + ("mode",)
_FAULT_CODES = {"freeze": 0, "stuck": 0, "dropout": 1, "spike": 2, "lost_counts": 3}
_FAILURES = {1: f"more than {dop853.MAX_STEPS} steps in a sample", 2: "the step size fell below round-off",
             3: "the model's right-hand side or outputs are not finite", 4: "bad arguments (a bug)",
             5: "the rows are full (a bug)", 6: "a generated function failed", 7: "the pre-drawn noise ran out (a bug)",
             8: "an instrument's delay queue overflowed", 9: "the records are full (a bug)"}
_LOG = [(sensor, fault) for sensor, fault in SUPERVISED] + [(instrument, f"interlock: {rule}")
                                                             for rule, instrument in INTERLOCK_RULES] + list(MODE_EVENTS) + list(STOP_EVENTS)
_c_double_p = ctypes.POINTER(ctypes.c_double)


class _Part(ctypes.Structure):
    """A generated function as the C code calls it (dop853.c `function`)."""

    _fields_ = [("eval", ctypes.c_void_p), ("iw", ctypes.POINTER(ctypes.c_longlong)), ("w", _c_double_p)]


class _Model(ctypes.Structure):
    _fields_ = [("rhs", _Part), ("outputs", _Part), ("events", _Part), ("n_state", ctypes.c_int),
                ("n_outputs", ctypes.c_int), ("p", _c_double_p)]


class _Options(ctypes.Structure):
    _fields_ = [("rtol", ctypes.c_double), ("atol", ctypes.c_double), ("start", dop853.Stepper),
                ("max_steps", ctypes.c_long)]


class _Instrument(ctypes.Structure):
    _fields_ = [("sample_time_s", ctypes.c_double), ("noise_std", ctypes.c_double), ("resolution", ctypes.c_double),
                ("delay_s", ctypes.c_double), ("n_faults", ctypes.c_int), ("kind", ctypes.c_int * _MAX_FAULTS),
                ("start_s", ctypes.c_double * _MAX_FAULTS), ("magnitude", ctypes.c_double * _MAX_FAULTS),
                ("next_sample_s", ctypes.c_double), ("head", ctypes.c_int), ("size", ctypes.c_int),
                ("queue_t", ctypes.c_double * _QUEUE), ("queue_v", ctypes.c_double * _QUEUE),
                ("queue_ok", ctypes.c_int * _QUEUE), ("delivered", ctypes.c_double), ("delivered_ok", ctypes.c_int),
                ("held", ctypes.c_double * _MAX_FAULTS), ("held_ok", ctypes.c_int * _MAX_FAULTS),
                ("faulty_samples", ctypes.c_long * _MAX_FAULTS), ("shown", ctypes.c_int), ("value", ctypes.c_double),
                ("ok", ctypes.c_int), ("fresh", ctypes.c_int)]


class _Bank(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("at", ctypes.POINTER(_Instrument)), ("normals", _c_double_p),
                ("n_normals", ctypes.c_long), ("next_normal", ctypes.c_long),
                ("slot", ctypes.c_int * len(READING_INSTRUMENTS))]


class _Ticks(ctypes.Structure):
    _fields_ = [("capacity", ctypes.c_long), ("written", ctypes.c_long), ("t_s", _c_double_p),
                ("readings", _c_double_p), ("supervised", _c_double_p), ("command", _c_double_p),
                ("safe", _c_double_p), ("drive", _c_double_p)]


class _Log(ctypes.Structure):
    _fields_ = [("n_flags", ctypes.c_int), ("flag_at", ctypes.POINTER(ctypes.c_int)), ("capacity", ctypes.c_long),
                ("written", ctypes.c_long), ("t_s", _c_double_p), ("flag", ctypes.POINTER(ctypes.c_int))]


class _Estimator(ctypes.Structure):
    _fields_ = [("step", _Part), ("n_z", ctypes.c_int), ("n_measured", ctypes.c_int),
                ("measured", ctypes.c_int * _MAX_MEASURED), ("p", _c_double_p), ("Q", _c_double_p),
                ("R", _c_double_p), ("delays_s", _c_double_p), ("ratio_at", ctypes.c_int),
                ("design_ratio", ctypes.c_double)]


class _Loop(ctypes.Structure):
    _fields_ = [("plant", ctypes.POINTER(_Model)), ("tolerances", ctypes.POINTER(_Options)), ("signals", _Part),
                ("signal_p", _c_double_p), ("law", _Part), ("law_config", _c_double_p), ("law_rows", ctypes.c_long),
                ("law_width", ctypes.c_int), ("n_law_memory", ctypes.c_int),
                ("safety", _Part), ("safety_config", _c_double_p), ("n_safety_memory", ctypes.c_int),
                ("supervisor", _Part), ("ekf", _Estimator), ("tick_s", ctypes.c_double), ("horizon_s", ctypes.c_double),
                ("output_dt_s", ctypes.c_double), ("n_offsets", ctypes.c_long), ("offsets", _c_double_p),
                ("t_out", _c_double_p), ("n_knots", ctypes.c_long), ("knots", _c_double_p),
                ("integral", _c_double_p), ("wind_index", ctypes.c_int), ("n_p", ctypes.c_int),
                ("parametric", _Part), ("p", _c_double_p), ("engine_path", ctypes.c_int),
                ("speed_index", ctypes.c_int), ("design_ratio", ctypes.c_double), ("plant_ratio", ctypes.c_double),
                ("time_constant_s", ctypes.c_double), ("top_rad_s", ctypes.c_double),
                ("limit_rad_s2", ctypes.c_double), ("brake_rad_s", ctypes.c_double),
                ("rpm_to_rad_s", ctypes.c_double), ("n_latches", ctypes.c_int),
                ("latch_at", ctypes.c_int * _MAX_LATCHES), ("n_end_latches", ctypes.c_int), ("rest_s", ctypes.c_double),
                ("at_rest", ctypes.c_double), ("not_before_s", ctypes.c_double), ("estimated_ratio", ctypes.c_int),
                ("rpm_max", ctypes.c_double)]


class _State(ctypes.Structure):
    _fields_ = [("t", ctypes.c_double), ("x", ctypes.c_double * _MAX_STATE), ("next", dop853.Stepper),
                ("sent", ctypes.c_double), ("memory", _c_double_p), ("ekf_memory", _c_double_p),
                ("ratio", ctypes.c_double), ("law_row", ctypes.c_long), ("top_speed", ctypes.c_double),
                ("rest_since", ctypes.c_double), ("finished", ctypes.c_int)]


class _Prestart(ctypes.Structure):
    _fields_ = [("signals", _Part), ("p", _c_double_p), ("states", _c_double_p), ("stride", ctypes.c_long),
                ("wind_m_s", _c_double_p), ("wind_at", ctypes.c_int), ("safety", _Part),
                ("safety_config", _c_double_p), ("n_safety_memory", ctypes.c_int), ("n_ticks", ctypes.c_long),
                ("tick_s", ctypes.c_double)]


@lru_cache(maxsize=1)
def _library() -> ctypes.CDLL:
    """The loop's library (the DOP853 driver and the loop in one translation unit), compiled or cached, loaded once."""
    text = (resources.files("dynamics") / "native" / "dop853.c").read_text() + "\n" + (
        resources.files("controllers") / "native" / "closed_loop.c").read_text()
    lib = load_library(ccache.library("tmm3m_closed_loop", {"closed_loop.c": text}))
    lib.tmm3m_loop_prestart.restype = lib.tmm3m_loop_run.restype = ctypes.c_int
    lib.tmm3m_loop_prestart.argtypes = [ctypes.POINTER(_Prestart), ctypes.POINTER(_Bank), _c_double_p,
                                        ctypes.POINTER(_Ticks), ctypes.POINTER(_Log)]
    lib.tmm3m_loop_run.argtypes = [ctypes.POINTER(_Loop), ctypes.POINTER(_Bank), ctypes.POINTER(_State),
                                   ctypes.POINTER(_Ticks), ctypes.POINTER(_Log), ctypes.c_void_p,
                                   ctypes.c_double]
    return lib


class _Native:
    """A generated function's entry in its loaded library (the `NativeFunction`'s), with work arrays of its own."""

    def __init__(self, native: NativeFunction) -> None:
        if not isinstance(native, NativeFunction):
            raise SimulationError(f"{native.name}: evaluated by CasADi (no C compiler, nothing cached)")
        lib, name = native._library, native.name  # the very library the Python runner calls
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(lib, f"{name}_work")(*(ctypes.byref(v) for v in sizes))
        sz_arg, sz_res, sz_iw, sz_w = (int(v.value) for v in sizes)
        if max(sz_arg, sz_res) > _MAX_ARGS:
            raise SimulationError(f"{name}: {sz_arg} arguments, {sz_res} results; the C loop takes {_MAX_ARGS}")
        self.iw, self.w = np.zeros(max(sz_iw, 1), dtype=np.int64), np.zeros(max(sz_w, 1))
        self.part = _Part(ctypes.cast(getattr(lib, name), ctypes.c_void_p).value,
                          self.iw.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)), self.w.ctypes.data_as(_c_double_p))
        self._library = lib


_NATIVES: dict[str, NativeFunction] = {}


def _native(f: ca.Function) -> _Native:
    """A CasADi function's generated C (`dynamics.compiled.function`'s, outputs stacked), built once per process."""
    if f.name() not in _NATIVES:
        native = compiled.function(f, True)
        _NATIVES[f.name()] = native
    return _Native(_NATIVES[f.name()])


def _signals(loop: ClosedLoop, names: tuple[str, ...]):
    """The true signals the instruments read, the very call the Python runner makes (`signal_function`)."""
    return signal_function(loop.plant.variant, tuple(loop.sensors[n].signal for n in names), loop.compiled_code)


def _compiled(model: dop853.CompiledFunction) -> tuple[_Part, list]:
    """A model function of `dynamics.dop853` as the C code calls it, and the work arrays to keep alive."""
    iw, w = np.zeros(max(model.sz_iw, 1), dtype=np.int64), np.zeros(max(model.sz_w, 1))
    return _Part(model.address, iw.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)), w.ctypes.data_as(_c_double_p)), \
        [iw, w]


def _pointer(array: np.ndarray) -> ctypes.POINTER:
    return array.ctypes.data_as(_c_double_p)


def unsupported(loop: ClosedLoop) -> str | None:
    """Why the C runner cannot run a loop (None: it can): its parts, its instruments, or no compiled code here.

    Parameters
    ----------
    loop : ClosedLoop
        The loop.

    Returns
    -------
    str or None
        The reason, naming what it would need.
    """
    from .nmpc import (  # the NMPC's module builds on the automation's, on this one
        FilterInTheLoop,
        NmpcController,
    )

    if loop.compiled_code is False:
        return "the loop's parts are evaluated by CasADi (compiled_code=False); the C loop runs their generated C"
    if not isinstance(loop.controller, (AngleScheduleController, NmpcController)):
        return (f"controller {type(loop.controller).__name__}: the C loop runs the angle-schedule law "
                "(AngleScheduleController) and the NMPC's tracking law (NmpcController)")
    if loop.estimator is not None and not isinstance(loop.estimator, FilterInTheLoop):
        return f"estimator {type(loop.estimator).__name__}: the C loop steps a FilterInTheLoop's generated EKF step"
    if isinstance(loop.controller, NmpcController) and loop.estimator is None:
        return "controller NmpcController without an estimator: its re-plans start from a FilterInTheLoop's estimate"
    if loop.plant.method != "dop853":
        return f"the plant simulates with {loop.plant.method}: the C loop integrates with DOP853 (a C compiler)"
    names = loop._names()
    if max(len(names), len(PRESTART_INSTRUMENTS)) > _MAX_INSTRUMENTS:
        return f"{len(names)} instruments: the C loop reads at most {_MAX_INSTRUMENTS}"
    for name in names + PRESTART_INSTRUMENTS:
        sensor = loop.sensors[name]  # samples are a tick apart at least, and a sample time less a tick
        if int(sensor.delay_s / max(loop.sample_time_s, sensor.sample_time_s - loop.sample_time_s)) + 3 > _QUEUE:
            return f"{name}: a delay of {loop.sensors[name].delay_s} s holds more samples than the C loop's {_QUEUE}"
        if sum(f.sensor == name for f in loop.faults) > _MAX_FAULTS:
            return f"{name}: more than {_MAX_FAULTS} faults"
    try:
        _library()
        for read in (names, PRESTART_INSTRUMENTS):
            _Native(_signals(loop, read))
        _native(loop.controller.function), _native(safety_function()), _native(supervisor_function())
        fallback = getattr(loop.controller, "fallback", None)
        if fallback is not None:
            _native(fallback.function)
    except SimulationError as exc:
        return str(exc)
    return None


@dataclass(frozen=True)
class CompiledRunner:
    """The C ticks as a `ClosedLoop`'s runner, by `dynamics.compiled`'s policy.

    Parameters
    ----------
    compiled : bool or None
        None: C where it can run the loop (`unsupported`), else the Python ticks; True: C or SimulationError;
        False: the Python ticks (the reference).
    """

    compiled: bool | None = None

    def runs(self, loop: ClosedLoop) -> bool:
        """Whether a loop runs in C.

        Parameters
        ----------
        loop : ClosedLoop
            The loop.

        Returns
        -------
        bool
            True: its ticks run in C.

        Raises
        ------
        SimulationError
            If compiled is True and the C runner cannot run the loop, saying why.
        """
        if self.compiled is False:
            return False
        reason = unsupported(loop)
        if reason is not None and self.compiled:
            raise SimulationError(f"compiled_loop=True: {reason}")
        return reason is None

    def __call__(self, loop: ClosedLoop, horizon_s: float, wind: WindSeries | None = None,
                 initial_state: np.ndarray | None = None, prestart: Prestart | None = None,
                 end_when_settled: bool = True) -> LoopResult | None:
        """The loop's run in C (`CompiledLoop.run`), or None where it does not run in C (`runs`).

        Parameters
        ----------
        loop : ClosedLoop
            The loop.
        horizon_s : float
            How long the lowering is simulated [s].
        wind : WindSeries or None
            A changing wind from t = 0 (None: the bridge's steady wind).
        initial_state : ndarray or None
            The state at t = 0 (None: the static start).
        prestart : Prestart or None
            The held bridge before t = 0 (None: at rest in the static start).
        end_when_settled : bool
            True: end once settled (`controllers.loop.SettledEnd`); False: run to horizon_s.

        Returns
        -------
        LoopResult or None
            The Python runner's result; None: run the Python ticks.
        """
        if not self.runs(loop):
            return None
        return CompiledLoop(loop).run(horizon_s, wind, initial_state, prestart, end_when_settled)


def _noise_count(sensors, t_last_s: float) -> int:
    """How many normals instruments sampling up to t_last_s draw at most (a sample per sample time, one more)."""
    return sum(int((t_last_s + 1e-12) / s.sample_time_s) + 2 for s in sensors if s.noise_std > 0)


class _Instruments:
    """A set of instruments in C, in their noise order, with its faults and its pre-drawn normals."""

    def __init__(self, sensors: dict, names: tuple[str, ...], seed, faults, t_last_s: float,
                 key: tuple[int, ...] = ()) -> None:
        self.names = tuple(names)
        self.array = (_Instrument * len(names))()
        for instrument, name in zip(self.array, names):
            s = sensors[name]
            instrument.sample_time_s, instrument.noise_std = s.sample_time_s, s.noise_std
            instrument.resolution, instrument.delay_s = s.resolution, s.delay_s
            own = sorted((f for f in faults if f.sensor == name), key=lambda f: f.start_s)
            instrument.n_faults = len(own)
            for k, fault in enumerate(own):
                instrument.kind[k], instrument.start_s[k] = _FAULT_CODES[fault.kind], fault.start_s
                instrument.magnitude[k] = fault.magnitude
        self.normals = noise_normals(seed, _noise_count([sensors[n] for n in names], t_last_s), key)
        self.bank = _Bank(len(names), self.array, _pointer(self.normals), self.normals.size, 0)
        for j, instrument in enumerate(READING_INSTRUMENTS.values()):
            self.bank.slot[j] = self.names.index(instrument) if instrument in self.names else -1


class _Records:
    """The tick records and the safety layer's log, as C arrays from power-on."""

    def __init__(self, capacity: int) -> None:
        self.t_s, self.command, self.safe, self.drive = (np.zeros(capacity) for _ in range(4))
        self.readings = np.zeros((capacity, 3 * len(READING_INSTRUMENTS)))
        self.supervised = np.zeros((capacity, 3 * len(READING_INSTRUMENTS)))
        self.ticks = _Ticks(capacity, 0, *(_pointer(a) for a in (self.t_s, self.readings, self.supervised, self.command,
                                                                  self.safe, self.drive)))
        self.flag_at = np.ascontiguousarray(_FLAGS, dtype=np.intc)
        self.log_t_s, self.log_flag = np.zeros(len(_LOG)), np.zeros(len(_LOG), dtype=np.intc)
        self.log = _Log(len(_LOG), self.flag_at.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), len(_LOG), 0,
                        _pointer(self.log_t_s), self.log_flag.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))

    def as_dict(self) -> dict[str, np.ndarray]:
        """By name, as `LoopResult.ticks`."""
        n = self.ticks.written
        return {"t_s": self.t_s[:n].copy(), "readings": self.readings[:n].copy(),
                "supervised": self.supervised[:n].copy(),
                "command_rad_s": self.command[:n].copy(), "safe_command_rad_s": self.safe[:n].copy(),
                "drive_command": self.drive[:n].copy()}

    def events(self) -> list[FaultEvent]:
        """The log's entries so far."""
        return [FaultEvent(float(t), *_LOG[f]) for t, f in zip(self.log_t_s[:self.log.written],
                                                               self.log_flag[:self.log.written])]


def _check(status: int, where: str) -> None:
    if status != 0:
        reason = _FAILURES.get(status, f"status {status}")
        raise SimulationError(f"the C loop failed in {where}: {reason}")


class CompiledLoop:
    """A `ClosedLoop` run in C, in segments: `begin`, `advance` (as often as wanted), `finish`; or `run`.

    Parameters
    ----------
    loop : ClosedLoop
        The loop's parts (its controller an `AngleScheduleController` or an `NmpcController`, its estimator None or a
        `FilterInTheLoop`, the NMPC's a `FilterInTheLoop`: `unsupported`).

    Raises
    ------
    SimulationError
        If the C runner cannot run the loop (`unsupported`).
    """

    def __init__(self, loop: ClosedLoop) -> None:
        reason = unsupported(loop)
        if reason is not None:
            raise SimulationError(reason)
        self.loop = loop
        self._lib = _library()

    def run(self, horizon_s: float, wind: WindSeries | None = None, initial_state: np.ndarray | None = None,
            prestart: Prestart | None = None, end_when_settled: bool = True) -> LoopResult:
        """The whole run, as `ClosedLoop.run` (its arguments): to the horizon, or until settled.

        Parameters
        ----------
        horizon_s : float
            How long the lowering is simulated [s].
        wind : WindSeries or None
            A changing wind from t = 0 (None: the bridge's steady wind).
        initial_state : ndarray or None
            The state at t = 0 (None: the static start).
        prestart : Prestart or None
            The held bridge before t = 0 (None: at rest in the static start).
        end_when_settled : bool
            True: end once settled (`controllers.loop.SettledEnd`); False: run to horizon_s.

        Returns
        -------
        LoopResult
            The Python runner's result.
        """
        self.begin(horizon_s, wind, initial_state, prestart, end_when_settled)
        self.advance(math.inf)
        return self.finish()

    def begin(self, horizon_s: float, wind: WindSeries | None = None, initial_state: np.ndarray | None = None,
              prestart: Prestart | None = None, end_when_settled: bool = True) -> None:
        """Tick the pre-start window, decide the start and set up the lowering at t = 0 (a refused one: held).

        A refused start is simulated for the sway window only, as the Python runner does; a started one to the
        horizon or (end_when_settled) until it has settled (`controllers.loop.SettledEnd`, the same tick).

        Parameters
        ----------
        horizon_s : float
            How long the lowering is simulated [s].
        wind : WindSeries or None
            A changing wind from t = 0 (None: the bridge's steady wind).
        initial_state : ndarray or None
            The state at t = 0 (None: the static start).
        prestart : Prestart or None
            The held bridge before t = 0 (None: at rest in the static start).
        end_when_settled : bool
            True: end once settled; False: run to horizon_s.
        """
        check_flag("end_when_settled", end_when_settled)
        loop, plant, h = self.loop, self.loop.plant, self.loop.sample_time_s
        x0 = _initial_state(plant, initial_state, wind)
        self.layer = SafetyLayer(loop.safety, loop.compiled_code)
        n_pre = round(loop.prestart_window_s / h)
        self._records = _Records(n_pre + math.ceil(max(horizon_s, SWAY_WINDOW_S) / h) + 2)
        self._prestart(prestart, n_pre)
        refused = self.layer.refuses_start()
        self.horizon_s = SWAY_WINDOW_S if refused else float(horizon_s)
        self._lowering(x0, wind, end_when_settled and not refused)

    def _prestart(self, prestart: Prestart | None, n: int) -> None:
        """The pre-start window in C (`controllers.loop.run_prestart`): the safety layer's memory and log after it."""
        loop, plant, h = self.loop, self.loop.plant, self.loop.sample_time_s
        bank = _Instruments(loop.sensors, PRESTART_INSTRUMENTS, loop.seed, [f for f in loop.faults if f.start_s == 0.0],
                            (n - 1) * h, key=(1,))
        signals = _Native(_signals(loop, PRESTART_INSTRUMENTS))
        safety = _native(safety_function())
        if prestart is None:
            states, stride, wind = np.ascontiguousarray(plant.start.state, dtype=float), 0, None
        else:
            t = (np.arange(n) - n) * h
            states = np.ascontiguousarray(np.column_stack([np.interp(t, prestart.t_s, prestart.states[:, j])
                                                           for j in range(prestart.states.shape[1])]))
            stride = N_STATE
            wind = None if prestart.wind_m_s is None else np.interp(t, prestart.t_s, prestart.wind_m_s)
        p = np.ascontiguousarray(plant.start.parameter_vector, dtype=float)
        config = self.layer.config.vector()
        self.layer.log_wind(log_wind(plant, loop.sensors, loop.seed, prestart, loop.wind_log_s, loop.prestart_window_s,
                                     loop.compiled_code))
        memory = self.layer.memory.copy()
        c = _Prestart(signals.part, _pointer(p), _pointer(states), stride, None if wind is None else _pointer(wind),
                      PRESTART_INSTRUMENTS.index("anemometer"), safety.part, _pointer(config), memory.size, n, h)
        _check(self._lib.tmm3m_loop_prestart(ctypes.byref(c), ctypes.byref(bank.bank), _pointer(memory),
                                             ctypes.byref(self._records.ticks), ctypes.byref(self._records.log)),
               "the pre-start window")
        self.layer.memory, self.layer.log = memory, self._records.events()

    def _lowering(self, x0: np.ndarray, wind: WindSeries | None, end_when_settled: bool) -> None:
        """The lowering's structures at t = 0: instruments, parts, drive, plant, state (the settled end's rule on
        if end_when_settled)."""
        loop, plant, h, T = self.loop, self.loop.plant, self.loop.sample_time_s, self.horizon_s
        controller = loop.controller
        names = loop._names()
        self._bank = _Instruments(loop.sensors, names, loop.seed, loop.faults, T)
        self._signals = _Native(_signals(loop, names))
        self._law, self._safety = _native(controller.function), _native(safety_function())
        self._supervisor = _native(supervisor_function())
        controller.reset()
        self._replanning = not isinstance(controller, AngleScheduleController)  # the NMPC: rows of its plan's values
        self._fallback = None  # the NMPC's fallback law in the law's slot, once it has taken over
        self._law_config = np.zeros(0) if self._replanning else np.ascontiguousarray(controller.config, dtype=float)
        latches = (ctypes.c_int * _MAX_LATCHES)(*(_INDEX[name] for name in _LATCHES))
        self._safety_config = self.layer.config.vector()
        self._memory = np.concatenate([controller.memory, self.layer.memory])
        self.layer.memory = self._memory[controller.memory.size:]  # a view the C ticks write: the rules read latches
        self._signal_p = np.ascontiguousarray(plant.start.parameter_vector, dtype=float)
        ekf = self._estimator(names)
        model = dop853.compiled_model(plant.variant, plant.params.paper_site) if wind is None else \
            dop853.compiled_model(plant.variant, False)
        self._p = model.extend(np.ascontiguousarray(plant.start.parameter_vector, dtype=float))
        rhs, keep_rhs = _compiled(model.rhs)
        outputs, keep_outputs = _compiled(model.outputs)
        parametric, keep_parametric = _compiled(model.parametric)
        self._keep = keep_rhs + keep_outputs + keep_parametric
        self._model = _Model(rhs, outputs, _Part(None, None, None), N_STATE, model.n_outputs, _pointer(self._p))
        tol = plant.tolerances
        self._options = _Options(tol.rtol, tol.atol, dop853.Stepper(), dop853.MAX_STEPS)
        self._offsets = np.ascontiguousarray(dop853.output_grid(np.array([0.0, h]), tol.output_dt_s))
        self._t_out = np.zeros(self._offsets.size + 2)
        n_ticks = math.ceil(T / h) + 1
        self._rows = dop853.Rows(n_ticks * (self._offsets.size - 1) + self._offsets.size + 2, model.n_outputs)
        self._knots, self._integral = _wind_integral(wind, T)
        top, limit = loop.actuator.drum_limits(plant.params.transmission_ratio)
        self._c = _Loop(
            ctypes.pointer(self._model), ctypes.pointer(self._options), self._signals.part, _pointer(self._signal_p),
            self._law.part, _pointer(self._law_config), 0, self._law_config.size, controller.memory.size,
            self._safety.part,
            _pointer(self._safety_config), self.layer.memory.size, self._supervisor.part, ekf, h, T, tol.output_dt_s, self._offsets.size,
            _pointer(self._offsets), _pointer(self._t_out), self._knots.size, _pointer(self._knots),
            _pointer(self._integral), PARAMETER_NAMES.index("wind_speed_m_s"), self._signal_p.size, parametric,
            _pointer(self._p), int(loop.actuator.engine_path), STATE_INDEX["drum_speed_rad_s"],
            controller.design_transmission_ratio, plant.params.transmission_ratio, loop.actuator.time_constant_s,
            top, limit, BRAKE_ENGAGE_RAD_S, RPM_TO_RAD_S, len(_LATCHES) if self._replanning else 0, latches,
            len(_END_LATCHES) if end_when_settled else 0, loop.settled_rest_s, _AT_REST, loop.settled_not_before_s,
            int(loop.estimator is not None), loop.setpoint_limit_rpm)
        self._state = _State(0.0)
        self._state.rest_since = math.nan
        self._state.x[:N_STATE] = x0
        self._state.memory = _pointer(self._memory)
        self._state.ekf_memory = _pointer(self._ekf_memory)

    def _estimator(self, names: tuple[str, ...]) -> _Estimator:
        """The estimator's C view (none: step NULL) and its memory [z; vec P] from its reset."""
        estimator = self.loop.estimator
        if estimator is None:
            self._ekf_memory = np.zeros(1)
            return _Estimator(_Part(None, None, None))
        estimator.reset()
        f = estimator.filter
        if f.compiled is False:
            raise SimulationError("the estimator's filter steps in Python (compiled=False): the C loop steps its "
                                  "generated step (step_function)")
        self._ekf_memory = np.concatenate([f.z, f.P.ravel(order="F")])
        self._ekf_step = _Native(f._native)  # the filter's own generated step (`step_function`)
        self._ekf_p = np.ascontiguousarray(f.design_parameters, dtype=float)
        self._ekf_tuning = [np.ravel(f.Q, order="F").astype(float), np.ravel(f.R, order="F").astype(float),
                            np.ascontiguousarray(f.delays, dtype=float)]  # the step's inputs after p, kept alive
        c = _Estimator(self._ekf_step.part, f.z.size, len(INSTRUMENTS))
        for k, name in enumerate(INSTRUMENTS):
            read = estimator.actuator.engine_path or name != "engine_tachometer"
            c.measured[k] = names.index(name) if read else -1
        c.p, c.ratio_at = _pointer(self._ekf_p), N_STATE + ESTIMATED.index("transmission_ratio")
        c.Q, c.R, c.delays_s = (_pointer(a) for a in self._ekf_tuning)
        c.design_ratio = estimator.design_transmission_ratio
        return c

    @property
    def t_s(self) -> float:
        """The plant's time [s]: where the next segment begins."""
        return float(self._state.t)

    @property
    def finished(self) -> bool:
        """The run has settled (`controllers.loop.SettledEnd`): no tick is left."""
        return bool(self._state.finished)

    @property
    def state(self) -> np.ndarray:
        """The plant's state at `t_s` (a copy)."""
        return np.array(self._state.x[:N_STATE])

    def advance(self, until_s: float) -> None:
        """Tick the lowering from `t_s` while a tick's time is before until_s and the horizon, unless `finished`.

        An NMPC's ticks (`controllers.nmpc.NmpcController`) go in segments between the ticks its rules act at: its
        rules before such a tick (on the safety latches the last tick left), its re-plan after it (on the estimate
        after the tick's update), its plan's values at each tick of a segment as its law's config rows.

        Parameters
        ----------
        until_s : float
            The segment's end [s] (inf: to the horizon).
        """
        if self._replanning:
            self._replanning_ticks(min(float(until_s), self.horizon_s))
        else:
            self._ticks(until_s)

    def _ticks(self, until_s: float, rows: np.ndarray | None = None) -> None:
        """The C ticks from `t_s` to until_s and the horizon; with the law's config rows, one a tick and as many
        ticks at most (a tick that sets a safety latch ends them)."""
        if rows is not None:
            self._law_rows = np.ascontiguousarray(rows, dtype=float)
            self._c.law_config = _pointer(self._law_rows)
            self._c.law_rows, self._c.law_width = self._law_rows.shape
            self._state.law_row = 0
        records = self._records
        _check(self._lib.tmm3m_loop_run(ctypes.byref(self._c), ctypes.byref(self._bank.bank),
                                        ctypes.byref(self._state), ctypes.byref(records.ticks),
                                        ctypes.byref(records.log), ctypes.addressof(self._rows.c), float(until_s)),
               f"the lowering at t = {self.t_s:.6g} s")

    def _replanning_ticks(self, end_s: float) -> None:
        """An NMPC's ticks to end_s: at each segment's first tick its rules, then the C ticks of its plan to the next
        tick the rules act at (one tick if a re-plan is due: it is made after that tick, on its estimate); once its
        fallback has taken over, the fallback's law in the law's slot to end_s."""
        controller = self.loop.controller
        while self.t_s < end_s - 1e-12 and not self.finished:
            t_s = self.t_s
            due = controller.begin_tick(t_s, self.layer)
            if controller.handed_over:
                self._hand_over(controller.fallback)
                self._ticks(end_s)
                continue
            self._ticks(math.inf, controller.law_config(self._segment_times(end_s, controller.acts_at, due)))
            if due:
                self._hand_back_estimate()
                controller.replan(t_s, self.loop.estimator)

    def _hand_over(self, fallback: AngleScheduleController) -> None:
        """The fallback's law in the law's slot, its one config every tick (its memory is the tracking law's), the
        command turned into rpm with the design's ratio, as the Python ticks turn it."""
        if self._fallback is not None:
            return
        self._fallback = _native(fallback.function)
        self._law_config = np.ascontiguousarray(fallback.config, dtype=float)
        self._c.law, self._c.law_config = self._fallback.part, _pointer(self._law_config)
        self._c.law_rows, self._c.law_width, self._state.law_row = 0, self._law_config.size, 0
        self._c.estimated_ratio = 0

    def _segment_times(self, end_s: float, acts_at, single: bool) -> np.ndarray:
        """The ticks' times from `t_s` (as C counts them: a tick on, the last at the horizon) to end_s, the first
        after it that acts_at, or (single) the first alone."""
        h, t = self.loop.sample_time_s, self.t_s
        times = [t]
        while not single:
            t = min(t + h, self.horizon_s)
            if t >= end_s - 1e-12 or acts_at(t):
                break
            times.append(t)
        return np.array(times)

    def _hand_back_estimate(self) -> None:
        """The estimator's filter (z, P) as the C ticks have left it."""
        estimator = self.loop.estimator
        if estimator is not None:
            n = estimator.filter.z.size
            estimator.filter.z = self._ekf_memory[:n].copy()
            estimator.filter.P = self._ekf_memory[n:].reshape(n, n, order="F").copy()

    def finish(self) -> LoopResult:
        """The run so far as the Python runner's `LoopResult`, the loop's parts left as its Python ticks leave them.

        The controller's and the estimator's state and the loop's `result` are set.

        Returns
        -------
        LoopResult
            The run (its trajectory to `t_s`), the tick record, the log and the interlock's decision.
        """
        loop, plant = self.loop, self.loop.plant
        n_law = loop.controller.memory.size
        loop.controller.memory = self._memory[:n_law].copy()
        self.layer.memory, self.layer.log = self._memory[n_law:].copy(), self._records.events()
        self._hand_back_estimate()
        path = dop853.Path.of([self._rows], -1)
        outputs = {name: path.outputs[i] for i, name in enumerate(plant.model.output_names)}
        trajectory = Trajectory(path.t_s, path.states, path.drum_acceleration_rad_s2, outputs, plant.params,
                                plant.variant, None, plant.start)
        loop.result = LoopResult(ScheduleRun.of(trajectory), self._records.as_dict(), list(self.layer.log),
                                 self.layer.decision, self.layer.mode, self.layer.landing_tolerance_rad)
        return loop.result


def _initial_state(plant, initial_state: np.ndarray | None, wind: WindSeries | None) -> np.ndarray:
    """The state at t = 0 with the drum at rest, refused as `Simulator.run` refuses it."""
    x0 = plant.start.state.copy() if initial_state is None else np.array(initial_state, dtype=float)
    if x0.shape != (N_STATE,) or not np.all(np.isfinite(x0)):
        raise ValidationError(f"initial_state: {N_STATE} finite numbers {STATE_NAMES}, got shape {x0.shape}")
    if wind is not None and not isinstance(wind, WindSeries):
        raise ValidationError(f"wind: a dynamics.WindSeries or None, got {wind!r}")
    x0[STATE_INDEX["drum_speed_rad_s"]] = 0.0
    return x0


def _wind_integral(wind: WindSeries | None, t_max_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The wind series' knots and integral (`dynamics.dop853.follow_law`'s, for its mean over a sample); empty:
    steady."""
    if wind is None:
        return np.zeros(0), np.zeros(0)
    knots = np.concatenate([wind.t_s, [max(t_max_s, float(wind.t_s[-1])) + 1.0]])
    values = np.concatenate([wind.speed_m_s, wind.speed_m_s[-1:]])
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * np.diff(knots))])
    return np.ascontiguousarray(knots, dtype=float), np.ascontiguousarray(integral, dtype=float)
