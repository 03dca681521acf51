"""The paper's constant-rpm survey: lowering time and tension figures per engine speed, and the fit (18)."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .drive import SpeedTable, drum_speed_from_engine_rpm
from .model import DEFAULT_VARIANT, ModelVariant
from .parameters import Parameters
from .simulate import Simulator, Tolerances, Trajectory

PAPER_RPMS: tuple[float, ...] = tuple(float(n) for n in range(900, 1801, 100))
PAPER_FIT = {"coefficient": 89041.0, "exponent": -0.993}  # eq. (18): t = a n^b
PAPER_END_TENSION_N = 46000.0  # section 3.3, "approximately 46000 N"
TENSION_LIMIT_N = 162000.0  # section 2.2.5, the allowable cable tension
START_TRANSIENT_S = 15.0  # section 3.1, "the damping time of the oscillation is approximately 15 seconds"


@dataclass(frozen=True)
class ConstantRpmCase:
    """One constant-rpm lowering: its time and the tension figures over the whole run.

    The extremes fall in the start transient.

    Parameters
    ----------
    rpm : float
        Engine speed [rpm].
    lowering_time_s : float
        Time [s] until the span's centroid line is horizontal.
    peak_tension_N : float
        Highest cable tension [N].
    min_tension_N : float
        Lowest cable tension [N].
    end_tension_N : float
        Cable tension at the end [N].
    slack_time_s : float
        Time [s] the cable would be slack (linear tension < 0).
    """

    rpm: float
    lowering_time_s: float
    peak_tension_N: float
    min_tension_N: float
    end_tension_N: float
    slack_time_s: float  # time the cable would be slack (linear tension < 0)

    def as_dict(self) -> dict[str, float]:
        """The case as a summary.json record.

        Returns
        -------
        dict of str to float
            {field: value}, the keys with their SI units.
        """
        return asdict(self)


def summarize_case(rpm: float, trajectory: Trajectory) -> ConstantRpmCase:
    """The survey figures of one simulated lowering."""
    tension = trajectory.tension_N if trajectory.variant.unilateral else trajectory.outputs["tension_linear_N"]
    dt = np.diff(trajectory.t_s, append=trajectory.t_s[-1])
    return ConstantRpmCase(
        rpm=float(rpm),
        lowering_time_s=trajectory.lowering_time_s,
        peak_tension_N=float(np.max(tension)),
        min_tension_N=float(np.min(tension)),
        end_tension_N=float(tension[-1]),
        slack_time_s=float(np.sum(dt[trajectory.slack])),
    )


def constant_rpm_survey(params: Parameters, rpms: tuple[float, ...] = PAPER_RPMS,
                        variant: ModelVariant = DEFAULT_VARIANT, tolerances: Tolerances = Tolerances()
                        ) -> tuple[list[ConstantRpmCase], dict[float, Trajectory]]:
    """Simulate each constant engine speed; the cases and their trajectories keyed by rpm.

    Parameters
    ----------
    params : Parameters
        The bridge.
    rpms : tuple of float
        Engine speeds [rpm]; default the paper's ten, 900-1800.
    variant : ModelVariant
        The model variant simulated.
    tolerances : Tolerances
        Integrator tolerances.

    Returns
    -------
    cases : list of ConstantRpmCase
        One per rpm, in order.
    trajectories : dict of float to Trajectory
        The simulated lowerings keyed by rpm.
    """
    sim = Simulator(params, variant, tolerances=tolerances)
    trajectories = {rpm: sim.run(SpeedTable.constant(drum_speed_from_engine_rpm(rpm, params))) for rpm in rpms}
    return [summarize_case(rpm, tr) for rpm, tr in trajectories.items()], trajectories


def fit_power_law(rpm: np.ndarray, time_s: np.ndarray) -> dict[str, float]:
    """Least-squares fit of log t = log a + b log n, the form of the paper's eq. (18)."""
    exponent, log_coefficient = np.polyfit(np.log(rpm), np.log(time_s), 1)
    return {"coefficient": float(np.exp(log_coefficient)), "exponent": float(exponent)}


def paper_fit_time_s(rpm: float | np.ndarray) -> float | np.ndarray:
    """Lowering time of the paper's fit (18)."""
    return PAPER_FIT["coefficient"] * np.asarray(rpm, dtype=float) ** PAPER_FIT["exponent"]


def highest_constant_rpm(params: Parameters, tension_max_N: float, slack_threshold_N: float,
                         variant: ModelVariant = DEFAULT_VARIANT, rpm_range: tuple[float, float] = (600.0, 2100.0),
                         resolution_rpm: float = 1.0) -> tuple[float, Trajectory] | tuple[None, None]:
    """The highest constant engine speed whose tension stays within [slack threshold, limit] (bisection).

    Assumes the limits get harder to meet as the rpm rises (true of the start transient; the survey shows it).

    Parameters
    ----------
    params : Parameters
        The bridge.
    tension_max_N : float
        Upper tension limit [N].
    slack_threshold_N : float
        Lower tension limit [N].
    variant : ModelVariant
        The model variant simulated.
    rpm_range : tuple of float
        (lowest, highest) engine speed searched [rpm].
    resolution_rpm : float
        Width [rpm] of the bracket at which the bisection stops.

    Returns
    -------
    rpm : float or None
        The highest engine speed found within the limits [rpm]; None if even the lowest of the range breaks them.
    trajectory : Trajectory or None
        Its lowering; None with rpm.
    """
    sim = Simulator(params, variant)

    def run(rpm: float) -> tuple[bool, Trajectory]:
        tr = sim.run(SpeedTable.constant(drum_speed_from_engine_rpm(rpm, params)))
        return bool(tr.tension_N.max() <= tension_max_N and tr.tension_N.min() >= slack_threshold_N), tr

    low, high = rpm_range
    ok_high, tr_high = run(high)
    if ok_high:
        return high, tr_high
    ok_low, best = run(low)
    if not ok_low:
        return None, None
    while high - low > resolution_rpm:
        mid = 0.5 * (low + high)
        ok, tr = run(mid)
        if ok:
            low, best = mid, tr
        else:
            high = mid
    return low, best
