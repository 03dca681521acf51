"""Benchmark of the closed loop's C runner (controllers.compiled_loop) against the Python runner, on the lowering
bench/run.py's bench_plc runs: the default bridge, the hydraulic drive with its damping gains, noisy instruments
(seed 1), the pre-start window and the whole lowering to the automation's horizon.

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
    differ in who ticks the loop. The runs are interleaved round by round (a slow spell of a shared machine hits
    both), after one warm-up run each (the libraries compiled or loaded).

    Parameters
    ----------
    repeats : int
        Timed runs of each runner.

    Returns
    -------
    dict
        angle_lowering_s (the C runner's median [s]), python_reference_s (the Python runner's median [s]),
        max_state_difference (max |x_C - x_Python| over the trajectory, SI units), statistic (what was timed).
    """
    from controllers import HYDRAULIC, AngleSchedule, AutomationDrive, design_schedule, verify_automation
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
    samples: dict[str, list[float]] = {name: [] for name in drives}
    for drive in drives.values():
        verify_automation(drive)  # warm-up
    for _ in range(repeats):
        for name, drive in drives.items():
            start = time.perf_counter()
            verify_automation(drive)
            samples[name].append(time.perf_counter() - start)
    c, python = (drives[name].result.run.trajectory for name in ("c", "python"))
    ticks = drives["c"].result.ticks["t_s"].size
    return {"angle_lowering_s": statistics.median(samples["c"]),
            "python_reference_s": statistics.median(samples["python"]),
            "max_state_difference": float(np.max(np.abs(c.states - python.states))) if c.states.shape ==
            python.states.shape else float("inf"),
            "statistic": f"median of {repeats} whole automated lowerings each (verify_automation: {ticks} ticks of "
                         f"5 ms from power-on, {c.t_s[-1]:.1f} s simulated), interleaved, after one warm-up each"}


if __name__ == "__main__":
    print(json.dumps(measure_closed_loop(), indent=1))
