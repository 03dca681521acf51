"""The conclusions of the sensitivity study stated with their numbers, and the parameters that matter most."""
from __future__ import annotations

import math

from analysis.local import top
from robustness.cases import OUTPUTS

from .sensitivity_format import fmt as _fmt
from .sensitivity_format import pct as _pct


def top_parameters(summary: dict, n: int = 3) -> dict:
    """For each output: the n parameters that matter most, locally (|elasticity|) and globally (ST)."""
    result = {}
    for output in OUTPUTS:
        entry = {"local": {}, "sobol": {}}
        for case, local in summary["local"].items():
            entry["local"][case] = [[name, value] for name, value in top(local[output], n)]
        for case, sobol in summary["sobol"].items():
            indices = sobol.get(output)
            if indices:
                ranked = sorted(indices.items(), key=lambda kv: -(kv[1]["ST"] or 0.0))[:n]
                entry["sobol"][case] = [[name, v["ST"], v["S1"]] for name, v in ranked]
        result[output] = entry
    return result


def findings(s: dict) -> list[str]:
    """The few conclusions the numbers support, stated with them."""
    lines = ["## Findings", ""]
    nominal = {case: c["nominal"] for case, c in s["cases"].items()}
    limit = s["tension_max_N"]
    if all(n["peak_tension_time_s"] < 0.05 for n in nominal.values()):
        p = s["parameters"]
        to_dead_centre = math.pi - (p["omega0_rad"] + p["gamma6"])
        peak = max(n["peak_tension_N"] for n in nominal.values())
        local = s["local"].get("baseline_1400rpm", {}).get("peak_tension_N", {})
        exceed = ", ".join(f"{case} {_pct(mc['p_tension_exceeded'])}" for case, mc in s["monte_carlo"].items())
        ranked = [name for indices in s["sobol"].values() for name, _ in sorted(
            ((indices.get("peak_tension_N") or {}).items()), key=lambda kv: -(kv[1]["ST"] or 0.0))[:2]]
        deciders = " and ".join(f"`{n}`" for n in dict.fromkeys(ranked)) or "the geometry"
        lines.append(
            f"- **Peak tension is the static tension of the start** in every case (at t = 0: {peak / 1e3:.1f} kN against "
            f"the {limit / 1e3:.0f} kN limit, a margin of {100 * (limit / peak - 1):.1f} %), so no drive can lower it. "
            f"The start is {to_dead_centre:.4f} rad from the cable's dead centre (ω0 + γ6 = π): its elasticities to "
            f"`gamma6` ({_fmt(local.get('gamma6'))}) and `omega0_rad` ({_fmt(local.get('omega0_rad'))}) mean that "
            f"0.001 rad of either moves it by about {100 * 0.001 * (local.get('gamma6') or 0) / p['gamma6']:.0f} %. "
            f"Over the ranges the limit is exceeded with probability {exceed}, decided by {deciders} (Sobol ST): "
            "measure them on the real bridge (or start lower than ω0) before an automated lowering.")
    for case, mc in s["monte_carlo"].items():
        if mc.get("p_end_not_reached"):
            sobol = (s["sobol"].get(case) or {}).get("lowering_time_s") or {}
            first = max(sobol.items(), key=lambda kv: kv[1]["ST"] or 0.0)[0] if sobol else None
            lines.append(
                f"- **{case} stops short**: followed open loop, the schedule pays out a fixed drum angle; on "
                f"{_pct(mc['p_end_not_reached'])} of the sampled bridges the span is not horizontal when the drum stops "
                f"(an overrun: the lowering must be finished by hand)"
                + (f", decided mostly by `{first}`" if first else "") + ". An automation needs the span angle (or "
                "the drum angle corrected for the real ratio) to end the lowering, not the clock.")
    for case, mc in s["monte_carlo"].items():
        if mc.get("p_slack"):
            sobol = (s["sobol"].get(case) or {}).get("min_tension_N") or {}
            first = max(sobol.items(), key=lambda kv: kv[1]["ST"] or 0.0)[0] if sobol else None
            lines.append(f"- **{case}**: the cable goes slack on {_pct(mc['p_slack'])} of the sampled bridges"
                         + (f"; its minimum tension depends most on `{first}`" if first else "") + ".")
    lines.append("")
    return lines
