"""Control of the span lowering, in two parts.

The linear design: linear models along the path, the drives (actuators), a gain-scheduled tension-feedback
law, input shaping, and the nonlinear check of each on dynamics' simulator (`DampedDrive`).

The automation, as a closed loop of parts (`ClosedLoop`): instruments (`Sensor`, `Instrument`), an estimator
(the extended Kalman filter), a controller (the angle-schedule law of the PLC, or the shrinking-horizon NMPC),
the safety layer defined once (pre-start interlock, fault checks, degraded modes on one lost instrument,
controlled stop, landing latch) and the drive.

>>> import controllers as ctl
>>> import dynamics as dyn
>>> linearizer = ctl.Linearizer(dyn.DEFAULT)
>>> point = linearizer.at(1.0, dyn.drum_speed_from_engine_rpm(1400.0, dyn.DEFAULT))
>>> mode = linearizer.mode_of(point, "span/cable")
>>> round(mode.frequency_hz, 1)
5.2
>>> ctl.lowest_design_angle_rad(linearizer.simulator)
0.19
"""
from .actuators import ACTUATORS, ENGINE, ENGINE_RATED_RPM, HYDRAULIC, Actuator
from .angle_schedule import ANGLE_CSV_HEADER, ANGLE_ROWS, AngleSchedule
from .automation import AUTOMATION_TAIL_S, AutomationDrive, verify_automation
from .damped_drive import CONTROLLERS, SAMPLE_TIME_S, DampedDrive, drive_for
from .damping import (MIN_PHASE_MARGIN_DEG, SCHEDULE_TOP_BELOW_START_RAD, DesignPoint, GainSchedule, ScheduleDesign,
                      controller, damped_loop, design_point, design_schedule, is_stable, loop_transfer, plant,
                      schedule_angles_rad)
from .errors import DesignError, DesignFailure
from .estimation import ESTIMATED, MEASURED, ExtendedKalmanFilter
from .faults import FAULT_KINDS, Fault, FaultEvent
from .instruments import SENSORS, Instrument, Instruments, Sensor
from .loop import ClosedLoop, LoopResult, Prestart, interlock_decision
from .plc import AngleScheduleController, CompiledPlc
from .evaluation import case_row, decay_time_s, dynamic_tension_N, robustness_case, start_static_tension_N
from .linearise import (LINEAR_STATES, MODE_NAMES, OUTPUTS, Linearizer, Mode, OperatingPoint, design_path_rad,
                        lowest_design_angle_rad)
from .compiled_loop import CompiledLoop, CompiledRunner
from .nmpc import NMPC_PERIOD_S, FilterInTheLoop, NmpcController, NmpcDrive, Plan, Replan, ShrinkingHorizonPlanner, \
    estimator_for
from .redundancy import MODES, RedundancyConfig
from .safety import InterlockDecision, OperatingRange, SafetyConfig, SafetyLayer
from .shaping import Shaper, zv_shaper, zvd_shaper

__all__ = [
    "Actuator", "ACTUATORS", "ANGLE_CSV_HEADER", "ANGLE_ROWS", "AngleSchedule", "AngleScheduleController",
    "AUTOMATION_TAIL_S", "AutomationDrive", "case_row", "ClosedLoop", "CompiledLoop", "CompiledRunner", "interlock_decision", "CompiledPlc", "FilterInTheLoop", "Instrument",
    "Instruments", "InterlockDecision", "LoopResult", "NmpcController", "OperatingRange", "Prestart", "SafetyConfig",
    "SafetyLayer", "controller", "CONTROLLERS", "damped_loop", "DampedDrive", "decay_time_s",
    "design_path_rad", "design_point", "design_schedule", "DesignError", "DesignFailure", "DesignPoint",
    "drive_for", "dynamic_tension_N", "ENGINE", "ENGINE_RATED_RPM", "ESTIMATED", "estimator_for",
    "ExtendedKalmanFilter", "Fault", "FAULT_KINDS", "FaultEvent", "GainSchedule", "HYDRAULIC", "is_stable",
    "LINEAR_STATES", "Linearizer", "loop_transfer", "lowest_design_angle_rad", "MEASURED",
    "MIN_PHASE_MARGIN_DEG", "Mode", "MODE_NAMES", "MODES", "RedundancyConfig", "NMPC_PERIOD_S", "NmpcDrive", "OperatingPoint", "OUTPUTS", "Plan",
    "plant", "Replan", "robustness_case", "SAMPLE_TIME_S", "schedule_angles_rad", "SCHEDULE_TOP_BELOW_START_RAD",
    "ScheduleDesign", "Sensor", "SENSORS", "Shaper", "ShrinkingHorizonPlanner",
    "start_static_tension_N", "verify_automation", "zv_shaper", "zvd_shaper",
]
