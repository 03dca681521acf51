"""Benchmark of the closed loop's C runner (controllers.compiled_loop) against the Python runner, on the lowering
bench/run.py's bench_plc runs: the default bridge, the hydraulic drive with its damping gains, noisy instruments
(seed 1), the pre-start window and the whole lowering to the automation's horizon; and on bench/run.py's bench_nmpc
lowering (the NMPC on the odd bridge, the engine path); against one default lowering S (bench/run.py's simulation
case), the target's unit.

    .venv/bin/python bench/closed_loop.py        # prints measure_closed_loop()'s figures as JSON
    .venv/bin/python bench/closed_loop.py nmpc   # prints measure_nmpc_lowering()'s
"""
from __future__ import annotations

import dataclasses
import json
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

__all__ = ["default_lowering", "measure_closed_loop", "measure_nmpc_lowering"]


def default_lowering() -> Callable[[], object]:
    """One default lowering S: bench/run.py's simulation case (the paper's model at a constant 1400 rpm)."""
    from dynamics.drive import SpeedTable, drum_speed_from_engine_rpm
    from dynamics.model import PAPER_VARIANT
    from dynamics.parameters import DEFAULT
    from dynamics.simulate import Simulator

    paper = Simulator(DEFAULT, PAPER_VARIANT)
    table = SpeedTable.constant(drum_speed_from_engine_rpm(1400.0, DEFAULT))
    return lambda: paper.run(table)


def _interleaved(cases: dict[str, Callable[[], object]], repeats: int) -> dict[str, list[float]]:
    """Each case's wall times [s], round by round (a slow spell of a shared machine hits them alike), after one
    warm-up each."""
    samples: dict[str, list[float]] = {name: [] for name in cases}
    for case in cases.values():
        case()  # warm-up
    for _ in range(repeats):
        for name, case in cases.items():
            start = time.perf_counter()
            case()
            samples[name].append(time.perf_counter() - start)
    return samples


def _max_difference(a, b) -> float:
    """max |a - b| over two runs' states (inf if their grids differ)."""
    return float(np.max(np.abs(a.states - b.states))) if a.states.shape == b.states.shape else float("inf")


def measure_closed_loop(repeats: int = 5) -> dict:
    """Median wall time of a whole automated lowering on the C runner and on the Python runner, and how far apart
    their states are.

    Both run the same generated functions (the law, the safety layer, the signals, the model) and DOP853; they
    differ in who ticks the loop. A lowering is `verify_automation` (the loop's run and the check of every limit,
    as bench/run.py's bench_plc times it); the loop's run alone and one default lowering S (bench/run.py's
    simulation case, the target's unit: the C lowering ≤ 10 S) are timed in the same rounds. The cases are
    interleaved round by round (a slow spell of a shared machine hits them alike), after one warm-up each.

    Parameters
    ----------
    repeats : int
        Timed runs of each case.

    Returns
    -------
    dict
        angle_lowering_s (the C runner's median [s]), python_reference_s (the Python runner's median [s]),
        max_state_difference (max |x_C - x_Python| over the trajectory, SI units), c_loop_run_s (the C runner's
        loop run alone, without the limits' check [s]), default_lowering_s (S [s]), angle_lowering_over_default
        (angle_lowering_s / S), statistic (what was timed).
    """
    from controllers import (
        HYDRAULIC,
        AngleSchedule,
        AutomationDrive,
        CompiledLoop,
        design_schedule,
        verify_automation,
    )
    from controllers.linearise import Linearizer
    from dynamics.parameters import DEFAULT
    from dynamics.simulate import Simulator
    from ocp import MinimumTimeLowering

    solution = MinimumTimeLowering(DEFAULT).solve()
    angle = AngleSchedule.from_solution(solution)
    gains, _ = design_schedule(Linearizer(DEFAULT), float(np.max(solution.schedule.drum_speed_rad_s)), HYDRAULIC)
    base = AutomationDrive(Simulator(DEFAULT), angle, HYDRAULIC, gains=gains, seed=1)
    drives = {"c": dataclasses.replace(base, compiled_loop=True),
              "python": dataclasses.replace(base, compiled_loop=False)}
    cases = {"c": lambda: verify_automation(drives["c"]), "python": lambda: verify_automation(drives["python"]),
             "c_loop": lambda: CompiledLoop(base.closed_loop()).run(base.horizon_s), "default": default_lowering()}
    median = {name: statistics.median(values) for name, values in _interleaved(cases, repeats).items()}
    c, python = (drives[name].result.run.trajectory for name in ("c", "python"))
    ticks = drives["c"].result.ticks["t_s"].size
    return {"angle_lowering_s": median["c"], "python_reference_s": median["python"],
            "max_state_difference": _max_difference(c, python), "c_loop_run_s": median["c_loop"], "default_lowering_s": median["default"],
            "angle_lowering_over_default": median["c"] / median["default"],
            "statistic": f"median of {repeats} runs each, interleaved, after one warm-up each; a lowering: "
                         f"verify_automation, {ticks} ticks of 5 ms from power-on, {c.t_s[-1]:.1f} s simulated"}


def measure_nmpc_lowering(repeats: int = 3) -> dict:
    """Median wall time of a whole NMPC lowering on the C loop and on the Python runner, how far apart their states
    are, and how much of the C loop's run is its re-plans.

    The case is bench/run.py's bench_nmpc: the odd bridge (ratio −1 %, k_c −30 %), the engine path, noisy
    instruments (seed 1), the EKF in the loop, a re-plan a second; a lowering is `verify_automation` (the loop's
    run and the check of every limit). The re-plans are bounded by their iterations (`replan_budget="iterations"`):
    on the wall-time budget a re-plan dropped in one run and not in the other would part the runs by more than the
    runners do. The re-plans' time is every `NmpcController.replan` call of the C loop's runs (the prediction, the
    NLP's numbers and IPOPT); one default lowering S is timed in the same rounds. The cases are interleaved round
    by round after one warm-up each.

    Parameters
    ----------
    repeats : int
        Timed runs of each case.

    Returns
    -------
    dict
        nmpc_lowering_s (the C loop's median [s]), nmpc_python_reference_s (the Python runner's median [s]),
        nmpc_max_state_difference (max |x_C - x_Python| over the trajectory, SI units), replan_total_s (the median
        over the C loop's runs of their re-plans' total [s]), replans (in a run), default_lowering_s (S [s]),
        nmpc_lowering_over_default (nmpc_lowering_s / S), nmpc_outside_replans_over_default ((nmpc_lowering_s -
        replan_total_s) / S), statistic (what was timed).
    """
    from controllers import ENGINE, verify_automation
    from controllers.nmpc import NmpcDrive
    from dynamics.parameters import DEFAULT
    from dynamics.simulate import Simulator
    from ocp import MinimumTimeLowering

    design = MinimumTimeLowering(DEFAULT).solve()
    odd = DEFAULT.replace(transmission_ratio=0.99 * DEFAULT.transmission_ratio, k_c=0.7 * DEFAULT.k_c)
    drives = {choice: NmpcDrive(Simulator(odd), design, ENGINE, seed=1, replan_budget="iterations",
                                compiled_loop=choice == "c") for choice in ("c", "python")}
    replans_s, totals_s = _time_replans(drives["c"].controller), []

    def c_lowering() -> None:
        replans_s.clear()
        verify_automation(drives["c"])
        totals_s.append(sum(replans_s))

    cases = {"c": c_lowering, "python": lambda: verify_automation(drives["python"]), "default": default_lowering()}
    median = {name: statistics.median(values) for name, values in _interleaved(cases, repeats).items()}
    c, python = (drives[name].result.run.trajectory for name in ("c", "python"))
    replan_s = statistics.median(totals_s[1:])  # the warm-up's aside
    return {"nmpc_lowering_s": median["c"], "nmpc_python_reference_s": median["python"],
            "nmpc_max_state_difference": _max_difference(c, python), "replan_total_s": replan_s,
            "replans": len(drives["c"].replans), "default_lowering_s": median["default"],
            "nmpc_lowering_over_default": median["c"] / median["default"],
            "nmpc_outside_replans_over_default": (median["c"] - replan_s) / median["default"],
            "statistic": f"median of {repeats} runs each, interleaved, after one warm-up each; a lowering: "
                         f"verify_automation, {drives['c'].result.ticks['t_s'].size} ticks of 5 ms from power-on, "
                         f"{c.t_s[-1]:.1f} s simulated, {len(drives['c'].replans)} re-plans"}


def _time_replans(controller) -> list[float]:
    """Time every re-plan of a controller from now on: the list its calls' wall times [s] are appended to."""
    times: list[float] = []
    replan = controller.replan

    def timed(t_s, estimator):
        start = time.perf_counter()
        replan(t_s, estimator)
        times.append(time.perf_counter() - start)

    controller.replan = timed
    return times


if __name__ == "__main__":
    measure = measure_nmpc_lowering if sys.argv[1:] == ["nmpc"] else measure_closed_loop
    print(json.dumps(measure(), indent=1))
