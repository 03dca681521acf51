"""The PLC: the angle-schedule law and the safety layer, each one CasADi function, and their composition
generated to C with one `step` function (what goes on the target).

The law (`angle_law_function`) takes a tick's readings (`controllers.safety.reading_vector`) and returns the
drum-speed command [rad/s at the drum, for the design bridge]: the angle schedule read ahead by the drive's lag,
and on the load pin the damping loop's washed-out correction; and whether its feed has ended (the schedule at
zero: the safety layer then latches the landing). `AngleScheduleController` runs it in the loop;
`CompiledPlc` is law + safety layer as one generated C function, replayed against the loop's record.
"""
from __future__ import annotations

import hashlib

import casadi as ca
import numpy as np

from dynamics import compiled
from dynamics.compiled import NativeFunction

from .angle_schedule import AngleSchedule
from .damping import GainSchedule
from .safety import (READING_INSTRUMENTS, SafetyConfig, initial_memory, safety_function, split_readings,
                     supervisor_function)

__all__ = ["ANGLE_LAW_INSTRUMENTS", "LAW_MEMORY", "LAW_TABLE_COLUMNS", "LAW_TABLE_CONFIG", "AngleScheduleController",
           "CompiledPlc", "angle_law_function", "angle_law_table_function", "law_table_config", "law_table_sizes",
           "plc_function"]

#: The instruments the angle law's loop reads, in the order they draw their noise (the chassis inclinometer for the
#: safety layer's substitute of the span angle, `controllers.redundancy`).
ANGLE_LAW_INSTRUMENTS = ("span_inclinometer", "load_pin", "drum_speed", "drum_encoder", "drum_index", "hinge_encoder",
                         "chassis_level")
#: The law's state: the damping loop's washout filter.
LAW_MEMORY = ("filter_has_last", "filter_last", "high_pass")


def _table(name: str, x: np.ndarray, y: np.ndarray):
    """Linear interpolation in x (increasing), held outside its range as np.interp does (CasADi's own
    interpolant would extrapolate)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    f = ca.interpolant(name, "linear", [x], y)
    return lambda v: f(ca.fmin(ca.fmax(v, float(x[0])), float(x[-1])))


def _symbolic_table(name: str, x: ca.SX, y: ca.SX):
    """`_table` with its points symbolic (CasADi's parametric interpolant), held outside its range the same way."""
    f = ca.interpolant(name, "linear", [x.numel()], 1)
    return lambda v: f(ca.fmin(ca.fmax(v, x[0]), x[-1]), x, y)


def _law_graph(t, rd, m, lag_s, sample_time_s, end_angle_rad, span_per_drum, ramp, table, gains):
    """The law's expressions: (command, done, memory') from a tick's symbols and its tables.

    ramp(t) and table(angle ahead) are the start ramp and the angle table; gains None, or (omega low, omega high,
    log gain(omega), washout(omega)) of the damping loop."""
    mem = dict(zip(LAW_MEMORY, ca.vertsplit(m)))
    r = split_readings(rd)
    valid = {tag: r[tag][1] > 0.5 for tag in r}
    speed = ca.if_else(valid["speed"], r["speed"][0], 0.0)
    above = r["angle"][0] - end_angle_rad
    ahead = above - span_per_drum * ca.fmax(speed * lag_s, 0.0)
    scheduled = ca.if_else(ahead > 0.0, ca.fmin(ramp(t), table(ahead)), 0.0)
    feed = ca.if_else(valid["angle"], scheduled, 0.0)
    done = ca.logic_and(valid["angle"], scheduled == 0.0)
    command, new = feed, dict(mem)
    if gains is not None:
        omega_low, omega_high, log_gain, washout_of = gains
        tension = r["tension"][0]
        w = ca.fmin(ca.fmax(r["hinge"][0], omega_low), omega_high)
        gain = ca.exp(log_gain(w))
        washout = washout_of(w)
        active = ca.logic_and(valid["tension"], feed > 0.0)
        last = ca.if_else(mem["filter_has_last"], mem["filter_last"], tension)
        high_pass = (mem["high_pass"] + tension - last) / (1.0 + washout * sample_time_s)
        new["high_pass"] = ca.if_else(active, high_pass, mem["high_pass"])
        new["filter_last"] = ca.if_else(active, tension, mem["filter_last"])
        new["filter_has_last"] = ca.logic_or(mem["filter_has_last"], active)
        command = ca.if_else(active, ca.fmax(feed + gain * high_pass, 0.0), feed)
    return command, done, ca.vertcat(*(new[n] for n in LAW_MEMORY))


def _law_symbols():
    return (ca.SX.sym("t"), ca.SX.sym("readings", 3 * len(READING_INSTRUMENTS)), ca.SX.sym("memory", len(LAW_MEMORY)))


def angle_law_function(schedule: AngleSchedule, gains: GainSchedule | None) -> ca.Function:
    """The angle-schedule law as one CasADi function (t, readings, memory, config) -> (command, done, memory').

    Parameters
    ----------
    schedule : AngleSchedule
        The angle-indexed schedule (its tables become constants of the code).
    gains : GainSchedule or None
        The damping loop's gains by span angle; None: no damping loop.

    Returns
    -------
    casadi.Function
        ``tmm3m_angle_law_<hash of the tables>``: the drum-speed command [rad/s], done (1: the schedule is at zero
        on a valid angle) and the new memory (`LAW_MEMORY`); config is (lag_s: how far ahead the table is read,
        the drive's lag plus the inclinometer's delay [s]; sample_time_s: the tick, the washout's backward Euler
        step [s]).
    """
    t, rd, m = _law_symbols()
    c = ca.SX.sym("config", 2)
    ramp = _table("plc_start_ramp", schedule.start_t_s, schedule.start_drum_speed_rad_s)
    table = _table("plc_angle_table", schedule.span_angle_rad[::-1], schedule.drum_speed_rad_s[::-1])
    damping = None if gains is None else (
        float(gains.omega_rad[0]), float(gains.omega_rad[-1]),
        _table("plc_log_gain", gains.omega_rad, np.log(gains.gain_rad_s_per_N)),
        _table("plc_washout", gains.omega_rad, gains.washout_rad_s))
    command, done, memory = _law_graph(t, rd, m, c[0], c[1], schedule.params.end_centroid_angle_rad,
                                       schedule.span_per_drum_rad_rad, ramp, table, damping)
    return ca.Function(f"tmm3m_angle_law_{_fingerprint(schedule, gains)}", [t, rd, m, c], [command, done, memory],
                       ["t", "readings", "memory", "config"], ["command", "done", "memory_next"])


def law_table_sizes(schedule: AngleSchedule, gains: GainSchedule | None) -> tuple[int, int, int]:
    """The rows of a schedule's start ramp, angle table and gain table (0: no damping loop).

    Parameters
    ----------
    schedule : AngleSchedule
        The angle-indexed schedule.
    gains : GainSchedule or None
        The damping loop's gains; None: none.

    Returns
    -------
    tuple of int
        (ramp rows, angle-table rows, gain rows), what `angle_law_table_function` is built for.
    """
    return schedule.start_t_s.size, schedule.span_angle_rad.size, 0 if gains is None else gains.omega_rad.size


#: The entries of `angle_law_table_function`'s config before its tables, and each table's columns in order.
LAW_TABLE_CONFIG = ("lag_s", "sample_time_s", "end_centroid_angle_rad", "span_per_drum_rad_rad")
LAW_TABLE_COLUMNS = {"ramp": ("start_t_s", "start_drum_speed_rad_s"), "angle": ("span_angle_rad", "drum_speed_rad_s"),
                     "gains": ("omega_rad", "log_gain_rad_s_per_N", "washout_rad_s")}


def angle_law_table_function(n_ramp: int, n_angle: int, n_gains: int) -> ca.Function:
    """The angle law with its tables in its config instead of in its code (`angle_law_function`'s graph).

    One generated code serves every schedule of these sizes: a PLC whose recipe is loaded as parameters.

    Parameters
    ----------
    n_ramp, n_angle, n_gains : int
        The rows of the start ramp, the angle table and the gain table (0: no damping loop), `law_table_sizes`.

    Returns
    -------
    casadi.Function
        (t, readings, memory, config) -> (command, done, memory') as `angle_law_function`; config is
        `LAW_TABLE_CONFIG`, then the tables' columns (`LAW_TABLE_COLUMNS`; the angle table by increasing angle),
        `law_table_config` builds it.
    """
    t, rd, m = _law_symbols()
    columns = [(name, column) for name, n in (("ramp", n_ramp), ("angle", n_angle), ("gains", n_gains)) if n
               for column in LAW_TABLE_COLUMNS[name]]
    sizes = {"ramp": n_ramp, "angle": n_angle, "gains": n_gains}
    c = ca.SX.sym("config", len(LAW_TABLE_CONFIG) + sum(sizes[name] for name, _ in columns))
    head = dict(zip(LAW_TABLE_CONFIG, ca.vertsplit(c[:len(LAW_TABLE_CONFIG)])))
    data, at = {}, len(LAW_TABLE_CONFIG)
    for name, column in columns:
        data[column], at = c[at:at + sizes[name]], at + sizes[name]
    ramp = _symbolic_table("plc_start_ramp", data["start_t_s"], data["start_drum_speed_rad_s"])
    table = _symbolic_table("plc_angle_table", data["span_angle_rad"], data["drum_speed_rad_s"])
    damping = None if not n_gains else (
        data["omega_rad"][0], data["omega_rad"][-1],
        _symbolic_table("plc_log_gain", data["omega_rad"], data["log_gain_rad_s_per_N"]),
        _symbolic_table("plc_washout", data["omega_rad"], data["washout_rad_s"]))
    command, done, memory = _law_graph(t, rd, m, head["lag_s"], head["sample_time_s"], head["end_centroid_angle_rad"],
                                       head["span_per_drum_rad_rad"], ramp, table, damping)
    return ca.Function(f"tmm3m_angle_law_tables_{n_ramp}_{n_angle}_{n_gains}", [t, rd, m, c], [command, done, memory],
                       ["t", "readings", "memory", "config"], ["command", "done", "memory_next"])


def law_table_config(schedule: AngleSchedule, gains: GainSchedule | None, lag_s: float,
                     sample_time_s: float) -> dict[str, np.ndarray]:
    """`angle_law_table_function`'s config by name: `LAW_TABLE_CONFIG`'s numbers and the tables' columns.

    Parameters
    ----------
    schedule : AngleSchedule
        The angle-indexed schedule.
    gains : GainSchedule or None
        The damping loop's gains; None: none.
    lag_s, sample_time_s : float
        As `AngleScheduleController`.

    Returns
    -------
    dict of str to ndarray
        In the config's order (concatenated, it is the config vector).
    """
    out = {"lag_s": np.array([lag_s]), "sample_time_s": np.array([sample_time_s]),
           "end_centroid_angle_rad": np.array([schedule.params.end_centroid_angle_rad]),
           "span_per_drum_rad_rad": np.array([schedule.span_per_drum_rad_rad]),
           "start_t_s": schedule.start_t_s, "start_drum_speed_rad_s": schedule.start_drum_speed_rad_s,
           "span_angle_rad": schedule.span_angle_rad[::-1], "drum_speed_rad_s": schedule.drum_speed_rad_s[::-1]}
    if gains is not None:
        out.update({"omega_rad": gains.omega_rad, "log_gain_rad_s_per_N": np.log(gains.gain_rad_s_per_N),
                    "washout_rad_s": gains.washout_rad_s})
    return {name: np.asarray(value, dtype=float) for name, value in out.items()}


def _fingerprint(schedule: AngleSchedule, gains: GainSchedule | None) -> str:
    """A short hash of the tables a law is generated from (its code's name)."""
    arrays = [schedule.span_angle_rad, schedule.drum_speed_rad_s, schedule.start_t_s, schedule.start_drum_speed_rad_s,
              np.array([schedule.span_per_drum_rad_rad, schedule.params.end_centroid_angle_rad])]
    if gains is not None:
        arrays += [gains.omega_rad, gains.gain_rad_s_per_N, gains.washout_rad_s]
    digest = hashlib.sha1(b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in arrays))
    return digest.hexdigest()[:12]


_LAWS: dict[tuple[str, bool | None], tuple[ca.Function, object]] = {}


def _law(schedule: AngleSchedule, gains: GainSchedule | None, compiled_code: bool | None):
    """The law's function and its fast call, built once per tables and policy in a process."""
    key = (_fingerprint(schedule, gains), compiled_code)
    if key not in _LAWS:
        f = angle_law_function(schedule, gains)
        _LAWS[key] = f, compiled.function(f, compiled_code)
    return _LAWS[key]


_TABLE_LAWS: dict[tuple[tuple[int, int, int], bool | None], tuple[ca.Function, object]] = {}


def _table_law(sizes: tuple[int, int, int], compiled_code: bool | None):
    """The law with its tables in its config and its fast call, built once per table sizes and policy."""
    key = (sizes, compiled_code)
    if key not in _TABLE_LAWS:
        f = angle_law_table_function(*sizes)
        _TABLE_LAWS[key] = f, compiled.function(f, compiled_code)
    return _TABLE_LAWS[key]


def plc_function(law: ca.Function, safety: ca.Function, supervisor: ca.Function) -> ca.Function:
    """The law through the safety layer as one function (t, readings, memory, config) -> [command; memory'] (the
    law's memory then the safety layer's; the law's config then the safety layer's): what the target runs each
    tick. The law gets the supervisor's readings (a lost instrument's substitute), the safety layer the raw ones.

    Parameters
    ----------
    law : casadi.Function
        `angle_law_function`.
    safety : casadi.Function
        `controllers.safety.safety_function`.
    supervisor : casadi.Function
        `controllers.safety.supervisor_function`.

    Returns
    -------
    casadi.Function
        ``tmm3m_plc_step``, one flat output.
    """
    t, rd = law.sx_in(0), law.sx_in(1)
    n_law, n_config = law.nnz_in(2), law.nnz_in(3)
    m = ca.SX.sym("memory", n_law + safety.nnz_in(4))
    c = ca.SX.sym("config", n_config + safety.nnz_in(5))
    supervised = supervisor(t, rd, m[n_law:], c[n_config:])
    command, done, law_next = law(t, supervised, m[:n_law], c[:n_config])
    out, safety_next = safety(t, rd, command, done, m[n_law:], c[n_config:])
    return ca.Function(f"tmm3m_plc_step_{law.name().rsplit('_', 1)[-1]}", [t, rd, m, c],
                       [ca.vertcat(out, law_next, safety_next)], ["t", "readings", "memory", "config"], ["step"])


class AngleScheduleController:
    """The angle-schedule law in the loop: `step` once a tick (its state the washout filter, `memory`).

    Parameters
    ----------
    schedule : AngleSchedule
        The angle-indexed schedule.
    gains : GainSchedule or None
        The damping loop's gains; None: none.
    lag_s : float
        How far ahead the table is read [s] (the drive's lag plus the inclinometer's delay).
    sample_time_s : float
        The tick [s].
    compiled_code : bool or None
        `dynamics.compiled.function`'s choice (None: C where a compiler is found).
    tables_in_config : bool
        The tables in the law's config (`angle_law_table_function`: one generated code for every schedule of the
        same sizes, for a schedule made at run time) instead of in its code (`angle_law_function`).
    """

    instruments = ANGLE_LAW_INSTRUMENTS

    def __init__(self, schedule: AngleSchedule, gains: GainSchedule | None, lag_s: float, sample_time_s: float,
                 compiled_code: bool | None = None, tables_in_config: bool = False) -> None:
        self.schedule, self.gains, self.lag_s, self.sample_time_s = schedule, gains, lag_s, sample_time_s
        if tables_in_config:
            self.function, self._call = _table_law(law_table_sizes(schedule, gains), compiled_code)
            self.config = np.concatenate(list(law_table_config(schedule, gains, lag_s, sample_time_s).values()))
        else:
            self.function, self._call = _law(schedule, gains, compiled_code)
            self.config = np.array([lag_s, sample_time_s], dtype=float)
        self.memory = np.zeros(len(LAW_MEMORY))

    @property
    def design_transmission_ratio(self) -> float:
        """The ratio the command is turned into engine rpm with (the design bridge's) [-]."""
        return self.schedule.params.transmission_ratio

    @property
    def state(self) -> dict[str, float]:
        """The law's state by name (`LAW_MEMORY`)."""
        return dict(zip(LAW_MEMORY, self.memory.tolist()))

    def reset(self) -> None:
        """A new run: the filter at rest."""
        self.memory = np.zeros(len(LAW_MEMORY))

    def step(self, tick, estimator, safety) -> tuple[float, bool]:
        """The drum-speed command [rad/s] and whether the feed has ended, for one tick.

        Parameters
        ----------
        tick : controllers.loop.Tick
            The tick's time and readings.
        estimator : object or None
            Unused (the law reads its instruments directly).
        safety : SafetyLayer
            Unused (the safety layer acts on the command after the law).

        Returns
        -------
        tuple of float and bool
            The command and done.
        """
        command, done, self.memory = self.evaluate(tick.t_s, tick.vector, self.memory)
        return command, done

    def evaluate(self, t_s: float, readings: np.ndarray, memory: np.ndarray) -> tuple[float, bool, np.ndarray]:
        """The law at one tick on a given memory, which it leaves as it was (the caller keeps the law's state).

        Parameters
        ----------
        t_s : float
            The tick's time [s].
        readings : ndarray
            The readings the law gets (`reading_vector`: the supervisor's, a lost instrument's substitute in a
            degraded mode).
        memory : ndarray
            The law's state before the tick (`LAW_MEMORY`).

        Returns
        -------
        tuple
            The command [rad/s], done and the law's state after the tick.
        """
        out = self._call(t_s, readings, memory, self.config)
        return float(out[0]), bool(out[1] > 0.5), np.asarray(out[2:], dtype=float)


class CompiledPlc:
    """Law + safety layer as one generated C function (`plc_function`), stepped through ctypes.

    Parameters
    ----------
    schedule : AngleSchedule
        The angle-indexed schedule.
    gains : GainSchedule or None
        The damping loop's gains; None: none.
    lag_s, sample_time_s : float
        As `AngleScheduleController`.
    safety : SafetyConfig
        The safety layer's configuration.

    Raises
    ------
    SimulationError
        If no C compiler is there (and the code is not cached).
    """

    def __init__(self, schedule: AngleSchedule, gains: GainSchedule | None, lag_s: float, sample_time_s: float,
                 safety: SafetyConfig) -> None:
        self.function = plc_function(angle_law_function(schedule, gains), safety_function(), supervisor_function())
        self._call = NativeFunction(self.function)
        self.config = np.concatenate([[lag_s, sample_time_s], safety.vector()])
        self.memory = np.concatenate([np.zeros(len(LAW_MEMORY)), initial_memory()])

    def step(self, t_s: float, readings: np.ndarray) -> float:
        """The drum-speed command for one tick.

        Parameters
        ----------
        t_s : float
            The tick [s].
        readings : ndarray
            Its readings (`reading_vector`).

        Returns
        -------
        float
            The command [rad/s].
        """
        out = self._call(t_s, readings, self.memory, self.config)
        self.memory = out[1:]
        return float(out[0])

    def replay(self, t_s: np.ndarray, readings: np.ndarray) -> np.ndarray:
        """The commands [rad/s] for a recorded run's ticks (rows of readings), from power-on.

        Parameters
        ----------
        t_s : ndarray
            The ticks [s], pre-start (< 0) included.
        readings : ndarray
            Each tick's readings (`reading_vector`), one row a tick.

        Returns
        -------
        ndarray
            The command of each tick.
        """
        return np.array([self.step(float(t), row) for t, row in zip(t_s, readings)])
