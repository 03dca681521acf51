"""Why a lowering problem has no solution: checks before solving, and a diagnosis when IPOPT fails."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dynamics.errors import ComputationError, InputError

if TYPE_CHECKING:
    from .collocation import CollocationSolution
    from .lowering import MinimumTimeLowering


@dataclass(frozen=True)
class Diagnosis:
    """One constraint that cannot be met: where, by how much, and what to relax.

    Parameters
    ----------
    constraint : str
        The constraint's name.
    reason : str
        Where and why it cannot be met.
    shortfall : float
        By how much, in unit.
    unit : str
        The shortfall's unit.
    relax : str
        What the user can relax.
    """

    constraint: str
    reason: str
    shortfall: float
    unit: str
    relax: str

    def __str__(self) -> str:
        return f"{self.constraint}: {self.reason} (short by {self.shortfall:.4g} {self.unit}); relax: {self.relax}"


class InfeasibleLimits(InputError):
    """No schedule can meet these limits; `issues` says which and why.

    Parameters
    ----------
    issues : list of Diagnosis
        The limits that cannot be met, and what to relax.
    """

    def __init__(self, issues: list[Diagnosis]) -> None:
        self.issues = issues
        super().__init__("infeasible limits:\n" + "\n".join(f"  - {issue}" for issue in issues))


class SolveFailed(ComputationError):
    """IPOPT did not converge; `issues` names the constraints violated or active at its last iterate.

    Parameters
    ----------
    issues : list of Diagnosis
        The constraints violated or active at IPOPT's last iterate, worst first.
    status : str
        IPOPT's return status.
    """

    def __init__(self, issues: list[Diagnosis], status: str) -> None:
        self.issues, self.status = issues, status
        super().__init__(f"IPOPT failed ({status}):\n" + "\n".join(f"  - {issue}" for issue in issues))


def precheck(problem: "MinimumTimeLowering") -> list[Diagnosis]:
    """Limits violated by the fixed start or end states, which no schedule can change."""
    model, p = problem.model, problem.p_vec
    static = {label: float(model.output_expressions(x, 0.0, p)["static_tension_N"])
              for label, x in (("start", problem.x0), ("end", problem.x_end))}
    limits, issues = problem.limits, []
    if "tension" in problem.constraints:
        if static["start"] > limits.tension_max_N:
            issues.append(Diagnosis("tension", f"the static tension at the start is {static['start'] / 1e3:.1f} kN, "
                                    f"above tension_max_N = {limits.tension_max_N / 1e3:.1f} kN: infeasible from t = 0",
                                    static["start"] - limits.tension_max_N, "N",
                                    f"raise tension_max_N above {static['start']:.0f} N"))
    if "slack" in problem.constraints:
        low = min(static.values())
        where = min(static, key=static.get)
        if not low > 0:  # the wind or the slope holds the span up: the cable would have to push
            issues.append(Diagnosis("slack", f"at rest at the {where} the cable would have to push "
                                    f"({low / 1e3:.1f} kN): the wind or the slope holds the span up",
                                    limits.slack_threshold_N - low, "N",
                                    "no limit: this site (wind, slope) is outside what a cable can lower"))
        elif limits.slack_threshold_N >= low:
            issues.append(Diagnosis("slack", f"at rest at the {where} the tension is {low / 1e3:.1f} kN, not above "
                                    f"slack_threshold_N = {limits.slack_threshold_N / 1e3:.1f} kN",
                                    limits.slack_threshold_N - low, "N",
                                    f"lower slack_threshold_N below {low:.0f} N"))
    if "slack" in problem.constraints and "tension" in problem.constraints \
            and limits.slack_threshold_N >= limits.tension_max_N:
        issues.append(Diagnosis("slack", "slack_threshold_N is not below tension_max_N",
                                limits.slack_threshold_N - limits.tension_max_N, "N",
                                "lower slack_threshold_N or raise tension_max_N"))
    return issues


def diagnose_failure(problem: "MinimumTimeLowering", solution: "CollocationSolution") -> list[Diagnosis]:
    """The constraints IPOPT's last iterate violates (or sits on), worst first, with what to relax."""
    relax = {"tension": "raise tension_max_N", "slack": "lower slack_threshold_N",
             "overload": "raise overload_max_N or lower engine_rpm_rate_max",
             "braking": "raise brake_factor"}
    issues = []
    for name, c in problem.constraints.items():
        values = solution.path_values.get(name)
        if values is None:
            continue
        margin = float(np.min(c.margins(values)))
        if margin < 1e-3 * c.scale:
            state = "violated" if margin < -1e-6 * c.scale else "active"
            issues.append(Diagnosis(name, f"{state} at IPOPT's last iterate (worst margin {margin:.4g} {c.unit})",
                                    max(-margin, 0.0), c.unit, relax[name]))
    issues.sort(key=lambda d: -d.shortfall)
    if not issues:
        issues.append(Diagnosis("dynamics/terminal", f"IPOPT status {solution.status}; no path constraint is "
                                "active, so the terminal rest or the mesh is the obstacle",
                                solution.constraint_violation, "(scaled)",
                                "raise residual_sway_max_rad, or try more intervals"))
    return issues
