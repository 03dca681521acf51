"""summary.json, report.md, the figures and the PLC's table of the closed-loop study (results/closed_loop/)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis import probability, quantiles
from ocp import VERIFY_TOLERANCE
from studies.common import markdown_table, write_json
from studies.reports.closed_loop_case import case_report
from studies.reports.closed_loop_interlock import interlock_lines
from studies.reports.closed_loop_nmpc import nmpc_lines
from studies.reports.text import number
from studies.plotting import figure, save

__all__ = ["render", "report"]

LABELS = {"time_schedule": "(a) time schedule, open loop", "angle_engine": "(b) angle schedule, engine path",
          "angle_hydraulic": "(b) angle schedule, hydraulic + damping", "nmpc_engine": "(c) NMPC, engine path",
          "nmpc_hydraulic": "(c) NMPC, hydraulic drive"}


def render(result, out: Path) -> None:
    """summary.json, angle_schedule.json/.csv, landing.png, worst.png and report.md into `out`."""
    summary = result.summary
    if "case" in summary:  # one case replayed: its record and a short report
        write_json(out / "summary.json", summary)
        (out / "report.md").write_text(case_report(summary, LABELS))
        return
    result.angle_schedule.to_json(out / "angle_schedule.json")
    result.angle_schedule.to_csv(out / "angle_schedule.csv")
    figures = [plot_landing(summary, out), plot_worst(summary, result.tasks, out)]
    write_json(out / "summary.json", summary)
    (out / "report.md").write_text(report(summary, figures))


def _started(records: list[dict]) -> list[dict]:
    """The runs the pre-start interlock let start."""
    return [r for r in records if not r.get("interlock_refused")]


def _figures(records: list[dict]) -> dict:
    records = _started(records)
    n = len(records)
    failed = sum(not r.get("landed") or not r.get("sway_ok", False) for r in records)
    times = [r["lowering_time_s"] for r in records if r.get("lowering_time_s") is not None]
    return {"n": n, "not_landed": probability(failed, n),
            "slack": probability(sum(bool(r.get("slack")) for r in records), n),
            "overload_ok": probability(sum(bool(r.get("overload_ok")) for r in records), n),
            "tension_ok": probability(sum(bool(r.get("tension_ok")) for r in records), n),
            "time_s": quantiles(times) if times else None,
            "errors": sum("error" in r for r in records)}


def _p(prob: dict) -> str:
    return f"{prob['events']} ({100 * prob['p']:.1f} %, 95 % CI {100 * prob['ci_low']:.1f}-{100 * prob['ci_high']:.1f} %)"


def report(summary: dict, figures: list[str]) -> str:
    cases = summary["cases"]
    landing_deg = np.degrees(summary["landing_rad"])
    lines = ["# Closed loop against open loop", "",
             "The automation's table for the PLC: angle_schedule.csv (span angle, drum speed, engine rpm) and "
             "angle_schedule.json (with its start ramp, its read-ahead ratio, the bridge and the limits: "
             "docs/automation.md says how the law uses them).", "",
             f"{summary['bridges']} bridges per case (for the NMPC the first {_nmpc_counts(summary)} of them) drawn "
             f"over the sensitivity study's ranges "
             f"({', '.join(f['name'] for f in summary['factors'])}; seed {summary['seed']}), the same bridges for "
             f"every case, with the instruments' noise (controllers.SENSORS). A bridge lands when the drum stops with "
             f"the span within ±{landing_deg:.1f}° of horizontal and its residual sway within the limit. The "
             f"nominal optimum takes {summary['nominal_optimum_s']:.2f} s. Ran on {summary['runner']} in "
             f"{summary['elapsed_s']:.0f} s.", ""]
    rows = []
    for case, records in cases.items():
        f = _figures(records)
        t = f["time_s"]
        landed = sum(r.get("lowering_time_s") is not None for r in records)
        refused = len(records) - f["n"]
        least = min((r for r in _started(records) if r.get("margin") is not None), key=lambda r: r["margin"], default=None)
        rows.append([LABELS.get(case, case), str(refused), _p(f["not_landed"]), _p(f["slack"]), _p(f["overload_ok"]),
                     _p(f["tension_ok"]), "—" if t is None else
                     f"{t['p50']:.2f} s ({t['min']:.2f}-{t['max']:.2f}; {landed} bridges)",
                     "—" if least is None else f"{least['margin']:+.3f} ({least['binding']})"])
    lines.append(markdown_table(["case", "refused at the start", "not landed (of the started)", "slack (failures)", "overload within its limit",
                                 "tension within its limit", "lowering time of the landed, median (range)",
                                 "least margin (binding)"], rows))
    lines += ["", "Counts with 95 % Wilson intervals. Not landed: the drum did not stop with the span within "
              f"±{landing_deg:.1f}° of horizontal (the automation's requirement, wider than the optimiser's 1 mrad "
              "`end_reached` check) or its residual sway beyond the limit. The lowering time is the drum's stop, over "
              "the bridges that landed. The landing error is the span's centroid line above horizontal when the drum "
              "stops: negative is past horizontal. Refused at the start: the pre-start interlock kept the brake set "
              "(controllers.safety; the open-loop time schedule has none); the other columns count the started "
              "bridges. Least margin: the smallest of the started runs' robustness margins (each requirement's "
              "(allowed − value) / scale, ≥ 0 iff it holds; docs/rare_failures.md) and the requirement it is."]
    if summary.get("sites"):
        lines += ["", f"Sites: {summary['sites']['class']}; each bridge held 30 s in its gusts before it starts "
                      "(robustness.site_class.gusty_start)."]
    lines += ["", "Case descriptions:", ""] + [f"- **{LABELS.get(c, c)}**: {d}" for c, d in summary["descriptions"].items()]
    over = {c: [r for r in records if r.get("tension_ok") is False] for c, records in cases.items()}
    at_start = all(r["start_tension_N"] > summary["limits"]["tension_max_N"] for rs in over.values() for r in rs)
    if any(over.values()) and at_start:
        lines += ["", "Every bridge above the tension limit is above it at the start already (the heaviest spans, "
                  "slopes and tail winds: the start's static tension alone exceeds it, as in the envelope study), "
                  "whatever the drive does."]
    lines += interlock_lines(cases, LABELS)
    lines += ["", "## The worst bridge of each case", "",
              "The bridge with the largest landing error among those the interlock let start; `failed` lists every "
              "check its verification broke "
              "(end_reached: beyond the optimiser's 1 mrad).", ""]
    for case, records in cases.items():
        worst = _worst(records)
        if worst is not None:
            overrides = ", ".join(f"{k} = {v:.4g}" for k, v in worst["overrides"].items())
            end = worst.get("end_error_rad")
            lines.append(f"- **{LABELS.get(case, case)}**: {overrides}: landing error "
                         f"{'—' if end is None else number(1e3 * end, '+.3f') + ' mrad'}; failed: "
                         f"{', '.join(worst.get('failed') or []) or 'nothing'}.")
    lines += nmpc_lines(summary, LABELS)
    if summary.get("faults"):
        lines += fault_lines(summary["faults"], summary["limits"])
    lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in figures]
    return "\n".join(lines) + "\n"


def _nmpc_counts(summary: dict) -> str:
    counts = summary.get("nmpc_bridges") or {}
    return ", ".join(f"{n} ({LABELS.get(c, c)})" for c, n in counts.items() if c in summary["cases"]) or "—"


def _worst(records: list[dict]) -> dict | None:
    """The started run with the largest landing error (a refused start never lowered the span)."""
    scored = [r for r in _started(records) if r.get("end_error_rad") is not None]
    return max(scored, key=lambda r: abs(r["end_error_rad"])) if scored else None


def plot_landing(summary: dict, out: Path) -> str:
    """Each case's landing errors, the ±0.1° band shaded."""
    fig, axes = figure(1, 1, width=8.0, height=4.0)
    ax = axes[0, 0]
    band = 1e3 * summary["landing_rad"]
    ax.axvspan(-band, band, color="0.9", label="±0.1° of horizontal")
    for case, records in summary["cases"].items():
        errors = [1e3 * r["end_error_rad"] for r in _started(records) if r.get("end_error_rad") is not None]
        if errors:
            ax.hist(errors, bins=40, histtype="step", label=LABELS.get(case, case))
    ax.set_xlabel("span above horizontal when the drum stops [mrad]")
    ax.set_ylabel("bridges")
    ax.legend(fontsize=7)
    return save(fig, out / "landing.png")


def plot_worst(summary: dict, tasks: dict, out: Path) -> str:
    """The worst bridge of each case re-simulated: the span above horizontal over the end of the lowering."""
    fig, axes = figure(1, 1, width=8.0, height=4.0)
    ax = axes[0, 0]
    for case, records in summary["cases"].items():
        worst = _worst(records)
        if worst is None:
            continue
        run = tasks[case].simulate(worst)[0]
        tr = run.trajectory
        above = 1e3 * (tr["centroid_angle_rad"] - tr.params.end_centroid_angle_rad)
        keep = above < 60.0
        ax.plot(tr.t_s[keep], above[keep], lw=0.9, label=LABELS.get(case, case))
    ax.axhspan(-1e3 * summary["landing_rad"], 1e3 * summary["landing_rad"], color="0.9")
    ax.axhline(0.0, color="black", lw=0.6)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("span above horizontal [mrad]")
    ax.set_title("the worst bridge of each case")
    ax.legend(fontsize=7)
    return save(fig, out / "worst.png")


def fault_lines(runs: list[dict], limits: dict) -> list[str]:
    """The faults section: per instrument and fault, how soon it was named and whether the stop was safe."""
    lines = ["", "## Instrument faults", "",
             f"{len(runs)} runs with one injected fault (instrument, kind and instant drawn; a load-pin spike of "
             "50 kN, 100 encoder counts lost), split over the automation cases. Safe: never slack, the stop within "
             "the brake limit, and the tension within its limit or no higher than at the start (heavy bridges "
             f"start above it), within the verification's {100 * VERIFY_TOLERANCE:g} %. Named: the safety layer's first log entry is that fault.", ""]
    rows = []
    started = _started(runs)
    for (sensor, kind) in sorted({(r["fault"]["sensor"], r["fault"]["kind"]) for r in started}):
        these = [r for r in started if (r["fault"]["sensor"], r["fault"]["kind"]) == (sensor, kind) and "error" not in r]
        named = [r for r in these if r["log"] and (r["log"][0]["sensor"], r["log"][0]["fault"]) == (sensor, kind)]
        delays = [r["log"][0]["t_s"] - r["fault"]["start_s"] for r in named]
        safe = [r for r in these if not r["slack"] and r["braking_ok"]
                and r["peak_tension_N"] <= max(limits["tension_max_N"], r["start_tension_N"]) * (1 + VERIFY_TOLERANCE)]
        engine = sum(r["case"] == "angle_engine" for r in these)
        rows.append([f"{sensor} {kind}", f"{len(these)} ({engine} / {len(these) - engine})", len(named), "—" if not delays else f"{max(delays):.3f} s",
                     len(safe), sum(bool(r["stopped"]) for r in these)])
    lines.append(markdown_table(["fault", "runs (engine path / hydraulic)", "named", "latest naming after the fault",
                                 "safe", "drum stopped"], rows))
    if len(started) < len(runs):
        lines += ["", f"{len(runs) - len(started)} of the {len(runs)} runs were refused at the start by the interlock "
                      "and are not in the table."]
    lines += ["", "A lost count is named at the drum's next index mark; a fault that comes after the drum's last "
              "index mark before it stops is not named, and needs not be (the landing does not use the count)."]
    return lines
