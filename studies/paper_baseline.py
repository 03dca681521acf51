"""The paper's constant-rpm survey (900-1800 rpm) reproduced, on its own model and on the consistent one.

Writes results/paper_baseline/: summary.json, report.md and the counterparts of the paper's Figs. 3-8.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynamics.model import DEFAULT_VARIANT, PAPER_VARIANT, ModelVariant
from dynamics.parameters import Parameters
from dynamics.simulate import Trajectory
from dynamics.survey import (PAPER_END_TENSION_N, PAPER_FIT, PAPER_RPMS, TENSION_LIMIT_N, ConstantRpmCase,
                             constant_rpm_survey, fit_power_law, paper_fit_time_s)
from studies.common import base_parser, load_parameters, progress, study_main
from studies.reports.paper_baseline import render

VARIANTS: dict[str, tuple[ModelVariant, str]] = {  # name: (model variant, what it is)
    "paper": (PAPER_VARIANT, "eq. (5) as printed, linear (bilateral) cable — the paper's model"),
    "consistent": (ModelVariant("consistent", unilateral=False),
                   "constant pre-stretch from the static start, bilateral cable"),
    "consistent_unilateral": (DEFAULT_VARIANT, "constant pre-stretch, cable that cannot push (slack)"),
}

Survey = tuple[list[ConstantRpmCase], dict[float, Trajectory]]


@dataclass(frozen=True)
class Config:
    """What a run needs: the parameters and the output folder."""

    params: Parameters
    out: Path


@dataclass
class PaperBaselineResult:
    """The study's summary (summary.json) and the surveys behind it, per variant name, for the figures."""

    summary: dict
    surveys: dict[str, Survey]


def parse(argv: list[str] | None = None) -> Config:
    """The command line as a Config; a bad parameter file raises its ParameterError."""
    args = base_parser("paper_baseline", __doc__.splitlines()[0]).parse_args(argv)
    return Config(load_parameters(args.params), args.out)


def run(config: Config) -> PaperBaselineResult:
    """The ten-rpm survey on each variant and the summary of the paper variant against the paper."""
    surveys = {}
    for name, (variant, _) in VARIANTS.items():
        progress(f"survey of {len(PAPER_RPMS)} constant rpms on the {name} variant")
        surveys[name] = constant_rpm_survey(config.params, PAPER_RPMS, variant)
    return PaperBaselineResult(summary(config.params, surveys), surveys)


def summary(params: Parameters, surveys: dict[str, Survey]) -> dict:
    """summary.json: the paper variant's cases and fit (the output contract), checks, every variant."""
    cases, _ = surveys["paper"]
    rpm = np.array([c.rpm for c in cases])
    times = np.array([c.lowering_time_s for c in cases])
    result = {
        "transmission_ratio": params.transmission_ratio,
        "cases": [c.as_dict() for c in cases],
        "fit": fit_power_law(rpm, times),
        "paper": {"fit": PAPER_FIT, "end_tension_N": PAPER_END_TENSION_N, "tension_limit_N": TENSION_LIMIT_N},
        "checks": {
            "max_time_deviation_from_eq18": float(np.max(np.abs(times / paper_fit_time_s(rpm) - 1))),
            "max_end_tension_deviation_from_paper": float(
                max(abs(c.end_tension_N / PAPER_END_TENSION_N - 1) for c in cases)),
            "peak_tension_below_limit": bool(max(c.peak_tension_N for c in cases) < TENSION_LIMIT_N),
        },
        "variants": {},
        "parameters": params.to_dict(),
    }
    for name, (variant, what) in VARIANTS.items():
        v_cases, _ = surveys[name]
        v_times = np.array([c.lowering_time_s for c in v_cases])
        result["variants"][name] = {**variant.as_dict(), "description": what,
                                    "cases": [c.as_dict() for c in v_cases], "fit": fit_power_law(rpm, v_times)}
    return result


def main(argv: list[str] | None = None) -> int:
    """Parse, run, write the results folder; exit code 2 for bad input, 3 for a failed computation."""
    return study_main("paper_baseline", argv, parse, run, render)


if __name__ == "__main__":
    sys.exit(main())
