"""Monte Carlo robustness of a lowering case: how often it breaks the tension limit, goes slack or overruns its
time, from `analysis`'s batch of sampled bridges (Wilson intervals)."""
from __future__ import annotations

from analysis.batch import SweepResult
from analysis.monte_carlo import CONF_LEVEL, event_probabilities, quantiles

from .cases import OVERRUN_FACTOR

__all__ = ["robustness", "flatten_probabilities"]


def robustness(sweep: SweepResult, nominal_lowering_time_s: float, tension_max_N: float) -> dict:
    """Event probabilities over the runs that completed; failed runs are counted and listed, not dropped.

    Parameters
    ----------
    sweep : SweepResult
        The batch of sampled bridges, each record `evaluate`'s outputs.
    nominal_lowering_time_s : float
        The case's lowering time on the nominal bridge [s]; an overrun is OVERRUN_FACTOR times it.
    tension_max_N : float
        The allowable cable tension [N].

    Returns
    -------
    dict
        p_tension_exceeded, p_slack, p_overrun, p_end_not_reached (each with its Wilson interval, as
        `analysis.event_probabilities` gives them), the thresholds, and quantiles of peak tension and
        lowering time.
    """
    threshold = OVERRUN_FACTOR * nominal_lowering_time_s
    summary = event_probabilities(sweep, {
        "p_tension_exceeded": lambda o: o["peak_tension_N"] > tension_max_N,
        "p_slack": lambda o: bool(o["slack"]),
        "p_overrun": lambda o: o["lowering_time_s"] is None or o["lowering_time_s"] > threshold,
        "p_end_not_reached": lambda o: o["lowering_time_s"] is None,
    })
    ok = [r.outputs for r in sweep.records if r.ok]
    summary.update({
        "tension_max_N": tension_max_N, "overrun_threshold_s": threshold,
        "nominal_lowering_time_s": nominal_lowering_time_s, "conf_level": CONF_LEVEL,
        "peak_tension_N": quantiles([o["peak_tension_N"] for o in ok]),
        "lowering_time_s": quantiles([o["lowering_time_s"] for o in ok if o["lowering_time_s"] is not None]),
    })
    return summary


def flatten_probabilities(mc: dict) -> dict:
    """summary.json's monte_carlo entry: each probability as a number, its 95 % interval beside it.

    Parameters
    ----------
    mc : dict
        `robustness`'s summary.

    Returns
    -------
    dict
        The same entries, each probability p_x as a number with p_x_ci ([low, high]) and p_x_events.
    """
    out = {}
    for key, value in mc.items():
        if key.startswith("p_") and isinstance(value, dict):
            out[key], out[f"{key}_ci"], out[f"{key}_events"] = value["p"], [value["ci_low"], value["ci_high"]], \
                value["events"]
        else:
            out[key] = value
    return out
