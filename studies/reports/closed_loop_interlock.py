"""The closed-loop report's section on the pre-start interlock: the starts each case's interlock refused."""
from __future__ import annotations

from studies.common import markdown_table

__all__ = ["interlock_lines"]


def interlock_lines(cases: dict, labels: dict) -> list[str]:
    """The interlock section: how many starts each case's interlock refused, by the first rule that refused."""
    refused = {c: [r for r in records if r.get("interlock_refused")] for c, records in cases.items()}
    if not any(refused.values()):
        return []
    lines = ["", "## The pre-start interlock", "",
             "Before the brake releases the interlock reads the load pin, the anemometer and the chassis "
             "inclinometer at rest for 10 s and refuses a start whose tension is over the limit less its "
             "uncertainty, or whose mean wind or slope is outside the automation's operating range less theirs (the "
             "site class, its head wind limited to robustness.closed_loop.AUTOMATION_HEAD_WIND_MAX_M_S; "
             "docs/automation.md).",
             ""]
    rows = []
    for case, these in refused.items():
        reasons: dict[str, int] = {}
        for r in these:
            first = r["interlock_reason"].removeprefix("start refused: ").split(" (")[0].split(",")[0]
            reasons[first] = reasons.get(first, 0) + 1
        rows.append([labels.get(case, case), len(these),
                     ", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) or "—"])
    return lines + [markdown_table(["case", "refused", "first rule (count)"], rows)]
