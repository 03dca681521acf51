"""The check of a drum-stopping run, defined once: every limit of the lowering (the named constraints of
`ocp.constraints`), the drive's speed and ramp (`drive_breaches`), the landing and the residual sway
(`RunCheck.verify`), and the figures a study reports of a run (`run_figures`, `tension_figures`). ocp's verification
of a schedule, the robustness cases and the closed loop all use it; the run itself is `ocp.evaluation.ScheduleRun`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from dynamics.drive import RPM_TO_RAD_S
from dynamics.equilibrium import end_state
from dynamics.model import DEFAULT_VARIANT, STATE_INDEX, ModelVariant
from dynamics.parameters import Parameters
from dynamics.simulate import TIGHT, Simulator, Trajectory, evaluate_rows

from .constraints import (ConstraintReport, NamedConstraint, brake_tension_limit_N, largest_static_load_torque_Nm,
                          drum_limits, path_constraints)
from .evaluation import END_ANGLE_TOLERANCE_RAD, ScheduleRun
from .limits import Limits
from .schedule import ramp_breaches, rpm_breaches

__all__ = ["DRIVE_TOLERANCE", "VERIFY_TOLERANCE", "RunCheck", "Verification", "drive_breaches", "drive_limits_rpm",
           "run_figures", "tension_figures"]

VERIFY_TOLERANCE = 0.01  # re-simulated constraints must hold within 1 % of their limit
#: How far [-] a run's drum speed and acceleration may exceed the drive's limits: the re-simulated constraints'
#: tolerance. A drum that follows an optimum's table, or an engine path's ramp-limited command, reaches its limits
#: only within IPOPT's tolerance on the bounds, far inside it; a table scaled past its limit by a few per cent fails.
DRIVE_TOLERANCE = VERIFY_TOLERANCE


@dataclass
class Verification:
    """The re-simulation of a schedule and each constraint's worst value on its fine grid.

    Parameters
    ----------
    trajectory : Trajectory
        The tight-tolerance re-simulation, to SWAY_WINDOW_S past the drum stop.
    lowering_time_s : float
        The schedule's duration [s] if the span landed horizontal when the drum stopped, else inf.
    worst : dict of str to ConstraintReport
        Each constraint's report on the re-simulation (also "end_reached" and "residual_sway").
    residual_sway_rad : float
        Span-angle sway [rad] left after the drum stopped (inf if it never stopped).
    engine_problems : list of str
        Where the schedule or the run leaves the drive's range or ramp (`drive_breaches`).
    """

    trajectory: Trajectory
    lowering_time_s: float
    worst: dict[str, ConstraintReport]
    residual_sway_rad: float
    engine_problems: list[str]

    @property
    def passed(self) -> bool:
        """Every constraint holds within VERIFY_TOLERANCE and the engine limits are kept."""
        return not self.engine_problems and all(w.relative_violation <= VERIFY_TOLERANCE for w in self.worst.values())

    @property
    def max_relative_violation(self) -> float:
        """The worst relative violation [-] of any constraint (0: all satisfied)."""
        return max((w.relative_violation for w in self.worst.values()), default=0.0)


class RunCheck:
    """Every limit of the lowering on one bridge, checked on a run of a drum-stopping drive.

    Parameters
    ----------
    params : Parameters
        The bridge.
    limits : Limits
        The limits.
    disabled : tuple of str
        Constraints not checked (`ocp.lowering.SWITCHABLE` names).
    variant : ModelVariant
        The model variant.
    """

    def __init__(self, params: Parameters, limits: Limits, disabled: tuple[str, ...] = (),
                 variant: ModelVariant = DEFAULT_VARIANT) -> None:
        self.params, self.limits, self.disabled = params, limits, tuple(sorted(disabled))
        self.simulator = Simulator(params, variant, tolerances=TIGHT)
        self.model = self.simulator.model
        self.p_vec = self.simulator.start.parameter_vector
        self.x0 = self.simulator.start.state.copy()
        self.x0[STATE_INDEX["drum_speed_rad_s"]] = 0.0  # the drum starts at rest
        self.x_end = end_state(self.model, self.simulator.start)
        self.static_load_torque_Nm = largest_static_load_torque_Nm(self.model, params, self.p_vec, self.x0, self.x_end)
        brake = brake_tension_limit_N(limits, self.static_load_torque_Nm, params)
        self.constraints: dict[str, NamedConstraint] = {
            n: c for n, c in path_constraints(self.model, limits, brake).items() if n not in self.disabled}
        x, u, p = self.model.x_sym, self.model.u_sym, self.model.p_sym
        self._values = ca.Function("run_check_constraints", [x, u, p],
                                   [ca.vertcat(*(c.fn(x, u, p) for c in self.constraints.values()))])

    def constraint_values(self, trajectory: Trajectory) -> dict[str, np.ndarray]:
        """Every checked constraint's quantity along a trajectory, the model's outputs evaluated once for all.

        Parameters
        ----------
        trajectory : Trajectory
            A run on this bridge.

        Returns
        -------
        dict of str to ndarray
            By constraint name, the values at the trajectory's samples, each in its unit (`NamedConstraint.values`).
        """
        if not self.constraints:
            return {}
        rows = evaluate_rows(self._values, trajectory.states, trajectory.drum_acceleration_rad_s2,
                             trajectory.start.parameter_vector)
        return {name: rows[:, k] for k, name in enumerate(self.constraints)}

    def verify(self, run: ScheduleRun, duration_s: float, engine_problems: list[str] = (),
               drive_limits: tuple[float, float] | None = None) -> Verification:
        """Check every constraint, the drive's limits, the landing and the residual sway on a run.

        Parameters
        ----------
        run : ScheduleRun
            The run on this bridge.
        duration_s : float
            When the drive stops the drum [s]: the lowering time if the span then landed.
        engine_problems : list of str
            Where the drive's schedule leaves the engine's range or ramp (its table's breaches); the run's own
            (`drive_breaches`) are added.
        drive_limits : tuple of float or None
            (top drum speed [rad/s], largest drum acceleration [rad/s²]) of a drive with limits of its own (a
            hydraulic winch, `controllers.Actuator.drum_limits`); None: the engine's, from the limits
            (engine_rpm_max, engine_rpm_rate_max through the bridge's transmission ratio).

        Returns
        -------
        Verification
            Each constraint's report; the lowering time is duration_s if the span landed, else inf.
        """
        values = self.constraint_values(run.trajectory)
        worst = {name: c.report_of(values[name]) for name, c in self.constraints.items()}
        end_error = run.end_error_rad if run.end_error_rad is not None else math.inf
        worst["end_reached"] = ConstraintReport(
            "end_reached", end_error, -END_ANGLE_TOLERANCE_RAD, END_ANGLE_TOLERANCE_RAD, "rad",
            END_ANGLE_TOLERANCE_RAD - abs(end_error), max(0.0, abs(end_error) / END_ANGLE_TOLERANCE_RAD - 1))
        sway = run.residual_sway_rad if run.residual_sway_rad is not None else math.inf
        if "residual_sway" not in self.disabled:
            limit = self.limits.residual_sway_max_rad
            worst["residual_sway"] = ConstraintReport("residual_sway", sway, 0.0, limit, "rad", limit - sway,
                                                      max(0.0, sway / limit - 1))
        problems = list(engine_problems) + drive_breaches(run.trajectory, self.limits, drive_limits)
        return Verification(run.trajectory, duration_s if run.landed else math.inf, worst, sway, problems)


def drive_breaches(trajectory: Trajectory, limits: Limits, drive_limits: tuple[float, float] | None = None,
                   tolerance: float = DRIVE_TOLERANCE) -> list[str]:
    """Where a run's drum goes faster, or speeds up or slows down harder, than its drive may, with the time.

    The drum's speed and acceleration as engine rpm and rpm/s through the bridge's transmission ratio, against
    the limits' engine_rpm_max and engine_rpm_rate_max (the engine path, and any schedule), or against a drive's
    own limits.

    Parameters
    ----------
    trajectory : Trajectory
        The run.
    limits : Limits
        The limits (the engine's).
    drive_limits : tuple of float or None
        (top drum speed [rad/s], largest drum acceleration [rad/s²]) of a drive with limits of its own; None:
        the engine's (`ocp.constraints.drum_limits`).
    tolerance : float
        Relative tolerance [-] on each limit.

    Returns
    -------
    list of str
        At most one message each for the speed and the ramp ("t = 12.340 s: engine_rpm 2070 above
        engine_rpm_max = 1800 rpm"); empty if the drive kept its limits.
    """
    own = drive_limits is not None
    top_rpm, ramp_rpm_s, per_rad_s = drive_limits_rpm(trajectory, limits, drive_limits)
    at = lambda i: f"t = {trajectory.t_s[i]:.3f} s"  # noqa: E731
    return (rpm_breaches(trajectory.engine_rpm, top_rpm, tolerance, at,
                         "the drive's top speed" if own else "engine_rpm_max")
            + ramp_breaches(trajectory.drum_acceleration_rad_s2 * per_rad_s, ramp_rpm_s, tolerance, at,
                            "the drive's acceleration limit" if own else "engine_rpm_rate_max"))


def drive_limits_rpm(trajectory: Trajectory, limits: Limits,
                     drive_limits: tuple[float, float] | None = None) -> tuple[float, float, float]:
    """A run's drive limits as the engine sees them: top speed [rpm], ramp [rpm/s] and rpm per drum rad/s.

    Parameters
    ----------
    trajectory : Trajectory
        The run (its bridge's transmission ratio).
    limits : Limits
        The limits (the engine's).
    drive_limits : tuple of float or None
        (top drum speed [rad/s], largest drum acceleration [rad/s²]) of a drive with limits of its own; None:
        the engine's (`ocp.constraints.drum_limits`).

    Returns
    -------
    tuple of float
        (top speed [rpm], ramp [rpm/s], engine rpm per drum rad/s [rpm·s/rad]).
    """
    top_rad_s, accel_rad_s2 = drive_limits if drive_limits is not None else drum_limits(limits, trajectory.params)
    per_rad_s = trajectory.params.transmission_ratio / RPM_TO_RAD_S
    return top_rad_s * per_rad_s, accel_rad_s2 * per_rad_s, per_rad_s


def tension_figures(trajectory: Trajectory, window: slice = slice(None)) -> dict:
    """The cable's figures over a window of a run: extremes and when, slack, the start's tension.

    Parameters
    ----------
    trajectory : Trajectory
        The run.
    window : slice
        The samples read (`ScheduleRun.window`: to the sway window past the drum's stop).

    Returns
    -------
    dict
        peak_tension_N, peak_tension_time_s, min_tension_N, min_tension_time_s, min_tension_linear_N, slack (the
        cable would be in compression: `Trajectory.slack`), start_tension_N.
    """
    t, tension = trajectory.t_s[window], trajectory.tension_N[window]
    return {"peak_tension_N": float(np.max(tension)), "peak_tension_time_s": float(t[np.argmax(tension)]),
            "min_tension_N": float(np.min(tension)), "min_tension_time_s": float(t[np.argmin(tension)]),
            "min_tension_linear_N": float(np.min(trajectory["tension_linear_N"][window])),
            "slack": bool(np.any(trajectory.slack[window])),
            "start_tension_N": float(trajectory.tension_N[0])}


def run_figures(run: ScheduleRun, verification: Verification, landing_rad: float) -> dict:
    """What a study reports of a drum-stopping run: its landing, stop, sway, cable and which limits held.

    Landed: within landing_rad with the drum stopped; the cable's figures are `tension_figures`'.

    Parameters
    ----------
    run : ScheduleRun
        The run.
    verification : Verification
        Its check (`RunCheck.verify`).
    landing_rad : float
        The landing requirement [rad] (|span above horizontal| when the drum stops).

    Returns
    -------
    dict
        landed, end_error_rad (None if it never stopped), stopped, lowering_time_s (the stop; None if not landed),
        residual_sway_rad, sway_ok, overload_N (the largest |T − T_static| as the overload limit reads it: over the
        whole run, T_static at the run's start parameters, the site's mean wind, so a gust's load counts; None if
        the overload is not checked), overload_ok, tension_ok, braking_ok, failed (the limits broken; "engine":
        the drive's speed or ramp, `Verification.engine_problems`), and `tension_figures` on the run's window.
    """
    worst = verification.worst
    end = worst["end_reached"].worst_value
    stopped = run.stop_time_s is not None
    landed = stopped and math.isfinite(end) and abs(end) <= landing_rad
    held = {name: worst[name].relative_violation == 0.0 if name in worst else True
            for name in ("residual_sway", "overload", "tension", "braking")}
    return {"landed": bool(landed), "end_error_rad": float(end) if math.isfinite(end) else None,
            "stopped": bool(stopped), "lowering_time_s": run.stop_time_s if landed else None,
            "residual_sway_rad": verification.residual_sway_rad if stopped else None,
            "sway_ok": held["residual_sway"],
            "overload_N": abs(worst["overload"].worst_value) if "overload" in worst else None,
            "overload_ok": held["overload"], "tension_ok": held["tension"],
            "braking_ok": held["braking"],
            "failed": sorted([name for name, r in worst.items() if r.relative_violation > 0.0]
                             + (["engine"] if verification.engine_problems else [])),
            **tension_figures(run.trajectory, run.window)}
