"""Damping the start-up oscillation: modal table, gain-scheduled tension feedback and input shaping,
designed on the linear models and checked on the nonlinear one, for the engine path and a hydraulic drive.

Writes results/damping/: summary.json, report.md and figures (studies/reports/damping.py).
Run: .venv/bin/python studies/damping.py [--rpm 900 1400 1800] [--no-robustness] [--params FILE] [--out DIR]
"""
from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import controllers as ctl
import dynamics as dyn
from studies.common import base_parser, load_parameters, progress, study_main
from studies.reports.damping import render

RPMS = (900.0, 1400.0, 1800.0)
DESIGN_RPM = 1400.0  # the modal table, the shaper and the robustness cases use this engine speed
MODAL_POINTS = 14  # span angles of the modal table, from the lowest design angle to the start
PERTURBATIONS = {  # name: factors on parameters (±20 % as the issue asks)
    "k_c +20 %": {"k_c": 1.2}, "k_c −20 %": {"k_c": 0.8},
    "m_b +20 %": {"m_b": 1.2}, "m_b −20 %": {"m_b": 0.8},
    "damping +20 %": {"b_ft": 1.2, "b_fs": 1.2, "b_ro": 1.2, "b_c": 1.2},
    "damping −20 %": {"b_ft": 0.8, "b_fs": 0.8, "b_ro": 0.8, "b_c": 0.8},
}
IDEAL_CONTROLLERS = ("none", "zvd")  # the paper's ideal drive has no actuator to take feedback


@dataclass(frozen=True)
class Config:
    """What to run: the bridge, the engine speeds of the case table, whether to run the ±20 % cases."""

    params: dyn.Parameters
    rpms: tuple[float, ...]
    robustness: bool
    out: Path


@dataclass
class DampingResult:
    """The study's summary (summary.json) and the objects its figures need."""

    summary: dict
    modes: list[ctl.Mode]  # the modal table along the path
    designs: dict[tuple[float, str], ctl.ScheduleDesign]  # by (rpm, actuator)
    trajectories: dict[tuple[float, str, str], dyn.Trajectory]  # by (rpm, actuator, controller)
    design_rpm: float = DESIGN_RPM  # the engine speed of the modal table and the figures


def parse(argv: list[str] | None = None) -> Config:
    """The command line as a Config; bad options end the program with exit code 2, a bad --params file
    raises its ParameterError."""
    parser = base_parser("damping", __doc__.splitlines()[0])
    parser.add_argument("--rpm", type=float, nargs="+", default=list(RPMS),
                        help="engine speeds of the case table (default: 900 1400 1800; allowed (0, 2100])")
    parser.add_argument("--no-robustness", action="store_true", help="skip the ±20 %% parameter cases")
    args = parser.parse_args(argv)
    if any(not 0 < rpm <= ctl.ENGINE_RATED_RPM for rpm in args.rpm):
        parser.error(f"--rpm: engine speeds must be in (0, 2100] rpm, got {args.rpm}")
    if not args.no_robustness and DESIGN_RPM not in args.rpm:
        parser.error("the robustness cases use the 1400-rpm design: include 1400 in --rpm or give --no-robustness")
    return Config(load_parameters(args.params), tuple(args.rpm), not args.no_robustness, args.out)


def run(config: Config) -> DampingResult:
    """Modal table, shaper, designs per rpm and actuator, the case table and the robustness cases."""
    params = config.params
    warnings.filterwarnings("ignore", category=RuntimeWarning, module="control")
    linearizer = ctl.Linearizer(params, dyn.DEFAULT_VARIANT)
    sim = linearizer.simulator
    design_speed = dyn.drum_speed_from_engine_rpm(DESIGN_RPM, params)
    progress("modal table along the path")
    modes = [m for w in ctl.design_path_rad(sim, MODAL_POINTS)
             for m in linearizer.modes(linearizer.at(w, design_speed))]
    start_mode = linearizer.mode_of(linearizer.at(params.omega0_rad, design_speed), "span/cable")
    shaper = ctl.zvd_shaper(start_mode.frequency_hz, start_mode.damping_ratio)

    cases, designs, trajectories = [], {}, {}
    for rpm in config.rpms:
        speed = dyn.drum_speed_from_engine_rpm(rpm, params)
        for actuator_name in ("ideal", *ctl.ACTUATORS):
            actuator = ctl.ACTUATORS.get(actuator_name)
            schedule = None
            if actuator is not None:
                progress(f"{rpm:.0f} rpm: gain schedule for the {actuator_name} drive")
                designs[(rpm, actuator_name)] = ctl.design_schedule(linearizer, speed, actuator)
                schedule = designs[(rpm, actuator_name)].schedule
            for controller in IDEAL_CONTROLLERS if actuator is None else ctl.CONTROLLERS:
                trajectory = sim.run(ctl.drive_for(sim, speed, controller, actuator, schedule, shaper))
                row = {"rpm": rpm, "actuator": actuator_name, "controller": controller, **ctl.case_row(trajectory)}
                cases.append(row)
                trajectories[(rpm, actuator_name, controller)] = trajectory
                progress(f"{rpm:.0f} rpm, {actuator_name}, {controller}: decay {row['decay_time_s']:.2f} s, "
                         f"lowering {row['lowering_time_s']:.2f} s, min T {row['min_tension_N'] / 1e3:.1f} kN")

    robustness = []
    if config.robustness:
        progress("robustness: ±20 % cable stiffness, span mass, damping, controller designed on nominal")
        nominal_schedule = designs[(DESIGN_RPM, ctl.HYDRAULIC.name)].schedule
        robustness = [{"case": name, **ctl.robustness_case(params, factors, design_speed, ctl.HYDRAULIC,
                                                            nominal_schedule)}
                      for name, factors in PERTURBATIONS.items()]
    summary = {
        "cases": cases, "modes": [m.as_dict() for m in modes], "shaper": shaper.as_dict(),
        "designs": [{"rpm": rpm, "actuator": act, **p.as_dict()} for (rpm, act), design in designs.items()
                    for p in design.points],
        "robustness": robustness,
        "actuators": {name: a.as_dict() for name, a in ctl.ACTUATORS.items()},
        "parameters": params.to_dict(),
    }
    return DampingResult(summary, modes, designs, trajectories)


def main(argv: list[str] | None = None) -> int:
    """Parse, run, write the results folder; exit code 2 for bad input, 3 for a failed computation."""
    return study_main("damping", argv, parse, run, render)


if __name__ == "__main__":
    sys.exit(main())
