"""Sensor faults and their supervision: what an instrument does when it fails, how the automation sees it,
and the safe reaction (a controlled drum stop within the drive's deceleration, then hold), with a log.

Faults (`Fault`, injected into a `SensorReader`): a load pin that freezes, drops out or spikes; an inclinometer
that sticks or drops out; a drum encoder that loses counts. The `Supervisor` checks every tick:

- **dropout**: an instrument that has delivered stops delivering (the PLC sees no valid value);
- **freeze / stuck**: a noisy instrument repeats the very same reading for `FROZEN_SAMPLES` of its samples
  while the drum turns (with its noise, an honest instrument's consecutive readings differ);
- **spike**: the load pin jumps by more than `SPIKE_N` between two samples (the cable's own dynamics change
  the tension by a few kN per 5 ms at most);
- **lost counts**: at each pass of the drum's index mark (once a turn) the encoder must read the mark's angle to
  within `INDEX_TOLERANCE_COUNTS` counts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import DesignError, check_number

__all__ = ["FAULT_KINDS", "FROZEN_SAMPLES", "INDEX_TOLERANCE_COUNTS", "SPIKE_N", "Fault", "FaultEvent", "Supervisor"]

#: The faults each instrument can have.
FAULT_KINDS = {"load_pin": ("freeze", "dropout", "spike"), "span_inclinometer": ("stuck", "dropout"),
               "drum_encoder": ("lost_counts",)}
FROZEN_SAMPLES = 20  # consecutive identical readings of a noisy instrument, with the drum turning
SPIKE_N = 20e3  # a load-pin jump between two of its samples no cable dynamics makes (they make < 3 kN)
INDEX_TOLERANCE_COUNTS = 2  # the encoder's count at the index mark may be off by this beyond the drum's turn
# since the reading was sampled: 1 count of quantisation, 1 of margin
_TURNING_RAD_S = 0.05  # the drum turns: a frozen reading is then suspicious


@dataclass(frozen=True)
class Fault:
    """A fault of one instrument from start_s on.

    Parameters
    ----------
    sensor : str
        The instrument (a key of `FAULT_KINDS`).
    kind : str
        One of its `FAULT_KINDS`: freeze/stuck (the reading held), dropout (no reading), spike (one reading
        off by magnitude), lost_counts (the encoder's count off by magnitude counts from then on).
    start_s : float
        When it happens [s], ≥ 0.
    magnitude : float
        The spike [N] or the counts lost [-]; unused otherwise.
    """

    sensor: str
    kind: str
    start_s: float
    magnitude: float = 0.0

    def __post_init__(self) -> None:
        if self.sensor not in FAULT_KINDS:
            raise DesignError(f"sensor: one of {sorted(FAULT_KINDS)}, got {self.sensor!r}")
        if self.kind not in FAULT_KINDS[self.sensor]:
            raise DesignError(f"kind: for {self.sensor} one of {FAULT_KINDS[self.sensor]}, got {self.kind!r}")
        check_number("start_s", "s", self.start_s, 0.0, math.inf, high_open=True)
        check_number("magnitude", "N or counts", self.magnitude, -math.inf, math.inf, low_open=True, high_open=True)
        if self.kind in ("spike", "lost_counts") and self.magnitude == 0.0:
            raise DesignError(f"magnitude [{'N' if self.kind == 'spike' else 'counts'}]: a {self.kind} needs a size "
                              "≠ 0 (0 would inject nothing)")

    def apply(self, value: float, first: bool, held: float | None, resolution: float) -> float | None:
        """The faulty instrument's sample (None: no valid value).

        Parameters
        ----------
        value : float
            The honest instrument's sample.
        first : bool
            It is the first sample since the fault began.
        held : float or None
            The last honest sample before the fault (None: there was none).
        resolution : float
            The instrument's resolution (an encoder's count).

        Returns
        -------
        float or None
            What the instrument delivers instead.
        """
        if self.kind in ("freeze", "stuck"):
            return value if held is None else held
        if self.kind == "dropout":
            return None
        if self.kind == "spike":
            return value + self.magnitude if first else value
        return value - self.magnitude * resolution  # lost counts: the count is short from now on


@dataclass(frozen=True)
class FaultEvent:
    """One entry of the supervision log: when, which instrument, what.

    Parameters
    ----------
    t_s : float
        When the fault was seen [s].
    sensor : str
        The instrument.
    fault : str
        What it did (dropout, freeze, stuck, spike, lost_counts).
    """

    t_s: float
    sensor: str
    fault: str


@dataclass
class Supervisor:
    """The automation's checks of its instruments, tick by tick; `tripped` once any fault is seen.

    Parameters
    ----------
    encoder_counts_per_turn : int
        The encoder's counts per drum turn (for the index check).
    log : list of FaultEvent
        The faults seen, in order (one entry per instrument and fault).
    """

    encoder_counts_per_turn: int = 4096
    log: list[FaultEvent] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._last: dict[str, float] = {}  # each instrument's last sample
        self._repeats: dict[str, int] = {}  # how often in a row it repeated
        self._seen: set[tuple[str, str]] = set()
        self._next_index_turn = 1

    @property
    def tripped(self) -> bool:
        """A fault has been seen: the drum is to be stopped and held."""
        return bool(self.log)

    def _report(self, t_s: float, sensor: str, fault: str) -> None:
        if (sensor, fault) not in self._seen:
            self._seen.add((sensor, fault))
            self.log.append(FaultEvent(float(t_s), sensor, fault))

    def check(self, t_s: float, sensor: str, reading: float | None, new_sample: bool, drum_speed_rad_s: float) -> None:
        """Check one instrument's reading at a tick.

        Parameters
        ----------
        t_s : float
            The tick's time [s].
        sensor : str
            The instrument ("load_pin", "span_inclinometer").
        reading : float or None
            What the PLC sees (None: no valid value).
        new_sample : bool
            The reading is a new sample (not the previous one held).
        drum_speed_rad_s : float
            The drum's speed as the PLC knows it [rad/s].
        """
        if reading is None or (isinstance(reading, float) and not np.isfinite(reading)):
            if sensor in self._last:
                self._report(t_s, sensor, "dropout")
            return
        last = self._last.get(sensor)
        if new_sample and last is not None:
            if sensor == "load_pin" and abs(reading - last) > SPIKE_N:
                self._report(t_s, sensor, "spike")
            repeats = self._repeats.get(sensor, 0) + 1 if reading == last else 0
            self._repeats[sensor] = repeats
            if repeats >= FROZEN_SAMPLES and abs(drum_speed_rad_s) > _TURNING_RAD_S:
                self._report(t_s, sensor, "freeze" if sensor == "load_pin" else "stuck")
        if new_sample:
            self._last[sensor] = reading

    def check_index(self, t_s: float, true_drum_angle_rad: float, encoder_angle_rad: float | None,
                    start_angle_rad: float, travel_rad: float) -> None:
        """At each pass of the drum's index mark (a whole turn from the start), the encoder must agree.

        Parameters
        ----------
        t_s : float
            The tick's time [s].
        true_drum_angle_rad : float
            The drum's angle [rad] (the index mark is on the drum: it passes at whole turns).
        encoder_angle_rad : float or None
            The encoder's angle [rad] (from its counts).
        start_angle_rad : float
            The drum's angle at the start [rad] (the counter's zero).
        travel_rad : float
            How far the drum may have turned since the encoder's reading was sampled [rad] (speed × its age).
        """
        turn = 2 * math.pi
        if encoder_angle_rad is None or true_drum_angle_rad - start_angle_rad < self._next_index_turn * turn:
            return
        self._next_index_turn += 1
        off_counts = (abs(encoder_angle_rad - true_drum_angle_rad) - abs(travel_rad)) * self.encoder_counts_per_turn / turn
        if off_counts > INDEX_TOLERANCE_COUNTS:
            self._report(t_s, "drum_encoder", "lost_counts")
