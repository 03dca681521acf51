"""Benchmark of the closed loop's C runner (controllers.compiled_loop) against the Python runner, on the lowering
bench/run.py's bench_plc runs: the default bridge, the hydraulic drive with its damping gains, noisy instruments
(seed 1), the pre-start window and the whole lowering to the automation's horizon; against one default lowering S
(bench/run.py's simulation case), the target's unit.

    .venv/bin/python bench/closed_loop.py        # prints measure_closed_loop()'s figures as JSON
"""
from __future__ import annotations

import dataclasses
import json
import statistics
import time

import numpy as np

__all__ = ["measure_closed_loop"]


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
    from controllers import (HYDRAULIC, AngleSchedule, AutomationDrive, CompiledLoop, design_schedule,
                             verify_automation)
    from controllers.linearise import Linearizer
    from dynamics.drive import SpeedTable, drum_speed_from_engine_rpm
    from dynamics.model import PAPER_VARIANT
    from dynamics.parameters import DEFAULT
    from dynamics.simulate import Simulator
    from ocp import MinimumTimeLowering

    solution = MinimumTimeLowering(DEFAULT).solve()
    angle = AngleSchedule.from_solution(solution)
    gains, _ = design_schedule(Linearizer(DEFAULT), float(np.max(solution.schedule.drum_speed_rad_s)), HYDRAULIC)
    base = AutomationDrive(Simulator(DEFAULT), angle, HYDRAULIC, gains=gains, seed=1)
    drives = {"c": dataclasses.replace(base, compiled_loop=True),
              "python": dataclasses.replace(base, compiled_loop=False)}
    paper = Simulator(DEFAULT, PAPER_VARIANT)
    table = SpeedTable.constant(drum_speed_from_engine_rpm(1400.0, DEFAULT))
    cases = {"c": lambda: verify_automation(drives["c"]), "python": lambda: verify_automation(drives["python"]),
             "c_loop": lambda: CompiledLoop(base.closed_loop()).run(base.horizon_s),
             "default": lambda: paper.run(table)}
    samples: dict[str, list[float]] = {name: [] for name in cases}
    for case in cases.values():
        case()  # warm-up
    for _ in range(repeats):
        for name, case in cases.items():
            start = time.perf_counter()
            case()
            samples[name].append(time.perf_counter() - start)
    median = {name: statistics.median(values) for name, values in samples.items()}
    c, python = (drives[name].result.run.trajectory for name in ("c", "python"))
    ticks = drives["c"].result.ticks["t_s"].size
    return {"angle_lowering_s": median["c"], "python_reference_s": median["python"],
            "max_state_difference": float(np.max(np.abs(c.states - python.states))) if c.states.shape ==
            python.states.shape else float("inf"),
            "c_loop_run_s": median["c_loop"], "default_lowering_s": median["default"],
            "angle_lowering_over_default": median["c"] / median["default"],
            "statistic": f"median of {repeats} runs each, interleaved, after one warm-up each; a lowering: "
                         f"verify_automation, {ticks} ticks of 5 ms from power-on, {c.t_s[-1]:.1f} s simulated"}


if __name__ == "__main__":
    print(json.dumps(measure_closed_loop(), indent=1))
