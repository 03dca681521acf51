"""The drives that can modulate the drum: the engine path and a hydraulic winch drive.

Each is a first-order lag from commanded to actual drum speed with a limit on the drum acceleration.
The engine cannot follow fast commands (governor and clutch lag, ramp limit); the later TMM-3M2
replaced the mechanical winch with a hydraulic drive, whose servo valve and motor answer in tens of ms.
"""
from __future__ import annotations

from dataclasses import dataclass

import control

from dynamics.drive import RPM_TO_RAD_S
from dynamics.parameters import Parameters


ENGINE_RATED_RPM = 2100.0  # YaMZ-238 rated speed


@dataclass(frozen=True)
class Actuator:
    """Commanded -> actual drum speed: 1 / (time_constant s + 1), |drum acceleration| <= a limit."""

    name: str
    time_constant_s: float
    description: str
    engine_rpm_rate_max: float | None = None  # the limit as an engine ramp (engine path)
    drum_accel_max_rad_s2: float | None = None  # the limit at the drum (hydraulic drive)

    def speed_limit_rad_s(self, params: Parameters) -> float:
        """Largest drum speed [rad/s]: the engine's rated 2100 rpm through the ratio (the hydraulic motor
        is sized to the same top speed, so the two drives are compared at equal speed)."""
        return ENGINE_RATED_RPM * RPM_TO_RAD_S / params.transmission_ratio

    def accel_limit_rad_s2(self, params: Parameters) -> float:
        """Largest drum acceleration [rad/s²]."""
        if self.drum_accel_max_rad_s2 is not None:
            return self.drum_accel_max_rad_s2
        return self.engine_rpm_rate_max * RPM_TO_RAD_S / params.transmission_ratio

    def transfer_function(self) -> control.TransferFunction:
        return control.tf([1.0], [self.time_constant_s, 1.0])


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
ACTUATORS = {a.name: a for a in (ENGINE, HYDRAULIC)}
