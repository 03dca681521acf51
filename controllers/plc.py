"""The automation's control law as a PLC runs it, one tick at a time: in Python (the reference) and as
CasADi-generated C with one `step` function (what goes on the target), the two checked against each other.

A tick takes the instruments' readings (`Readings`: NaN where an instrument delivers nothing) and returns the
drum-speed command [rad/s at the drum, for the design bridge]: the angle schedule read ahead by the drive's
lag, the damping loop's correction on the load pin, the brake latch at horizontal, and the supervision with
its controlled stop (`controllers.supervision`). The drive and the bridge's ratio are the plant's, not the
PLC's (`controllers.automation`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from dynamics.dop853 import NativeFunction

from .angle_schedule import AngleSchedule
from .damping import GainSchedule
from .supervision import FROZEN_SAMPLES, INDEX_TOLERANCE_COUNTS, SPIKE_N, FaultEvent, Supervisor, _TURNING_RAD_S

__all__ = ["PlcConstants", "Readings", "PythonPlc", "CompiledPlc", "SUPERVISED"]

#: The faults the compiled PLC flags, in the order of its flag outputs.
SUPERVISED = (("span_inclinometer", "dropout"), ("span_inclinometer", "stuck"), ("load_pin", "dropout"),
              ("load_pin", "freeze"), ("load_pin", "spike"), ("drum_encoder", "lost_counts"))


@dataclass(frozen=True)
class PlcConstants:
    """What the PLC is configured with.

    Parameters
    ----------
    end_angle_rad : float
        The centroid line's angle at horizontal on the design bridge [rad].
    lag_s : float
        The drive's lag plus the inclinometer's delay [s]: how far ahead the table is read.
    encoder_age_s : float
        The encoder reading's age at most [s] (a tick and its delay).
    drum_start_rad : float
        The drum's angle at the start [rad] (the encoder's zero).
    stop_decel_rad_s2 : float
        The controlled stop's deceleration [rad/s²].
    counts_per_turn : int
        The encoder's counts per drum turn.
    sample_time_s : float
        The tick [s].
    """

    end_angle_rad: float
    lag_s: float
    encoder_age_s: float
    drum_start_rad: float
    stop_decel_rad_s2: float
    counts_per_turn: int
    sample_time_s: float


@dataclass(frozen=True)
class Readings:
    """One tick's readings (NaN: none delivered).

    Parameters
    ----------
    angle_rad : float
        The span inclinometer [rad].
    angle_fresh : bool
        It is a new sample.
    tension_N : float
        The load pin [N].
    tension_fresh : bool
        It is a new sample.
    drum_speed_rad_s : float
        The drum speed from the encoder [rad/s].
    encoder_rad : float
        The encoder's angle [rad].
    index_rad : float
        The drum's angle as its index mark tells it [rad].
    hinge_rad : float
        The span's joint angle from the hinge encoder [rad] (the damping gains' index).
    """

    angle_rad: float
    angle_fresh: bool
    tension_N: float
    tension_fresh: bool
    drum_speed_rad_s: float
    encoder_rad: float
    index_rad: float
    hinge_rad: float


def _value(x: float) -> float | None:
    return None if math.isnan(x) else x


class PythonPlc:
    """The law in Python, tick by tick: the reference the compiled one is checked against.

    Parameters
    ----------
    schedule : AngleSchedule
        The angle-indexed schedule.
    gains : GainSchedule or None
        The damping loop's gains; None: no damping loop.
    constants : PlcConstants
        The PLC's configuration.
    """

    def __init__(self, schedule: AngleSchedule, gains: GainSchedule | None, constants: PlcConstants) -> None:
        self.schedule, self.gains, self.k = schedule, gains, constants
        self.supervisor = Supervisor(constants.counts_per_turn)
        self._landed, self._trip, self._last, self._high_pass = False, None, None, 0.0

    @property
    def log(self) -> list[FaultEvent]:
        """The faults seen, in order."""
        return self.supervisor.log

    def step(self, t_s: float, r: Readings) -> float:
        """The drum-speed command [rad/s] for one tick."""
        k, sup = self.k, self.supervisor
        measured, tension = _value(r.angle_rad), _value(r.tension_N)
        speed = _value(r.drum_speed_rad_s)
        known_speed = 0.0 if speed is None else speed
        sup.check(t_s, "span_inclinometer", measured, r.angle_fresh, known_speed)
        sup.check(t_s, "load_pin", tension, r.tension_fresh, known_speed)
        sup.check_index(t_s, r.index_rad, _value(r.encoder_rad), k.drum_start_rad, known_speed * k.encoder_age_s)
        above = math.inf if measured is None else measured - k.end_angle_rad
        self._landed = self._landed or (above <= 0.0 and t_s > 0.0)
        if sup.tripped and self._trip is None:  # a fault: a controlled stop, then hold
            self._trip = (t_s, known_speed)
        stop = self._landed or measured is None or self._trip is not None
        command = 0.0 if stop else self.schedule.command_rad_s(t_s, above, known_speed * k.lag_s)
        if self._trip is not None and not self._landed:
            command = max(self._trip[1] - k.stop_decel_rad_s2 * (t_s - self._trip[0]), 0.0)
        self._landed = self._landed or (command == 0.0 and t_s > 0.0 and measured is not None)
        if self.gains is not None and tension is not None and command > 0.0:  # the washout: no static part
            gain, washout = self.gains.at(r.hinge_rad)
            last = tension if self._last is None else self._last
            self._high_pass = (self._high_pass + tension - last) / (1.0 + washout * k.sample_time_s)
            self._last = tension
            command = max(command + gain * self._high_pass, 0.0)
        return command


_MEMORY = ("landed", "tripped", "trip_t", "trip_v", "filter_has_last", "filter_last", "high_pass",
           "angle_has", "angle_last", "angle_repeats", "tension_has", "tension_last", "tension_repeats",
           "next_index_turn") + tuple(f"seen_{s}_{f}" for s, f in SUPERVISED)


#: The compiled step's readings: each instrument's value (0 where it delivers none) and its flags.
_READINGS = ("angle", "angle_valid", "angle_fresh", "tension", "tension_valid", "tension_fresh", "speed", "speed_valid",
             "encoder", "encoder_valid", "index", "hinge")


def _table(name: str, x: np.ndarray, y: np.ndarray):
    """Linear interpolation in x (increasing), held outside its range as np.interp does (CasADi's own
    interpolant would extrapolate)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    f = ca.interpolant(name, "linear", [x], y)
    return lambda v: f(ca.fmin(ca.fmax(v, float(x[0])), float(x[-1])))


def plc_step_function(schedule: AngleSchedule, gains: GainSchedule | None, k: PlcConstants) -> ca.Function:
    """The law of `PythonPlc.step` as one CasADi function (t, readings, memory) -> (command, memory').

    Parameters
    ----------
    schedule : AngleSchedule
        The angle-indexed schedule (its tables become constants of the code).
    gains : GainSchedule or None
        The damping loop's gains; None: no damping loop.
    k : PlcConstants
        The PLC's configuration.

    Returns
    -------
    casadi.Function
        ``tmm3m_plc_step``: inputs t [s], readings (`_READINGS`: values, and 0/1 flags for valid and fresh)
        and memory (`_MEMORY`); outputs the command [rad/s] and the new memory.
    """
    t, rd, m = ca.SX.sym("t"), ca.SX.sym("readings", len(_READINGS)), ca.SX.sym("memory", len(_MEMORY))
    mem = dict(zip(_MEMORY, ca.vertsplit(m)))
    r = dict(zip(_READINGS, ca.vertsplit(rd)))
    angle, angle_fresh, tension, tension_fresh = r["angle"], r["angle_fresh"], r["tension"], r["tension_fresh"]
    speed_in, encoder, index, hinge = r["speed"], r["encoder"], r["index"], r["hinge"]
    valid = {name: r[f"{name}_valid"] > 0.5 for name in ("angle", "tension", "speed", "encoder")}
    speed = ca.if_else(valid["speed"], speed_in, 0.0)
    new = dict(mem)
    seen = {key: mem[f"seen_{key[0]}_{key[1]}"] for key in SUPERVISED}

    def supervise(sensor, value, fresh, tag, frozen_name, spike):
        ok = valid[tag]
        dropout = ca.logic_and(ca.logic_not(ok), mem[f"{tag}_has"])
        compare = ca.logic_and(ca.logic_and(fresh, ok), mem[f"{tag}_has"])
        repeats = ca.if_else(compare, ca.if_else(value == mem[f"{tag}_last"], mem[f"{tag}_repeats"] + 1, 0.0),
                             mem[f"{tag}_repeats"])
        frozen = ca.logic_and(ca.logic_and(compare, repeats >= FROZEN_SAMPLES), ca.fabs(speed) > _TURNING_RAD_S)
        fresh_ok = ca.logic_and(fresh, ok)
        new[f"{tag}_repeats"] = repeats
        new[f"{tag}_last"] = ca.if_else(fresh_ok, value, mem[f"{tag}_last"])
        new[f"{tag}_has"] = ca.logic_or(mem[f"{tag}_has"], fresh_ok)
        seen[(sensor, "dropout")] = ca.logic_or(seen[(sensor, "dropout")], dropout)
        seen[(sensor, frozen_name)] = ca.logic_or(seen[(sensor, frozen_name)], frozen)
        if spike:
            jump = ca.logic_and(compare, ca.fabs(value - mem[f"{tag}_last"]) > SPIKE_N)
            seen[(sensor, "spike")] = ca.logic_or(seen[(sensor, "spike")], jump)

    supervise("span_inclinometer", angle, angle_fresh, "angle", "stuck", False)
    supervise("load_pin", tension, tension_fresh, "tension", "freeze", True)
    turn = 2 * math.pi
    passed = ca.logic_and(valid["encoder"], index - k.drum_start_rad >= mem["next_index_turn"] * turn)
    off = (ca.fabs(ca.if_else(valid["encoder"], encoder, 0.0) - index) - ca.fabs(speed * k.encoder_age_s)) \
        * k.counts_per_turn / turn
    new["next_index_turn"] = ca.if_else(passed, mem["next_index_turn"] + 1, mem["next_index_turn"])
    seen[("drum_encoder", "lost_counts")] = ca.logic_or(seen[("drum_encoder", "lost_counts")],
                                                        ca.logic_and(passed, off > INDEX_TOLERANCE_COUNTS))
    tripped = ca.logic_or(mem["tripped"], sum(seen.values()) > 0)

    above = ca.if_else(valid["angle"], angle - k.end_angle_rad, ca.inf)
    landed = ca.logic_or(mem["landed"], ca.logic_and(above <= 0.0, t > 0.0))
    start_trip = ca.logic_and(tripped, ca.logic_not(mem["tripped"]))
    trip_t = ca.if_else(start_trip, t, mem["trip_t"])
    trip_v = ca.if_else(start_trip, speed, mem["trip_v"])
    stop = ca.logic_or(ca.logic_or(landed, ca.logic_not(valid["angle"])), tripped)
    ahead = above - schedule.span_per_drum_rad_rad * ca.fmax(speed * k.lag_s, 0.0)
    ramp = _table("plc_start_ramp", schedule.start_t_s, schedule.start_drum_speed_rad_s)(t)
    table = _table("plc_angle_table", schedule.span_angle_rad[::-1], schedule.drum_speed_rad_s[::-1])(ahead)
    scheduled = ca.if_else(ahead > 0.0, ca.fmin(ramp, table), 0.0)
    command = ca.if_else(stop, 0.0, scheduled)
    command = ca.if_else(ca.logic_and(tripped, ca.logic_not(landed)),
                         ca.fmax(trip_v - k.stop_decel_rad_s2 * (t - trip_t), 0.0), command)
    landed = ca.logic_or(landed, ca.logic_and(ca.logic_and(command == 0.0, t > 0.0), valid["angle"]))
    if gains is not None:
        w = ca.fmin(ca.fmax(hinge, float(gains.omega_rad[0])), float(gains.omega_rad[-1]))
        gain = ca.exp(_table("plc_log_gain", gains.omega_rad, np.log(gains.gain_rad_s_per_N))(w))
        washout = _table("plc_washout", gains.omega_rad, gains.washout_rad_s)(w)
        active = ca.logic_and(valid["tension"], command > 0.0)
        last = ca.if_else(mem["filter_has_last"], mem["filter_last"], tension)
        high_pass = (mem["high_pass"] + tension - last) / (1.0 + washout * k.sample_time_s)
        new["high_pass"] = ca.if_else(active, high_pass, mem["high_pass"])
        new["filter_last"] = ca.if_else(active, tension, mem["filter_last"])
        new["filter_has_last"] = ca.logic_or(mem["filter_has_last"], active)
        command = ca.if_else(active, ca.fmax(command + gain * high_pass, 0.0), command)
    new.update({"landed": landed, "tripped": tripped, "trip_t": trip_t, "trip_v": trip_v})
    new.update({f"seen_{s}_{f}": seen[(s, f)] for s, f in SUPERVISED})
    return ca.Function("tmm3m_plc_step", [t, rd, m], [command, ca.vertcat(*(new[name] for name in _MEMORY))],
                       ["t", "readings", "memory"], ["command", "memory_next"])


def _single_output(step: ca.Function) -> ca.Function:
    """The step with its two outputs stacked in one vector (the compiled call's one output)."""
    t, rd, m = step.sx_in()
    command, memory = step(t, rd, m)
    return ca.Function("tmm3m_plc_step_flat", [t, rd, m], [ca.vertcat(command, memory)])


class CompiledPlc:
    """The law as generated C: one `step` call a tick through ctypes (`dynamics.dop853.NativeFunction`).

    Parameters
    ----------
    schedule : AngleSchedule
        The angle-indexed schedule.
    gains : GainSchedule or None
        The damping loop's gains; None: no damping loop.
    constants : PlcConstants
        The PLC's configuration.

    Raises
    ------
    SimulationError
        If no C compiler is there (and the code is not cached).
    """

    def __init__(self, schedule: AngleSchedule, gains: GainSchedule | None, constants: PlcConstants) -> None:
        self.function = plc_step_function(schedule, gains, constants)
        self._call = NativeFunction(_single_output(self.function))
        self._memory = np.zeros(len(_MEMORY))
        self._memory[_MEMORY.index("next_index_turn")] = 1.0
        self._readings = np.zeros(len(_READINGS))
        self.log: list[FaultEvent] = []

    def step(self, t_s: float, r: Readings) -> float:
        """The drum-speed command [rad/s] for one tick (the log gets each fault the tick first flags)."""
        values = (r.angle_rad, r.tension_N, r.drum_speed_rad_s, r.encoder_rad)
        (a, av), (tn, tv), (sp, sv), (en, ev) = ((0.0, 0.0) if math.isnan(v) else (v, 1.0) for v in values)
        self._readings[:] = (a, av, float(r.angle_fresh), tn, tv, float(r.tension_fresh), sp, sv, en, ev,
                             r.index_rad, r.hinge_rad)
        out = self._call(t_s, self._readings, self._memory)
        first = len(_MEMORY) - len(SUPERVISED)
        for j, (sensor, fault) in enumerate(SUPERVISED):
            if out[1 + first + j] > 0.5 and self._memory[first + j] < 0.5:
                self.log.append(FaultEvent(float(t_s), sensor, fault))
        self._memory[:] = out[1:]
        return float(out[0])
