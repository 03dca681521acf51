"""summary.json, report.md, the worst cases' case files and the figures of the rare-failure study
(results/rare_failures/)."""
from __future__ import annotations

from pathlib import Path

from robustness.replay import write_case
from studies.common import markdown_table, write_json
from studies.reports.rare_failures_figures import controller_label as _label
from studies.reports.rare_failures_figures import plot_margins, plot_search, plot_worst
from studies.reports.text import number

__all__ = ["render", "report"]


def render(result, out: Path) -> None:
    """The case files, the figures, summary.json and report.md into `out`."""
    summary = result.summary
    (out / "cases").mkdir()
    for row in summary["controllers"]:
        task = result.tasks[row["name"]]
        for which, worst in (("worst", row["worst_case"]), ("rare", row["rare_event_worst"])):
            if worst["case_file"] is not None:
                write_case(out / worst["case_file"], row["name"], result.worst_items[row["name"]][which], result.base,
                           task.angle.limits, task.turbulence, task.landing_rad)
    figures = [plot_margins(summary, out), plot_search(summary, out), plot_worst(result, out)]
    write_json(out / "summary.json", summary)
    (out / "report.md").write_text(report(summary, figures))


#: How a requirement's levels ended (`analysis.RareEventResult.stop`), in the report's words.
_STOPS = {"threshold": "reached 0", "floor": "at the floor", "stalled": "stalled", "budget": "budget spent"}


def _num(value: float | None, spec: str) -> str:
    """A number of the summary, "—" where it is None (not finite)."""
    return "—" if value is None else number(value, spec)


def _moves(moves) -> str:
    """A requirement's levels' fractions of new points, first Markov-chain level to last."""
    return " / ".join(f"{m:.2f}" for m in moves) or "—"


def _ci(ci) -> str:
    return f"{_num(ci[0], '.2e')} – {_num(ci[1], '.2e')}"


def report(summary: dict, figures: list[str]) -> str:
    """report.md: the probability table, the worst cases, the validation and the degraded-mode matrix."""
    rows = summary["controllers"]
    lines = ["# Rare failures of the closed loop", "",
             f"Seed {summary['seed']}, {summary['budget']} budgets, {summary['runner']}, {summary['elapsed_s']:.0f} s. "
             "A failure is a run whose robustness margin (the least of its normalised margins: landing, slack, "
             "overload, braking, residual sway, tension, engine; docs/rare_failures.md) is below 0. A start the "
             "interlock refused is a refusal, counted apart, not a failure.", "",
             "## Failure probabilities", "",
             "P(margin < 0) over the random inputs (bridge factors, site, gusts, noise; no fault): a run fails when "
             "any requirement does, so P lies between the largest requirement's probability and their sum. Each "
             "requirement has its own subset simulation (one on the least margin follows the requirement that crowds "
             "nearest 0, such as the tension at the interlock's threshold, and misses the others: "
             "docs/rare_failures.md): a screening of every requirement from one shared plain first level, then the "
             "requirements whose screening did not end at the floor again with more samples a level. Their chains "
             "move by conditional sampling, the gusts and the noise as Gaussian streams, so that a chain moves "
             "through the records by small steps (docs/rare_event_methods.md). The table's P is the sum (a "
             "requirement not reaching 0 counts with its bound); resolved: every requirement either reached 0 or was "
             f"bounded at or below {summary['probability_floor']:g}. The least margin seen is the estimate's worst run (its case "
             "file is cases/<controller>_rare_worst.json).", ""]
    lines.append(markdown_table(
        ["controller", "P(margin < 0)", "largest requirement", "CoV", "95 % interval", "runs", "screening a level",
         "resolved", "refusals", "least margin seen"],
        [[_label(r["name"]), _num(r["probability"], ".2e"), _num(r["probability_low"], ".2e"), _num(r["cov"], ".2f"),
          _ci(r["ci95"]), r["simulations"], r["screen_per_level"], "yes" if r["converged"] else "no",
          r["interlock_refusals"],
          f"{_num(r['rare_event_worst']['margin'], '+.4f')} ({r['rare_event_worst']['binding'] or '—'})"]
         for r in rows]))
    lines += ["", "By requirement (how its levels ended: reached 0; at or below the floor, P(margin < the last level) "
                  "bounds it; stalled, its margins have a floor above 0 that the levels could not pass; budget spent). "
                  "The chains' moves are each level's new points over its samples: near 0 its chains repeat a few "
                  "points, and the c.o.v., estimated from their correlation, rests on those few (docs/rare_failures.md):",
              ""]
    lines.append(markdown_table(
        ["controller", "requirement", "P", "CoV", "95 % interval", "levels ended", "last level", "chains' moves",
         "runs", "refined"],
        [[_label(r["name"]), q["requirement"], _num(q["probability"], ".2e"), _num(q["cov"], ".2f"), _ci(q["ci95"]),
          _STOPS[q["stop"]], _num(q["levels"][-1] if q["levels"] else None, ".4f"), _moves(q.get("moves", [])),
          q["simulations"], "yes" if q["refined"] else "no"] for r in rows for q in r["requirements"]]))
    held = [f"{_label(r['name'])}: {w['requirement']} (least margin over all its runs {_num(w['least_margin'], '.6f')})"
            for r in rows for w in r["watched"]]
    if held:
        lines += ["", "Held by the drive, watched and not estimated (docs/rare_failures.md): " + "; ".join(held) + "."]
    for r in rows:
        worst = r["rare_event_worst"]
        if worst["margin"] is not None and worst["margin"] < 0.0:
            broken = next((q for q in r["requirements"] if q["requirement"] == worst["binding"]), None)
            covered = broken is not None and bool(broken["levels"]) and broken["levels"][-1] > worst["margin"]
            lines += ["", f"**{_label(r['name'])}: the estimate's runs include a failure**, margin "
                          f"{worst['margin']:+.4f} ({worst['binding']}): `{worst['case_file']}` replays it. " + (
                              f"It lies inside the {worst['binding']}'s estimate (its levels ended at "
                              f"{broken['levels'][-1]:.4f}, above it): P ≤ {broken['probability']:.2e}." if covered
                              else f"It lies outside the {worst['binding']}'s levels, which do not cover it: not "
                                   "to be signed.")]
        if not r["consistent_with_monte_carlo"]:
            lines += ["", f"**{_label(r['name'])}: not to be signed.** Its plain Monte Carlo (the worst cases' runs, "
                          f"with a fault) saw {r['monte_carlo_failures']} failures in {r['monte_carlo_started']} "
                          f"started runs, which this estimate makes improbable: a failure region its levels did not "
                          "follow (docs/rare_failures.md, the full run), or failures the faults cause."]
    lines += ["", "## Worst cases", "",
              "The least margin a global search found (differential evolution over the unit hypercube of the inputs, "
              "with one instrument fault) beside the least of a plain Monte Carlo with as many "
              "runs. Each worst case is a case file: `python studies/closed_loop.py --case FILE --out DIR` replays it.",
              ""]
    lines.append(markdown_table(
        ["controller", "least margin", "binding", "found by", "after runs", "search's least", "Monte Carlo's least",
         "case file"],
        [[_label(r["name"]), _num(w["margin"], "+.4f"), w["binding"] or "—", w["found_by"], w["found_after"],
          _num(w["search_margin"], "+.4f"), _num(r["monte_carlo_worst_margin"], "+.4f"), w["case_file"]]
         for r in rows for w in [r["worst_case"]]]))
    v = summary["validation"]
    lines += ["", "## Validation", "",
              f"On {v['case']}: crude Monte Carlo {_num(v['crude_mc_probability'], '.3e')} (95 % {_ci(v['crude_mc_ci95'])}, "
              f"{v['crude_mc_simulations']} runs), subset simulation by requirement between "
              f"{_num(v['rare_event_probability_low'], '.3e')} and {_num(v['rare_event_probability'], '.3e')} "
              f"(95 % {_ci(v['rare_event_ci95'])}, {v['rare_event_simulations']} runs): the intervals "
              f"{'overlap' if v['agree'] else 'do NOT overlap'}.", "",
              "## Degraded modes", "",
              "Every single instrument fault at instants over the lowering on both drives (the angle schedule's, and "
              "the NMPC's where it is studied), and two faults at once. "
              "A single fault must land (within ±0.1°, or the degraded mode's tolerance) within every limit; two "
              "faults must stop safely (never slack, within every limit). A controlled stop before the span has "
              "left its start (a fault there at the release) leaves the bridge where the interlock held it: "
              "counted apart, as the refusals are; \"runs started\" are the others.", ""]
    lines.append(markdown_table(
        ["fault", "controller", "drive", "runs started", "refused", "stopped at the start", "landed", "slack runs",
         "over-limit runs", "mode", "least margin"],
        [[d["fault"], d.get("controller", "—"), d["drive"], d.get("runs", "—"), d.get("refused", "—"),
          d.get("stopped_at_start", "—"),
          "—" if d.get("landed_fraction") is None else f"{100 * d['landed_fraction']:.0f} %",
          d.get("slack_runs", "—"), d.get("over_limit_runs", "—"), d.get("mode", d.get("error", "—")),
          _num(d.get("worst_margin"), "+.3f")]
         for d in summary["degraded"]]))
    lines += ["", "## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in figures]
    return "\n".join(lines) + "\n"
