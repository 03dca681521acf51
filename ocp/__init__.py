"""Minimum-time lowering schedules: Radau collocation with the parameters symbolic, the named constraints,
limits, verification by re-simulation, rpm schedules, sweeps over limits, the envelope-theorem sensitivity.

>>> import ocp
>>> problem = ocp.MinimumTimeLowering(limits=ocp.Limits(engine_rpm_max=2100.0))
>>> solution = problem.solve()                        # doctest: +SKIP
>>> solution.schedule.to_csv("schedule.csv")          # doctest: +SKIP
"""
from .braking_check import braking_check
from .collocation import (CollocationSolution, MinimumTimeProblem, Multipliers, NlpData, PathConstraint,
                          RadauTranscription, envelope_derivative, graded_fractions)
from .constraints import ConstraintReport, NamedConstraint, stop_tension, sway_amplitude
from .evaluation import END_ANGLE_TOLERANCE_RAD, SWAY_WINDOW_S, ScheduleRun, run_schedule
from .feasibility import Diagnosis, InfeasibleLimits, SolveFailed
from .limits import LimitError, Limits
from .lowering import SWITCHABLE, TRANSCRIPTIONS, LoweringSolution, MeshRound, MinimumTimeLowering
from .run_check import VERIFY_TOLERANCE, RunCheck, Verification, run_figures, tension_figures
from .schedule import CSV_HEADER, EngineRpmSchedule, RpmSchedule, ScheduleError
from .sweep import case_record, limit_grid, solve_cases

__all__ = [
    "CSV_HEADER", "CollocationSolution", "ConstraintReport", "Diagnosis", "END_ANGLE_TOLERANCE_RAD",
    "InfeasibleLimits", "LimitError", "Limits", "LoweringSolution", "MeshRound", "MinimumTimeLowering",
    "MinimumTimeProblem", "Multipliers", "NamedConstraint", "NlpData", "PathConstraint", "RadauTranscription", "RunCheck",
    "EngineRpmSchedule", "RpmSchedule", "SWAY_WINDOW_S", "SWITCHABLE", "ScheduleError", "ScheduleRun", "SolveFailed", "TRANSCRIPTIONS",
    "VERIFY_TOLERANCE", "Verification", "braking_check", "case_record", "envelope_derivative", "graded_fractions",
    "limit_grid", "run_figures", "run_schedule", "solve_cases", "stop_tension", "sway_amplitude", "tension_figures",
]
