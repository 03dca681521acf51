"""Simulation of a drum-speed profile, stopped when the span is horizontal (or at another terminal event).

Two integrators (bench/README.md has the measurements):

- **DOP853 in C** (`dynamics.dop853`, the default when a C compiler or a library compiled earlier is
  available): Hairer's explicit 8th-order Runge-Kutta with its dense output, calling the model compiled
  from CasADi's C code. A whole lowering over a `SpeedTable` is one C call: the drum acceleration is
  piecewise constant (the integrator restarts at breakpoints), states and outputs are written on the
  output grid by dense output, and events are located on the dense output. A `FeedbackLaw` is one C
  call per sample, the step size carried over.
- **CasADi's CVODES** (the fallback without a compiler, or `Tolerances(method="adams"|"bdf")`): the
  integrator runs over chunks of the uniform output grid (drum acceleration piecewise constant on it), so
  a constant-rpm lowering is a handful of integrator calls; the end instant is then located by Newton's
  method on the integration time of one short final step. Adams-Moulton takes fewer steps than BDF for
  this lightly damped, non-stiff system; results are written straight into numpy arrays (Function.buffer);
  the chunk in which the end is predicted to fall is cut short; Tolerances(jit=True) compiles the model.
"""
from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from . import ccache, dop853
from .drive import FeedbackLaw, SpeedTable, engine_rpm_from_drum_speed
from .equilibrium import StartState, start_state
from .errors import SimulationError, ValidationError, keyboard_interrupts
from .model import (DEFAULT_VARIANT, N_STATE, PARAMETER_NAMES, STATE_INDEX, STATE_NAMES,  # noqa: F401
                    LoweringModel, ModelVariant, model_for)
from .parameters import Parameters
from .wind import WindSeries


METHODS: tuple[str, ...] = ("auto", "dop853", "adams", "bdf")
CVODES_METHODS: tuple[str, ...] = ("adams", "bdf")


@dataclass(frozen=True)
class Tolerances:
    """Integrator tolerances and output grid of a simulation.

    The defaults put the lowering time within 1e-8 s and the tension within 2e-6 of its peak of an
    rtol-1e-11 run with DOP853 (within 1e-6 s and 0.02 % with CVODES Adams); TIGHT is for verifying
    optimal profiles.

    Parameters
    ----------
    rtol : float
        Relative tolerance [-], > 0 (the same meaning for every method: the local error of a state is kept
        below atol + rtol·|state|).
    atol : float
        Absolute tolerance [SI units of the states], > 0.
    output_dt_s : float
        Spacing of the output grid [s], > 0.
    chunk_s : float
        Length of one CVODES call [s], > 0 (the output grid restarts at its multiples for every method).
    method : {"auto", "dop853", "adams", "bdf"}
        The integrator. "auto" (the default) resolves when the Simulator is built: "dop853" if a C
        compiler, or a library compiled earlier (`dynamics.ccache`), is available, else "adams".
        "dop853": Hairer's explicit 8th-order Runge-Kutta in C (~5x faster than "adams" and ~20x more
        accurate in tension at the same rtol/atol; SimulationError at Simulator construction if it cannot
        be compiled). "adams": CVODES Adams-Moulton (the path without a compiler). "bdf": CVODES BDF
        (~1.3-1.5x slower than "adams" here and ~10x larger tension error).
    jit : bool
        For the CVODES methods: compile the model's right-hand side, its Jacobian and the outputs to C
        (~1.4x faster than without; cached on disk like DOP853's libraries). With method "auto" it selects
        "adams". Results agree with jit=False to within the integrator tolerance, not bit for bit. Without a
        C compiler (and no cached library), Simulator raises SimulationError.

    Raises
    ------
    ValidationError
        If method is unknown, jit is asked for with "dop853", or a tolerance or length is not a positive
        finite number.
    """

    rtol: float = 1e-6
    atol: float = 1e-8
    output_dt_s: float = 0.01
    chunk_s: float = 20.0
    method: str = "auto"
    jit: bool = False

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValidationError(f"method: must be one of {METHODS}, got {self.method!r}")
        if not isinstance(self.jit, (bool, np.bool_)):
            raise ValidationError(f"jit: must be true or false, got {self.jit!r}")
        if self.jit and self.method == "dop853":
            raise ValidationError(f"jit: only for the CVODES methods {CVODES_METHODS} (DOP853 is always compiled), "
                                  f"got method {self.method!r} with jit=True")
        for name, unit in (("rtol", "-"), ("atol", "-"), ("output_dt_s", "s"), ("chunk_s", "s")):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0 < value < math.inf:
                raise ValidationError(f"{name} [{unit}], allowed (0, inf): got {value!r}")


@dataclass(frozen=True)
class Event:
    """A terminal event, as scipy's solve_ivp takes them: the run ends where its value crosses zero from above.

    Pass events to `Simulator.run`.

    Parameters
    ----------
    name : str
        The event's name (`Trajectory.ended_by`).
    value : callable
        model -> an expression in the model's `x_sym` and `p_sym` (`LoweringModel`), positive before the event.
    """

    name: str
    value: Callable[[LoweringModel], ca.SX]


def _span_above_end(model: LoweringModel) -> ca.SX:
    return model.end_function(model.x_sym, model.p_sym)


#: The end of the lowering: the span's centroid line reaches end_centroid_angle_rad (horizontal).
SPAN_HORIZONTAL = Event("span_horizontal", _span_above_end)


@dataclass
class Trajectory:
    """One simulated run: time series of the states and derived outputs by name, in SI units.

    Read a series by name: ``trajectory["tension_N"]``, ``trajectory["omega_rad"]``.

    Parameters
    ----------
    t_s : ndarray
        Output times [s], (n,).
    states : ndarray
        States, (n, 10), columns `STATE_NAMES` (SI units).
    drum_acceleration_rad_s2 : ndarray
        Drum acceleration [rad/s²] of the interval ending at each output time, (n,).
    outputs : dict of str to ndarray
        The model's outputs (`LoweringModel.output_names`) over time, each (n,).
    params : Parameters
        The bridge simulated.
    variant : ModelVariant
        The model variant simulated.
    ended_by : str or None
        The name of the event that ended the run; None: it ran to t_max_s.
    start : StartState
        The static start of the run's bridge.
    """

    t_s: np.ndarray
    states: np.ndarray  # (n, 10), columns STATE_NAMES
    drum_acceleration_rad_s2: np.ndarray
    outputs: dict[str, np.ndarray]
    params: Parameters
    variant: ModelVariant
    ended_by: str | None
    start: StartState

    def __getitem__(self, name: str) -> np.ndarray:
        """A state (STATE_NAMES) or an output (the model's output_names) over time."""
        if name in STATE_INDEX:
            return self.states[:, STATE_INDEX[name]]
        if name in self.outputs:
            return self.outputs[name]
        raise KeyError(f"{name!r} is neither a state nor an output: {self.signal_names}")

    @property
    def signal_names(self) -> tuple[str, ...]:
        """Every name the trajectory can be indexed by: the states, then the outputs."""
        return STATE_NAMES + tuple(self.outputs)

    @property
    def reached_end(self) -> bool:
        """The span reached the end condition (SPAN_HORIZONTAL) within the run."""
        return self.ended_by == SPAN_HORIZONTAL.name

    @property
    def lowering_time_s(self) -> float:
        """Time [s] at which the span reached the end condition; SimulationError if it did not."""
        if not self.reached_end:
            left = float(self["centroid_angle_rad"][-1] - self.params.end_centroid_angle_rad)
            raise SimulationError(
                f"the span did not reach the end condition in this simulation: after {self.t_s[-1]:.1f} s its centroid "
                f"line is still {left:.3g} rad above the end, the drum at {self.drum_speed_rad_s[-1]:.3g} rad/s "
                "(a drive too slow for the horizon, e.g. a transmission_ratio far from the calibrated 150)")
        return float(self.t_s[-1])

    @property
    def tension_N(self) -> np.ndarray:
        """Cable tension [N] over time (the unilateral cable's smooth max(0, T) in that variant)."""
        return self.outputs["tension_N"]

    @property
    def drum_speed_rad_s(self) -> np.ndarray:
        """Drum speed [rad/s] over time."""
        return self["drum_speed_rad_s"]

    @property
    def engine_rpm(self) -> np.ndarray:
        """Engine speed [rpm] over time, through the bridge's transmission ratio."""
        return engine_rpm_from_drum_speed(self.drum_speed_rad_s, self.params)

    @property
    def slack(self) -> np.ndarray:
        """True where the cable would be in compression (slack for a real, unilateral cable)."""
        return self.outputs["tension_linear_N"] < 0.0


TIGHT = Tolerances(rtol=1e-8, atol=1e-10)

# A table piece is cut just past the end instant predicted from the previous piece, when that saves
# at least _MIN_CUT_SAVING_S of integration (the restart costs far less); the margin covers the error
# of the linear prediction, a miss only costs one more short piece.
_MIN_CUT_SAVING_S = 2.0
_CUT_MARGIN_S = 0.5
_CUT_MARGIN_REL = 0.05
_CUT_QUANTUM_S = 1.0  # cut pieces are whole seconds long, so that few integrator lengths get built
_MIN_SECANT_S = 1.0


class Simulator:
    """Simulates one model variant for one parameter set; integrators are built once and reused.

    Parameters
    ----------
    params : Parameters
        The bridge.
    variant : ModelVariant
        The model variant; default `DEFAULT_VARIANT` (consistent, unilateral cable).
    tolerances : Tolerances
        Integrator tolerances and output grid; its method "auto" is resolved here (`method`).

    Attributes
    ----------
    method : str
        The integrator the runs use: "dop853", "adams" or "bdf".

    Raises
    ------
    ValidationError
        If variant is not a ModelVariant.
    EquilibriumError
        If the bridge has no static start.
    SimulationError
        If method "dop853" or jit is asked for and the C code can neither be compiled nor found in the cache.
    """

    def __init__(self, params: Parameters, variant: ModelVariant = DEFAULT_VARIANT, *,
                 tolerances: Tolerances = Tolerances()) -> None:
        if not isinstance(variant, ModelVariant):
            raise ValidationError(f"variant: must be a ModelVariant, got {variant!r}")
        self.params = params
        self.variant = variant
        self.model = model_for(variant)
        self.tolerances = tolerances
        self.method = _resolved_method(tolerances, variant)
        self.start = start_state(self.model, params)
        if self.method == "dop853":
            self._compiled = dop853.compiled_model(variant, params.paper_site)
        else:
            self._kernels = _kernels(variant, bool(tolerances.jit))

    def run(self, drive: SpeedTable | FeedbackLaw, t_max_s: float = 400.0,
            initial_state: np.ndarray | None = None, events: Sequence[Event] = (SPAN_HORIZONTAL,),
            wind: WindSeries | None = None) -> Trajectory:
        """Simulate until the first of the terminal `events` (default: the span horizontal) or t_max_s.

        A feedback law may end the run at a sample before (`FeedbackLaw.finished`).

        Parameters
        ----------
        drive : SpeedTable or FeedbackLaw
            The drum-speed input; its speed at t = 0 overrides the initial state's.
        t_max_s : float
            The longest run [s].
        initial_state : ndarray or None
            The state at t = 0 (10 entries, `STATE_NAMES`, SI units); None: the static equilibrium.
        events : sequence of Event
            Terminal events; () runs to t_max_s.
        wind : WindSeries or None
            A wind that changes (`dynamics.wind`: gusts, turbulence), in place of the parameters' steady
            `wind_speed_m_s`; held over each interval of the series at its mean. The start stays the static
            equilibrium in the steady wind: begin the series there for a start at rest. None: the steady wind.
            Needs the compiled integrator (the method "dop853"); a feedback law holds it over each of its
            samples at the series' mean over the sample.

        Returns
        -------
        Trajectory
            The run, its `ended_by` the event that ended it (None at t_max_s).

        Raises
        ------
        ValidationError
            If t_max_s, initial_state or wind is malformed.
        SimulationError
            If the integrator fails, or a wind series is asked of CVODES.
        """
        if isinstance(t_max_s, bool) or not isinstance(t_max_s, numbers.Real) or not 0 < t_max_s < math.inf:
            raise ValidationError(f"t_max_s [s], allowed (0, inf): got {t_max_s!r}")
        x0 = self.start.state.copy() if initial_state is None else np.array(initial_state, dtype=float)
        if x0.shape != (N_STATE,) or not np.all(np.isfinite(x0)):
            raise ValidationError(f"initial_state: {N_STATE} finite numbers {STATE_NAMES}, got shape {x0.shape}")
        x0[STATE_INDEX["drum_speed_rad_s"]] = drive.initial_speed_rad_s
        if wind is not None:
            if not isinstance(wind, WindSeries):
                raise ValidationError(f"wind: a dynamics.WindSeries or None, got {wind!r}")
            if self.method != "dop853":
                raise SimulationError("a wind series needs the compiled DOP853 integrator (a C compiler); a steady "
                                      "wind runs anywhere: Parameters.wind_speed_m_s")
        if self.method == "dop853":
            return self._run_dop853(drive, float(t_max_s), x0, tuple(events), wind)
        with keyboard_interrupts():  # a Ctrl-C in CasADi's conversions is still one
            watch = [_EventWatch(self.variant, event, self.start.parameter_vector) for event in events]
        try:
            with keyboard_interrupts():  # CVODES would report Ctrl-C as a failed right-hand side
                if isinstance(drive, FeedbackLaw):
                    return self._run_feedback(drive, t_max_s, x0, watch)
                return self._run_table(drive, t_max_s, x0, watch)
        except SimulationError:
            raise
        except RuntimeError as exc:  # CasADi's integrator failed: its own message carries CVODES' status
            raise SimulationError(f"the integrator failed: {str(exc).splitlines()[-1][-300:]}") from exc

    def _run_dop853(self, drive: SpeedTable | FeedbackLaw, t_max_s: float, x0: np.ndarray,
                    events: tuple[Event, ...], wind: WindSeries | None = None) -> Trajectory:
        """A run with the compiled DOP853: one C call for a table (one per wind interval in a changing wind),
        one per sample for a feedback law (its wind held per sample at the series' mean over it)."""
        tol = self.tolerances
        order, affine, general = _compiled_events(self.variant, events, self.start.parameter_vector)
        model = self._compiled if wind is None else dop853.compiled_model(self.variant, False)
        integrator = dop853.Integrator(model, self.start.parameter_vector, tol.rtol, tol.atol, affine,
                                       general, len(order) - len(affine[1]))
        if isinstance(drive, FeedbackLaw):
            path = dop853.follow_law(integrator, x0, drive.law, drive.sample_time_s, t_max_s, tol.output_dt_s,
                                     None if wind is None else (wind.t_s, wind.speed_m_s,
                                                                PARAMETER_NAMES.index("wind_speed_m_s")),
                                     drive.finished)
        elif wind is not None:
            edges = _table_edges(drive, t_max_s, tol.chunk_s)
            path = dop853.follow_table_in_wind(integrator, x0, edges, drive.acceleration(edges[:-1]), wind.t_s,
                                               wind.speed_m_s, PARAMETER_NAMES.index("wind_speed_m_s"),
                                               tol.output_dt_s)
        else:
            edges = _table_edges(drive, t_max_s, tol.chunk_s)
            path = dop853.follow_table(integrator, x0, edges, drive.acceleration(edges[:-1]), tol.output_dt_s)
        outputs = {name: path.outputs[i] for i, name in enumerate(self.model.output_names)}
        return Trajectory(path.t_s, path.states, path.drum_acceleration_rad_s2, outputs, self.params, self.variant,
                          order[path.event].name if path.event >= 0 else None, self.start)

    # --- internals ---
    def _run_table(self, drive: SpeedTable, t_max_s: float, x: np.ndarray, watch: list) -> Trajectory:
        dt = self.tolerances.output_dt_s
        edges = _table_edges(drive, t_max_s, self.tolerances.chunk_s)
        latest: dict = {}

        def pieces():
            for ta, tb in zip(edges[:-1], edges[1:]):
                ta, tb = float(ta), float(tb)
                u = float(drive.acceleration(np.array([ta]))[0])
                while True:
                    cut = _cut(ta, tb, dt, latest.get("secant"))
                    if cut is None:
                        yield ta, tb, u
                        break
                    yield ta, cut, u
                    ta = cut

        return self._run_pieces(pieces(), x, watch, latest)

    def _run_feedback(self, drive: FeedbackLaw, t_max_s: float, x: np.ndarray, watch: list) -> Trajectory:
        h = drive.sample_time_s
        state = {"x": x}

        def pieces():
            t = 0.0
            while t < t_max_s - 1e-12:
                t_next = min(t + h, t_max_s)
                yield t, t_next, float(drive.law(t, state["x"].copy()))
                t = t_next
                if drive.finished is not None and drive.finished(t, state["x"]):
                    return

        return self._run_pieces(pieces(), x, watch, state)

    def _run_pieces(self, pieces, x: np.ndarray, watch: list, latest: dict) -> Trajectory:
        """Integrate pieces (t_start, t_end, drum acceleration) in turn until an event fires.

        Each output point carries the drum acceleration of the interval that ends there (the start
        point that of the first interval); `latest` receives the newest state, for feedback laws, and
        the first event's values at the ends of the last piece (the secant that predicts the end).
        """
        dt = self.tolerances.output_dt_s
        times, states, accels = [np.array([0.0])], [x[None, :]], []
        for ta, tb, u in pieces:
            if not accels:  # the start point takes the first piece's acceleration
                accels.append(np.array([u]))
            n_full = int(np.floor((tb - ta) / dt + 1e-9))
            steps = [dt] * n_full
            if tb - ta - n_full * dt > 1e-9:
                steps.append(tb - ta - n_full * dt)
            grid = ta + np.cumsum(steps)
            path = self._integrate(x, n_full, dt, steps[n_full:], u)  # row 0 is x
            xs = path[1:]
            values = [w.values(path) for w in watch]
            first = None  # (interval, event) of the earliest crossing
            for w, g in zip(watch, values):
                hits = np.nonzero((g[:-1] > 0) & (g[1:] <= 0))[0]
                if hits.size and (first is None or hits[0] < first[0]):
                    first = (int(hits[0]), w)
            if first is not None:
                k, w = first
                x_end, tau = self._locate(w, path[k], u, steps[k])
                times += [grid[:k], np.array([(grid[k - 1] if k else ta) + tau])]
                states += [xs[:k], x_end[None, :]]
                accels.append(np.full(k + 1, u))
                return self._trajectory(times, states, accels, ended_by=w.event.name)
            times.append(grid); states.append(xs); accels.append(np.full(len(steps), u))
            x = xs[-1]
            latest["x"] = x
            if values:
                latest["secant"] = (ta, float(values[0][0]), float(grid[-1]), float(values[0][-1]))
        return self._trajectory(times, states, accels, ended_by=None)

    def _integrate(self, x0: np.ndarray, n_full: int, dt: float, remainder: list[float], u: float) -> np.ndarray:
        """x0 and the states after each of n_full steps of dt and then the remainder steps, drum acceleration u."""
        p = np.r_[self.start.parameter_vector, u]
        path = np.empty((1 + n_full + len(remainder), N_STATE))
        path[0] = x0
        if n_full:
            _evaluate(self._integrator(n_full, dt), {"x0": path[0], "p": p}, path[1:n_full + 1])
        for i, h in enumerate(remainder, start=n_full):
            _evaluate(self._integrator(1, h), {"x0": path[i], "p": p}, path[i + 1:i + 2])
        return path

    def _integrator(self, n_steps: int, h: float) -> ca.Function:
        tol = self.tolerances
        return _integrator(self.variant, n_steps, round(h, 12), tol.rtol, tol.atol, self.method, bool(tol.jit))

    def _locate(self, watch: "_EventWatch", x_k: np.ndarray, u_k: float, h: float) -> tuple[np.ndarray, float]:
        """State and time offset in [0, h] where the event crosses zero (Newton on the step length)."""
        p = self.start.parameter_vector
        tol = self.tolerances
        step = _variable_step(self.variant, tol.rtol, tol.atol, self.method, bool(tol.jit))
        tau, x = 0.0, x_k
        x_k = np.ascontiguousarray(x_k, dtype=float)
        for _ in range(30):
            g, rate = watch.value_and_rate(x, u_k)
            delta = -g / rate if rate < 0 else h - tau
            tau = float(np.clip(tau + delta, 0.0, h))
            x = np.empty(N_STATE)
            _evaluate(step, {"x0": x_k, "p": np.r_[p, u_k, tau]}, x)
            if abs(delta) < 1e-9:
                break
        return x, tau

    def _trajectory(self, times: list, states: list, accels: list, ended_by: str | None) -> Trajectory:
        t = np.concatenate(times)
        xs = np.vstack(states)
        u = np.concatenate(accels) if accels else np.zeros(1)
        y = evaluate_rows(self._kernels["outputs"], xs, u, self.start.parameter_vector).T.copy()
        outputs = {name: y[i] for i, name in enumerate(self.model.output_names)}
        return Trajectory(t, xs, u, outputs, self.params, self.variant, ended_by, self.start)


class _EventWatch:
    """One event of a run at its parameters: its value along a path (affine in x: one matrix product) and,
    at a state, its value and rate of change."""

    def __init__(self, variant: ModelVariant, event: Event, p: np.ndarray) -> None:
        self.event = event
        self._p = p
        self._value, self._rate, affine = _event_functions(variant, event)
        self._affine = None if affine is None else [np.array(v).ravel() for v in affine(p)]

    def values(self, xs: np.ndarray) -> np.ndarray:
        if self._affine is not None:
            c, g0 = self._affine
            return xs @ c + g0[0]
        return evaluate_rows(self._value, xs, None, self._p)[:, 0]

    def value_and_rate(self, x: np.ndarray, u: float) -> tuple[float, float]:
        out = np.empty(2)
        _evaluate(self._rate, {0: x, 1: np.array([u]), 2: self._p}, out)
        return float(out[0]), float(out[1])


def _table_edges(drive: SpeedTable, t_max_s: float, chunk_s: float) -> np.ndarray:
    """The pieces of a table run: its breakpoints and the multiples of chunk_s before t_max_s, then t_max_s."""
    edges = np.union1d(drive.breakpoints_s[drive.breakpoints_s < t_max_s], np.arange(0.0, t_max_s, chunk_s))
    return np.append(edges, t_max_s)


def _resolved_method(tolerances: Tolerances, variant: ModelVariant) -> str:
    """The integrator a simulator uses: the method asked for, or for "auto" DOP853 when it is available."""
    if tolerances.method != "auto":
        return tolerances.method
    if tolerances.jit:
        return "adams"
    return "dop853" if _dop853_available(variant) else "adams"


@lru_cache(maxsize=8)
def _dop853_available(variant: ModelVariant) -> bool:
    """Whether the compiled DOP853 and the variant's model load (compiled now, or found in the disk cache).

    Without a C compiler (and nothing cached) the answer is no, silently: the simulator then runs CVODES
    Adams, as before the compiled integrator existed. A compiler that fails is warned about."""
    try:
        dop853.driver()
        dop853.compiled_model(variant)
    except SimulationError as exc:
        if ccache.find_compiler() is not None:
            warnings.warn(f"the compiled DOP853 integrator is not available, simulating with CVODES Adams: {exc}",
                          RuntimeWarning, stacklevel=3)
        return False
    return True


def _compiled_events(variant: ModelVariant, events: tuple[Event, ...], p: np.ndarray
                     ) -> tuple[list[Event], tuple[np.ndarray, np.ndarray], dop853.CompiledFunction | None]:
    """The events in the driver's order (affine ones first), their rows c and offsets g0 at p, and the
    compiled values of the others (None if there are none)."""
    functions = [_event_functions(variant, e) for e in events]
    affine = [(e, f[2]) for e, f in zip(events, functions) if f[2] is not None]
    general = [e for e, f in zip(events, functions) if f[2] is None]
    rows = [[np.array(v).ravel() for v in f(p)] for _, f in affine]
    c = np.array([r[0] for r in rows]).reshape(-1, N_STATE)
    g0 = np.array([r[1][0] for r in rows])
    compiled = dop853.compiled_events(variant, tuple(general)) if general else None
    return [e for e, _ in affine] + general, (c, g0), compiled


def _cut(ta: float, tb: float, dt: float, secant: tuple[float, float, float, float] | None) -> float | None:
    """Where to end a table piece [ta, tb] early: on the output grid just past the end instant that the
    end function's secant over the previous piece predicts, or None to integrate the whole piece."""
    if secant is None:
        return None
    t0, g0, t1, g1 = secant
    if t1 - t0 < _MIN_SECANT_S or not g1 > 0 or not g1 < g0:
        return None
    t_end = t1 + g1 * (t1 - t0) / (g0 - g1)
    target = t_end + _CUT_MARGIN_S + _CUT_MARGIN_REL * max(t_end - ta, 0.0)
    if target > tb - _MIN_CUT_SAVING_S:
        return None
    quantum = max(int(round(_CUT_QUANTUM_S / dt)), 1)
    n = quantum * max(int(np.ceil((target - ta) / (quantum * dt) - 1e-9)), 1)
    return ta + n * dt if ta + n * dt < tb - 1e-9 else None


def _evaluate(f: ca.Function, args: dict, out: np.ndarray) -> None:
    """Evaluate f into the first output `out` (C-contiguous float64) without CasADi's DM conversions.

    args maps input names or indices to float64 arrays laid out as CasADi's column-major nonzeros."""
    buf, call = f.buffer()
    keep = []  # the buffer only holds pointers: keep converted arrays alive until the call
    for key, value in args.items():
        a = np.ascontiguousarray(value, dtype=float)
        keep.append(a)
        buf.set_arg(f.index_in(key) if isinstance(key, str) else key, memoryview(a))
    buf.set_res(0, memoryview(out))
    call()


_BLOCK = 256  # columns per mapped evaluation (maps are built once; building one for all columns costs more)


def evaluate_rows(f: ca.Function, xs: np.ndarray, u: np.ndarray | None, p: np.ndarray) -> np.ndarray:
    """A scalar- or vector-valued f(x, [u,] p) at each state of a trajectory, fast (blocks of a mapped f).

    Parameters
    ----------
    f : casadi.Function
        (x, u, p) -> (n_out,) or, with u None, (x, p) -> (n_out,).
    xs : ndarray
        States, (n, 10), `STATE_NAMES` columns.
    u : ndarray or None
        Drum acceleration [rad/s²] at each state, (n,); None for a function of (x, p).
    p : ndarray
        The parameter vector (`parameter_vector`).

    Returns
    -------
    ndarray
        (n, n_out) values.
    """
    n = xs.shape[0]
    n_out = f.size1_out(0)
    blocks = -(-n // _BLOCK)
    size = blocks * _BLOCK
    mapped = _mapped(f, _BLOCK)
    x_pad = np.empty((size, N_STATE))
    x_pad[:n] = xs
    x_pad[n:] = xs[-1]
    p_tile = np.tile(p, (_BLOCK, 1))
    y = np.empty((size, n_out))
    if u is not None:
        u_pad = np.empty(size)
        u_pad[:n] = u
        u_pad[n:] = u[-1]
    for b in range(blocks):
        rows = slice(b * _BLOCK, (b + 1) * _BLOCK)
        args = {0: x_pad[rows], 1: u_pad[rows], 2: p_tile} if u is not None else {0: x_pad[rows], 1: p_tile}
        _evaluate(mapped, args, y[rows])
    return y[:n]


@lru_cache(maxsize=64)
def _mapped(f: ca.Function, n: int) -> ca.Function:
    """f mapped over n columns (built once per function; the cache keeps f alive)."""
    return f.map(n)


def _cvodes_options(rtol: float, atol: float, method: str) -> dict:
    opts = {"abstol": atol, "reltol": rtol}
    if method == "adams":
        opts["linear_multistep_method"] = "adams"
    return opts


@lru_cache(maxsize=1024)  # a 150-interval schedule needs ~300 (steps, length) pairs
def _integrator(variant: ModelVariant, n_steps: int, h: float, rtol: float, atol: float,
                method: str = "adams", jit: bool = False) -> ca.Function:
    """CVODES over a uniform grid of n_steps intervals of h; p is the parameter vector and the drum acceleration.

    (A drum acceleration that changes on the grid, CasADi's "u", perturbs CVODES at the jumps by ~1e-5;
    pieces of constant acceleration, each its own call, integrate exactly.)
    """
    m = model_for(variant)
    if jit:
        dae = _kernels(variant, True)["dae"]
    else:
        dae = {"x": m.x_sym, "p": ca.vertcat(m.p_sym, m.u_sym), "ode": m.xdot_expr}
    opts = dict(_cvodes_options(rtol, atol, method), max_num_steps=100000)
    return ca.integrator("lowering", "cvodes", dae, 0.0, list(h * np.arange(1, n_steps + 1)), opts)


@lru_cache(maxsize=16)
def _variable_step(variant: ModelVariant, rtol: float, atol: float, method: str = "adams",
                   jit: bool = False) -> ca.Function:
    """CVODES over one step whose duration tau is the last entry of p (after the drum acceleration)."""
    m = model_for(variant)
    if jit:
        dae = _kernels(variant, True)["step_dae"]
    else:
        tau = ca.SX.sym("tau")
        dae = {"x": m.x_sym, "p": ca.vertcat(m.p_sym, m.u_sym, tau), "ode": tau * m.xdot_expr}
    return ca.integrator("end_step", "cvodes", dae, 0.0, 1.0, _cvodes_options(rtol, atol, method))


@lru_cache(maxsize=16)
def _event_functions(variant: ModelVariant, event: Event) -> tuple[ca.Function, ca.Function, ca.Function | None]:
    """An event's value g(x, p), [g, dg/dt](x, u, p) along the model's motion, and p -> (c, g0) with
    g = g0 + c.x when g is affine in x (else None)."""
    m = model_for(variant)
    g = event.value(m)
    value = ca.Function(f"{event.name}_value", [m.x_sym, m.p_sym], [g])
    c = ca.jacobian(g, m.x_sym)
    rate = ca.Function(f"{event.name}_rate", [m.x_sym, m.u_sym, m.p_sym], [ca.vertcat(g, ca.mtimes(c, m.xdot_expr))])
    if ca.depends_on(c, m.x_sym):
        return value, rate, None
    affine = ca.Function(f"{event.name}_affine", [m.p_sym], [c, ca.substitute(g, m.x_sym, ca.DM.zeros(N_STATE))])
    return value, rate, affine


@lru_cache(maxsize=8)
def _kernels(variant: ModelVariant, jit: bool) -> dict[str, ca.Function]:
    """The model functions a simulation evaluates: "outputs" (x, u, p), and when jit also the right-hand
    sides "dae" and "step_dae" (CasADi's dyn_in/dyn_out signature) with their Jacobians, all compiled
    from one C file (once: the library is kept in the disk cache, `dynamics.ccache`)."""
    m = model_for(variant)
    if not jit:
        return {"outputs": m.outputs}
    t, empty = ca.SX.sym("t"), ca.SX(0, 1)
    tau = ca.SX.sym("tau")
    prefix = f"tmm3m_{variant.cable}_{'unilateral' if variant.unilateral else 'bilateral'}"
    dae = ca.Function(f"{prefix}_dae", [t, m.x_sym, empty, ca.vertcat(m.p_sym, m.u_sym), empty],
                      [m.xdot_expr, empty, empty, empty], ca.dyn_in(), ca.dyn_out())
    step_dae = ca.Function(f"{prefix}_step_dae", [t, m.x_sym, empty, ca.vertcat(m.p_sym, m.u_sym, tau), empty],
                           [tau * m.xdot_expr, empty, empty, empty], ca.dyn_in(), ca.dyn_out())
    outputs = ca.Function(f"{prefix}_outputs", [m.x_sym, m.u_sym, m.p_sym], [m.outputs(m.x_sym, m.u_sym, m.p_sym)])
    library = str(ccache.casadi_library(f"{prefix}_jit", [dae, dae.jacobian(), step_dae, step_dae.jacobian(), outputs]))
    return {name: ca.external(f.name(), library) for name, f in
            (("dae", dae), ("step_dae", step_dae), ("outputs", outputs))}
