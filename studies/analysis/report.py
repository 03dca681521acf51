"""Figures and the markdown report of the sensitivity study, from its summary dict (results/sensitivity/)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from studies.common import markdown_table
from studies.plotting import figure, save

from .cases import OUTPUT_LABELS, OUTPUTS
from .local import top

UNITS = {"lowering_time_s": ("s", 1.0), "peak_tension_N": ("kN", 1e-3), "min_tension_N": ("kN", 1e-3),
         "residual_sway_rad": ("mrad", 1e3)}


def finite(value):
    """JSON-safe: non-finite floats become None, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    if isinstance(value, np.generic):
        return finite(value.item())
    return value


def _fmt(value, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(value)
    return f"{value:.{digits}g}"


def _pm(value: float | None, conf: float | None) -> str:
    if value is None:
        return "–"
    return f"{value + 0.0:.3f} ± " + ("–" if conf is None else f"{conf:.3f}")


def _two(value: float | None) -> str:
    return "–" if value is None else f"{value + 0.0:.2f}".replace("-0.00", "0.00")


def _pct(p: float | None) -> str:
    return "–" if p is None else f"{100 * p:.1f} %"


# --- figures ---------------------------------------------------------------------------------------------

def tornado(local: dict, output: str, path: Path, n: int = 12) -> str:
    """Horizontal bars of the largest elasticities of one output, one bar per local case."""
    cases = list(local)
    score: dict[str, float] = {}
    for case in cases:
        for name, value in local[case][output].items():
            if value is not None:
                score[name] = max(score.get(name, 0.0), abs(value))
    names = [k for k, _ in sorted(score.items(), key=lambda kv: -kv[1])[:n]][::-1]
    fig, axes = figure(1, 1, width=7.0, height=0.35 * max(len(names), 4) + 1.2)
    ax = axes[0, 0]
    height = 0.8 / max(len(cases), 1)
    for j, case in enumerate(cases):
        values = [local[case][output].get(name) or 0.0 for name in names]
        ax.barh(np.arange(len(names)) + (j - (len(cases) - 1) / 2) * height, values, height=height, label=case)
    ax.set_yticks(np.arange(len(names)), names)
    ax.axvline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel("elasticity (∂y/∂p)·p/y")
    ax.set_title(f"local sensitivity of {OUTPUT_LABELS[output]}")
    ax.legend(loc="lower right")
    return save(fig, path)


def sobol_bars(sobol: dict, case: str, path: Path) -> str:
    """S1 and ST with their confidence half-widths, one panel per output."""
    fig, axes = figure(2, 2, width=9.0, height=2.8)
    for ax, output in zip(axes.ravel(), OUTPUTS):
        indices = sobol.get(output)
        ax.set_title(OUTPUT_LABELS[output], fontsize=9)
        if not indices:
            ax.text(0.5, 0.5, "not computed", ha="center", va="center", transform=ax.transAxes)
            continue
        names = list(indices)
        x = np.arange(len(names))
        s1, st = ([indices[n][key] or 0.0 for n in names] for key in ("S1", "ST"))
        s1_conf, st_conf = ([indices[n][key] or 0.0 for n in names] for key in ("S1_conf", "ST_conf"))
        ax.bar(x - 0.2, s1, 0.4, yerr=s1_conf, capsize=2, label="S1 (first order)")
        ax.bar(x + 0.2, st, 0.4, yerr=st_conf, capsize=2, label="ST (total)")
        ax.set_xticks(x, names, rotation=30, ha="right", fontsize=7)
        ax.set_ylim(min(-0.1, min(s1) - 0.1), max(1.1, max(st + s1) + 0.1))
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"Sobol indices, {case} (95 % confidence intervals)", fontsize=10)
    return save(fig, path)


def histograms(values: dict[str, list[float]], not_reached: int, tension_max_N: float, overrun_s: float, case: str,
               path: Path) -> str:
    """Monte Carlo histograms of peak tension and lowering time, with the limit and the overrun threshold."""
    fig, axes = figure(1, 2, width=9.0, height=3.2)
    ax = axes[0, 0]
    ax.hist(np.asarray(values["peak_tension_N"]) / 1e3, bins=30, color="tab:blue", alpha=0.8)
    ax.axvline(tension_max_N / 1e3, color="crimson", linestyle="--", label=f"limit {tension_max_N / 1e3:.0f} kN")
    ax.set_xlabel("peak tension [kN]"); ax.set_ylabel("samples"); ax.legend()
    ax = axes[0, 1]
    times = [t for t in values["lowering_time_s"] if t is not None]
    if times:
        ax.hist(times, bins=30, color="tab:green", alpha=0.8)
    ax.axvline(overrun_s, color="crimson", linestyle="--", label=f"overrun threshold {overrun_s:.1f} s")
    title = f"{not_reached} samples never horizontal (overrun)" if not_reached else "every sample reached horizontal"
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("lowering time [s]"); ax.legend()
    fig.suptitle(f"Monte Carlo, {case}", fontsize=10)
    return save(fig, path)


def make_figures(summary: dict, mc_values: dict[str, dict[str, list]], out: Path) -> dict[str, str]:
    """Every figure of the report; name -> file."""
    files = {}
    for output in OUTPUTS:
        files[f"tornado_{output}"] = tornado(summary["local"], output, out / f"tornado_{output}.png")
    for case, sobol in summary["sobol"].items():
        files[f"sobol_{case}"] = sobol_bars(sobol, case, out / f"sobol_{case}.png")
    for case, mc in summary["monte_carlo"].items():
        values = mc_values[case]
        files[f"histograms_{case}"] = histograms(values, mc["p_end_not_reached_events"], mc["tension_max_N"],
                                                 mc["overrun_threshold_s"], case, out / f"histograms_{case}.png")
    return files


# --- the report ------------------------------------------------------------------------------------------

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


def render(summary: dict, files: dict[str, str]) -> str:
    """report.md."""
    s = summary
    lines = ["# Sensitivity and robustness of the span lowering", ""]
    lines += [f"Model: consistent, unilateral cable (the model ocp/ optimises). Seed {s['seed']} (all sampling). "
              f"{'**Quick run** (small samples, wide intervals: a first look). ' if s['quick'] else ''}"
              f"Sweeps on {s['runner']}; {s['total_runs']} runs in {s['elapsed_s']:.0f} s. "
              "Methods, ranges and their sources: docs/sensitivity.md.", ""]
    lines += ["## Cases", ""]
    rows = [[name, c["description"], _fmt(c["nominal"]["lowering_time_s"], 5),
             f"{_fmt(c['nominal']['peak_tension_N'] / 1e3, 5)} at {c['nominal']['peak_tension_time_s']:.2f} s",
             f"{_fmt(c['nominal']['min_tension_N'] / 1e3, 4)} at {c['nominal']['min_tension_time_s']:.2f} s",
             _fmt(c["nominal"]["residual_sway_rad"] * 1e3, 3)] for name, c in s["cases"].items()]
    rows += [[name, f"**{reason}**", "", "", "", ""] for name, reason in s["pending_cases"].items()]
    lines += [markdown_table(["case", "drive", "lowering time [s]", "peak tension [kN]", "min tension [kN]",
                              "residual sway [mrad]"], rows), ""]
    lines += [f"Overrun: lowering time above {s['overrun_factor']} × the case's nominal time, or the span never "
              f"horizontal (within {s['tail_s']:.0f} s past a schedule's end). Tension limit "
              f"{s['tension_max_N'] / 1e3:.0f} kN (ocp/ `Limits`). Slack: linear cable tension < 0 anywhere.", ""]

    lines += findings(s)
    lines += ["## What matters most", ""]
    for output, entry in s["top_parameters"].items():
        parts = []
        for case, ranked in entry["local"].items():
            parts.append(f"locally for {case}: " + ", ".join(f"`{n}` {v:+.3g}" for n, v in ranked))
        for case, ranked in entry["sobol"].items():
            parts.append(f"over the ranges for {case}: " + ", ".join(
                f"`{n}` ST {_two(st)} (S1 {_two(s1)})" for n, st, s1 in ranked))
        lines.append(f"- **{OUTPUT_LABELS[output]}**: " + "; ".join(parts) + ".")
    lines += ["", "Local figures are elasticities: a 1 % change of the parameter changes the output by that many "
              "per cent. ST is the share of the output's variance over the ranges that involves the factor "
              "(S1: the share it explains alone).", ""]

    lines += ["## Local sensitivities", ""]
    lines += [f"Parameters: every `Parameters` field except {', '.join(f'`{k}` ({v})' for k, v in s['excluded_parameters'].items())}. "
              f"`end_centroid_angle_rad` is zero nominally, so it is normalised by {s['local_normalisation']['end_centroid_angle_rad']} "
              "instead of by its value. `l3` and `gamma3` are not used by the model (assumptions.md): their zeros "
              "are a check.", ""]
    for case, method in s["local_methods"].items():
        lines.append(f"- {case}: {method}.")
    sway_limit = s["limits"]["residual_sway_max_rad"]
    for case, nominal in s["local_nominal"].items():
        if nominal.get("residual_sway_rad") is not None and nominal["residual_sway_rad"] < 0.05 * sway_limit:
            lines.append(f"- {case}: its residual sway is {nominal['residual_sway_rad'] * 1e3:.3g} mrad, "
                         f"{100 * nominal['residual_sway_rad'] / sway_limit:.1f} % of the {sway_limit * 1e3:g} mrad "
                         "limit: a numerical residue, whose large elasticities are nothing to act on.")
    lines.append("")
    names = s["local_parameters"]
    header = ["parameter"] + [f"{case}: {OUTPUT_LABELS[o]}" for case in s["local"] for o in OUTPUTS]
    table = [[f"`{n}`"] + [_fmt(s["local"][case][o].get(n)) for case in s["local"] for o in OUTPUTS] for n in names]
    lines += [markdown_table(header, table), ""]
    for output in OUTPUTS:
        lines.append(f"![tornado {output}]({files[f'tornado_{output}']})")
    lines.append("")
    agreement = s["local_agreement"]
    lines += ["### The optimum, two ways", "",
              f"Envelope theorem (one solve of the parametric NLP, dT*/dp = ∂L/∂p from IPOPT's multipliers) against "
              f"central differences of re-solved optima (each warm-started from the nominal optimum and re-simulated), "
              f"on the {len(agreement['comparison'])} largest lowering-time elasticities; required agreement "
              f"{100 * agreement['tolerance']:.0f} %. The parametric copy of the NLP reproduces ocp/'s optimum: "
              f"{agreement['parametric_final_time_s']:.9f} s against {agreement['ocp_final_time_s']:.9f} s.", ""]
    lines += [markdown_table(["parameter", "envelope theorem", "re-solves", "relative difference", "within 5 %"],
                             [[f"`{c['parameter']}`", _fmt(c["envelope"], 6), _fmt(c["resolve"], 6),
                               _fmt(c["relative_difference"], 2), _fmt(c["agree"])] for c in agreement["comparison"]]),
              ""]
    check = s["local_step_check"]
    lines += [f"Step-size check on `{check['parameter']}` (baseline): "
              + "; ".join(f"step {step}: " + ", ".join(f"{OUTPUT_LABELS[o]} {_fmt(v, 5)}" for o, v in values.items())
                          for step, values in check["by_step"].items()) + ".", ""]

    lines += ["## Global sensitivity (Sobol, Morris)", ""]
    lines += [markdown_table(["factor", "parameters", "range", "why"],
                             [[f"`{r['name']}`", ", ".join(f"`{f}`" for f in r["fields"]), r["range"], r["justification"]]
                              for r in s["ranges"]]), ""]
    lines += [f"Sobol: Saltelli sampling on a scrambled Sobol sequence, base sample {s['settings']['sobol_base_samples']} "
              f"(N·(D + 2) = {s['settings']['sobol_runs']} runs per case), first-order and total indices with "
              f"95 % bootstrap intervals. Morris: {s['settings']['morris_trajectories']} trajectories on 4 levels. "
              "A lowering that never ends enters the lowering-time indices at the simulated horizon (censored; "
              "counted below).", ""]
    for case, sobol in s["sobol"].items():
        lines += [f"### {case}", ""]
        rows = []
        for output in OUTPUTS:
            indices = sobol.get(output)
            if not indices:
                rows.append([OUTPUT_LABELS[output], f"not computed: {s['sobol_notes'][case].get(output, '')}"] + [""] * 2)
                continue
            for name, v in indices.items():
                morris = (s["morris"][case].get(output) or {}).get(name, {})
                scale = UNITS[output][1]
                rows.append([OUTPUT_LABELS[output], f"`{name}`", _pm(v["S1"], v["S1_conf"]), _pm(v["ST"], v["ST_conf"]),
                             _fmt(morris.get("mu_star", float("nan")) * scale if morris else None)])
        lines += [markdown_table(["output", "factor", "S1", "ST", "Morris μ* (s, kN, mrad)"],
                                 [r + [""] * (5 - len(r)) for r in rows]), ""]
        censored = s["sobol_censored"].get(case, {})
        if censored.get("lowering_time_s"):
            lines.append(f"{censored['lowering_time_s']} of {s['settings']['sobol_runs']} Sobol runs never reached "
                         "horizontal (lowering time censored at the horizon).")
        lines += [f"![sobol {case}]({files[f'sobol_{case}']})", ""]

    lines += ["## Monte Carlo robustness", ""]
    rows = []
    for case, mc in s["monte_carlo"].items():
        def cell(key):
            lo, hi = mc[f"{key}_ci"]
            return f"{_pct(mc[key])} [{_pct(lo)}, {_pct(hi)}]"
        rows.append([case, mc["samples"], mc["failed"], cell("p_tension_exceeded"), cell("p_slack"), cell("p_overrun"),
                     cell("p_end_not_reached"), _fmt(mc["peak_tension_N"].get("p95", 0) / 1e3, 4)])
    lines += [markdown_table(["case", "samples", "failed", "P(tension > limit)", "P(slack)", "P(overrun)",
                              "P(never horizontal)", "peak tension p95 [kN]"], rows), ""]
    lines += [f"Independent uniform samples over the ranges above (seed {s['seed']}), probabilities with 95 % Wilson "
              "score intervals.", ""]
    for case in s["monte_carlo"]:
        lines.append(f"![histograms {case}]({files[f'histograms_{case}']})")
    lines.append("")

    lines += ["## Failures", ""]
    if s["failures"]:
        lines += [markdown_table(["sweep", "index", "parameters", "error"],
                                 [[f["sweep"], f["index"], ", ".join(f"{k}={v:.6g}" for k, v in f["inputs"].get("overrides", {}).items()),
                                   f["error"]] for f in s["failures"]]), ""]
    else:
        lines += ["None: every run completed.", ""]
    lines += ["## Sweeps", "", markdown_table(["sweep", "runs", "read back from checkpoint", "wall time [s]", "runs/s"],
                                             [[k, v["runs"], v["resumed"], f"{v['elapsed_s']:.1f}", f"{v['runs_per_s']:.1f}"]
                                              for k, v in s["timing"].items()]), ""]
    return "\n".join(lines) + "\n"
