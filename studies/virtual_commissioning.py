"""The bridge and the PLC as FMI 2.0 co-simulation FMUs for virtual commissioning (docs/virtual_commissioning.md).

Writes results/fmu/: tmm3m_bridge.fmu; tmm3m_plc.fmu (the minimum-time optimum's angle schedule on the hydraulic
drive with its damping loop, configured for the fitted instruments); summary.json and report.md: FMPy's validation
of both, the paper's 1400-rpm lowering through the bridge FMU against the simulator, and the two FMUs' loop at 5 ms
against the Python closed loop with noise-free instruments. Without a C compiler it stops with exit code 3 and a
message saying so; without fmpy (the test extra) the FMUs are written and the checks are left out.
"""
from __future__ import annotations

import dataclasses
import shutil
import sys
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.actuators import HYDRAULIC
from controllers.angle_schedule import AngleSchedule
from controllers.automation import AutomationDrive
from controllers.damping import design_schedule
from controllers.instruments import SENSORS
from controllers.linearise import Linearizer
from dynamics.drive import SpeedTable, drum_speed_from_engine_rpm
from dynamics.parameters import Parameters
from dynamics.simulate import Simulator
from fmu import DRIVE_KINDS, build_bridge, build_plc
from fmu.bridge import PAPER_ENGINE_RPM, start_values
from fmu.plc import co_simulated_loop
from ocp import MinimumTimeLowering
from studies.common import base_parser, load_parameters, markdown_table, progress, study_main, write_json

TICK_S = 0.005  # the PLC's tick and the loop's communication step (controllers.damped_drive.SAMPLE_TIME_S)


@dataclass(frozen=True)
class Config:
    """What a run needs: the design bridge and the output folder."""

    params: Parameters
    out: Path


@dataclass
class FmuResult:
    """The summary (summary.json) and the folder the FMUs were built in."""

    summary: dict
    built: Path


def parse(argv: list[str] | None = None) -> Config:
    """The command line as a Config; a bad parameter file raises its ParameterError."""
    parser = base_parser("fmu", __doc__.splitlines()[0])
    parser.prog = "studies/virtual_commissioning.py"  # its results are results/fmu/ (`make fmu`), its file this one
    args = parser.parse_args(argv)
    return Config(load_parameters(args.params), args.out)


def _drive(params: Parameters) -> AutomationDrive:
    """The hydraulic drive with its damping loop on the bridge's minimum-time optimum, on its angle schedule."""
    progress("the minimum-time optimum and its damping loop")
    solution = MinimumTimeLowering(params).solve()
    with warnings.catch_warnings():  # python-control's margins warn on the loops' NaN crossings, harmlessly
        warnings.simplefilter("ignore", RuntimeWarning)
        gains, _ = design_schedule(Linearizer(params), float(np.max(solution.schedule.drum_speed_rad_s)), HYDRAULIC)
    return AutomationDrive(Simulator(params), AngleSchedule.from_solution(solution), HYDRAULIC, gains,
                           sensors=dict(SENSORS), sample_time_s=TICK_S)


def _paper_lowering(bridge: Path, params: Parameters) -> dict:
    """The 1400-rpm lowering through the bridge FMU (FMPy) and the simulator."""
    from fmpy import simulate_fmu

    speed = float(drum_speed_from_engine_rpm(PAPER_ENGINE_RPM, params))
    trajectory = Simulator(params).run(SpeedTable.constant(speed))
    values = {**start_values(params), "drum_speed_command_rad_s": speed}
    result = simulate_fmu(str(bridge), stop_time=trajectory.lowering_time_s + 5.0, output_interval=0.01,
                          start_values=values, output=["cable_tension_N", "span_horizontal_time_s"])
    during = result["time"] <= trajectory.lowering_time_s
    return {"lowering_time_s": {"simulator": trajectory.lowering_time_s,
                                "fmu": float(result["span_horizontal_time_s"][-1])},
            "peak_tension_N": {"simulator": float(trajectory.tension_N.max()),
                               "fmu": float(result["cable_tension_N"][during].max())}}


def _loop(bridge: Path, params: Parameters, drive: AutomationDrive, scratch: Path) -> dict:
    """The FMU loop against the Python loop, both with noise-free instruments (a sample every tick)."""
    perfect = {k: dataclasses.replace(s, noise_std=0.0, resolution=0.0, delay_s=0.0, sample_time_s=TICK_S)
               for k, s in SENSORS.items()}
    ideal = dataclasses.replace(drive, sensors=perfect)
    python = ideal.closed_loop().run(ideal.horizon_s).run
    plc = build_plc(ideal, scratch)
    progress("the FMU loop in FMPy")
    run, record = co_simulated_loop(bridge, plc, params, HYDRAULIC, float(python.trajectory.t_s[-1]), TICK_S)
    return {"stop_time_s": {"python": python.stop_time_s, "fmu": run.stop_time_s},
            "landing_error_rad": {"python": python.end_error_rad, "fmu": run.end_error_rad},
            "landed": bool(record["plc.landed"][-1]), "tripped": bool(record["plc.tripped"][-1])}


def run(config: Config) -> FmuResult:
    """Build both FMUs, then check them with FMPy where it is installed (the scratch folder removed on failure)."""
    built = Path(tempfile.mkdtemp(prefix="tmm3m_fmu_"))
    try:
        return _built_and_checked(config, built)
    except BaseException:
        shutil.rmtree(built, ignore_errors=True)
        raise


def _built_and_checked(config: Config, built: Path) -> FmuResult:
    """`run` into its scratch folder."""
    progress("building tmm3m_bridge.fmu")
    bridge = build_bridge(built)
    drive = _drive(config.params)
    progress("building tmm3m_plc.fmu")
    plc = build_plc(drive, built)
    summary = {"fmus": {"tmm3m_bridge.fmu": {"drive_kinds": {str(k): m for k, (_, m) in DRIVE_KINDS.items()}},
                        "tmm3m_plc.fmu": {"drive": HYDRAULIC.name, "damping_loop": True, "tick_s": TICK_S}}}
    try:
        from fmpy.validation import validate_fmu
    except ImportError:
        summary["checks"] = "not run: fmpy is not installed (pip install -e '.[test]')"
        return FmuResult(summary, built)
    summary["validation"] = {path.name: validate_fmu(str(path)) for path in (bridge, plc)}
    progress("the paper's lowering through the bridge FMU")
    summary["paper_lowering"] = _paper_lowering(bridge, config.params)
    summary["closed_loop"] = _loop(bridge, config.params, drive, built / "check")
    return FmuResult(summary, built)


def render(result: FmuResult, out: Path) -> None:
    """Copy the FMUs into out, write summary.json and report.md."""
    for name in ("tmm3m_bridge.fmu", "tmm3m_plc.fmu"):
        shutil.copy(result.built / name, out / name)
    shutil.rmtree(result.built, ignore_errors=True)
    write_json(out / "summary.json", result.summary)
    lines = ["# The FMUs for virtual commissioning", "",
             "tmm3m_bridge.fmu and tmm3m_plc.fmu (FMI 2.0 co-simulation, linux64 binary and C sources); "
             "docs/virtual_commissioning.md lists their variables and how to load them.", ""]
    s = result.summary
    if "validation" not in s:
        lines.append(f"Checks {s['checks']}.")
    else:
        problems = {name: found or "none" for name, found in s["validation"].items()}
        lines += [f"FMPy's validation problems: {problems}.", ""]
        rows = [[f"{what} ({unit})", f"{pair[a]:.9g}", f"{pair[b]:.9g}", f"{abs(pair[b] - pair[a]):.2g}"]
                for section, a, b in (("paper_lowering", "simulator", "fmu"), ("closed_loop", "python", "fmu"))
                for what, pair in s[section].items() if isinstance(pair, dict)
                for unit in [what.rsplit("_", 1)[-1]]]
        lines += [markdown_table(["figure", "reference", "FMU", "difference"], rows), "",
                  "Reference: the simulator for the 1400-rpm lowering, the Python closed loop (noise-free instruments) "
                  "for the loop; the loop landed: " + str(s["closed_loop"]["landed"]) + "."]
    (out / "report.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    """Parse, run, write the results folder; exit code 2 for bad input, 3 for a failed computation."""
    return study_main("fmu", argv, parse, run, render)


if __name__ == "__main__":
    sys.exit(main())
