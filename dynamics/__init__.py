"""The physics of the TMM-3M span lowering: parameters, the model derived from its energies, the static
start, drum drives, simulation with terminal events, the paper's constant-rpm survey.

>>> import dynamics as dyn
>>> sim = dyn.Simulator(dyn.DEFAULT, dyn.PAPER_VARIANT)
>>> trajectory = sim.run(dyn.ConstantRpm(1400.0)(dyn.DEFAULT))
>>> round(trajectory.lowering_time_s, 1)
66.9
"""
from .calibration import calibrate_transmission_ratio, lowering_time_s
from .drive import (RPM_TO_RAD_S, ConstantRpm, FeedbackLaw, SpeedTable, drum_speed_from_engine_rpm,
                    engine_rpm_from_drum_speed)
from .equilibrium import StartState, end_state, rest_state_at, start_state
from .errors import (CalibrationError, ComputationError, DriveError, EquilibriumError, InputError, LoweringError,
                     ModelError, ParameterError, SimulationError, ValidationError, WindError)
from .model import (DEFAULT_VARIANT, PAPER_VARIANT, PARAMETER_NAMES, STATE_INDEX, STATE_NAMES, LoweringModel,
                    ModelVariant, parameter_vector, state)
from .parameters import DEFAULT, Parameters
from .simulate import SPAN_HORIZONTAL, TIGHT, Event, Simulator, Tolerances, Trajectory, evaluate_rows, model_for
from .stops import StopResponse, abrupt_stop
from .streams import (StreamGenerator, check_noise_seed, check_stream, is_stream, noise_generator, noise_normals,
                      stream_normals)
from .survey import PAPER_RPMS, ConstantRpmCase, constant_rpm_survey, highest_constant_rpm
from .wind import (GUST_DURATION_S, WIND_SPEED_LIMIT_M_S, Turbulence, WindSeries, discrete_gust, spectral_density,
                   steady_wind, turbulent_wind)

__all__ = [
    "StreamGenerator", "check_noise_seed", "check_stream", "is_stream", "noise_generator", "noise_normals",
    "stream_normals",
    "CalibrationError", "ComputationError", "ConstantRpm", "ConstantRpmCase", "DEFAULT", "DEFAULT_VARIANT",
    "DriveError", "EquilibriumError", "Event", "FeedbackLaw", "InputError", "LoweringError", "LoweringModel",
    "ModelError", "ModelVariant", "PAPER_RPMS", "PAPER_VARIANT", "PARAMETER_NAMES", "ParameterError",
    "Parameters", "RPM_TO_RAD_S", "SPAN_HORIZONTAL", "STATE_INDEX", "STATE_NAMES", "SimulationError",
    "Simulator", "SpeedTable", "StartState", "StopResponse", "TIGHT", "Tolerances", "Trajectory",
    "ValidationError", "abrupt_stop", "calibrate_transmission_ratio", "constant_rpm_survey",
    "drum_speed_from_engine_rpm", "end_state", "engine_rpm_from_drum_speed", "highest_constant_rpm",
    "evaluate_rows", "lowering_time_s", "model_for", "parameter_vector", "rest_state_at", "start_state", "state",
    "GUST_DURATION_S", "WIND_SPEED_LIMIT_M_S", "Turbulence", "WindError", "WindSeries", "discrete_gust",
    "spectral_density", "steady_wind", "turbulent_wind",
]
