"""summary.json and report.md of the sensitivity study (results/sensitivity/), from its result."""
from __future__ import annotations

from pathlib import Path


from robustness.cases import OUTPUT_LABELS, OUTPUTS
from studies.common import markdown_table, write_json
from studies.reports.text import number

from .sensitivity_figures import make_figures
from .sensitivity_format import fmt as _fmt
from .sensitivity_format import pct as _pct
from .sensitivity_format import pm as _pm
from .sensitivity_format import two as _two
from .sensitivity_findings import findings, top_parameters

__all__ = ["PENDING", "render", "report", "top_parameters"]

#: cases a study may leave out, with the reason the report gives when it does
PENDING: dict[str, str] = {
    "min_time_damping_controller": "not run: give --with-controller. The schedule through the hydraulic drive "
                                   "with the damping controller is a 200 Hz sampled feedback simulation, ≈3 s a "
                                   "run: ≈15 min with --quick, ≈2 h at the full sample sizes on two cores",
}

UNITS = {"lowering_time_s": ("s", 1.0), "peak_tension_N": ("kN", 1e-3), "min_tension_N": ("kN", 1e-3),
         "residual_sway_rad": ("mrad", 1e3)}


def report(summary: dict, files: dict[str, str]) -> str:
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
            parts.append(f"locally for {case}: " + ", ".join(f"`{n}` {number(v, '+.3g')}" for n, v in ranked))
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
              f"Envelope theorem (dT*/dp from the multipliers of ocp's optimum: its NLP has the parameters symbolic) against "
              f"central differences of re-solved optima (each warm-started from the nominal optimum and re-simulated), "
              f"on the {len(agreement['comparison'])} largest lowering-time elasticities; required agreement "
              f"{100 * agreement['tolerance']:.0f} %; optimum {agreement['final_time_s']:.9f} s on "
              f"{agreement['mesh_intervals']} intervals.", ""]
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


def render(result, out: Path) -> None:
    """Every file of the study into `out`: the figures, schedule.json, summary.json, report.md."""
    files = make_figures(result.summary, result.mc_values, out)
    result.schedule.to_json(out / "schedule.json")
    write_json(out / "summary.json", result.summary)
    (out / "report.md").write_text(report(result.summary, files))
