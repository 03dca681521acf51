"""The NMPC's approach to horizontal on the measured span angle: the bound by hand, a drum under it stops before
horizontal (a lag drum with its deceleration limit, integrated apart), and a loss of encoder counts after the last
index mark before the landing, unseen, still lands within ±0.1°."""
import math

import numpy as np
import pytest

from controllers import ENGINE, HYDRAULIC, Fault
from controllers.nmpc import APPROACH_DECEL_FRACTION, CREEP_RAD_S, TRACKING_CONFIG, NmpcDrive, tracking_law_function
from controllers.plc import LAW_MEMORY
from controllers.safety import READING_INSTRUMENTS
from dynamics.model import STATE_INDEX
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator
from ocp.constraints import drum_limits
from robustness.closed_loop import FAULT_MAGNITUDES, LANDING_RAD

APPROACH = {"end_angle_rad": 0.01, "span_per_drum_rad_rad": 0.02, "approach_decel_rad_s2": 0.28,
            "approach_latency_s": 0.01}
END = APPROACH["end_angle_rad"]
LAG_S = 0.35


def _command(span_rad: float | None, speed_ahead_rad_s: float = 0.9) -> float:
    """The law's command with the encoder on the plan and the span inclinometer reading span_rad (None: none)."""
    readings = np.zeros(3 * len(READING_INSTRUMENTS))
    tags = list(READING_INSTRUMENTS)
    readings[3 * tags.index("encoder"):3 * tags.index("encoder") + 3] = (100.0, 1.0, 1.0)
    if span_rad is not None:
        readings[3 * tags.index("angle"):3 * tags.index("angle") + 3] = (span_rad, 1.0, 1.0)
    config = {"lead_s": LAG_S, "plan_end_s": 55.0, "speed_ahead_rad_s": speed_ahead_rad_s, "angle_rad": 100.0,
              "top_speed_rad_s": 2.0, **APPROACH}
    out = tracking_law_function()(20.0, readings, np.zeros(len(LAW_MEMORY)), [config[n] for n in TRACKING_CONFIG])
    return float(out[0])


def test_the_bound_is_the_speed_the_drum_stops_from_at_horizontal_by_hand():
    a, delay, s = APPROACH["approach_decel_rad_s2"], APPROACH["approach_latency_s"], APPROACH["span_per_drum_rad_rad"]
    drum_left = 0.02 / s
    by_hand = a * (math.sqrt(delay ** 2 + 2 * drum_left / a) - delay - LAG_S)
    assert _command(END + 0.02) == pytest.approx(by_hand, rel=1e-12) and by_hand < 0.9
    assert _command(END + 0.5) == pytest.approx(0.9)  # far above horizontal: the plan's
    assert _command(END) == pytest.approx(CREEP_RAD_S) == _command(END - 0.01)  # at or past it: the creep
    assert _command(None) == pytest.approx(0.9)  # no span reading: no bound (the safety layer acts on its loss)


def test_a_lagging_drum_under_the_bound_stops_before_horizontal():
    """The drive apart (a first-order lag of 0.35 s, its deceleration limited at the approach's / 0.8), read through
    the inclinometer's delay, from 3 % above the bound at 1° of span above horizontal: the command stepped to 0 once
    the delayed reading is horizontal (the latch), the drum stops within 0.03° past it (the lag's coast from near the
    creep), where the same drum on the bare stopping curve at its limit overshoots by more than the tolerance."""
    limit = APPROACH["approach_decel_rad_s2"] / APPROACH_DECEL_FRACTION
    s, dt = APPROACH["span_per_drum_rad_rad"], 1e-3
    delay_steps = round(APPROACH["approach_latency_s"] / dt)

    def overshoot_deg(law) -> float:
        span, v = END + math.radians(1.0), 1.03 * _command(END + math.radians(1.0), 5.0)
        read = [span] * (delay_steps + 1)  # the inclinometer's readings, the oldest first
        while v > 1e-4:
            command = 0.0 if read[0] <= END else law(read[0])
            v += dt * min(max((command - v) / LAG_S, -limit), limit)
            span -= dt * s * max(v, 0.0)
            read = read[1:] + [span]
        return math.degrees(END - span)

    bounded = overshoot_deg(lambda span: _command(span, 5.0))
    bare = overshoot_deg(lambda span: math.sqrt(2 * limit * (span - END) / s))
    assert bounded < 0.03 < 0.1 < bare, (bounded, bare)


def test_encoder_counts_lost_after_the_last_index_mark_still_land_within_the_tolerance(nominal_optimum):
    """Lost counts are seen at the next index mark; lost after the last one before the landing they are never seen,
    and the drum's angle the tracking follows is wrong by them. The span's own angle ends the approach: the run
    lands within ±0.1° in the nominal mode."""
    design = nominal_optimum[1]
    nominal = NmpcDrive(Simulator(DEFAULT), design, ENGINE, seed=3, replan_budget="iterations")
    run = nominal.closed_loop().run(nominal.horizon_s).run
    drum = run.trajectory.states[:, STATE_INDEX["drum_angle_rad"]]
    turns = np.floor((drum - drum[0]) / (2 * math.pi))
    last_mark_s = float(run.trajectory.t_s[np.nonzero(np.diff(turns) > 0)[0][-1] + 1])
    assert last_mark_s < run.stop_time_s - 2.0  # room for a loss the check cannot see
    fault = Fault("drum_encoder", "lost_counts", last_mark_s + 0.5, FAULT_MAGNITUDES["lost_counts"])
    drive = NmpcDrive(Simulator(DEFAULT), design, ENGINE, seed=3, faults=(fault,), replan_budget="iterations")
    result = drive.closed_loop().run(drive.horizon_s)
    assert result.mode == "nominal" and not [e for e in result.log if e.fault == "lost_counts"]
    assert abs(result.run.end_error_rad) <= LANDING_RAD, math.degrees(result.run.end_error_rad)


@pytest.mark.parametrize("actuator", [ENGINE, HYDRAULIC], ids=["engine", "hydraulic"])
def test_the_drive_s_approach_is_the_safety_layer_s_horizontal_at_a_gentle_deceleration(nominal_optimum, actuator):
    """The law's columns are the drive's approach: the latch's horizontal, the angle schedule's span turn per drum
    turn, the inclinometer's delay; on the engine path 0.8 of the engine's ramp, on the hydraulic winch (whose own
    limit is far above) the plans' own ramp."""
    drive = NmpcDrive(Simulator(DEFAULT), nominal_optimum[1], actuator, seed=3)
    row = dict(zip(TRACKING_CONFIG, drive.controller.law_config(np.array([10.0]))[0]))
    plans_rad_s2 = drum_limits(drive.limits, DEFAULT)[1]
    assert row["end_angle_rad"] == drive.closed_loop().safety.end_angle_rad
    assert row["span_per_drum_rad_rad"] == drive.angle_schedule.span_per_drum_rad_rad
    assert row["approach_latency_s"] == drive.sensors["span_inclinometer"].delay_s
    own_rad_s2 = actuator.accel_limit_rad_s2(DEFAULT)
    want = APPROACH_DECEL_FRACTION * own_rad_s2 if actuator is ENGINE else plans_rad_s2
    assert row["approach_decel_rad_s2"] == pytest.approx(want, rel=1e-12) and want <= plans_rad_s2
