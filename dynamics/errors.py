"""The toolkit's one error hierarchy: every error it raises is a `LoweringError`.

Input errors (a value outside its range, a malformed file) are also `ValueError`s and name the field,
its unit and the allowed range; failures of a computation (integrator, Newton, IPOPT) are also
`RuntimeError`s and carry the solver's status. Studies map the first to exit code 2, the second to 3.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator

__all__ = ["caused_by_interrupt", "keyboard_interrupts", "LoweringError", "InputError", "ComputationError",
           "ValidationError", "ParameterError", "ModelError", "DriveError", "SimulationError", "EquilibriumError",
           "CalibrationError"]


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


class WindError(ValidationError):
    """A wind input outside what the model can take: a speed, a turbulence spectrum, a series."""


class SimulationError(ComputationError):
    """The integrator failed, or a result was asked of a run that does not have it."""


class EquilibriumError(ComputationError):
    """Newton's method found no static equilibrium."""


class CalibrationError(ComputationError):
    """The calibration of the transmission ratio did not converge."""


def caused_by_interrupt(exc: BaseException) -> bool:
    """Whether an exception is a KeyboardInterrupt or was raised because of one, or while handling one.

    CasADi's SWIG layer turns an interrupt that lands inside its Python code (a DM's conversion to numpy) into
    a SystemError caused by the KeyboardInterrupt, and its `__array__` then raises a TypeError while handling that.
    A context that was suppressed (`raise ... from None`) is not followed.

    Parameters
    ----------
    exc : BaseException
        The exception caught.

    Returns
    -------
    bool
        True if a KeyboardInterrupt is in its chain of causes and contexts.
    """
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ if exc.__cause__ is not None else (None if exc.__suppress_context__ else exc.__context__)
    return False


@contextlib.contextmanager
def keyboard_interrupts() -> Iterator[None]:
    """Let Ctrl-C stop a CasADi solver as a KeyboardInterrupt.

    CasADi's IPOPT and CVODES interfaces catch the interrupt themselves and report an ordinary failure
    ("NonIpopt_Exception_Thrown", "CV_RHSFUNC_FAIL"), which a study would take for a result, and its SWIG
    layer reports one inside its Python code as another error (`caused_by_interrupt`). Within this block a
    SIGINT is recorded, and any error after it is raised as the KeyboardInterrupt. Outside the main thread (a
    Dask worker's thread) signals cannot be handled and the block does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    hits: list[int] = []

    def handler(signum, frame):
        hits.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    except Exception as exc:
        if hits or caused_by_interrupt(exc):
            raise KeyboardInterrupt from None
        raise
    finally:
        signal.signal(signal.SIGINT, previous)
    if hits:
        raise KeyboardInterrupt
