"""The NMPC's section of the closed-loop report: each bridge against its own optimum, the re-plans, the estimates."""
from __future__ import annotations

import numpy as np

from analysis import quantiles
from controllers.nmpc import NMPC_MAX_ITERATIONS, NMPC_PERIOD_S
from studies.common import markdown_table
from studies.reports.text import number

__all__ = ["OWN_OPTIMUM_MARGIN", "nmpc_lines"]

OWN_OPTIMUM_MARGIN = 0.02  # the issue's bound on the NMPC's lowering time over each bridge's own optimum


def nmpc_lines(summary: dict, labels: dict[str, str]) -> list[str]:
    """The NMPC's section: its lowering time against each bridge's own optimum, its re-plans, its estimates.

    Parameters
    ----------
    summary : dict
        The study's summary (its "cases", "parameters").
    labels : dict of str to str
        The cases' labels.

    Returns
    -------
    list of str
        The section's markdown lines (none without an NMPC case).
    """
    cases = {c: rs for c, rs in summary["cases"].items() if c.startswith("nmpc")}
    if not cases:
        return []
    base = summary["parameters"]
    lines = ["", "## The NMPC against each bridge's own optimum", "",
             "Own optimum: the minimum-time OCP solved on the bridge's true parameters (its site's mean wind, slope "
             "and ground included; on the hydraulic drive, which has no transmission, the design's drum limits), "
             "re-simulated; excess: the NMPC's drum stop over it. Re-plan: the wall time of one "
             f"re-plan (the budget is its {NMPC_PERIOD_S:g} s period; a dropped re-plan neither converged nor stopped "
             f"on a feasible plan in {NMPC_MAX_ITERATIONS} IPOPT iterations ({2 * NMPC_MAX_ITERATIONS} from the design's "
             "plan), or overran its period, or its filter "
             "had diverged). "
             "Estimate: the EKF's factor at its last re-plan against the bridge's own.", ""]
    rows = []
    for case, records in cases.items():
        pairs = [(r["lowering_time_s"], r["own_optimum_s"]) for r in records
                 if r.get("lowering_time_s") is not None and r.get("own_optimum_s")]
        excess = [100.0 * (t / own - 1.0) for t, own in pairs]
        q = quantiles(excess) if excess else None
        beyond = sum(e > 100 * OWN_OPTIMUM_MARGIN for e in excess)
        medians = [r["replan_median_s"] for r in records if r.get("replan_median_s") is not None]
        worst = max((r["replan_max_s"] for r in records if r.get("replan_max_s") is not None), default=None)
        dropped = sum(r.get("replans_dropped", 0) for r in records)
        total = sum(r.get("replans", 0) for r in records)
        errors = {name: [abs(r["factors"][factor] - r["overrides"][name] / base[name]) for r in records
                         if r.get("factors") and name in r["overrides"]]
                  for name, factor in (("k_c", "k_c"), ("transmission_ratio", "transmission_ratio"))
                  if name == "k_c" or case.endswith("engine")}  # no engine, no ratio observed: its prior
        rows.append([labels.get(case, case), f"{len(pairs)} of {len(records)}",
                     "—" if q is None else f"{number(q['p50'], '+.2f')} % ({number(q['min'], '+.2f')} to {number(q['max'], '+.2f')} %)",
                     f"{beyond}", "—" if not medians else f"{1e3 * float(np.median(medians)):.0f} ms / "
                     f"{1e3 * worst:.0f} ms", f"{dropped} of {total}",
                     " ; ".join(f"{n} {100 * float(np.median(e)):.2f} %" for n, e in errors.items() if e)])
    lines.append(markdown_table(["case", "landed with an own optimum", "excess over the own optimum, median (range)",
                                 f"beyond {100 * OWN_OPTIMUM_MARGIN:g} %", "re-plan median / max",
                                 "re-plans dropped", "estimate's error, median"], rows))
    return lines
