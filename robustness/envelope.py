"""The operating envelope: over a grid of wind × slope × ground, is there a schedule within every limit, and
how long does it take? A batch task per site, and the tables an operator's manual prints from them.

Each site is the minimum-time problem of `ocp` on that site (docs/site.md), solved cold (a neighbouring
site is too far for a warm start) with an iteration cap, so that a site with no schedule fails in seconds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from controllers import SENSORS, OperatingRange, interlock_decision
from controllers.automation import safety_config
from dynamics.errors import InputError
from dynamics.ground import GROUNDS
from dynamics.parameters import Parameters
from dynamics.simulate import Simulator
from ocp import InfeasibleLimits, Limits, MinimumTimeLowering, SolveFailed
from ocp.constraints import drum_limits

__all__ = ["ENVELOPE_MAX_ITERATIONS", "MARGIN_BINDING", "InterlockTask", "SiteTask", "site_ranges", "allowed_winds", "feasible_wind_ranges",
           "site_parameters", "start_limits", "start_tension_N"]

#: IPOPT iterations a site may take: the feasible sites need 10-30 from the trapezoid; one that needs more
#: is reported as "no schedule found" with IPOPT's diagnosis.
ENVELOPE_MAX_ITERATIONS = 150

#: A limit binds at a feasible site when the optimum comes within this fraction of it (its margin).
MARGIN_BINDING = 0.01


def site_parameters(base: Parameters, wind_speed_m_s: float, slope_deg: float, ground: str) -> Parameters:
    """The bridge `base` on a site: steady wind, slope and a ground class of `dynamics.ground.GROUNDS`.

    Parameters
    ----------
    base : Parameters
        The bridge.
    wind_speed_m_s : float
        Steady wind at the span [m/s], + towards the gap.
    slope_deg : float
        Longitudinal slope [°], + rising towards the gap.
    ground : str
        A key of `GROUNDS`.

    Returns
    -------
    Parameters
        The bridge on that site (out-of-range values raise ParameterError).
    """
    if ground not in GROUNDS:
        raise InputError(f"ground: one of {sorted(GROUNDS)}, got {ground!r}")
    soil = GROUNDS[ground]
    return base.replace(wind_speed_m_s=float(wind_speed_m_s), slope_rad=math.radians(slope_deg),
                        tyre_ground_compliance_m_N=soil.tyre_compliance_m_N,
                        outrigger_ground_compliance_m_N=soil.outrigger_compliance_m_N)


@dataclass(frozen=True)
class SiteTask:
    """A batch task: the minimum-time lowering on one site; item {"wind_speed_m_s", "slope_deg", "ground"}.

    Returns feasible, lowering_time_s (None without a schedule), binding (the limits that bind: within
    `MARGIN_BINDING` at the optimum, or the ones that make it infeasible), reason, start_tension_N.

    Parameters
    ----------
    base : Parameters
        The bridge.
    limits : Limits
        The limits every schedule must meet.
    """

    base: Parameters
    limits: Limits

    def __call__(self, item: dict) -> dict:
        params = site_parameters(self.base, item["wind_speed_m_s"], item["slope_deg"], item["ground"])
        problem = MinimumTimeLowering(params, self.limits)
        figures = {"start_tension_N": start_tension_N(params), "feasible": False, "lowering_time_s": None}
        try:
            solution = problem.solve(max_iterations=ENVELOPE_MAX_ITERATIONS)
        except InfeasibleLimits as exc:
            return {**figures, "binding": [i.constraint for i in exc.issues], "reason": str(exc.issues[0])}
        except SolveFailed as exc:
            return {**figures, "binding": [i.constraint for i in exc.issues[:2]],
                    "reason": f"no schedule found ({exc.status}): {exc.issues[0] if exc.issues else ''}"}
        verification = solution.verification
        binding = [name for name, report in verification.worst.items()
                   if math.isfinite(report.margin_min) and report.margin_min <= MARGIN_BINDING * _limit(report)]
        return {**figures, "feasible": verification.passed, "lowering_time_s": solution.lowering_time_s,
                "binding": binding, "reason": "" if verification.passed else "the re-simulation breaks a limit"}


def _limit(report) -> float:
    bounds = [abs(b) for b in (report.lower, report.upper) if math.isfinite(b) and b != 0.0]
    return max(bounds) if bounds else 1.0


def allowed_winds(winds_m_s: np.ndarray, feasible: np.ndarray) -> tuple[float | None, float | None]:
    """The strongest head and tail winds [m/s] of the grid up to which every wind towards zero is feasible.

    Parameters
    ----------
    winds_m_s : ndarray
        The grid's signed wind speeds, increasing, including 0.
    feasible : ndarray
        Whether each has a schedule.

    Returns
    -------
    tuple of float or None
        (head, tail): the largest |v| of the contiguous feasible run around 0 on each side, as positive
        numbers; None on a side if calm air itself has no schedule.
    """
    winds_m_s, feasible = np.asarray(winds_m_s, dtype=float), np.asarray(feasible, dtype=bool)
    calm = np.flatnonzero(winds_m_s == 0.0)
    if calm.size == 0 or not feasible[calm[0]]:
        return None, None
    i = j = int(calm[0])
    while i > 0 and feasible[i - 1]:
        i -= 1
    while j < winds_m_s.size - 1 and feasible[j + 1]:
        j += 1
    return float(-winds_m_s[i]), float(winds_m_s[j])


def feasible_wind_ranges(winds_m_s: np.ndarray, feasible: np.ndarray) -> list[tuple[float, float]]:
    """The runs of consecutive grid winds [m/s] that have a schedule, as (lowest, highest) signed speeds.

    Parameters
    ----------
    winds_m_s : ndarray
        The grid's signed wind speeds, increasing.
    feasible : ndarray
        Whether each has a schedule.

    Returns
    -------
    list of tuple of float
        The runs in increasing order; empty if no wind has a schedule.
    """
    runs: list[tuple[float, float]] = []
    for wind, ok in zip(np.asarray(winds_m_s, dtype=float), np.asarray(feasible, dtype=bool)):
        if ok and runs and runs[-1][2]:
            runs[-1] = (runs[-1][0], float(wind), True)
        elif ok:
            runs.append((float(wind), float(wind), True))
        elif runs:
            runs[-1] = (runs[-1][0], runs[-1][1], False)
    return [(low, high) for low, high, _ in runs]


def start_tension_N(params: Parameters) -> float:
    """The cable tension [N] at the static start of a bridge on its site.

    Parameters
    ----------
    params : Parameters
        The bridge on its site.

    Returns
    -------
    float
        The tension of the start's equilibrium (nan where the cable would have to push).
    """
    sim = Simulator(params)
    return float(sim.model.output_expressions(sim.start.state, 0.0, sim.start.parameter_vector)["tension_N"])


def start_limits(base: Parameters, limits: Limits, ground: str) -> dict[str, float | None]:
    """Where the start alone reaches the tension limit, which no schedule can change: the falling slope [°] in
    calm air and the tail wind [m/s] on level ground at which the start's tension is `limits.tension_max_N`.

    Parameters
    ----------
    base : Parameters
        The bridge.
    limits : Limits
        The limits (its tension_max_N).
    ground : str
        A key of `GROUNDS`.

    Returns
    -------
    dict
        falling_slope_deg (negative) and tail_wind_m_s; None where calm, level ground already breaks the limit
        or the limit is not reached within the model's range.
    """
    def excess(wind: float, slope_deg: float) -> float:
        return start_tension_N(site_parameters(base, wind, slope_deg, ground)) - limits.tension_max_N

    found: dict[str, float | None] = {"falling_slope_deg": None, "tail_wind_m_s": None}
    if not excess(0.0, 0.0) < 0:
        return found
    steepest = -math.degrees(0.2) * (1 - 1e-9)  # the model's range, inside its rounding
    if excess(0.0, steepest) > 0:
        found["falling_slope_deg"] = brentq(lambda a: excess(0.0, a), steepest, 0.0, xtol=1e-4)
    if excess(25.0, 0.0) > 0:
        found["tail_wind_m_s"] = brentq(lambda v: excess(v, 0.0), 0.0, 25.0, xtol=1e-4)
    return found


def _half_cell(values: list[float], value: float) -> tuple[float, float]:
    """The grid's cell around a value: halfway to its neighbours (a neighbour's own distance at an edge)."""
    grid = sorted(set(values))
    k = grid.index(value)
    below = grid[k] - grid[k - 1] if k > 0 else (grid[1] - grid[0] if len(grid) > 1 else math.inf)
    above = grid[k + 1] - grid[k] if k + 1 < len(grid) else (grid[-1] - grid[-2] if len(grid) > 1 else math.inf)
    return value - 0.5 * below, value + 0.5 * above


def site_ranges(sites: list[dict]) -> list[dict | None]:
    """Each site's operating range for the interlock: its own optimum was made for it, so its range is its cell of
    the grid (halfway to the neighbouring winds and slopes); None for a site without a schedule.

    Parameters
    ----------
    sites : list of dict
        The grid's sites (wind_speed_m_s, slope_deg, feasible).

    Returns
    -------
    list of dict or None
        `OperatingRange` fields per site, in the sites' order.
    """
    winds, slopes = [s["wind_speed_m_s"] for s in sites], [s["slope_deg"] for s in sites]
    ranges = []
    for site in sites:
        if not site["feasible"]:
            ranges.append(None)
            continue
        low_w, high_w = _half_cell(winds, site["wind_speed_m_s"])
        low_s, high_s = _half_cell(slopes, site["slope_deg"])
        ranges.append({"head_wind_max_m_s": -low_w, "tail_wind_max_m_s": high_w, "slope_min_rad": math.radians(low_s),
                       "slope_max_rad": math.radians(high_s),
                       "source": f"this site's cell of the envelope: winds {low_w:+g} to {high_w:+g} m/s, slopes "
                                 f"{low_s:+g} to {high_s:+g}°"})
    return ranges


@dataclass(frozen=True)
class InterlockTask:
    """A batch task: the pre-start interlock on one site of the envelope, at rest; item a site (wind_speed_m_s,
    slope_deg, ground, feasible, binding) with "range" (`site_ranges`) and "seed" (its instruments' noise).

    Returns interlock_refused and interlock_reason: the safety layer's decision (`controllers.interlock_decision`)
    with the site's range; a site without a schedule is refused in any case, naming its binding limits.

    Parameters
    ----------
    base : Parameters
        The bridge.
    limits : Limits
        The limits (the start tension is checked against its tension limit).
    """

    base: Parameters
    limits: Limits

    def __call__(self, item: dict) -> dict:
        params = site_parameters(self.base, item["wind_speed_m_s"], item["slope_deg"], item["ground"])
        if not math.isfinite(start_tension_N(params)):  # no held start to read instruments in
            return {"interlock_refused": True, "interlock_reason": "start refused: no static start at this site (the "
                    "cable would have to push to hold the span); no schedule at this site"}
        plant = Simulator(params)
        span = OperatingRange() if item["range"] is None else OperatingRange(**item["range"])
        config = safety_config(plant, Simulator(self.base), self.limits, SENSORS,
                               drum_limits(self.limits, self.base)[1], span)
        decision, _ = interlock_decision(plant, SENSORS, config, int(item["seed"]))
        reason = decision.describe()
        if item["range"] is None:  # outside the envelope: no schedule here, whatever the instruments say
            binding = ", ".join(item.get("binding") or []) or "none named"
            reason = (reason if decision.refused else "start refused") + f"; no schedule at this site (binding: {binding})"
        return {"interlock_refused": bool(decision.refused or item["range"] is None), "interlock_reason": reason}
