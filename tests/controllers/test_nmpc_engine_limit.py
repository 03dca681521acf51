"""The NMPC's tracking law never runs the engine past the limits' engine_rpm_max to catch up on its plan: the drum
falls behind a plan that starts at the engine's ramp limit, and a plan at its top speed is then followed at the top
speed the ratio the loop believes allows (the plan's own speed is never cut). Where the first re-plans are not taken
(IPOPT's primal start not converged, or dropped under load), an uncut catch-up would ask past it."""
import math

import numpy as np
import pytest

from controllers import ENGINE, HYDRAULIC
from controllers.loop import SETPOINT_ALLOWANCE
from controllers.nmpc import TRACKING_CONFIG, NmpcDrive, tracking_law_function
from controllers.plc import LAW_MEMORY
from controllers.safety import READING_INSTRUMENTS
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator
from ocp.run_check import drive_breaches

#: The bridge of the study's breaches: a ratio 0.3 % above the design's (the EKF finds it within a second or two).
RATIO_UP = DEFAULT.replace(transmission_ratio=1.003 * DEFAULT.transmission_ratio)
RPM_TO_RAD_S = 2.0 * math.pi / 60.0


@pytest.fixture(scope="module")
def design(nominal_optimum):
    return nominal_optimum[1]


def _law_command(speed_ahead_rad_s: float, angle_error_rad: float, top_rad_s: float, t_s: float = 20.0) -> float:
    """The law's command at a tick with the encoder reading the planned angle minus angle_error_rad."""
    readings = np.zeros(3 * len(READING_INSTRUMENTS))
    k = list(READING_INSTRUMENTS).index("encoder")
    readings[3 * k:3 * k + 3] = (100.0 - angle_error_rad, 1.0, 1.0)
    config = {"lead_s": 0.35, "plan_end_s": 55.0, "speed_ahead_rad_s": speed_ahead_rad_s, "angle_rad": 100.0,
              "top_speed_rad_s": top_rad_s, "end_angle_rad": 0.0, "span_per_drum_rad_rad": 0.02,
              "approach_decel_rad_s2": 0.28, "approach_latency_s": 0.01}  # no span reading: no approach bound
    out = tracking_law_function()(t_s, readings, np.zeros(len(LAW_MEMORY)), [config[name] for name in TRACKING_CONFIG])
    return float(out[0])


def test_the_catch_up_stops_at_the_top_speed_and_the_plan_s_own_speed_passes():
    top = 1.25
    assert _law_command(1.20, 0.04, top) == pytest.approx(1.20 + 0.04)  # below the top: the whole catch-up
    assert _law_command(1.24, 0.04, top) == top  # the catch-up cut at the top
    assert _law_command(1.26, 0.04, top) == 1.26  # a plan above the top (another ratio's) is followed as planned
    assert _law_command(1.24, -0.04, top) == pytest.approx(1.24 - 0.04)  # ahead of the plan: slowed as before
    assert _law_command(0.0, 0.0, top, t_s=56.0) == pytest.approx(0.015)  # past the plan's end: the creep


def test_the_top_speed_is_engine_rpm_max_through_the_ratio_believed_at_the_last_re_plan(design):
    """engine_rpm_max / ratio at the drum, the design's ratio until the first re-plan's takeover, then the one the
    loop believed at that re-plan; none on a hydraulic drive (its own top speed clips it)."""
    drive = NmpcDrive(Simulator(RATIO_UP), design, ENGINE, seed=25, max_iterations=1, replan_budget="iterations")
    trajectory = drive.simulator.run(drive.closed_loop().feedback_law()[0], t_max_s=1.6, events=())
    controller, rpm_max = drive.controller, drive.limits.engine_rpm_max
    believed = drive.controller.state.next_top_speed_rad_s
    top = controller.law_config(np.array([0.5, 1.0, 1.995, 2.0, 3.0]))[:, TRACKING_CONFIG.index("top_speed_rad_s")]
    design_top = rpm_max * RPM_TO_RAD_S / DEFAULT.transmission_ratio
    np.testing.assert_allclose(top, [design_top] * 3 + [believed] * 2, rtol=1e-12)
    assert [r.t_s for r in drive.replans] == pytest.approx([1.0]) and trajectory.t_s[-1] == pytest.approx(1.6)
    ratio = rpm_max * RPM_TO_RAD_S / believed  # the ratio believed at 1 s: the EKF's, already above the design's
    assert 1.0 < ratio / DEFAULT.transmission_ratio < 1.01
    hydraulic = NmpcDrive(Simulator(RATIO_UP), design, HYDRAULIC, seed=25)
    assert hydraulic.controller.law_config(np.array([1.0]))[0, TRACKING_CONFIG.index("top_speed_rad_s")] == math.inf


def test_a_plan_followed_past_failed_re_plans_keeps_the_engine_limit(design):
    """Every re-plan fails (one IPOPT iteration): the design's plan followed on a bridge of another ratio. The drum
    falls behind it on the start's ramp; the first 8 s, through the ramp and the catch-up after it, keep
    engine_rpm_max within the verification's tolerance (before: 1843 rpm at 4.3 s)."""
    drive = NmpcDrive(Simulator(RATIO_UP), design, ENGINE, seed=25, max_iterations=1, replan_budget="iterations")
    trajectory = drive.simulator.run(drive.closed_loop().feedback_law()[0], t_max_s=8.0, events=())
    assert drive.replans and not any(r.used for r in drive.replans)
    assert drive_breaches(trajectory, drive.limits) == []
    plan_angle = design.collocation.sample(np.array([3.8]))[0, -2]
    behind_rad = plan_angle - trajectory["drum_angle_rad"][np.searchsorted(trajectory.t_s, 3.8)]
    assert behind_rad > 0.01  # it had fallen behind the plan on the ramp
    assert trajectory.engine_rpm.max() > 0.995 * drive.limits.engine_rpm_max  # and ran at the top speed


def test_lost_encoder_counts_before_their_index_mark_cannot_run_the_engine_past_its_limit(design):
    """100 counts lost at 8.86 s, seen at the next index mark ~3 s later: meanwhile the filter reads the encoder's
    jump as another ratio and the command turned into rpm with it asks ~2007 rpm; the loop's setpoint limiter keeps
    the engine at engine_rpm_max (the tracking law's own cut is in drum speed, through the ratio of the last
    re-plan, so it cannot see the filter's ratio move)."""
    from controllers import Fault

    drive = NmpcDrive(Simulator(DEFAULT), design, ENGINE, seed=1, replan_budget="iterations",
                      faults=(Fault("drum_encoder", "lost_counts", 8.86, 100.0),))
    rpm_max, top = drive.limits.engine_rpm_max, {}
    for limiter in (True, False):
        loop = drive.closed_loop()
        if not limiter:
            loop.engine_rpm_max = math.inf
        result = loop.run(drive.horizon_s)
        assert result.mode == "encoder_lost"
        top[limiter] = float(np.max(result.run.trajectory.engine_rpm))
    assert top[False] > 1.1 * rpm_max and top[True] <= rpm_max * (1.0 + SETPOINT_ALLOWANCE)
