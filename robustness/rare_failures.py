"""The closed loop's rare-failure problem: its random inputs as a point of the unit hypercube, for the physics-free
searches and estimates of `analysis` (`falsify`, `subset_simulation`), and what the study reports on them.

A point u in [0, 1]^d is one closed-loop run (`RareFailureSpace.item`): the bridge factors of `FACTORS` (uniform
over their ranges, as the closed-loop study draws them), the site of `CLOSED_LOOP_SITES` (mean wind and slope
uniform, the ground one of the class's, the gusts' seed), the instruments' noise seed and, for the search, one
fault (an instrument and kind of `FAULT_KINDS`, uniform, at an instant uniform over `SEARCH_FAULT_WINDOW_S`).
Discrete inputs (seeds, ground, fault kind) are a coordinate's floor: any u is a valid run, and a small move of u either
keeps the choice or draws another one. The run's figure is its robustness margin (`robustness.margins`): < 0 is a
failure, None a start the interlock refused (a refusal, not a failure). A controlled stop at the start meets its
landing requirement there (`robustness.margins.STOPPED_AT_START_RAD`); the degraded matrix counts such stops apart.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from analysis import StreamPoints
from controllers import FAULT_KINDS, DesignError
from dynamics.parameters import DEFAULT, Parameters
from dynamics.streams import check_stream

from .closed_loop import CLOSED_LOOP_SITES, FAULT_MAGNITUDES, FAULT_WINDOW_S, NMPC_CASES, ClosedLoopTask
from .margins import MARGIN_REQUIREMENTS
from .ranges import FACTORS, Factor, item_maker
from .replay import REPLAY_BUDGET
from .site_class import SiteClass

__all__ = ["HELD_BY_THE_DRIVE", "REQUIREMENT_MARGIN", "SEARCH_FAULT_WINDOW_S", "SEED_SPAN", "SINGLE_FAULTS",
           "STREAMS", "TWO_FAULTS",
           "RareFailureSpace", "RequirementMargin", "degraded_items", "degraded_rows", "estimate_inputs",
           "estimate_item", "replayable"]

#: The requirements a controller's drive holds by construction, watched (their least margin over every run is
#: reported) but not estimated (docs/rare_failures.md, the series estimate). On the engine path the drum runs at the
#: engine's top speed, its command clipped there (the loop's setpoint limiter), and the engine margin sits at 1 in
#: every run: subset simulation's levels have no tail to follow and stall at the first. A hydraulic drive's model
#: clips its speed target and the drum's acceleration at the very limits its engine margin is measured against
#: (`controllers.Actuator.drum_acceleration_rad_s2`, `drum_limits`), and its lag (25 ms) is longer than the loop's
#: 5 ms tick, so a held acceleration never carries the drum past the top: that margin is at least 1 (to rounding) in
#: every run, and its levels would only bound a probability that is 0.
HELD_BY_THE_DRIVE = {"angle_engine": ("engine",), "angle_hydraulic": ("engine",), "nmpc_engine": ("engine",),
                     "nmpc_hydraulic": ("engine",)}

#: The output `RequirementMargin` adds to a run's record: one requirement's margin, None for a refused start.
REQUIREMENT_MARGIN = "requirement_margin"
#: When the search's and the degraded matrix's faults begin [s]: from the brake's release (a latent fault, there
#: before the start, is seen once the span moves) to the closed-loop study's last instant (`FAULT_WINDOW_S`).
SEARCH_FAULT_WINDOW_S = (0.0, FAULT_WINDOW_S[1])
#: Seeds are drawn from 0 to this (numpy's and the gusts' generators take any of them).
SEED_SPAN = 2 ** 31 - 1
#: Every single fault the instruments can have: (instrument, kind), in `FAULT_KINDS` order.
SINGLE_FAULTS = tuple((sensor, kind) for sensor, kinds in FAULT_KINDS.items() for kind in kinds)
#: Two faults at once, on different instruments (the degraded modes' limit: these must end in a safe stop): the span
#: inclinometer with each instrument its substitute leans on (the load pin, the encoder, the chassis inclinometer),
#: and the load pin with the encoder.
TWO_FAULTS = ((("load_pin", "dropout"), ("span_inclinometer", "dropout")),
              (("span_inclinometer", "stuck"), ("drum_encoder", "lost_counts")),
              (("span_inclinometer", "dropout"), ("chassis_level", "stuck")),
              (("load_pin", "freeze"), ("drum_encoder", "lost_counts")))
_SITE = ("wind_speed", "slope", "ground", "gust_seed", "noise_seed")
#: The Gaussian streams the rare-failure estimate moves in place of the seed coordinates (`RareFailureSpace.
#: stream_item`): the gusts' record and the instruments' noise.
STREAMS = ("gusts", "noise")
_STREAM_SEEDS = ("gust_seed", "noise_seed")  # the coordinates each stream replaces, in STREAMS order
_FAULT = ("fault_kind", "fault_start")
_NOT_LIMITS = ("landing", "slack")  # the margins that are not a limit of the cable or the drive
#: A controlled stop is judged by the safe-stop requirements (the closed-loop study's fault table: never slack,
#: the brake limit, the tension), with the cable's dynamic load: its residual sway is the landed span's
#: requirement, not a limit of a span held on the brake mid-air.
_NOT_STOP_LIMITS = _NOT_LIMITS + ("residual_sway",)


def _choice(u: float, n: int) -> int:
    """The index of n equally likely choices that u in [0, 1] falls in."""
    return min(int(u * n), n - 1)


@dataclass(frozen=True)
class RareFailureSpace:
    """The closed loop's random inputs as the unit hypercube: `item` turns a point into a closed-loop run.

    Parameters
    ----------
    base : Parameters
        The nominal bridge the factors move (on the paper's level, rigid, windless site).
    factors : tuple of Factor
        The bridge factors, each uniform over its range.
    sites : SiteClass
        The sites: mean wind and slope uniform over the class, its grounds equally likely, a gust seed.
    fault : bool
        Each run has one instrument fault (the search over the automation's faults); False: none.
    """

    base: Parameters = DEFAULT
    factors: tuple[Factor, ...] = FACTORS
    sites: SiteClass = CLOSED_LOOP_SITES
    fault: bool = False

    @property
    def names(self) -> tuple[str, ...]:
        """The coordinates' names, in order."""
        return tuple(f.name for f in self.factors) + _SITE + (_FAULT if self.fault else ())

    @property
    def dimension(self) -> int:
        """The number of coordinates."""
        return len(self.names)

    def item(self, u) -> dict:
        """The closed-loop run (a `ClosedLoopTask` item) at a point of the unit hypercube.

        Parameters
        ----------
        u : array_like
            The point, `dimension` numbers in [0, 1].

        Returns
        -------
        dict
            {"x", "overrides", "seed", "site"} and, with `fault`, "fault" (`controllers.Fault`'s fields).
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (self.dimension,) or not np.all((u >= 0.0) & (u <= 1.0)):
            raise DesignError(f"u [-]: {self.dimension} numbers in [0, 1] ({', '.join(self.names)}), got {u!r}")
        n = len(self.factors)
        row = [f.low + x * (f.high - f.low) for f, x in zip(self.factors, u[:n])]
        wind, slope, ground, gust, noise = u[n:n + len(_SITE)]
        s = self.sites
        site = {"wind_speed_m_s": float(-s.head_wind_m_s + wind * (s.head_wind_m_s + s.tail_wind_m_s)),
                "slope_deg": float(s.slope_min_deg + slope * (s.slope_max_deg - s.slope_min_deg)),
                "ground": s.grounds[_choice(ground, len(s.grounds))], "seed": _choice(gust, SEED_SPAN)}
        item = {**item_maker(self.factors, self.base)(np.array(row)), "seed": _choice(noise, SEED_SPAN), "site": site}
        if self.fault:
            kind, start = u[n + len(_SITE):]
            sensor, name = SINGLE_FAULTS[_choice(kind, len(SINGLE_FAULTS))]
            first, last = SEARCH_FAULT_WINDOW_S
            item["fault"] = {"sensor": sensor, "kind": name, "start_s": float(first + start * (last - first)),
                             "magnitude": FAULT_MAGNITUDES.get(name, 0.0)}
        return item

    @property
    def stream_dimension(self) -> int:
        """The coordinates beside the streams: all but the gust and noise seeds."""
        return self.dimension - len(STREAMS)

    def stream_item(self, u, streams: dict) -> dict:
        """The closed-loop run at a point of the unit hypercube without the seed coordinates, with Gaussian streams
        for the gusts and the noise (`analysis.conditional_sampling`'s points).

        Parameters
        ----------
        u : array_like
            `stream_dimension` numbers in [0, 1]: the coordinates of `names` but gust_seed and noise_seed.
        streams : dict
            `STREAMS` -> a stream of (seed, weight) pairs (`dynamics.streams`).

        Returns
        -------
        dict
            `item`'s, with the site's seed and the noise seed the streams, as lists of [seed, weight].
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (self.stream_dimension,) or not np.all((u >= 0.0) & (u <= 1.0)):
            names = [n for n in self.names if n not in _STREAM_SEEDS]
            raise DesignError(f"u [-]: {self.stream_dimension} numbers in [0, 1] ({', '.join(names)}), got {u!r}")
        full = list(u)
        for name in _STREAM_SEEDS:
            full.insert(self.names.index(name), 0.0)
        item = self.item(full)
        gusts, noise = ([[int(s), float(w)] for s, w in check_stream(streams[k], k)] for k in STREAMS)
        item["site"]["seed"], item["seed"] = gusts, noise
        return item

    def describe(self) -> list[dict]:
        """Each coordinate: its name and what u maps to (for the summary).

        Returns
        -------
        list of dict
            {"name", "maps_to"} in coordinate order.
        """
        s = self.sites
        out = [{"name": f.name, "maps_to": f"{f.kind} factor {f.range_label()}"} for f in self.factors]
        out += [{"name": "wind_speed", "maps_to": f"mean wind {-s.head_wind_m_s:+g} to {s.tail_wind_m_s:+g} m/s"},
                {"name": "slope", "maps_to": f"slope {s.slope_min_deg:+g} to {s.slope_max_deg:+g}°"},
                {"name": "ground", "maps_to": f"one of {', '.join(s.grounds)}"},
                {"name": "gust_seed", "maps_to": f"the gusts' seed, 0 to {SEED_SPAN - 1}"},
                {"name": "noise_seed", "maps_to": f"the instruments' noise seed, 0 to {SEED_SPAN - 1}"}]
        if self.fault:
            out += [{"name": "fault_kind", "maps_to": "one of " + ", ".join(f"{a} {b}" for a, b in SINGLE_FAULTS)},
                    {"name": "fault_start",
                     "maps_to": f"{SEARCH_FAULT_WINDOW_S[0]:g} to {SEARCH_FAULT_WINDOW_S[1]:g} s"}]
        return out


def estimate_inputs(space: RareFailureSpace) -> dict:
    """The failure-probability estimate's inputs on a space (`analysis.series_subset_simulation`'s arguments): its
    coordinates but the seeds, and the gusts and the noise as Gaussian streams, moved by conditional sampling.

    Parameters
    ----------
    space : RareFailureSpace
        The inputs.

    Returns
    -------
    dict
        dimension, to_item, sampler and streams.
    """
    return {"dimension": space.stream_dimension, "to_item": space.stream_item, "sampler": "conditional",
            "streams": STREAMS}


def estimate_item(space: RareFailureSpace, row: np.ndarray) -> dict:
    """The closed-loop run at one of the estimate's points (an `analysis.StreamPoints` row of `estimate_inputs`).

    Parameters
    ----------
    space : RareFailureSpace
        The inputs.
    row : numpy.ndarray
        The point.

    Returns
    -------
    dict
        Its `RareFailureSpace.stream_item`.
    """
    return space.stream_item(*StreamPoints(space.stream_dimension, STREAMS).decode(row))


def replayable(task: ClosedLoopTask) -> ClosedLoopTask:
    """The task with its NMPC re-plans bounded by their iterations, without the bridge's own optimum: a run gives
    the same margin on any computer, so a search's checkpoint resumes and its worst case replays from its file,
    and its time is not compared with an optimum.

    Parameters
    ----------
    task : ClosedLoopTask
        A closed-loop case's task.

    Returns
    -------
    ClosedLoopTask
        The same with `REPLAY_BUDGET` and no own optimum (unchanged for the cases without re-plans).
    """
    return dataclasses.replace(task, replan_budget=REPLAY_BUDGET, own_optimum=False) if task.case in NMPC_CASES \
        else task


@dataclass(frozen=True)
class RequirementMargin:
    """A closed-loop task whose record also carries one requirement's margin as `REQUIREMENT_MARGIN`: the event
    "this requirement fails" for a rare-event estimate, apart from the run's least margin (where requirements that
    cannot fail, as the tension at the interlock's floor, can fill a subset simulation's levels).

    Parameters
    ----------
    task : ClosedLoopTask
        The task (`replayable`'s, for a search or an estimate).
    requirement : str
        One of `robustness.margins.MARGIN_REQUIREMENTS`.
    """

    task: ClosedLoopTask
    requirement: str

    def __post_init__(self) -> None:
        if self.requirement not in MARGIN_REQUIREMENTS:
            raise DesignError(f"requirement: one of {', '.join(MARGIN_REQUIREMENTS)}, got {self.requirement!r}")

    def __call__(self, item: dict) -> dict:
        """The task's record with `REQUIREMENT_MARGIN`: the requirement's margin, None where the start was refused."""
        record = self.task(item)
        refused = record.get("margin") is None
        return {**record, REQUIREMENT_MARGIN: None if refused else record["margins"][self.requirement]}


def degraded_items(space: RareFailureSpace, bridges: int, instants: int, seed: int) -> list[dict]:
    """The degraded-mode matrix's runs: drawn bridges and sites, each single fault and each pair of `TWO_FAULTS`
    (both at once) at instants evenly over `SEARCH_FAULT_WINDOW_S`.

    Parameters
    ----------
    space : RareFailureSpace
        Where the bridges, sites and seeds are drawn (its own fault coordinates unused).
    bridges : int
        Bridges (with their sites and seeds), ≥ 1.
    instants : int
        Fault instants, ≥ 1 (1: the window's start).
    seed : int
        Seed of the draw.

    Returns
    -------
    list of dict
        `ClosedLoopTask` items with "fault" (one) or "faults" (two).
    """
    rng = np.random.default_rng(seed)
    faultless = dataclasses.replace(space, fault=False)
    drawn = [faultless.item(rng.random(faultless.dimension)) for _ in range(bridges)]

    def fault(sensor: str, kind: str, t_s: float) -> dict:
        return {"sensor": sensor, "kind": kind, "start_s": float(t_s), "magnitude": FAULT_MAGNITUDES.get(kind, 0.0)}
    times = np.linspace(*SEARCH_FAULT_WINDOW_S, instants) if instants > 1 else np.array(SEARCH_FAULT_WINDOW_S[:1])
    return [{**b, "fault": fault(s, k, t)} for b in drawn for s, k in SINGLE_FAULTS for t in times] + [
        {**b, "faults": [fault(s, k, t) for s, k in pair]} for b in drawn for pair in TWO_FAULTS for t in times]


def degraded_rows(records: list[dict]) -> list[dict]:
    """The degraded-mode matrix: for each fault and drive, how its runs ended.

    Parameters
    ----------
    records : list of dict
        Closed-loop records, each with "case", "fault" (one fault's fields, or "faults": several), "landed",
        "slack", "margin", "margins" and "mode" (the safety layer's mode at the end).

    Returns
    -------
    list of dict
        {fault, controller, drive, runs, refused, stopped_at_start, landed_fraction, slack_runs, over_limit_runs,
        mode, worst_margin}: controller "angle" or "nmpc", drive "engine" or "hydraulic" (the record's case); runs
        the started runs that left their start (a start the interlock refused never met its fault: counted in
        refused, apart; a controlled stop before the span left its start in stopped_at_start, apart); mode the
        mode most of them ended in ("stopped" if all stopped at the start); slack runs went slack or below the
        slack threshold; over-limit runs have a margin other than the landing's and the slack's < 0 (of a stop,
        nor its residual sway's); slack runs, over-limit runs and worst_margin count the stops at the start too.
    """
    groups: dict[tuple[str, str], list[dict]] = {}
    refused: dict[tuple[str, str], int] = {}
    at_start: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        faults = r.get("faults") or [r["fault"]]
        name = " + ".join(f"{f['sensor']} {f['kind']}" for f in faults)
        key = (name, r["case"])
        refused[key] = refused.get(key, 0) + bool(r.get("refused"))
        groups.setdefault(key, [])
        at_start.setdefault(key, [])
        if r.get("stopped_at_start"):
            at_start[key].append(r)
        elif not r.get("refused"):
            groups[key].append(r)
    rows = []
    for (fault, case), runs in groups.items():
        stops = at_start[(fault, case)]
        started = runs + stops  # the limits hold in every started run, a stop at the start too
        modes = [str(r.get("mode")) for r in runs] or (["stopped"] if stops else ["refused"])
        margins = [r["margin"] for r in started if r.get("margin") is not None]
        controller, drive = case.split("_", 1)
        rows.append({"fault": fault, "controller": controller, "drive": drive, "runs": len(runs),
                     "refused": refused[(fault, case)], "stopped_at_start": len(stops),
                     "landed_fraction": sum(bool(r["landed"]) for r in runs) / len(runs) if runs else math.nan,
                     "slack_runs": sum(bool(r["slack"]) or (r.get("margins") or {}).get("slack", 0.0) < 0.0
                                       for r in started),
                     "over_limit_runs": sum(any(m < 0.0 for name, m in (r.get("margins") or {}).items() if name
                                                not in (_NOT_STOP_LIMITS if r.get("mode") == "stopped" else _NOT_LIMITS))
                                            for r in started),
                     "mode": max(set(modes), key=modes.count),
                     "worst_margin": min(margins) if margins else math.nan})
    return rows
