"""The toolkit's one error hierarchy: every error it raises is a `LoweringError`.

Input errors (a value outside its range, a malformed file) are also `ValueError`s and name the field,
its unit and the allowed range; failures of a computation (integrator, Newton, IPOPT) are also
`RuntimeError`s and carry the solver's status. Studies map the first to exit code 2, the second to 3.
"""
from __future__ import annotations

__all__ = ["LoweringError", "InputError", "ComputationError", "ValidationError", "ParameterError",
           "ModelError", "DriveError", "SimulationError", "EquilibriumError", "CalibrationError"]


class LoweringError(Exception):
    """Base of every error the toolkit raises."""


class InputError(LoweringError, ValueError):
    """Something a user gave is invalid: the message names it, its unit and what is allowed."""


class ComputationError(LoweringError, RuntimeError):
    """A numerical method failed on valid input: the message gives the method's status."""


class ValidationError(InputError):
    """A quantity is unknown, not a number or outside its allowed range."""


class ParameterError(ValidationError):
    """A parameter is missing, unknown, not a number or outside its allowed range."""


class ModelError(InputError):
    """An unknown model variant or event."""


class DriveError(InputError):
    """A drum-speed profile is malformed."""


class SimulationError(ComputationError):
    """The integrator failed, or a result was asked of a run that does not have it."""


class EquilibriumError(ComputationError):
    """Newton's method found no static equilibrium."""


class CalibrationError(ComputationError):
    """The calibration of the transmission ratio did not converge."""
