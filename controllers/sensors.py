"""The sensors an automation upgrade would fit, as measurement models: sample rate, noise, resolution, delay.

Each `Sensor` reads one signal of the simulation (a state or a model output) the way the instrument would:
sampled at its own rate and held, with Gaussian noise, quantised to its resolution, and seen by the
controller after its delay. A `SensorReader` is one instrument on one run (its noise seeded, its samples
kept for the delay). The figures of `SENSORS` are assumptions, not the paper's: each names its source.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .errors import DesignError, check_number

__all__ = ["Sensor", "SensorReader", "SENSORS"]


@dataclass(frozen=True)
class Sensor:
    """One instrument: what it reads and how.

    Parameters
    ----------
    name : str
        Its name in logs and reports.
    signal : str
        The state or model output it reads (`STATE_NAMES`, `LoweringModel.output_names`).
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
    """

    name: str
    signal: str
    unit: str
    sample_time_s: float
    noise_std: float
    resolution: float
    delay_s: float
    source: str

    def __post_init__(self) -> None:
        check_number(f"{self.name}.sample_time_s", "s", self.sample_time_s, 0.0, 1.0, low_open=True)
        check_number(f"{self.name}.noise_std", self.unit, self.noise_std, 0.0, math.inf, high_open=True)
        check_number(f"{self.name}.resolution", self.unit, self.resolution, 0.0, math.inf, high_open=True)
        check_number(f"{self.name}.delay_s", "s", self.delay_s, 0.0, 1.0)


class SensorReader:
    """One sensor on one run: `read(t, true_value)` at the controller's ticks returns what the controller sees.

    Parameters
    ----------
    sensor : Sensor
        The instrument.
    rng : numpy.random.Generator
        Its noise source (seed it for a reproducible run).
    fault : controllers.supervision.Fault or None
        A fault it develops (from its start_s on).
    """

    def __init__(self, sensor: Sensor, rng: np.random.Generator, fault=None) -> None:
        if not isinstance(rng, np.random.Generator):
            raise DesignError(f"rng: a numpy.random.Generator, got {rng!r}")
        self.sensor, self.rng, self.fault = sensor, rng, fault
        self.fresh = False  # the last read returned a sample that had just arrived
        self._next_sample_s = 0.0
        self._samples: deque[tuple[float, float | None]] = deque()  # (sampled at [s], value), oldest first
        self._honest: float | None = None  # the last sample before the fault
        self._faulty_samples = 0
        self._shown = False  # the queue's head has been shown already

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
            if self.fault is not None and t_s >= self.fault.start_s:
                value = self.fault.apply(value, self._faulty_samples == 0, self._honest, s.resolution)
                self._faulty_samples += 1
            else:
                self._honest = value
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
           "noise, 10 ms input filter (assumed)"),
    Sensor("drum_speed", "drum_speed_rad_s", "rad/s", 0.005, 0.002, 0.0, 0.005,
           "the drum speed from the encoder's counts over 5 ms (the encoder's quantisation as noise)"),
    Sensor("engine_tachometer", "engine_rpm", "rpm", 0.01, 2.0, 1.0, 0.02,
           "the engine speed the operator's gauge shows (the drum speed times the bridge's ratio), from the "
           "flywheel's magnetic pickup into the PLC: 1 rpm resolution, 2 rpm noise, 100 Hz (assumed)"),
)}
