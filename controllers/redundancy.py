"""Analytical redundancy for the safety layer's degraded modes: the span angle from the drum encoder, the load pin,
the chassis inclinometer and the cable's geometry, calibrated online while the span inclinometer is healthy; the
drum angle re-referenced at the drum's index mark. Symbolic (CasADi) pieces that `controllers.safety` builds into
its one function, and their configuration (`RedundancyConfig`).

The cable runs from the chassis's sheave to the span: its length L(β) = √(l6² + l4² + 2 l4 l6 cos β) with
β = ω + γ6 the hinge angle, and it is the drum's payout plus the stretch T/k_c (the consistent cable law,
`dynamics.model.energies`) plus a constant. The span inclinometer reads θ = φ + ω − γ1 − γ5 (φ the chassis
pitch, which the chassis inclinometer reads with the slope). Three numbers are not known well enough on a real
bridge: the constant (the pre-stretch), the cable's compliance (k_c ±30 %) and an offset of the hinge angle (γ6,
the rest pitch): a recursive least-squares fit (`calibration_update`) estimates them from the healthy readings,
with the design's values as its prior.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import casadi as ca

from .errors import check_flag, check_number
from .instruments import Sensor

__all__ = ["CALIBRATION", "CONSISTENCY_SIGMAS", "FIELD_SPECS", "INCLINOMETER_LOST_LANDING_MAX_RAD",
           "INCLINOMETER_LOST_LANDING_RAD", "INCLINOMETER_LOST_SPEED_FRACTION", "INNOVATION_TIME_CONSTANT_S",
           "LANDING_SIGMAS",
           "LOAD_PIN_LOST_SPEED_FRACTION", "MODEL_ERROR_M", "MODES", "REDUNDANCY_FIELDS", "RedundancyConfig",
           "cable_length_m", "calibration_update", "initial_calibration", "landing_sigma_rad", "substitute_angle_rad"]

#: The safety layer's modes, by their code in its memory (`controllers.safety.MEMORY_FIELDS` "mode").
MODES = ("nominal", "load_pin_lost", "inclinometer_lost", "encoder_lost", "chassis_lost", "stopped")
#: The calibration's parameters: the cable's length constant [m], its compliance relative to the design's [-] and
#: the hinge angle's offset [rad]; then the covariance's nine entries (row-major).
CALIBRATION = ("cal_length_m", "cal_compliance_rel", "cal_angle_rad") + tuple(
    f"cal_P{i}{j}" for i in range(3) for j in range(3))
#: The least landing tolerance [rad] of a run that lost its span inclinometer and landed on the substitute: the
#: nominal ±0.1° (a calibration that has seen the span turn supports it: docs/degraded_modes.md).
INCLINOMETER_LOST_LANDING_RAD = math.radians(0.1)
#: The substitute's landing tolerance in units of the calibration's 1σ at the landing (`landing_sigma_rad`): 4σ, a
#: landing error beyond it with probability 6e-5 on a Gaussian calibration error (as `CONSISTENCY_SIGMAS`).
LANDING_SIGMAS = 4.0
#: The widest landing tolerance [rad] the substitute may latch; beyond it an inclinometer loss stops: 0.5°, above
#: the 4σ of a loss at 1 s on both drives over the bridge ranges and the site class (at most 0.455°); at the far end
#: of the 10.5 m span, 92 mm of height, which the crew trims by inching the winch in sight of it (an assumption:
#: docs/degraded_modes.md).
INCLINOMETER_LOST_LANDING_MAX_RAD = math.radians(0.5)
#: The consistency check's threshold: the innovations' moving mean in units of its own standard deviation (4σ:
#: a false stop with probability 6e-5 at a loss on white innovations; Bar-Shalom et al., Estimation with
#: Applications to Tracking and Navigation, 2001, §5.4: the normalised innovation test).
CONSISTENCY_SIGMAS = 4.0
#: The innovations' moving mean's time constant [s]: half a second of the inclinometer's 100 Hz samples (long
#: enough to average the noise, short enough to see a model that has stopped fitting before the loss).
INNOVATION_TIME_CONSTANT_S = 0.5
#: The drum's speed limit without the load pin, as a fraction of the schedule's top speed, where the law has a
#: damping loop: a precaution, the undamped dynamic tension being ~10 kN against ~1 kN damped (docs/automation.md);
#: on the drawn bridges the undamped law keeps the overload limit at full speed too (docs/degraded_modes.md).
LOAD_PIN_LOST_SPEED_FRACTION = 0.75
#: The drum's speed limit on the substitute span angle, as a fraction of the schedule's top speed: a slower approach
#: on an estimate less certain than the instrument; 0.5 took a loss at 15 s 37 s longer, 0.75 takes 12 s with the
#: same landing errors (docs/degraded_modes.md).
INCLINOMETER_LOST_SPEED_FRACTION = 0.75
#: The cable model's own error 1σ [m] beside the readings' noise: its damping force b_c·ṡ, the load pin's and the
#: inclinometer's different delays and the span's sway, not white over the start transient where the lever arm is
#: short; 0.5 mm (the innovations' size there) let a loss at 3 s land at 3.96σ, 1 mm keeps the 4σ landing
#: tolerance above every landing error (docs/degraded_modes.md).
MODEL_ERROR_M = 1.0e-3

#: Each configuration number: (unit, low, high, low end open, infinity allowed, what it is and why; its source).
#: The ends are the one definition `RedundancyConfig` checks and the PLC FMU's parameters refuse outside
#: (`fmu.plc`): a weight, a threshold or a factor that 0 would switch off is open at 0.
_FIELDS = {
    "fail_operational": ("-", 0.0, 1.0, False, False, "1: one lost instrument degrades the mode (its substitute); "
                         "0: every fault ends in the controlled stop"),
    "load_pin_lost_speed_rad_s": ("rad/s", 0.0, math.inf, False, True, "the drum's speed limit without the load pin "
                                  "(inf: none): the hydraulic drive's dynamic tension undamped "
                                  "(docs/degraded_modes.md)"),
    "inclinometer_lost_speed_rad_s": ("rad/s", 0.0, math.inf, False, True, "the drum's speed limit on the substitute "
                                      "angle: a slower approach to the landing (docs/degraded_modes.md)"),
    "cable_l4_m": ("m", 0.0, math.inf, True, False, "the design's hinge-to-span-anchor length l4 "
                   "(dynamics.Parameters)"),
    "cable_l6_m": ("m", 0.0, math.inf, True, False, "the design's hinge-to-sheave length l6 (dynamics.Parameters)"),
    "cable_gamma6_rad": ("rad", -math.pi, math.pi, False, False, "the design's angle H-F-G2 (dynamics.Parameters)"),
    "drum_radius_m": ("m", 0.0, math.inf, True, False, "the design's drum radius R_t (dynamics.Parameters)"),
    "centroid_offset_rad": ("rad", -math.pi, math.pi, False, False, "γ1 + γ5: the centroid line against the hinge "
                            "angle"),
    "compliance_m_N": ("m/N", 0.0, math.inf, False, False, "the design cable's compliance 1/k_c (dynamics.Parameters)"),
    "compliance_prior_rel": ("-", 0.0, math.inf, False, False, "the compliance's prior 1σ, relative: k_c's ±30 % "
                             "(robustness.FACTORS) as 1σ, wider than the range's own 0.17: a prior that never binds"),
    "angle_prior_rad": ("rad", 0.0, math.inf, False, False, "the hinge angle offset's prior 1σ: γ6's ±2 mrad "
                        "uniform (1σ 1.15 mrad, robustness.FACTORS) and the site's rest pitch: 2 mrad, the offsets "
                        "losses at 1 s landed with reaching 4.7 mrad over the drawn bridges and sites "
                        "(docs/degraded_modes.md)"),
    "length_prior_m": ("m", 0.0, math.inf, False, False, "the length constant's prior 1σ: unknown before the first "
                       "sample (3 m: more than the cable's whole change of length)"),
    "angle_noise_rad": ("rad", 0.0, math.inf, False, False, "the span inclinometer's noise 1σ (controllers.SENSORS)"),
    "chassis_noise_rad": ("rad", 0.0, math.inf, False, False, "the chassis inclinometer's noise 1σ "
                          "(controllers.SENSORS)"),
    "tension_noise_N": ("N", 0.0, math.inf, False, False, "the load pin's noise 1σ (controllers.SENSORS)"),
    "model_error_m": ("m", 0.0, math.inf, False, False, "the cable model's own error 1σ in length, beside the "
                      "readings' noise (MODEL_ERROR_M)"),
    "angle_lag_s": ("s", 0.0, 1.0, False, False, "the span inclinometer's delay less the encoder's: the drum read "
                    "back by it"),
    "landing_beta_rad": ("rad", 0.0, math.pi, False, False, "the design's hinge angle β at horizontal (the "
                         "substitute's landing sensitivity)"),
    "landing_tension_N": ("N", 0.0, math.inf, False, False, "the design's static tension at horizontal (ditto)"),
    "landing_sigmas": ("-", 0.0, math.inf, True, False, "the substitute's landing tolerance in units of the "
                       "calibration's 1σ at the landing (LANDING_SIGMAS; 0 would latch the least whatever the "
                       "calibration)"),
    "landing_tolerance_min_rad": ("rad", 0.0, math.inf, False, False, "the least landing tolerance on the "
                                  "substitute: the nominal (INCLINOMETER_LOST_LANDING_RAD)"),
    "landing_tolerance_max_rad": ("rad", 0.0, math.inf, False, False, "the widest landing tolerance the substitute "
                                  "may latch; beyond it a loss stops (INCLINOMETER_LOST_LANDING_MAX_RAD)"),
    "innovation_alpha": ("-", 0.0, 1.0, True, False, "the innovations' moving mean's weight per sample (tick/time "
                         "constant; 0 would hold the mean at 0 and pass every substitute)"),
    "consistency_sigmas": ("-", 0.0, math.inf, True, False, "the consistency check's threshold "
                           "(CONSISTENCY_SIGMAS)"),
}
#: The redundancy's numbers in the safety function's config (`controllers.safety.CONFIG_FIELDS`), in order.
REDUNDANCY_FIELDS: tuple[str, ...] = tuple(_FIELDS)
#: Each field's unit, allowed range (its ends) and one-line reason (the PLC FMU's parameters).
FIELD_SPECS = dict(_FIELDS)


@dataclass(frozen=True)
class RedundancyConfig:
    """The degraded modes' configuration: whether they are on, their speed limits, the substitute's model.

    Parameters
    ----------
    fail_operational : bool
        True: one lost instrument degrades the mode; False: every fault stops (the default).
    load_pin_lost_speed_rad_s, inclinometer_lost_speed_rad_s : float
        The drum's speed limit [rad/s] in those modes (inf: none).
    cable_l4_m, cable_l6_m, cable_gamma6_rad, drum_radius_m, centroid_offset_rad, compliance_m_N : float
        The design bridge's cable geometry, drum radius, γ1 + γ5 and 1/k_c.
    compliance_prior_rel, angle_prior_rad, length_prior_m : float
        The calibration's prior 1σ of its three parameters.
    angle_noise_rad, chassis_noise_rad, tension_noise_N : float
        The instruments' noise 1σ.
    model_error_m : float
        The cable model's own error 1σ [m] (`MODEL_ERROR_M`).
    angle_lag_s : float
        The span inclinometer's delay less the encoder's [s].
    landing_beta_rad, landing_tension_N : float
        The design's hinge angle and static tension at horizontal.
    landing_sigmas : float
        The substitute's landing tolerance in units of the calibration's 1σ at the landing [-].
    landing_tolerance_min_rad, landing_tolerance_max_rad : float
        The least and the widest landing tolerance [rad] the substitute latches; wider than the widest: a stop.
    innovation_alpha : float
        The innovations' moving mean's weight per sample [-].
    consistency_sigmas : float
        The consistency threshold [σ].
    """

    fail_operational: bool = False
    load_pin_lost_speed_rad_s: float = math.inf
    inclinometer_lost_speed_rad_s: float = math.inf
    cable_l4_m: float = 1.0
    cable_l6_m: float = 1.0
    cable_gamma6_rad: float = 0.0
    drum_radius_m: float = 1.0
    centroid_offset_rad: float = 0.0
    compliance_m_N: float = 0.0
    compliance_prior_rel: float = 0.3
    angle_prior_rad: float = 0.002
    length_prior_m: float = 3.0
    angle_noise_rad: float = 0.0
    chassis_noise_rad: float = 0.0
    tension_noise_N: float = 0.0
    model_error_m: float = 0.0
    angle_lag_s: float = 0.0
    landing_beta_rad: float = math.pi / 2
    landing_tension_N: float = 0.0
    landing_sigmas: float = LANDING_SIGMAS
    landing_tolerance_min_rad: float = INCLINOMETER_LOST_LANDING_RAD
    landing_tolerance_max_rad: float = INCLINOMETER_LOST_LANDING_MAX_RAD
    innovation_alpha: float = 0.01
    consistency_sigmas: float = CONSISTENCY_SIGMAS

    def __post_init__(self) -> None:
        check_flag("fail_operational", self.fail_operational)
        for f in fields(self):
            if f.name == "fail_operational":
                continue
            unit, low, high, low_open, infinite, _ = _FIELDS[f.name]
            check_number(f.name, unit, getattr(self, f.name), low, high, low_open=low_open,
                         high_open=high == math.inf and not infinite)

    @classmethod
    def of_design(cls, params, sensors: dict[str, Sensor], top_speed_rad_s: float,
                  load_pin_lost_fraction: float, inclinometer_lost_fraction: float) -> "RedundancyConfig":
        """The substitute's model on a design bridge, its instruments and the drive's reduced speeds.

        Parameters
        ----------
        params : dynamics.Parameters
            The design bridge.
        sensors : dict of str to Sensor
            The instruments (their noise and delays).
        top_speed_rad_s : float
            The schedule's top drum speed [rad/s].
        load_pin_lost_fraction, inclinometer_lost_fraction : float
            The modes' speed limits as fractions of it (inf: none).

        Returns
        -------
        RedundancyConfig
            Fail-operational.
        """
        end_omega = params.end_centroid_angle_rad + params.gamma1 + params.gamma5
        beta = end_omega + params.gamma6
        length = math.sqrt(params.l6 ** 2 + params.l4 ** 2 + 2 * params.l4 * params.l6 * math.cos(beta))
        lever = params.l4 * params.l6 * math.sin(beta) / length
        tension = params.m_b * params.gravity_m_s2 * params.l5 * math.cos(params.end_centroid_angle_rad) / lever
        incl = sensors["span_inclinometer"]
        return cls(True, load_pin_lost_fraction * top_speed_rad_s, inclinometer_lost_fraction * top_speed_rad_s,
                   params.l4, params.l6, params.gamma6, params.R_t, params.gamma1 + params.gamma5, 1.0 / params.k_c,
                   angle_noise_rad=incl.noise_std, chassis_noise_rad=sensors["chassis_level"].noise_std,
                   tension_noise_N=sensors["load_pin"].noise_std, model_error_m=MODEL_ERROR_M,
                   angle_lag_s=max(incl.delay_s - sensors["drum_encoder"].delay_s, 0.0), landing_beta_rad=beta,
                   landing_tension_N=tension,
                   innovation_alpha=min(incl.sample_time_s / INNOVATION_TIME_CONSTANT_S, 1.0))

    def vector(self) -> list[float]:
        """The numbers the safety function's config takes.

        Returns
        -------
        list of float
            In `REDUNDANCY_FIELDS` order (fail_operational as 0 or 1).
        """
        return [float(getattr(self, name)) for name in REDUNDANCY_FIELDS]


def initial_calibration(config) -> list[float]:
    """The calibration before any reading: the design's values, the prior's covariance (config symbolic or not)."""
    return [0.0, 0.0, 0.0, config.length_prior_m ** 2, 0.0, 0.0, 0.0, config.compliance_prior_rel ** 2, 0.0,
            0.0, 0.0, config.angle_prior_rad ** 2]


def cable_length_m(k, beta):
    """The cable's length [m] at a hinge angle β [rad] (eq. 6 of the paper, `dynamics.model`)."""
    return ca.sqrt(k.cable_l6_m ** 2 + k.cable_l4_m ** 2 + 2 * k.cable_l4_m * k.cable_l6_m * ca.cos(beta))


def _lever_m(k, beta):
    """−dL/dβ [m]: the cable's lever arm about the hinge."""
    return k.cable_l4_m * k.cable_l6_m * ca.sin(beta) / cable_length_m(k, beta)


def _hinge_angle(k, length):
    """The hinge angle β [rad] of a cable length [m] (the inverse of `cable_length_m` on [0, π])."""
    c = (length ** 2 - k.cable_l6_m ** 2 - k.cable_l4_m ** 2) / (2 * k.cable_l4_m * k.cable_l6_m)
    return ca.acos(ca.fmin(ca.fmax(c, -1.0), 1.0))


def substitute_angle_rad(k, cal, drum_rad, tension_N, chassis_rad, slope_rad):
    """The span's centroid angle [rad] from the drum, the tension and the chassis, on the calibrated cable.

    Parameters
    ----------
    k : object
        The configuration's fields (`RedundancyConfig`'s, as symbols or numbers) by attribute.
    cal : sequence
        The calibration (`CALIBRATION`'s first three: length constant, relative compliance, angle offset).
    drum_rad, tension_N, chassis_rad, slope_rad : casadi.SX or float
        The drum's angle from its start, the load pin, the chassis inclinometer against gravity and the slope the
        interlock measured.

    Returns
    -------
    casadi.SX
        The angle.
    """
    length = cal[0] + k.drum_radius_m * drum_rad + k.compliance_m_N * tension_N * (1.0 + cal[1])
    return _hinge_angle(k, length) - k.cable_gamma6_rad + cal[2] + chassis_rad - k.centroid_offset_rad - slope_rad


def calibration_update(k, cal, angle_rad, drum_rad, tension_N, chassis_rad, slope_rad):
    """One recursive least-squares step of the calibration on a healthy sample, and its normalised innovation.

    The regression: L(ω̂ + γ6) − R_t·drum − T/k_c = c + (T/k_c)·κ − lever·ε, with ω̂ = θ − chassis + γ1 + γ5
    + slope from the readings; its noise the readings' (the angles' through the lever, the tension's through
    1/k_c) and the model's own (`MODEL_ERROR_M`).

    Parameters
    ----------
    k : object
        The configuration's fields by attribute.
    cal : list
        The calibration (`CALIBRATION`: parameters then the covariance, row-major).
    angle_rad, drum_rad, tension_N, chassis_rad, slope_rad : casadi.SX
        The span inclinometer, the drum's angle from its start (read back to the inclinometer's sample), the load
        pin, the chassis inclinometer, the measured slope.

    Returns
    -------
    tuple of list and casadi.SX
        The new calibration and the innovation in units of its standard deviation.
    """
    theta = ca.vertcat(*cal[:3])
    P = ca.reshape(ca.vertcat(*cal[3:]), 3, 3).T
    beta = angle_rad - chassis_rad + k.centroid_offset_rad + slope_rad + k.cable_gamma6_rad
    lever = _lever_m(k, beta)
    stretch = k.compliance_m_N * tension_N
    y = cable_length_m(k, beta) - k.drum_radius_m * drum_rad - stretch
    phi = ca.vertcat(1.0, stretch, -lever)
    R = lever ** 2 * (k.angle_noise_rad ** 2 + k.chassis_noise_rad ** 2) + (k.compliance_m_N * k.tension_noise_N) ** 2 \
        + k.model_error_m ** 2
    S = R + ca.dot(phi, ca.mtimes(P, phi))
    gain = ca.mtimes(P, phi) / S
    innovation = y - ca.dot(phi, theta)
    theta = theta + gain * innovation
    P = P - ca.mtimes(gain, ca.mtimes(phi.T, P))
    P = 0.5 * (P + P.T)
    return ca.vertsplit(theta) + ca.vertsplit(ca.reshape(P.T, 9, 1)), innovation / ca.sqrt(S)


def landing_sigma_rad(k, cal):
    """The calibration's 1σ of the substitute angle at the landing [rad] (its covariance through the angle's
    gradient at the design's horizontal).

    Parameters
    ----------
    k : object
        The configuration's fields by attribute.
    cal : list
        The calibration (`CALIBRATION`).

    Returns
    -------
    casadi.SX
        The standard deviation.
    """
    P = ca.reshape(ca.vertcat(*cal[3:]), 3, 3).T
    lever = _lever_m(k, k.landing_beta_rad)
    g = ca.vertcat(-1.0 / lever, -k.compliance_m_N * k.landing_tension_N / lever, 1.0)
    return ca.sqrt(ca.fmax(ca.dot(g, ca.mtimes(P, g)), 0.0))
