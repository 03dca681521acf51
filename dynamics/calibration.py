"""Calibration of the one drive parameter the paper leaves out: the transmission ratio engine -> drum.

The paper gives only results: t(1800 rpm) ≈ 52 s on its own model (eq. 5 cable, linear). The ratio
is fitted to that single point; every other rpm is then a prediction tested against eq. (18).
"""
from __future__ import annotations

from .drive import SpeedTable, drum_speed_from_engine_rpm
from .errors import CalibrationError
from .model import PAPER_VARIANT, ModelVariant
from .parameters import Parameters
from .simulate import Simulator, Tolerances

CALIBRATION_RPM = 1800.0
CALIBRATION_TIME_S = 52.0


def lowering_time_s(params: Parameters, engine_rpm: float, variant: ModelVariant = PAPER_VARIANT,
                    tolerances: Tolerances = Tolerances()) -> float:
    """Lowering time at a constant engine speed (default: on the paper's model, which is calibrated).

    Parameters
    ----------
    params : Parameters
        The bridge and its drive.
    engine_rpm : float
        Constant engine speed [rpm] from t = 0.
    variant : ModelVariant
        The model variant simulated; default the paper's (eq. 5 cable, linear), on which the ratio is fitted.
    tolerances : Tolerances
        Integrator tolerances.

    Returns
    -------
    float
        Time [s] until the span's centroid line is horizontal.
    """
    sim = Simulator(params, variant, tolerances=tolerances)
    return sim.run(SpeedTable.constant(drum_speed_from_engine_rpm(engine_rpm, params))).lowering_time_s


def calibrate_transmission_ratio(params: Parameters, engine_rpm: float = CALIBRATION_RPM,
                                 target_time_s: float = CALIBRATION_TIME_S, rel_tol: float = 1e-7) -> float:
    """The transmission ratio at which the paper's model lowers in target_time_s at engine_rpm (secant).

    Parameters
    ----------
    params : Parameters
        The bridge; its transmission_ratio is the secant's first guess.
    engine_rpm : float
        Engine speed [rpm] of the calibration point (the paper's 1800 rpm).
    target_time_s : float
        Lowering time [s] the paper reports at engine_rpm (52 s).
    rel_tol : float
        Relative change of the ratio [-] at which the secant stops.

    Returns
    -------
    float
        The transmission ratio engine -> drum [-].

    Raises
    ------
    CalibrationError
        If the secant does not converge in 20 steps.
    """
    ratios = [params.transmission_ratio, params.transmission_ratio * 1.01]
    errors = [lowering_time_s(params.replace(transmission_ratio=r), engine_rpm) - target_time_s for r in ratios]
    for _ in range(20):
        r_new = ratios[-1] - errors[-1] * (ratios[-1] - ratios[-2]) / (errors[-1] - errors[-2])
        ratios.append(r_new)
        errors.append(lowering_time_s(params.replace(transmission_ratio=r_new), engine_rpm) - target_time_s)
        if abs(ratios[-1] - ratios[-2]) < rel_tol * abs(ratios[-1]):
            return r_new
    raise CalibrationError(f"transmission ratio calibration did not converge: last ratios {ratios[-3:]}")


if __name__ == "__main__":
    from .parameters import DEFAULT

    print(f"transmission_ratio = {calibrate_transmission_ratio(DEFAULT):.6f}")
