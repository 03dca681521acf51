"""The drives that can modulate the drum: the engine path and a hydraulic winch drive.

Each is a first-order lag from commanded to actual drum speed with a limit on the drum acceleration,
in the design model and in the simulation alike. The engine cannot follow fast commands (governor and
clutch lag, ramp limit); the later TMM-3M2 replaced the mechanical winch with a hydraulic drive, whose
servo valve and motor answer in tens of ms. Both share the top drum speed, so they compare at equal speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import control

from dynamics.drive import RPM_TO_RAD_S
from dynamics.parameters import Parameters

from .errors import DesignError, check_number

ENGINE_RATED_RPM = 2100.0  # YaMZ-238 rated speed: the top drum speed of both drives
#: The holding brake sets once the drive is commanded to stop and the drum is slower than this (EN 14492-1
#: requires a power-driven winch's brake to set automatically when the control returns to stop; a band brake
#: set at creep speed, 1.6 % of the schedule's top drum speed at 1800 rpm: assumed).
BRAKE_ENGAGE_RAD_S = 0.02


@dataclass(frozen=True)
class Actuator:
    """A drive: commanded to actual drum speed through 1 / (τ s + 1), |drum acceleration| ≤ a limit.

    The limit is given either as an engine ramp (the engine path, scaled to the drum through the
    transmission ratio) or directly at the drum (a hydraulic drive): exactly one of the two.

    Parameters
    ----------
    name : str
        Its name in tables ("engine", "hydraulic").
    time_constant_s : float
        The lag τ [s], > 0.
    description : str
        What it is and where its figures come from.
    engine_rpm_rate_max : float, optional
        The acceleration limit as an engine ramp [rpm/s], > 0.
    drum_accel_max_rad_s2 : float, optional
        The acceleration limit at the drum [rad/s²], > 0.
    """

    name: str
    time_constant_s: float
    description: str
    engine_rpm_rate_max: float | None = None
    drum_accel_max_rad_s2: float | None = None

    def __post_init__(self) -> None:
        check_number("time_constant_s", "s", self.time_constant_s, 0.0, math.inf, low_open=True, high_open=True)
        limits = {("engine_rpm_rate_max", "rpm/s"): self.engine_rpm_rate_max,
                  ("drum_accel_max_rad_s2", "rad/s²"): self.drum_accel_max_rad_s2}
        given = {name: value for name, value in limits.items() if value is not None}
        if len(given) != 1:
            raise DesignError(f"actuator {self.name!r}: give exactly one of "
                              f"{tuple(name for name, _ in limits)}, got {given}")
        ((name, unit), value), = given.items()
        check_number(name, unit, value, 0.0, math.inf, low_open=True, high_open=True)

    def drum_limits(self, transmission_ratio: float) -> tuple[float, float]:
        """(top drum speed [rad/s], largest drum acceleration [rad/s²]) on a bridge's ratio.

        The engine's rated 2100 rpm through the ratio (the hydraulic motor is sized to the same top speed); the
        engine ramp through the ratio, or the hydraulic drive's own limit.

        Parameters
        ----------
        transmission_ratio : float or casadi.SX
            The bridge's engine-to-drum ratio [-].

        Returns
        -------
        tuple of float
            The top speed [rad/s] and the acceleration limit [rad/s²].
        """
        top = ENGINE_RATED_RPM * RPM_TO_RAD_S / transmission_ratio
        if self.engine_path:
            return top, self.engine_rpm_rate_max * RPM_TO_RAD_S / transmission_ratio
        return top, self.drum_accel_max_rad_s2

    def speed_limit_rad_s(self, params: Parameters) -> float:
        """The largest drum speed [rad/s] on a bridge (`drum_limits`).

        Parameters
        ----------
        params : dynamics.Parameters
            The bridge (its transmission_ratio).

        Returns
        -------
        float
            The top drum speed [rad/s].
        """
        return self.drum_limits(params.transmission_ratio)[0]

    def accel_limit_rad_s2(self, params: Parameters) -> float:
        """The largest drum acceleration [rad/s²] on a bridge (`drum_limits`).

        Parameters
        ----------
        params : dynamics.Parameters
            The bridge (its transmission_ratio, for an engine ramp).

        Returns
        -------
        float
            The limit [rad/s²].
        """
        return self.drum_limits(params.transmission_ratio)[1]

    @property
    def engine_path(self) -> bool:
        """The drive is commanded in engine rpm (the engine path), else in drum speed."""
        return self.engine_rpm_rate_max is not None

    def drum_acceleration_rad_s2(self, command, drum_speed_rad_s, transmission_ratio):
        """The drum's acceleration under a command: the lag towards it, within the top speed and the limit.

        One definition for the simulated plant and the estimator's drive model (numbers or CasADi symbols).

        Parameters
        ----------
        command : float or casadi.SX
            Engine rpm on the engine path, else the drum speed [rad/s].
        drum_speed_rad_s : float or casadi.SX
            The drum's speed now [rad/s].
        transmission_ratio : float or casadi.SX
            The bridge's engine-to-drum ratio [-] (it sets the top speed, and the drum speed of an rpm).

        Returns
        -------
        float or casadi.SX
            The drum acceleration [rad/s²].
        """
        top, limit = self.drum_limits(transmission_ratio)
        target = command * RPM_TO_RAD_S / transmission_ratio if self.engine_path else command
        return ca.fmin(ca.fmax((ca.fmin(target, top) - drum_speed_rad_s) / self.time_constant_s, -limit), limit)

    def plant_rad_s2(self, command: float, drum_speed_rad_s: float, transmission_ratio: float, tick_s: float) -> float:
        """The drum's acceleration over a controller tick, with the holding brake (`BRAKE_ENGAGE_RAD_S`).

        Parameters
        ----------
        command : float
            Engine rpm on the engine path, else the drum speed [rad/s]; 0 asks for a stop.
        drum_speed_rad_s : float
            The drum's speed [rad/s].
        transmission_ratio : float
            The bridge's engine-to-drum ratio [-].
        tick_s : float
            The tick the acceleration is held for [s].

        Returns
        -------
        float
            The drum acceleration [rad/s²]: once set, the brake brings the drum to rest within the tick (at
            most at the drive's limit) and holds it.
        """
        if command == 0.0 and abs(drum_speed_rad_s) < BRAKE_ENGAGE_RAD_S:
            limit = self.drum_limits(transmission_ratio)[1]
            return float(min(max(-drum_speed_rad_s / tick_s, -limit), limit))
        return float(self.drum_acceleration_rad_s2(command, drum_speed_rad_s, transmission_ratio))

    def transfer_function(self) -> control.TransferFunction:
        """The lag from commanded to actual drum speed.

        Returns
        -------
        control.TransferFunction
            1 / (τ s + 1).
        """
        return control.tf([1.0], [self.time_constant_s, 1.0])

    def as_dict(self) -> dict:
        """The actuator's figures, the form summary.json stores.

        Returns
        -------
        dict
            {"time_constant_s", "description"}.
        """
        return {"time_constant_s": self.time_constant_s, "description": self.description}


ENGINE = Actuator(
    "engine", 0.35,
    "YaMZ-238 through clutch, gearbox and transfer case: governor and fuel-pump lag ≈0.35 s (0.45 Hz "
    "bandwidth), ramp ≤ 500 rpm/s as in ocp/limits.py",
    engine_rpm_rate_max=500.0,
)
HYDRAULIC = Actuator(
    "hydraulic", 0.025,
    "servo-valve controlled hydraulic winch motor (as on the TMM-3M2): ≈6 Hz bandwidth (τ 25 ms), drum "
    "acceleration ≤ 15 rad/s² (pump flow and motor torque)",
    drum_accel_max_rad_s2=15.0,
)
ACTUATORS: dict[str, Actuator] = {a.name: a for a in (ENGINE, HYDRAULIC)}


def check_actuator(actuator) -> Actuator:
    """The drive if it is an `Actuator`, else a DesignError naming the drives there are (a name is not a drive).

    Parameters
    ----------
    actuator : Actuator
        The drive.

    Returns
    -------
    Actuator
        The same.
    """
    if not isinstance(actuator, Actuator):
        hint = f" (controllers.ACTUATORS[{actuator!r}])" if isinstance(actuator, str) and actuator in ACTUATORS else ""
        raise DesignError(f"actuator: an Actuator, one of controllers.ENGINE, HYDRAULIC{hint}, got {actuator!r}")
    return actuator
