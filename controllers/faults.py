"""Instrument faults: what an instrument does when it fails (`Fault`, injected into an `Instrument`), the log
entry of one seen (`FaultEvent`), and the thresholds of the checks the safety layer (`controllers.safety`)
runs every tick to see them:

Faults: a load pin that freezes, drops out or spikes; an inclinometer (the span's or the chassis's) that sticks or
drops out; a drum encoder that loses counts. The checks:

- **dropout**: an instrument that has delivered stops delivering (the PLC sees no valid value);
- **freeze / stuck**: a noisy instrument repeats the very same reading for `FROZEN_SAMPLES` of its samples
  while the drum turns (with its noise, an honest instrument's consecutive readings differ);
- **spike**: the load pin jumps by more than `SPIKE_N` between two samples (the cable's own dynamics change
  the tension by a few kN per 5 ms at most);
- **lost counts**: at each pass of the drum's index mark (once a turn) the encoder must read the mark's angle to
  within `INDEX_TOLERANCE_COUNTS` counts;
- **no reading** (`NO_READING`): an instrument the loop needs has given no valid reading since the start within its
  timeout (`controllers.safety.no_reading_timeout_s`): dead from power-on, a dropout is never seen as one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import DesignError, check_number

__all__ = ["FAULT_KINDS", "FROZEN_SAMPLES", "INDEX_TOLERANCE_COUNTS", "NO_READING", "SPIKE_N", "TURNING_RAD_S",
           "Fault", "FaultEvent", "fault_tuple"]

#: The faults each instrument can have.
FAULT_KINDS = {"load_pin": ("freeze", "dropout", "spike"), "span_inclinometer": ("stuck", "dropout"),
               "drum_encoder": ("lost_counts",), "chassis_level": ("stuck", "dropout")}
FROZEN_SAMPLES = 20  # consecutive identical readings of a noisy instrument, with the drum turning
SPIKE_N = 20e3  # a load-pin jump between two of its samples no cable dynamics makes (they make < 3 kN)
INDEX_TOLERANCE_COUNTS = 2  # the encoder's count at the index mark may be off by this beyond the drum's turn
# since the reading was sampled: 1 count of quantisation, 1 of margin
TURNING_RAD_S = 0.05  # the drum turns: a frozen reading is then suspicious
NO_READING = "no_reading"  # the log's name of an instrument that has given no valid reading since the start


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
        value : float or None
            The instrument's sample, with the faults that began before this one (None: no valid value).
        first : bool
            It is the first sample since the fault began.
        held : float or None
            The last sample delivered before the fault (None: there was none, a freeze holds this sample).
        resolution : float
            The instrument's resolution (an encoder's count).

        Returns
        -------
        float or None
            What the instrument delivers instead.
        """
        if self.kind in ("freeze", "stuck"):
            return value if held is None else held
        if self.kind == "dropout" or value is None:
            return None
        if self.kind == "spike":
            return value + self.magnitude if first else value
        return value - self.magnitude * resolution  # lost counts: the count is short from now on


@dataclass(frozen=True)
class FaultEvent:
    """One entry of the safety layer's log: when, which instrument, what.

    Parameters
    ----------
    t_s : float
        When it was seen [s] (the pre-start interlock's decisions at t = 0).
    sensor : str
        The instrument.
    fault : str
        What it did (dropout, freeze, stuck, spike, lost_counts, no_reading: none since the start), or the
        interlock's refusal
        ("interlock: <rule>").
    """

    t_s: float
    sensor: str
    fault: str


def fault_tuple(faults) -> tuple[Fault, ...]:
    """The faults as a tuple, or a DesignError naming what is allowed (a single Fault is not a collection of them).

    Parameters
    ----------
    faults : iterable of Fault
        The faults (a tuple or a list; several may be on one instrument).

    Returns
    -------
    tuple of Fault
        The same, in their order.
    """
    if isinstance(faults, (Fault, str, bytes)) or not isinstance(faults, (tuple, list)):
        raise DesignError(f"faults: a tuple of Fault (e.g. (Fault('load_pin', 'freeze', 20.0),)), got {faults!r}")
    wrong = [f for f in faults if not isinstance(f, Fault)]
    if wrong:
        raise DesignError(f"faults: each a controllers.faults.Fault, got {wrong[0]!r}")
    return tuple(faults)
