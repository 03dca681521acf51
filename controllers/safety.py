"""The safety layer, defined once: one CasADi function of (time, readings, the controller's command, its state)
that every controller's command passes through, evaluated from Python and generated to C from the same graph.

It holds, in order of authority:

- **the pre-start interlock**: before the brake releases (t < 0, the drum held), it averages the load pin, the
  anemometer and the chassis inclinometer and checks that every instrument delivers; at t = 0 it refuses the
  start (the drum stays held for good) when the measured start tension is over the limit less its uncertainty,
  the mean wind or the slope is outside the loaded schedule's `OperatingRange` less theirs, or an instrument
  gave no reading (`INTERLOCK_RULES`; each refusal logged with its margin);
- **the fault checks** of `controllers.faults` (dropout, frozen, spike, lost counts, no reading since the start;
  the span and the chassis inclinometers by one check);
- **the degraded modes** (`controllers.redundancy.MODES`), where the configuration is fail-operational: one lost
  instrument (the load pin, the span inclinometer or the drum encoder) is replaced by its substitute in the
  readings the controller gets (the chassis inclinometer, which only the span angle's substitute reads, by none) (`supervisor_function`, the same graph), the drum's speed limited in its mode
  (the command ramped from the last one towards it at `SafetyConfig.stop_decel_rad_s2`, up or down: a lost
  damping loop's correction is not a step), the last command held at the tick the fault is seen; a span
  inclinometer's loss latches the landing tolerance its substitute's calibration supports (memory
  ``landing_tolerance_rad``: the nominal until then), and stops where that is wider than the configured widest;
- **the controlled stop**: on two lost instruments, a substitute that fails its consistency check, an instrument
  silent since the start, or any fault where the configuration is not fail-operational: the drum ramped to rest
  from its speed at the trip at `SafetyConfig.stop_decel_rad_s2`, then held; a failed substitute's check is
  logged after the stop (`STOP_EVENTS`);
- **the landing latch**: once the measured span is horizontal (read ahead by the inclinometer's delay where the
  controller asks for it), or the controller says its feed has ended, the command is zero for good;
- no command without a span angle. The holding brake then sets on the zero command (`Actuator.plant_rad_s2`).

Commands are drum speeds [rad/s at the drum]. The readings are by instrument (`READING_INSTRUMENTS`): each a
value, a valid flag (it delivered) and a fresh flag (a new sample), `reading_vector` packs them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from dynamics import compiled
from dynamics.wind import WIND_SPEED_LIMIT_M_S, Turbulence, window_mean_std_m_s

from .errors import DesignError, check_number
from .faults import FROZEN_SAMPLES, INDEX_TOLERANCE_COUNTS, NO_READING, SPIKE_N, TURNING_RAD_S, FaultEvent
from .instruments import Sensor
from .redundancy import (CALIBRATION, MODES, REDUNDANCY_FIELDS, RedundancyConfig, calibration_update,
                         initial_calibration, landing_sigma_rad, substitute_angle_rad)

__all__ = ["CONFIG_FIELDS", "COVERAGE_FACTOR", "INTERLOCK_RULES", "INTERLOCK_TURBULENCE", "MEMORY_FIELDS",
           "MODE_EVENTS", "PRESTART_INSTRUMENTS", "PRESTART_WINDOW_S", "READING_INSTRUMENTS", "STOP_CHECKS",
           "STOP_EVENTS", "SUPERVISED", "WIND_LOG_S", "InterlockDecision", "OperatingRange", "SafetyConfig",
           "SafetyLayer", "measurement_uncertainty", "no_reading_timeout_s", "reading_vector", "safety_function",
           "split_readings", "supervisor_function", "wind_mean_uncertainty_m_s"]

#: The readings every controller tick carries, by the instrument that gives them (each: value, valid, fresh).
READING_INSTRUMENTS: dict[str, str] = {
    "angle": "span_inclinometer", "tension": "load_pin", "speed": "drum_speed", "encoder": "drum_encoder",
    "index": "drum_index", "hinge": "hinge_encoder", "wind": "anemometer", "chassis": "chassis_level"}
#: The instruments the interlock reads at rest, in the order they draw their noise.
PRESTART_INSTRUMENTS = ("span_inclinometer", "load_pin", "drum_encoder", "chassis_level", "anemometer")
#: How long the brake stays set after the start command while the interlock reads its instruments [s]: ten of the
#: anemometer's 1-s samples for its mean (a crane's wind-speed limiter averages over seconds, EN 13000: assumed).
PRESTART_WINDOW_S = 10.0
#: How long before the start the interlock's wind mean reaches [s]: the anemometer logged from power-on, while the
#: bridge is set up, since a mean over seconds misjudges the site's mean wind in gusts (docs/rare_failures.md, "The
#: interlock's 10-s wind mean"); half the synthesised record (`dynamics.wind.RECORD_S`), which holds the lowering too.
WIND_LOG_S = 300.0
#: The gusts the interlock's wind mean is judged in: the site class's, EN 1991-1-4 terrain category II at 5 m
#: (`dynamics.wind.Turbulence`'s defaults, the turbulence every closed-loop study draws its gusts with).
INTERLOCK_TURBULENCE = Turbulence()
#: The expanded uncertainty's coverage factor (GUM, JCGM 100:2008 §6.3: k = 2, about 95 %).
COVERAGE_FACTOR = 2.0
#: The faults the checks flag, in the order of their flags in the state: an instrument's own faults, then, for
#: every instrument of the readings, no valid reading since the start (`no_reading_timeout_s`).
SUPERVISED = (("span_inclinometer", "dropout"), ("span_inclinometer", "stuck"), ("load_pin", "dropout"),
              ("load_pin", "freeze"), ("load_pin", "spike"), ("drum_encoder", "lost_counts"),
              ("chassis_level", "dropout"), ("chassis_level", "stuck")) + tuple(
    (name, NO_READING) for name in READING_INSTRUMENTS.values())
#: The interlock's rules: (name, the instrument whose reading decides it).
INTERLOCK_RULES = (("start_tension", "load_pin"), ("head_wind", "anemometer"), ("tail_wind", "anemometer"),
                   ("slope_falling", "chassis_level"), ("slope_rising", "chassis_level")) + tuple(
    (f"no_reading_{name}", name) for name in PRESTART_INSTRUMENTS)
_READ_BY = tuple(READING_INSTRUMENTS.values())
_NOTHING = (None, False)
_INFINITE = (math.inf, -math.inf)
_MARGINS = ("start_tension", "head_wind", "tail_wind", "slope_falling", "slope_rising")
_MARGIN_UNITS = {"start_tension": "N", "head_wind": "m/s", "tail_wind": "m/s", "slope_falling": "rad",
                 "slope_rising": "rad"}
#: The readings checked for dropouts and freezes (and spikes): (tag, instrument, its frozen fault, spike checked).
_CHECKS = (("angle", "span_inclinometer", "stuck", False), ("tension", "load_pin", "freeze", True),
           ("chassis", "chassis_level", "stuck", False))
_CHECKED = tuple(tag for tag, _, _, _ in _CHECKS)
#: The failed substitute checks a stop logs after "controlled stop", by their memory latch stop_<name>:
#: (instrument, entry) of the span angle's checks (a)-(d) and the encoder's at the index mark.
STOP_CHECKS = {"no_calibration": ("span_inclinometer", "stop: substitute not calibrated"),
                "innovations": ("span_inclinometer", "stop: substitute inconsistent with the last readings"),
                "landing_tolerance": ("span_inclinometer", "stop: substitute's landing tolerance over the widest"),
                "substitute_readings": ("span_inclinometer", "stop: substitute's instruments not delivering"),
                "index_mark": ("drum_encoder", "stop: re-referenced encoder off at the index mark")}
#: The log's entries of a stop's failed substitute check (instrument, entry), in their flags' order.
STOP_EVENTS = tuple(STOP_CHECKS.values())
_MEMORY = ("landed", "tripped", "trip_t", "trip_v", "next_index_turn") + tuple(
    f"{tag}_{what}" for tag in _CHECKED for what in ("has", "last", "repeats")) + tuple(
    f"seen_{s}_{f}" for s, f in SUPERVISED) + (
    "decided", "refused", "n_tension", "sum_tension", "n_wind", "sum_wind", "n_chassis", "sum_chassis") + tuple(
    f"delivered_{name}" for name in PRESTART_INSTRUMENTS) + tuple(
    f"rule_{rule}" for rule, _ in INTERLOCK_RULES) + tuple(f"margin_{m}" for m in _MARGINS) + (
    "measured_tension_N", "measured_wind_m_s", "measured_slope_rad") + tuple(f"read_{tag}" for tag in READING_INSTRUMENTS) + (
    "mode", "mode_t", "mode_v", "last_command", "encoder_offset_rad", "cal_started") + CALIBRATION + (
    "innovation_mean", "landing_tolerance_rad") + tuple(f"mode_{name}" for name in MODES[1:]) + tuple(
    f"stop_{name}" for name in STOP_CHECKS)
_INDEX = {name: k for k, name in enumerate(_MEMORY)}
#: The safety layer's state, entry by entry (`initial_memory`): its latches, the checks' memory, the flags
#: seen_<instrument>_<fault> of `SUPERVISED` and rule_<rule> of `INTERLOCK_RULES`, the interlock's means.
MEMORY_FIELDS: tuple[str, ...] = _MEMORY
#: The degraded modes by the instrument whose loss they are.
_LOST_BY = {"load_pin_lost": "load_pin", "inclinometer_lost": "span_inclinometer", "encoder_lost": "drum_encoder",
            "chassis_lost": "chassis_level"}
#: The log's entries of the modes entered, in `MODES` order after nominal: (instrument, fault).
MODE_EVENTS = (("load_pin", "degraded: load_pin_lost"), ("span_inclinometer", "degraded: inclinometer_lost"),
               ("drum_encoder", "degraded: encoder_lost"), ("chassis_level", "degraded: chassis_lost"),
               ("safety_layer", "controlled stop"))
_FLAGS = np.array([_INDEX[f"seen_{s}_{f}"] for s, f in SUPERVISED] + [_INDEX[f"rule_{r}"] for r, _ in INTERLOCK_RULES]
                  + [_INDEX[f"mode_{name}"] for name in MODES[1:]] + [_INDEX[f"stop_{name}"] for name in STOP_CHECKS])
#: The safety function's config input: `SafetyConfig`'s numbers, its operating range's four.
CONFIG_FIELDS = ("end_angle_rad", "latch_lead_rad_per_rad_s", "encoder_age_s", "drum_start_rad", "stop_decel_rad_s2",
                 "counts_per_turn", "tension_max_N", "rest_pitch_rad", "tension_uncertainty_N", "wind_uncertainty_m_s",
                 "slope_uncertainty_rad", "head_wind_max_m_s", "tail_wind_max_m_s", "slope_min_rad", "slope_max_rad") + tuple(
    f"no_reading_timeout_{tag}_s" for tag in READING_INSTRUMENTS) + REDUNDANCY_FIELDS


def measurement_uncertainty(sensor: Sensor, window_s: float) -> float:
    """The expanded uncertainty [unit] of a sensor's mean over a window: k·√(a²/3 + σ²/n + q²/12).

    The accuracy bound a as a rectangular distribution, the noise σ averaged over the window's n samples, the
    resolution q as uniform rounding (GUM type B for a and q, type A for σ).

    Parameters
    ----------
    sensor : Sensor
        The instrument.
    window_s : float
        The averaging window [s].

    Returns
    -------
    float
        The uncertainty, with `COVERAGE_FACTOR`.
    """
    n = max(1, int(window_s / sensor.sample_time_s + 1e-9))
    return COVERAGE_FACTOR * math.sqrt(sensor.accuracy ** 2 / 3 + sensor.noise_std ** 2 / n + sensor.resolution ** 2 / 12)


def wind_mean_uncertainty_m_s(sensor: Sensor, window_s: float, operating_range: "OperatingRange",
                              turbulence: Turbulence = INTERLOCK_TURBULENCE) -> float:
    """The expanded uncertainty [m/s] of the anemometer's mean over a window as the site's mean wind.

    The instrument's (`measurement_uncertainty`) and the gusts' sampling error of a window's mean
    (`dynamics.wind.window_mean_std_m_s`) at the range's strongest finite wind limit, where the rules decide, in
    quadrature, both with `COVERAGE_FACTOR`. One uncertainty serves the head-wind and the tail-wind rule (one
    config field): at the weaker limit it is larger than its own, on the safe side. A range without a finite wind
    limit has no sampling term.

    Parameters
    ----------
    sensor : Sensor
        The anemometer.
    window_s : float
        The mean's window [s], in (0, 600].
    operating_range : OperatingRange
        The wind limits the mean is judged against.
    turbulence : Turbulence
        The gusts' intensity and length scale.

    Returns
    -------
    float
        The uncertainty [m/s].
    """
    check_number("window_s", "s", window_s, 0.0, 600.0, low_open=True)
    limits = [min(abs(v), WIND_SPEED_LIMIT_M_S) for v in (operating_range.head_wind_max_m_s,
                                                          operating_range.tail_wind_max_m_s) if math.isfinite(v)]
    sampling = COVERAGE_FACTOR * window_mean_std_m_s(max(limits), turbulence, window_s) if limits else 0.0
    return math.hypot(measurement_uncertainty(sensor, window_s), sampling)


def no_reading_timeout_s(sensor: Sensor, tick_s: float) -> float:
    """How long after the start an instrument may give no valid reading before it is a fault [s].

    Its clock's phase against the start is unknown, so its first sample is taken within a sample time of it; the
    controller sees that sample after the instrument's delay, at its next tick: one sample time, the delay and
    one tick. An instrument that has delivered nothing by then is dead (from power-on, or since the start).

    Parameters
    ----------
    sensor : Sensor
        The instrument.
    tick_s : float
        The controller's tick [s].

    Returns
    -------
    float
        The timeout [s].
    """
    return sensor.sample_time_s + sensor.delay_s + tick_s


@dataclass(frozen=True)
class OperatingRange:
    """The sites a loaded schedule was made for: mean winds and slopes (± at their signs' conventions).

    Parameters
    ----------
    head_wind_max_m_s : float
        The strongest mean head wind [m/s], ≥ 0 (inf: no limit).
    tail_wind_max_m_s : float
        The strongest mean tail wind [m/s] (may be negative: a head wind at least that strong is required).
    slope_min_rad, slope_max_rad : float
        The slopes [rad], + rising towards the gap (±inf: no limit).
    source : str
        What the range is (a site class, the envelope's cell, ...).
    """

    head_wind_max_m_s: float = math.inf
    tail_wind_max_m_s: float = math.inf
    slope_min_rad: float = -math.inf
    slope_max_rad: float = math.inf
    source: str = "unbounded"

    def __post_init__(self) -> None:
        check_number("head_wind_max_m_s", "m/s", self.head_wind_max_m_s, -math.inf, math.inf, low_open=True)
        check_number("tail_wind_max_m_s", "m/s", self.tail_wind_max_m_s, -math.inf, math.inf, low_open=True)
        check_number("slope_min_rad", "rad", self.slope_min_rad, -math.inf, math.inf)
        check_number("slope_max_rad", "rad", self.slope_max_rad, -math.inf, math.inf)
        if -self.head_wind_max_m_s > self.tail_wind_max_m_s or self.slope_min_rad > self.slope_max_rad:
            raise DesignError(f"OperatingRange: an empty range ({self})")

    @classmethod
    def of_site_class(cls, site_class) -> "OperatingRange":
        """The range of a `robustness.site_class.SiteClass`-like object (its winds [m/s] and slopes [°]).

        Parameters
        ----------
        site_class : object
            With head_wind_m_s, tail_wind_m_s, slope_min_deg, slope_max_deg.

        Returns
        -------
        OperatingRange
            Its winds and slopes.
        """
        return cls(site_class.head_wind_m_s, site_class.tail_wind_m_s, math.radians(site_class.slope_min_deg),
                   math.radians(site_class.slope_max_deg), f"site class {site_class.describe()}"
                   if hasattr(site_class, "describe") else "site class")


@dataclass(frozen=True)
class SafetyConfig:
    """What the safety layer is configured with.

    Parameters
    ----------
    end_angle_rad : float
        The centroid line's angle at horizontal on the design bridge [rad].
    latch_lead_rad_per_rad_s : float
        The landing latch reads ahead by this × the measured drum speed [rad per rad/s] (the inclinometer's
        delay × the span's turn per drum turn; 0: it latches on the measured angle).
    encoder_age_s : float
        The encoder reading's age at most [s] (a tick and its delay).
    drum_start_rad : float
        The drum's angle at the start [rad] (the encoder's zero).
    stop_decel_rad_s2 : float
        The controlled stop's deceleration [rad/s²], > 0.
    counts_per_turn : int
        The encoder's counts per drum turn.
    tension_max_N : float
        The cable's tension limit [N] the start is checked against.
    operating_range : OperatingRange
        The sites the loaded schedule was made for.
    rest_pitch_rad : float
        The design bridge's chassis pitch at rest on level ground [rad] (the slope is the chassis level less it).
    tension_uncertainty_N, wind_uncertainty_m_s, slope_uncertainty_rad : float
        The expanded uncertainties of the interlock's means (`measurement_uncertainty`), ≥ 0.
    reading_timeouts_s : tuple of (str, float)
        The instruments the loop needs, each with how long after the start it may give no valid reading [s]
        (`no_reading_timeout_s`; `with_reading_timeouts`); an instrument not named is not needed.
    redundancy : RedundancyConfig
        The degraded modes (default: not fail-operational, every fault stops).
    """

    end_angle_rad: float
    latch_lead_rad_per_rad_s: float
    encoder_age_s: float
    drum_start_rad: float
    stop_decel_rad_s2: float
    counts_per_turn: int
    tension_max_N: float
    operating_range: OperatingRange = field(default_factory=OperatingRange)
    rest_pitch_rad: float = 0.0
    tension_uncertainty_N: float = 0.0
    wind_uncertainty_m_s: float = 0.0
    slope_uncertainty_rad: float = 0.0
    reading_timeouts_s: tuple[tuple[str, float], ...] = ()
    redundancy: RedundancyConfig = field(default_factory=RedundancyConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.redundancy, RedundancyConfig):
            raise DesignError(f"redundancy: a controllers.redundancy.RedundancyConfig, got {self.redundancy!r}")
        check_number("stop_decel_rad_s2", "rad/s²", self.stop_decel_rad_s2, 0.0, math.inf, low_open=True,
                     high_open=True)
        check_number("latch_lead_rad_per_rad_s", "s", self.latch_lead_rad_per_rad_s, 0.0, 1.0)
        check_number("tension_max_N", "N", self.tension_max_N, 0.0, math.inf, low_open=True, high_open=True)
        for name, unit in (("tension_uncertainty_N", "N"), ("wind_uncertainty_m_s", "m/s"),
                           ("slope_uncertainty_rad", "rad")):
            check_number(name, unit, getattr(self, name), 0.0, math.inf, high_open=True)
        for instrument, timeout_s in self.reading_timeouts_s:
            if instrument not in _READ_BY:
                raise DesignError(f"reading_timeouts_s: an instrument of the readings {_READ_BY}, got {instrument!r}")
            check_number(f"reading_timeouts_s[{instrument!r}]", "s", timeout_s, 0.0, 600.0, low_open=True)

    def vector(self) -> np.ndarray:
        """The numbers the safety function takes as its config input.

        Returns
        -------
        ndarray
            In `CONFIG_FIELDS` order.
        """
        span = self.operating_range
        values = {**{name: getattr(self, name) for name in CONFIG_FIELDS if hasattr(self, name)},
                  "head_wind_max_m_s": span.head_wind_max_m_s, "tail_wind_max_m_s": span.tail_wind_max_m_s,
                  "slope_min_rad": span.slope_min_rad, "slope_max_rad": span.slope_max_rad}
        timeouts = dict(self.reading_timeouts_s)
        values.update({f"no_reading_timeout_{tag}_s": timeouts.get(instrument, math.inf)
                       for tag, instrument in READING_INSTRUMENTS.items()})
        values.update(zip(REDUNDANCY_FIELDS, self.redundancy.vector()))
        return np.array([float(values[name]) for name in CONFIG_FIELDS])

    def with_instruments(self, sensors: dict[str, Sensor], window_s: float = PRESTART_WINDOW_S,
                         wind_log_s: float = WIND_LOG_S,
                         turbulence: Turbulence = INTERLOCK_TURBULENCE) -> "SafetyConfig":
        """The same, with the interlock's uncertainties from the instruments and the gusts.

        The tension's and the slope's means are over the pre-start window, the wind's over the anemometer's log
        with the gusts' sampling error (`wind_mean_uncertainty_m_s`).

        Parameters
        ----------
        sensors : dict of str to Sensor
            The instruments (load_pin, anemometer, chassis_level).
        window_s : float
            The pre-start window [s].
        wind_log_s : float
            How far back before the start the wind mean reaches [s] (`WIND_LOG_S`; at most window_s: the window's).
        turbulence : Turbulence
            The gusts the wind mean is judged in.

        Returns
        -------
        SafetyConfig
            The configuration with its uncertainties.
        """
        wind = wind_mean_uncertainty_m_s(sensors["anemometer"], max(wind_log_s, window_s), self.operating_range,
                                         turbulence)
        return replace(self, tension_uncertainty_N=measurement_uncertainty(sensors["load_pin"], window_s),
                       wind_uncertainty_m_s=wind,
                       slope_uncertainty_rad=measurement_uncertainty(sensors["chassis_level"], window_s))

    def with_reading_timeouts(self, sensors: dict[str, Sensor], read: tuple[str, ...], tick_s: float) -> "SafetyConfig":
        """The same, with every instrument the loop reads (and the readings carry) needed from the start.

        Parameters
        ----------
        sensors : dict of str to Sensor
            The instruments.
        read : tuple of str
            The instruments the loop reads (its controller's and estimator's).
        tick_s : float
            The controller's tick [s].

        Returns
        -------
        SafetyConfig
            The configuration with their timeouts (`no_reading_timeout_s`).
        """
        needed = [name for name in _READ_BY if name in read]
        return replace(self, reading_timeouts_s=tuple((name, no_reading_timeout_s(sensors[name], tick_s))
                                                      for name in needed))


def split_readings(vector) -> dict[str, tuple]:
    """The readings vector (symbolic or numeric) by instrument tag: {tag: (value, valid, fresh)}.

    Parameters
    ----------
    vector : casadi.SX or ndarray
        `reading_vector`'s layout: value, valid, fresh for each of `READING_INSTRUMENTS`.

    Returns
    -------
    dict
        By tag of `READING_INSTRUMENTS`.
    """
    return {tag: (vector[3 * k], vector[3 * k + 1], vector[3 * k + 2]) for k, tag in enumerate(READING_INSTRUMENTS)}


def reading_vector(readings: dict[str, tuple[float | None, bool]], out: np.ndarray | None = None) -> np.ndarray:
    """Pack a tick's readings by instrument name (`Instruments.read`) into the safety layer's vector (0 and
    invalid where an instrument is not read or delivered nothing).

    Parameters
    ----------
    readings : dict of str to (float or None, bool)
        By instrument name: the value (None: nothing) and whether it is a new sample.
    out : ndarray or None
        A vector to fill (3 × len(READING_INSTRUMENTS)).

    Returns
    -------
    ndarray
        The vector.
    """
    values = []
    for instrument in _READ_BY:
        value, fresh = readings.get(instrument, _NOTHING)
        if value is None or value != value or value in _INFINITE:
            values += (0.0, 0.0, 0.0)
        else:
            values += (value, 1.0, 1.0 if fresh else 0.0)
    if out is None:
        return np.array(values)
    out[:] = values
    return out


def initial_memory() -> np.ndarray:
    """The safety layer's state before power-on: nothing seen, nothing decided, the first index mark next."""
    m = np.zeros(len(_MEMORY))
    m[_INDEX["next_index_turn"]] = 1.0
    for name in _MARGINS:
        m[_INDEX[f"margin_{name}"]] = math.nan
    for name in ("measured_tension_N", "measured_wind_m_s", "measured_slope_rad"):
        m[_INDEX[name]] = math.nan
    return m


def _symbols():
    """The safety layer's inputs as symbols, and its config and memory by name."""
    t, rd = ca.SX.sym("t"), ca.SX.sym("readings", 3 * len(READING_INSTRUMENTS))
    m = ca.SX.sym("memory", len(_MEMORY))
    c = ca.SX.sym("config", len(CONFIG_FIELDS))
    return t, rd, m, c, _SymbolicConfig(dict(zip(CONFIG_FIELDS, ca.vertsplit(c)))), \
        {name: m[i] for i, name in enumerate(_MEMORY)}


def _calibration(k, mem) -> list:
    """The calibration the memory holds, or the prior before its first sample."""
    prior = initial_calibration(k)
    return [ca.if_else(mem["cal_started"] > 0.5, mem[name], value) for name, value in zip(CALIBRATION, prior)]


def _supervised(r, mem, k) -> tuple[dict, dict]:
    """The readings the controller gets in the mode the memory holds (the lost instrument's substitute in its
    place), and the substitute's pieces: (readings by tag, {drum_rad, substitute_valid})."""
    mode = mem["mode"]
    valid = {tag: r[tag][1] > 0.5 for tag in r}
    drum = r["encoder"][0] + ca.if_else(mem["seen_drum_encoder_lost_counts"] > 0.5, mem["encoder_offset_rad"], 0.0)
    usable = ca.logic_and(ca.logic_and(valid["encoder"], valid["tension"]), valid["chassis"])
    angle = substitute_angle_rad(k, _calibration(k, mem), drum - k.drum_start_rad, r["tension"][0], r["chassis"][0],
                                 mem["measured_slope_rad"])
    out = dict(r)
    out["encoder"] = (drum, r["encoder"][1], r["encoder"][2])
    inclinometer_lost = mode == MODES.index("inclinometer_lost")
    flag = ca.if_else(usable, 1.0, 0.0)
    out["angle"] = tuple(ca.if_else(inclinometer_lost, sub, raw) for sub, raw in
                         zip((ca.if_else(usable, angle, 0.0), flag, flag), r["angle"]))
    pin_lost = mode == MODES.index("load_pin_lost")  # no load pin: the law runs without its damping loop
    out["tension"] = tuple(ca.if_else(pin_lost, 0.0, raw) for raw in r["tension"])
    return out, {"drum_rad": drum, "substitute_valid": usable}


def _vector(readings: dict) -> ca.SX:
    """The readings by tag packed as `reading_vector` packs them."""
    return ca.vertcat(*(v for tag in READING_INSTRUMENTS for v in readings[tag]))


@lru_cache(maxsize=1)
def supervisor_function() -> ca.Function:
    """The readings the controller gets, in the safety layer's mode: (t, readings, memory, config) -> readings.

    Of the memory the last tick left and this tick's readings (the safety function computes the same from the
    same graph): in a degraded mode the lost instrument's substitute in its place.

    Returns
    -------
    casadi.Function
        ``tmm3m_supervisor``: the readings (`reading_vector`'s layout).
    """
    t, rd, m, c, k, mem = _symbols()
    readings, _ = _supervised(split_readings(rd), mem, k)
    return ca.Function("tmm3m_supervisor", [t, rd, m, c], [_vector(readings)], ["t", "readings", "memory", "config"],
                       ["supervised"])


@lru_cache(maxsize=1)
def safety_function() -> ca.Function:
    """The safety layer as one CasADi function (t, readings, command, done, memory, config) -> (command, memory').

    The configuration is an input (`SafetyConfig.vector`), so one generated code serves every bridge and site.

    Returns
    -------
    casadi.Function
        ``tmm3m_safety``: t [s], readings (`reading_vector`), the controller's drum-speed command [rad/s], done
        (1: its feed has ended), memory (`initial_memory`), config (`CONFIG_FIELDS`); the command passed on
        [rad/s] and the new memory.
    """
    t, rd, m, c, k, mem = _symbols()
    u, done = ca.SX.sym("u"), ca.SX.sym("done")
    new = dict(mem)
    r = split_readings(rd)
    supervised, substitute = _supervised(r, mem, k)
    valid = {tag: r[tag][1] > 0.5 for tag in r}
    fresh = {tag: ca.logic_and(r[tag][2] > 0.5, valid[tag]) for tag in r}
    speed = ca.if_else(valid["speed"], r["speed"][0], 0.0)
    running = t >= 0.0

    # the pre-start interlock: means at rest, every instrument delivering, the decision at t = 0
    before = ca.logic_not(running)
    for tag in ("tension", "wind", "chassis"):
        take = ca.logic_and(before, fresh[tag])
        new[f"n_{tag}"] = mem[f"n_{tag}"] + ca.if_else(take, 1.0, 0.0)
        new[f"sum_{tag}"] = mem[f"sum_{tag}"] + ca.if_else(take, r[tag][0], 0.0)
    tags = {instrument: tag for tag, instrument in READING_INSTRUMENTS.items()}
    for name in PRESTART_INSTRUMENTS:
        new[f"delivered_{name}"] = ca.logic_or(mem[f"delivered_{name}"], ca.logic_and(before, valid[tags[name]]))
    deciding = ca.logic_and(running, ca.logic_not(mem["decided"] > 0.5))
    tension = new["sum_tension"] / new["n_tension"]
    wind = new["sum_wind"] / new["n_wind"]
    slope = new["sum_chassis"] / new["n_chassis"] - k.rest_pitch_rad
    margins = {"start_tension": k.tension_max_N - k.tension_uncertainty_N - tension,
               "head_wind": wind + k.head_wind_max_m_s - k.wind_uncertainty_m_s,
               "tail_wind": k.tail_wind_max_m_s - k.wind_uncertainty_m_s - wind,
               "slope_falling": slope - k.slope_min_rad - k.slope_uncertainty_rad,
               "slope_rising": k.slope_max_rad - k.slope_uncertainty_rad - slope}
    refuse = 0
    for rule, instrument in INTERLOCK_RULES:
        if rule in margins:
            broken = margins[rule] < 0.0
            new[f"margin_{rule}"] = ca.if_else(deciding, margins[rule], mem[f"margin_{rule}"])
        else:
            broken = ca.logic_not(new[f"delivered_{instrument}"])
        fired = ca.logic_or(mem[f"rule_{rule}"], ca.logic_and(deciding, broken))
        new[f"rule_{rule}"] = fired
        refuse = ca.logic_or(refuse, fired)
    for name, value in (("measured_tension_N", tension), ("measured_wind_m_s", wind), ("measured_slope_rad", slope)):
        new[name] = ca.if_else(deciding, value, mem[name])
    new["decided"] = ca.logic_or(mem["decided"], running)
    refused = ca.logic_or(mem["refused"], refuse)
    new["refused"] = refused

    # the fault checks, on the loop's readings only
    seen = {key: mem[f"seen_{key[0]}_{key[1]}"] for key in SUPERVISED}
    for tag, sensor, frozen_name, spike in _CHECKS:
        value, has = r[tag][0], mem[f"{tag}_has"]
        dropout = ca.logic_and(running, ca.logic_and(ca.logic_not(valid[tag]), has))
        compare = ca.logic_and(ca.logic_and(running, fresh[tag]), has)
        repeats = ca.if_else(compare, ca.if_else(value == mem[f"{tag}_last"], mem[f"{tag}_repeats"] + 1, 0.0),
                             mem[f"{tag}_repeats"])
        frozen = ca.logic_and(ca.logic_and(compare, repeats >= FROZEN_SAMPLES), ca.fabs(speed) > TURNING_RAD_S)
        take = ca.logic_and(running, fresh[tag])
        new[f"{tag}_repeats"] = repeats
        new[f"{tag}_last"] = ca.if_else(take, value, mem[f"{tag}_last"])
        new[f"{tag}_has"] = ca.logic_or(has, take)
        seen[(sensor, "dropout")] = ca.logic_or(seen[(sensor, "dropout")], dropout)
        seen[(sensor, frozen_name)] = ca.logic_or(seen[(sensor, frozen_name)], frozen)
        if spike:
            jump = ca.logic_and(compare, ca.fabs(value - mem[f"{tag}_last"]) > SPIKE_N)
            seen[(sensor, "spike")] = ca.logic_or(seen[(sensor, "spike")], jump)
    turn = 2 * math.pi
    index = r["index"][0]
    passed = ca.logic_and(ca.logic_and(running, valid["encoder"]),
                          index - k.drum_start_rad >= mem["next_index_turn"] * turn)
    age = ca.fabs(speed * k.encoder_age_s)
    off = (ca.fabs(r["encoder"][0] - index) - age) * k.counts_per_turn / turn
    new["next_index_turn"] = ca.if_else(passed, mem["next_index_turn"] + 1, mem["next_index_turn"])
    lost_counts = mem["seen_drum_encoder_lost_counts"] > 0.5
    seen[("drum_encoder", "lost_counts")] = ca.logic_or(seen[("drum_encoder", "lost_counts")],
                                                        ca.logic_and(passed, off > INDEX_TOLERANCE_COUNTS))
    # the encoder's substitute: re-referenced at every index mark once it lost counts, and checked there first
    substitute_off = (ca.fabs(substitute["drum_rad"] - index) - age) * k.counts_per_turn / turn
    encoder_inconsistent = ca.logic_and(ca.logic_and(passed, lost_counts), substitute_off > INDEX_TOLERANCE_COUNTS)
    new["encoder_offset_rad"] = ca.if_else(ca.logic_and(passed, seen[("drum_encoder", "lost_counts")]),
                                           index - r["encoder"][0], mem["encoder_offset_rad"])
    for tag, instrument in READING_INSTRUMENTS.items():  # no valid reading since the start (a refusal names it)
        read = ca.logic_or(mem[f"read_{tag}"], ca.logic_and(running, valid[tag]))
        new[f"read_{tag}"] = read
        late = t > getattr(k, f"no_reading_timeout_{tag}_s")
        seen[(instrument, NO_READING)] = ca.logic_or(
            seen[(instrument, NO_READING)], ca.logic_and(ca.logic_and(late, ca.logic_not(read)), ca.logic_not(refused)))

    # the mode: one lost instrument degrades it (fail-operational), else a controlled stop
    lost = {}
    for name, sensor in _LOST_BY.items():
        lost[name] = 0
        for s, f in SUPERVISED:
            if s == sensor and f != NO_READING:
                lost[name] = ca.logic_or(lost[name], seen[(s, f)])
    n_lost = sum(ca.if_else(flag, 1.0, 0.0) for flag in lost.values())
    silent = sum(ca.if_else(seen[(s, f)], 1.0, 0.0) for s, f in SUPERVISED if f == NO_READING) > 0
    calibration = _calibration(k, mem)
    spread = k.consistency_sigmas * ca.sqrt(k.innovation_alpha / (2.0 - k.innovation_alpha))
    supported = ca.fmax(k.landing_tolerance_min_rad, k.landing_sigmas * landing_sigma_rad(k, calibration))
    checks = {"no_calibration": mem["cal_started"] > 0.5, "innovations": ca.fabs(mem["innovation_mean"]) <= spread,
              "landing_tolerance": supported <= k.landing_tolerance_max_rad,
              "substitute_readings": substitute["substitute_valid"]}  # (a)-(d): the substitute passes
    failed = {name: ca.logic_and(lost["inclinometer_lost"], ca.logic_not(ok)) for name, ok in checks.items()}
    failed["index_mark"] = encoder_inconsistent
    inconsistent = 0
    for why in failed.values():
        inconsistent = ca.logic_or(inconsistent, why)
    fail_operational = k.fail_operational > 0.5  # one threshold for the stop and the mode latches
    faulted = ca.logic_or(ca.logic_or(silent, n_lost > 1.5), ca.logic_and(n_lost > 0.5, ca.logic_not(fail_operational)))
    stop_now = ca.logic_or(faulted, inconsistent)
    tripped = ca.logic_or(mem["tripped"], stop_now)
    mode = MODES.index("nominal")
    for name in reversed(tuple(_LOST_BY)):  # one lost instrument: its mode
        mode = ca.if_else(lost[name], MODES.index(name), mode)
    mode = ca.if_else(tripped, MODES.index("stopped"), mode)
    changed = mode != mem["mode"]
    new["mode"] = mode
    new["mode_t"] = ca.if_else(changed, t, mem["mode_t"])
    new["mode_v"] = ca.if_else(changed, mem["last_command"], mem["mode_v"])
    # the landing tolerance the span angle supports: the nominal, latched wider at an inclinometer loss
    new["landing_tolerance_rad"] = ca.if_else(ca.logic_and(changed, mode == MODES.index("inclinometer_lost")),
                                              supported, ca.fmax(mem["landing_tolerance_rad"],
                                                                 k.landing_tolerance_min_rad))
    for name in MODES[1:]:
        entered = ca.logic_and(mode == MODES.index(name), fail_operational)
        new[f"mode_{name}"] = ca.logic_or(mem[f"mode_{name}"], entered)
    limit = ca.if_else(mode == MODES.index("load_pin_lost"), k.load_pin_lost_speed_rad_s, ca.if_else(
        mode == MODES.index("inclinometer_lost"), k.inclinometer_lost_speed_rad_s, ca.inf))
    ramped = k.stop_decel_rad_s2 * (t - new["mode_t"])  # from the last command towards the mode's limit
    towards = ca.if_else(new["mode_v"] >= limit, ca.fmax(limit, new["mode_v"] - ramped),
                         ca.fmin(limit, new["mode_v"] + ramped))
    degraded = ca.logic_and(mode != MODES.index("nominal"), ca.logic_not(tripped))
    cap = ca.if_else(degraded, towards, ca.inf)

    # the calibration of the inclinometer's substitute, on healthy samples only (a repeated one may be stuck)
    healthy = ca.logic_and(ca.logic_or(mode == MODES.index("nominal"), mode == MODES.index("encoder_lost")),
                           ca.logic_and(ca.logic_and(running, fresh["angle"]), new["angle_repeats"] == 0.0))
    healthy = ca.logic_and(healthy, ca.logic_and(substitute["substitute_valid"], ca.logic_not(mem["landed"])))
    drum_then = substitute["drum_rad"] - k.drum_start_rad - speed * k.angle_lag_s
    updated, innovation = calibration_update(k, calibration, r["angle"][0], drum_then, r["tension"][0],
                                             r["chassis"][0], new["measured_slope_rad"])
    for name, before_value, after_value in zip(CALIBRATION, calibration, updated):
        new[name] = ca.if_else(healthy, after_value, before_value)
    new["cal_started"] = ca.logic_or(mem["cal_started"], healthy)
    new["innovation_mean"] = ca.if_else(healthy, (1.0 - k.innovation_alpha) * mem["innovation_mean"]
                                        + k.innovation_alpha * innovation, mem["innovation_mean"])

    # the landing latch, the controlled stop, no command without an angle; nothing before the start or if refused
    angle, angle_valid = supervised["angle"][0], supervised["angle"][1] > 0.5
    above = ca.if_else(angle_valid, angle - k.end_angle_rad, ca.inf)
    landed = ca.logic_or(mem["landed"], ca.logic_and(above <= speed * k.latch_lead_rad_per_rad_s, t > 0.0))
    start_trip = ca.logic_and(tripped, ca.logic_not(mem["tripped"]))
    checked_stop = ca.logic_and(start_trip, ca.logic_not(faulted))  # a stop no logged fault explains
    for name, why in failed.items():  # why the stop: the substitute's failed check
        new[f"stop_{name}"] = ca.logic_or(mem[f"stop_{name}"], ca.logic_and(checked_stop, why))
    trip_t = ca.if_else(start_trip, t, mem["trip_t"])
    trip_v = ca.if_else(start_trip, speed, mem["trip_v"])
    ramp = ca.fmax(trip_v - k.stop_decel_rad_s2 * (t - trip_t), 0.0)
    degraded_now = ca.logic_and(changed, ca.logic_not(tripped))  # the fault's reading reaches no drive: hold
    command = ca.if_else(degraded_now, mem["last_command"], ca.if_else(angle_valid, ca.fmin(u, cap), 0.0))
    command = ca.if_else(ca.logic_or(landed, tripped), 0.0, command)
    stopping = ca.logic_and(tripped, ca.logic_not(landed))
    command = ca.if_else(stopping, ramp, command)
    held = ca.logic_or(ca.logic_not(running), refused)
    command = ca.if_else(held, 0.0, command)
    new["last_command"] = command
    ended = ca.if_else(tripped, ramp == 0.0, done > 0.5)
    landed = ca.logic_or(landed, ca.logic_and(ca.logic_and(ca.logic_and(t > 0.0, angle_valid), ended),
                                              ca.logic_not(held)))
    new.update({"landed": landed, "tripped": tripped, "trip_t": trip_t, "trip_v": trip_v})
    new.update({f"seen_{s}_{f}": seen[(s, f)] for s, f in SUPERVISED})
    return ca.Function("tmm3m_safety", [t, rd, u, done, m, c], [command, ca.vertcat(*(new[n] for n in _MEMORY))],
                       ["t", "readings", "command", "done", "memory", "config"], ["command_out", "memory_next"])


class _SymbolicConfig:
    """The configuration's fields as the function's symbols, by attribute."""

    def __init__(self, fields: dict) -> None:
        self.__dict__.update(fields)


@dataclass(frozen=True)
class InterlockDecision:
    """The pre-start interlock's decision.

    Parameters
    ----------
    refused : bool
        The start was refused (the drum stays held).
    reasons : tuple of str
        The rules that refused it (`INTERLOCK_RULES`), in order.
    margins : dict of str to float
        Each measured rule's margin (limit less uncertainty less measurement; < 0 refuses), in its unit
        (`margin_units`); NaN where its instrument gave nothing.
    measured : dict of str to float
        The means it decided on: tension_N, wind_m_s, slope_rad.
    """

    refused: bool
    reasons: tuple[str, ...]
    margins: dict[str, float]
    measured: dict[str, float]

    @property
    def margin_units(self) -> dict[str, str]:
        """The unit of each margin."""
        return dict(_MARGIN_UNITS)

    def describe(self) -> str:
        """One line: started, or refused by which rules with their margins.

        Returns
        -------
        str
            The line.
        """
        if not self.refused:
            return "start allowed"
        parts = []
        for rule in self.reasons:
            margin = self.margins.get(rule)
            parts.append(rule if margin is None else f"{rule} (margin {margin:.4g} {_MARGIN_UNITS[rule]})")
        return "start refused: " + ", ".join(parts)


@lru_cache(maxsize=3)
def _call(compiled_code: bool | None):
    """The safety function's fast call, its outputs stacked (one per process and policy)."""
    return compiled.function(safety_function(), compiled_code)


@lru_cache(maxsize=3)
def _supervise(compiled_code: bool | None):
    """The supervisor function's fast call (one per process and policy)."""
    return compiled.function(supervisor_function(), compiled_code)


class SafetyLayer:
    """The safety layer on one run: `step` once a tick, its log the faults and refusals it saw.

    Parameters
    ----------
    config : SafetyConfig
        Its configuration.
    compiled_code : bool or None
        `dynamics.compiled.function`'s choice for the step (None: C where a compiler is found).
    """

    def __init__(self, config: SafetyConfig, compiled_code: bool | None = None) -> None:
        self.config, self.function = config, safety_function()
        self._call, self._supervise = _call(compiled_code), _supervise(compiled_code)
        self._config = config.vector()
        self.memory = initial_memory()
        self.log: list[FaultEvent] = []
        self._stepped = False

    def step(self, t_s: float, readings: np.ndarray, command_rad_s: float, done: bool = False) -> float:
        """The command passed on to the drive [rad/s] for one tick (the log gets what the tick first flags).

        Parameters
        ----------
        t_s : float
            The tick [s] (< 0: before the brake releases).
        readings : ndarray
            The tick's readings (`reading_vector`).
        command_rad_s : float
            The controller's drum-speed command [rad/s].
        done : bool
            The controller's feed has ended (its schedule is at zero).

        Returns
        -------
        float
            The drum-speed command [rad/s].
        """
        out = self._call(t_s, readings, command_rad_s, float(done), self.memory, self._config)
        self._stepped = True
        self._log(t_s, out[1:])
        self.memory = out[1:]
        return float(out[0])

    def log_wind(self, readings_m_s) -> None:
        """Sum the anemometer logger's readings before the pre-start window into the interlock's wind mean.

        Parameters
        ----------
        readings_m_s : sequence of float
            The logged readings [m/s], in time order.
        """
        readings = np.asarray(readings_m_s, dtype=float).ravel()
        if readings.size == 0:
            return
        if not np.all(np.isfinite(readings)):
            raise DesignError("readings_m_s: the logger's anemometer readings [m/s] must be finite")
        if self._stepped or self.memory[_INDEX["n_wind"]] > 0:
            raise DesignError(f"readings_m_s: the logger's readings come once, before the layer's first step (at "
                              f"power-on); it has {'stepped' if self._stepped else 'not stepped'}, with "
                              f"{self.memory[_INDEX['n_wind']]:g} wind readings summed")
        self.memory[_INDEX["sum_wind"]] += float(np.sum(readings))
        self.memory[_INDEX["n_wind"]] += readings.size

    def supervise(self, t_s: float, readings: np.ndarray) -> np.ndarray:
        """The readings the controller gets this tick, in the mode the last tick left (`supervisor_function`).

        Parameters
        ----------
        t_s : float
            The tick [s].
        readings : ndarray
            The tick's readings (`reading_vector`).

        Returns
        -------
        ndarray
            The same layout, the lost instrument's substitute in its place.
        """
        return np.asarray(self._supervise(t_s, readings, self.memory, self._config), dtype=float).ravel()

    def refuses_start(self) -> bool:
        """Whether the interlock will refuse the start, from the pre-start so far (a dry step at t = 0).

        Returns
        -------
        bool
            True: refused.
        """
        out = self._call(0.0, np.zeros(3 * len(READING_INSTRUMENTS)), 0.0, 0.0, self.memory, self._config)
        return bool(out[1 + _INDEX["refused"]] > 0.5)

    def _log(self, t_s: float, memory: np.ndarray) -> None:
        if not np.any(memory[_FLAGS] > self.memory[_FLAGS]):
            return
        for sensor, fault in SUPERVISED:
            j = _INDEX[f"seen_{sensor}_{fault}"]
            if memory[j] > 0.5 and self.memory[j] < 0.5:
                self.log.append(FaultEvent(float(t_s), sensor, fault))
        for rule, instrument in INTERLOCK_RULES:
            j = _INDEX[f"rule_{rule}"]
            if memory[j] > 0.5 and self.memory[j] < 0.5:
                self.log.append(FaultEvent(float(t_s), instrument, f"interlock: {rule}"))
        for flag, (instrument, what) in zip([f"mode_{name}" for name in MODES[1:]] + [f"stop_{name}" for name in
                                                                                    STOP_CHECKS],
                                            MODE_EVENTS + STOP_EVENTS):
            j = _INDEX[flag]
            if memory[j] > 0.5 and self.memory[j] < 0.5:
                self.log.append(FaultEvent(float(t_s), instrument, what))

    def _flag(self, name: str) -> bool:
        return bool(self.memory[_INDEX[name]] > 0.5)

    @property
    def landed(self) -> bool:
        """The landing latch is set: the command is zero for good."""
        return self._flag("landed")

    @property
    def tripped(self) -> bool:
        """The controlled stop was tripped: the drum ramped to rest, then held.

        On two lost instruments, a failed substitute, a silent instrument, or any fault where not fail-operational.
        """
        return self._flag("tripped")

    @property
    def refused(self) -> bool:
        """The interlock refused the start."""
        return self._flag("refused")

    @property
    def landing_tolerance_rad(self) -> float:
        """The landing tolerance [rad] the run's span angle supports.

        The nominal, or the one latched at an inclinometer loss from the substitute's calibration.
        """
        return float(self.memory[_INDEX["landing_tolerance_rad"]])

    @property
    def mode(self) -> str:
        """The mode (`controllers.redundancy.MODES`): nominal, a degraded one, or stopped."""
        return MODES[int(round(self.memory[_INDEX["mode"]]))]

    @property
    def faults(self) -> list[FaultEvent]:
        """The instrument faults seen (the log without the interlock's refusals)."""
        return [e for e in self.log if not e.fault.startswith("interlock")
                and (e.sensor, e.fault) not in MODE_EVENTS + STOP_EVENTS]

    @property
    def decision(self) -> InterlockDecision | None:
        """The interlock's decision (None before t = 0)."""
        if not self._flag("decided"):
            return None
        reasons = tuple(rule for rule, _ in INTERLOCK_RULES if self._flag(f"rule_{rule}"))
        margins = {name: float(self.memory[_INDEX[f"margin_{name}"]]) for name in _MARGINS}
        measured = {"tension_N": float(self.memory[_INDEX["measured_tension_N"]]),
                    "wind_m_s": float(self.memory[_INDEX["measured_wind_m_s"]]),
                    "slope_rad": float(self.memory[_INDEX["measured_slope_rad"]])}
        return InterlockDecision(self.refused, reasons, margins, measured)
