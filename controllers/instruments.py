"""The instruments an automation upgrade would fit, as measurement models: sample rate, noise, resolution, delay.

Each `Sensor` reads one signal of the plant (`SIGNALS`: a state, a model output, or one derived from them) the
way the instrument would: sampled at its own rate and held, with Gaussian noise, quantised to its resolution,
and seen by the controller after its delay. An `Instrument` is one sensor on one run (its noise seeded, its
samples kept for the delay); `Instruments` is the set a controller reads, in its order, with one noise source,
and `signal_function` the plant's true signals of a set in one call. The figures of `SENSORS` are assumptions,
not the paper's: each names its source.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import casadi as ca
import numpy as np

from dynamics import compiled
from dynamics.drive import RPM_TO_RAD_S
from dynamics.model import CABLE_LAWS, PARAMETER_NAMES, STATE_INDEX, STATE_NAMES, ModelVariant
from dynamics.simulate import model_for
from dynamics.streams import StreamGenerator, noise_generator

from .errors import DesignError, check_number

__all__ = ["DERIVED_SIGNALS", "Instrument", "Instruments", "SENSORS", "Sensor", "check_sensors", "known_signals",
           "plant_signals", "signal_function"]

#: Signals that are neither a state nor a model output, from (x, p): what each is.
DERIVED_SIGNALS = {
    "engine_rpm": "the engine speed [rpm]: the drum speed times the bridge's transmission ratio",
    "chassis_pitch_rad": "the chassis pitch against gravity [rad]: the model's pitch on its ground plus the slope",
    "wind_speed_m_s": "the steady along-wind speed at the span [m/s] (a gust series adds to it: `Instruments.read`)",
}


@dataclass(frozen=True)
class Sensor:
    """One instrument: what it reads and how.

    Parameters
    ----------
    name : str
        Its name in logs and reports.
    signal : str
        The state, model output or derived signal it reads (`known_signals`).
    unit : str
        The signal's unit.
    sample_time_s : float
        Its sampling period [s], > 0.
    noise_std : float
        Standard deviation of its white noise [unit], ≥ 0.
    resolution : float
        Its quantisation step [unit], ≥ 0 (0: none).
    delay_s : float
        How long after sampling the controller sees a sample [s], ≥ 0 (filter and bus).
    source : str
        Where the figures come from.
    accuracy : float
        Its systematic error bound [unit], ≥ 0 (calibration, linearity, temperature: the datasheet's accuracy
        class), which averaging does not remove; the pre-start interlock's uncertainty includes it.
    """

    name: str
    signal: str
    unit: str
    sample_time_s: float
    noise_std: float
    resolution: float
    delay_s: float
    source: str
    accuracy: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.signal, str) or self.signal not in known_signals():
            raise DesignError(f"{self.name}.signal: one of the plant's signals {known_signals()}, got {self.signal!r}")
        check_number(f"{self.name}.accuracy", self.unit, self.accuracy, 0.0, math.inf, high_open=True)
        check_number(f"{self.name}.sample_time_s", "s", self.sample_time_s, 0.0, 1.0, low_open=True)
        check_number(f"{self.name}.noise_std", self.unit, self.noise_std, 0.0, math.inf, high_open=True)
        check_number(f"{self.name}.resolution", self.unit, self.resolution, 0.0, math.inf, high_open=True)
        check_number(f"{self.name}.delay_s", "s", self.delay_s, 0.0, 1.0)


class Instrument:
    """One sensor on one run: `read(t, true_value)` at the controller's ticks returns what the controller sees.

    Parameters
    ----------
    sensor : Sensor
        The instrument.
    rng : numpy.random.Generator or dynamics.streams.StreamGenerator
        Its noise source (seed it for a reproducible run; a stream's for a sampler that moves the noise).
    faults : iterable of controllers.faults.Fault
        The faults it develops, each from its start_s on, in time order: each acts on what the earlier ones left
        (a freeze holds the last sample delivered before it; a dropout after it delivers nothing).
    """

    def __init__(self, sensor: Sensor, rng: np.random.Generator | StreamGenerator, faults=()) -> None:
        if not isinstance(rng, (np.random.Generator, StreamGenerator)):
            raise DesignError(f"rng: a numpy.random.Generator or a dynamics.streams.StreamGenerator, got {rng!r}")
        self.sensor, self.rng = sensor, rng
        self.faults = tuple(sorted(faults, key=lambda f: f.start_s))
        self.fresh = False  # the last read returned a sample that had just arrived
        self._next_sample_s = 0.0
        self._samples: deque[tuple[float, float | None]] = deque()  # (sampled at [s], value), oldest first
        self._delivered: float | None = None  # the last sample delivered
        self._held: list[float | None] = [None] * len(self.faults)  # what each freeze holds
        self._faulty_samples = [0] * len(self.faults)
        self._shown = False  # the queue's head has been shown already

    def _inject(self, t_s: float, value: float | None) -> float | None:
        """The sample after the faults begun by t_s, in time order (a freeze from the first sample on holds it)."""
        for k, fault in enumerate(self.faults):
            if t_s < fault.start_s:
                break
            first = self._faulty_samples[k] == 0
            if first:
                self._held[k] = self._delivered
            value = fault.apply(value, first, self._held[k], self.sensor.resolution)
            if self._held[k] is None:
                self._held[k] = value
            self._faulty_samples[k] += 1
        return value

    def read(self, t_s: float, true_value: float) -> float | None:
        """The latest sample the controller can see at t_s (None before the first has arrived).

        Parameters
        ----------
        t_s : float
            The controller's time [s], not decreasing from call to call.
        true_value : float
            The signal's true value at t_s [unit].

        Returns
        -------
        float or None
            The measured value [unit]; None before the first sample has arrived, or while it delivers none
            (a dropout). `fresh` says whether it is a new sample.
        """
        s = self.sensor
        if t_s >= self._next_sample_s - 1e-12:  # the instrument samples on its own clock
            value = true_value + (self.rng.normal(0.0, s.noise_std) if s.noise_std > 0 else 0.0)
            if s.resolution > 0:
                value = s.resolution * round(value / s.resolution)
            value = self._inject(t_s, value)
            self._delivered = value
            self._samples.append((t_s, value))
            self._next_sample_s = max(self._next_sample_s + s.sample_time_s, t_s)
        seen, arrived = None, 0
        while self._samples and self._samples[0][0] <= t_s - s.delay_s + 1e-12:
            seen, arrived = self._samples.popleft(), arrived + 1
        self.fresh = arrived > (1 if self._shown else 0)
        if seen is not None:  # keep the newest visible sample for the ticks until the next one arrives
            self._samples.appendleft(seen)
            self._shown = True
            return seen[1]
        return None


def plant_signals(variant: ModelVariant) -> tuple[str, ...]:
    """The signals an instrument can read on a model variant: the states, the model's outputs, `DERIVED_SIGNALS`.

    Parameters
    ----------
    variant : ModelVariant
        The model variant.

    Returns
    -------
    tuple of str
        The names.
    """
    return STATE_NAMES + model_for(variant).output_names + tuple(DERIVED_SIGNALS)


@lru_cache(maxsize=1)
def known_signals() -> tuple[str, ...]:
    """The signals an instrument can read on some model variant (`plant_signals` of each), in order.

    Returns
    -------
    tuple of str
        The names.
    """
    names = [name for cable in CABLE_LAWS for unilateral in (True, False)
             for name in plant_signals(ModelVariant(cable, unilateral))]
    return tuple(dict.fromkeys(names))


def check_sensors(sensors: dict[str, Sensor], needed: tuple[str, ...], variant: ModelVariant) -> None:
    """Refuse instruments that are not Sensors, miss one the loop reads, or read a signal the model has not.

    Parameters
    ----------
    sensors : dict of str to Sensor
        The instruments by name.
    needed : tuple of str
        The instruments the loop reads (its law's, its estimator's and the pre-start interlock's).
    variant : ModelVariant
        The plant's model variant.
    """
    if not isinstance(sensors, dict) or not all(isinstance(s, Sensor) for s in sensors.values()):
        raise DesignError(f"sensors: a dict of instrument name to Sensor (controllers.SENSORS), got {sensors!r}")
    missing = [name for name in dict.fromkeys(needed) if name not in sensors]
    if missing:
        raise DesignError(f"sensors: the loop reads {missing}, not among {sorted(sensors)}; give them "
                          "(controllers.SENSORS has each)")
    known = plant_signals(variant)
    for name in dict.fromkeys(needed):
        if sensors[name].signal not in known:
            raise DesignError(f"sensors[{name!r}].signal: one of the plant's signals {known}, got "
                              f"{sensors[name].signal!r}")


@lru_cache(maxsize=16)
def signal_function(variant: ModelVariant, signals: tuple[str, ...], compiled_code: bool | None = None
                    ) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """(x, p) -> the true values of `signals` (one call a tick), compiled by `dynamics.compiled`'s policy.

    Parameters
    ----------
    variant : ModelVariant
        The model variant.
    signals : tuple of str
        Names of `plant_signals(variant)`.
    compiled_code : bool or None
        `dynamics.compiled.function`'s choice (None: C where a compiler is found).

    Returns
    -------
    callable
        The values, in the order of `signals`.
    """
    known = plant_signals(variant)
    unknown = [s for s in signals if s not in known]
    if unknown:
        raise DesignError(f"signals: {unknown} are not among the plant's signals {known}")
    m = model_for(variant)
    x, p = m.x_sym, m.p_sym
    out = m.output_expressions(x, 0.0, p)
    derived = {"engine_rpm": x[STATE_INDEX["drum_speed_rad_s"]] * p[PARAMETER_NAMES.index("transmission_ratio")]
               / RPM_TO_RAD_S,
               "chassis_pitch_rad": x[STATE_INDEX["phi_rad"]] + p[PARAMETER_NAMES.index("slope_rad")],
               "wind_speed_m_s": p[PARAMETER_NAMES.index("wind_speed_m_s")]}
    values = [x[STATE_INDEX[name]] if name in STATE_INDEX else out[name] if name in out else derived[name]
              for name in signals]
    name = "signals_" + "_".join(str(known.index(s)) for s in signals) \
        + f"_{variant.cable}_{'unilateral' if variant.unilateral else 'bilateral'}"
    return compiled.function(ca.Function(name, [x, p], [ca.vertcat(*values)]), compiled_code)


#: The instruments of the upgrade (assumed: the paper fits none). Angles in rad, forces in N, speeds in rad/s.
SENSORS: dict[str, Sensor] = {s.name: s for s in (
    Sensor("span_inclinometer", "centroid_angle_rad", "rad", 0.01, math.radians(0.014), math.radians(0.001), 0.02,
           "the span's centroid line against the chassis (the model's end condition): a span inclinometer less "
           "the chassis one, CANopen MEMS units of the class fitted to crane booms (100 Hz, 0.01° noise each, "
           "0.001° resolution, 20 ms filter delay: catalogue figures of such units; assumed)"),
    Sensor("chassis_inclinometer", "phi_rad", "rad", 0.01, math.radians(0.01), math.radians(0.001), 0.02,
           "the same inclinometer on the chassis (assumed)"),
    Sensor("drum_encoder", "drum_angle_rad", "rad", 0.001, 0.0, 2 * math.pi / 4096, 0.001,
           "an incremental encoder of 1024 lines read in quadrature (4096 counts per turn) at 1 kHz"),
    Sensor("load_pin", "tension_N", "N", 0.005, 250.0, 250e3 / 4096, 0.01,
           "a 250 kN load pin in the cable anchor, 4-20 mA into a 12-bit PLC input (61 N per count), 0.1 % FS "
           "noise, 10 ms input filter; accuracy class 0.5 % FS (1.25 kN), the usual figure of strain-gauge load "
           "pins for cranes (assumed)", accuracy=1250.0),
    Sensor("drum_speed", "drum_speed_rad_s", "rad/s", 0.005, 0.002, 0.0, 0.005,
           "the drum speed from the encoder's counts over 5 ms (the encoder's quantisation as noise)"),
    Sensor("engine_tachometer", "engine_rpm", "rpm", 0.01, 2.0, 1.0, 0.02,
           "the engine speed the operator's gauge shows (the drum speed times the bridge's ratio), from the "
           "flywheel's magnetic pickup into the PLC: 1 rpm resolution, 2 rpm noise, 100 Hz (assumed)"),
    Sensor("anemometer", "wind_speed_m_s", "m/s", 1.0, 0.1, 0.1, 1.0,
           "a cup anemometer at the span's height as EN 13000 asks of cranes (1 Hz, 0.1 m/s resolution and "
           "noise, ±0.3 m/s accuracy below 10 m/s: catalogue figures of class-1 units; assumed)", accuracy=0.3),
    Sensor("chassis_level", "chassis_pitch_rad", "rad", 0.01, math.radians(0.01), math.radians(0.001), 0.02,
           "the chassis inclinometer against gravity before the lowering: the slope and the pitch (the same unit "
           "as chassis_inclinometer; in the loop the surveyed slope is subtracted from it)",
           accuracy=math.radians(0.05)),
    Sensor("hinge_encoder", "omega_rad", "rad", 0.005, 0.0, 0.0, 0.0,
           "the span joint's absolute encoder, read every tick (exact: it only indexes the damping gains)"),
    Sensor("drum_index", "drum_angle_rad", "rad", 0.005, 0.0, 0.0, 0.0,
           "the drum's index mark: where the drum is when the mark passes (once a turn), read every tick"),
)}


class Instruments:
    """The instruments a controller reads on one run, in its order, with one seeded noise source.

    Parameters
    ----------
    sensors : dict of str to Sensor
        The instruments by name.
    names : tuple of str
        Which are read, in the order they draw their noise (a run's noise depends on it).
    seed : int or stream
        Seed of the noise: a whole number, or a stream of (seed, weight) pairs (`dynamics.streams`).
    faults : iterable of Fault
        Faults injected (each into its instrument; several into one act in time order).
    key : tuple of int
        A sub-stream of the seed's noise (``SeedSequence([seed, *key])``): the pre-start window's is (1,).
    """

    def __init__(self, sensors: dict[str, Sensor], names: tuple[str, ...], seed, faults=(),
                 key: tuple[int, ...] = ()) -> None:
        missing = [n for n in names if n not in sensors]
        if missing:
            raise DesignError(f"sensors: the controller reads {missing}, not among {sorted(sensors)}")
        faults = tuple(faults)
        rng = noise_generator(seed, key)
        self.names = tuple(names)
        self.sensors = {n: sensors[n] for n in names}
        self.instruments = {n: Instrument(sensors[n], rng, [f for f in faults if f.sensor == n]) for n in names}
        self.signals = tuple(sensors[n].signal for n in names)

    def read(self, t_s: float, truth: np.ndarray) -> dict[str, tuple[float | None, bool]]:
        """Every instrument's reading at a tick, in order.

        Parameters
        ----------
        t_s : float
            The tick [s].
        truth : ndarray
            The true signals (`signal_function(variant, self.signals)`).

        Returns
        -------
        dict of str to (float or None, bool)
            Each instrument's value (None: nothing delivered) and whether it is a new sample.
        """
        seen = {}
        for name, value in zip(self.names, truth):
            instrument = self.instruments[name]
            reading = instrument.read(t_s, float(value))
            seen[name] = (reading, instrument.fresh)
        return seen

