"""Triggered schedule files (robust_schedule.json): what a drive may follow loads back exactly; what it must not is
refused with a ScheduleError naming the file and the row, or the field (docs/reliability.md)."""
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dynamics import DEFAULT, RPM_TO_RAD_S
from dynamics.errors import InputError
from ocp import Limits, ScheduleError
from ocp.robust import TriggeredSchedule

LIMITS = Limits(engine_rpm_max=1800.0, engine_rpm_rate_max=500.0)
PER_RPM = RPM_TO_RAD_S / DEFAULT.transmission_ratio


def to_hold(top_rpm: float, cruise_s: float, hold_fraction: float, trigger_rad: float, stop_rpm_s: float,
            ramp_rpm_s: float = 400.0) -> TriggeredSchedule:
    """Up to top_rpm at ramp_rpm_s, a cruise, down to a hold speed; the trigger and the ramp to rest."""
    hold = hold_fraction * top_rpm
    t_up, t_down = top_rpm / ramp_rpm_s, (top_rpm - hold) / ramp_rpm_s
    t = np.cumsum([0.0, t_up, cruise_s, max(t_down, 0.1)])
    return TriggeredSchedule(t, np.array([0.0, top_rpm, top_rpm, hold]) * PER_RPM, trigger_rad, stop_rpm_s * PER_RPM,
                             DEFAULT, LIMITS)


schedules = st.builds(to_hold, st.floats(min_value=700.0, max_value=1800.0), st.floats(min_value=0.5, max_value=60.0),
                      st.floats(min_value=0.05, max_value=1.0), st.floats(min_value=1e-3, max_value=0.2),
                      st.floats(min_value=10.0, max_value=500.0))
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@SETTINGS
@given(schedules)
def test_a_followable_triggered_schedule_round_trips_through_json(tmp_path, schedule):
    assert schedule.limit_breaches() == []
    schedule.to_json(tmp_path / "s.json", what="a test", operating_range={"head_wind_max_m_s": 5.1})
    loaded = TriggeredSchedule.from_json(tmp_path / "s.json")
    np.testing.assert_array_equal(loaded.t_s, schedule.t_s)
    np.testing.assert_array_equal(loaded.drum_speed_rad_s, schedule.drum_speed_rad_s)
    assert (loaded.trigger_angle_rad, loaded.stop_deceleration_rad_s2) == (schedule.trigger_angle_rad,
                                                                             schedule.stop_deceleration_rad_s2)
    assert loaded.params == DEFAULT and loaded.limits == LIMITS and loaded.variant == schedule.variant
    assert json.loads((tmp_path / "s.json").read_text())["operating_range"] == {"head_wind_max_m_s": 5.1}


def _consistent(data: dict) -> dict:
    """The file's derived entries made to agree with its drum speeds and deceleration (a corruption of the truth)."""
    speed = np.array(data["drum_speed_rad_s"])
    return {**data, "engine_rpm": (speed / PER_RPM).tolist(), "hold_speed_rad_s": float(speed[-1]),
            "ramp_duration_s": float(speed[-1]) / data["stop_deceleration_rad_s2"]}


@SETTINGS
@given(schedules, st.data())
def test_every_kind_of_corrupted_triggered_file_is_refused_naming_the_row(tmp_path, schedule, data):
    schedule.to_json(tmp_path / "s.json")
    good = json.loads((tmp_path / "s.json").read_text())
    rows = len(good["t_s"])
    k = data.draw(st.integers(min_value=1, max_value=rows - 1), label="row")  # any row after the start
    kind = data.draw(st.sampled_from(["hoist", "overspeed", "tiny_ramp", "huge_time", "rpm_edit", "hold_edit"]),
                     label="kind")
    bad = dict(good, drum_speed_rad_s=list(good["drum_speed_rad_s"]), t_s=list(good["t_s"]),
               engine_rpm=list(good["engine_rpm"]))
    if kind == "hoist":
        bad["drum_speed_rad_s"][k] = -1.0
        bad, words = _consistent(bad), [f"row {k + 1}", "hoist"]
        if k == rows - 1:  # the hold speed: a table that ends backwards is no triggered schedule
            words = ["hold speed > 0"]
    elif kind == "overspeed":
        bad["drum_speed_rad_s"][k] *= 3.0 * 1800.0 / good["engine_rpm"][k]
        bad, words = _consistent(bad), [f"row {k + 1}", "engine_rpm_max = 1800"]
    elif kind == "tiny_ramp":  # a 1e-9 rad/s² stop: a ramp of 1e9 s
        bad, words = _consistent({**bad, "stop_deceleration_rad_s2": 1e-9}), ["stop_deceleration_rad_s2 1e-09",
                                                                               "longer than 3600 s"]
    elif kind == "huge_time":  # the table stretched to 1e7 s
        bad["t_s"] = [t * 1e7 / good["t_s"][-1] for t in good["t_s"]]
        first = next(i for i, t in enumerate(bad["t_s"]) if t > 3600.0)
        words = [f"row {first + 1}", "longer than 3600 s"]
    elif kind == "rpm_edit":  # engine rpm edited by hand, drum speed left: the drum speed is the truth
        bad["engine_rpm"][k] = good["engine_rpm"][k] * 0.5
        words = [f"row {k + 1}", "engine_rpm", "disagrees with drum_speed_rad_s"]
    else:
        bad["hold_speed_rad_s"] = good["hold_speed_rad_s"] * 0.5
        words = ["hold_speed_rad_s", "disagrees with drum_speed_rad_s's last row"]
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(ScheduleError) as info:
        TriggeredSchedule.from_json(tmp_path / "bad.json")
    assert str(tmp_path / "bad.json") in str(info.value)
    for word in words:
        assert word in str(info.value), (kind, str(info.value))


@pytest.mark.parametrize("content, words", [
    ("{", ["not JSON"]),
    ("[1, 2]", ["not a triggered schedule", "JSON list"]),
    ('{"t_s": [0, 1]}', ["not a triggered schedule written by TriggeredSchedule.to_json", "KeyError"]),
])
def test_a_file_that_is_not_a_triggered_schedule_is_named(tmp_path, content, words):
    (tmp_path / "x.json").write_text(content)
    with pytest.raises(ScheduleError) as info:
        TriggeredSchedule.from_json(tmp_path / "x.json")
    assert str(tmp_path / "x.json") in str(info.value) and all(w in str(info.value) for w in words), str(info.value)


@pytest.mark.parametrize("edit, words", [
    (lambda d: d.update(ramp_duration_s=d["ramp_duration_s"] * 2), ["ramp_duration_s", "disagrees"]),
    (lambda d: d["model"].update(cable="elastic"), ["cable: must be one of"]),
    (lambda d: d["limits"].update(engine_rpm_max=1000.0), ["row 2", "engine_rpm_max = 1000"]),
    (lambda d: d.update(_consistent({**d, "stop_deceleration_rad_s2": 10.0})),
     ["the ramp to rest", "engine_rpm_rate_max = 500"]),
    (lambda d: d.update(trigger_angle_rad=0.5), ["trigger_angle_rad [rad], allowed (0, 0.2]"]),
])
def test_bad_fields_of_a_triggered_file_are_refused(tmp_path, edit, words):
    to_hold(1500.0, 20.0, 0.5, 0.03, 300.0).to_json(tmp_path / "s.json")
    data = json.loads((tmp_path / "s.json").read_text())
    edit(data)
    (tmp_path / "s.json").write_text(json.dumps(data))
    with pytest.raises(ScheduleError) as info:
        TriggeredSchedule.from_json(tmp_path / "s.json")
    assert all(w in str(info.value) for w in words), str(info.value)


def test_extra_fields_may_not_overwrite_the_schedule(tmp_path):
    with pytest.raises(InputError, match=r"\['t_s'\] are the schedule's own keys"):
        to_hold(1500.0, 20.0, 0.5, 0.03, 300.0).to_json(tmp_path / "s.json", t_s=[0.0])


@pytest.mark.parametrize("field, value", [("trigger_angle_rad", "0.05"), ("stop_deceleration_rad_s2", "1.0"),
                                          ("trigger_angle_rad", True)])
def test_a_trigger_or_ramp_that_is_not_a_number_is_an_input_error_naming_it(field, value):
    good = to_hold(1800.0, 10.0, 0.3, 0.05, 400.0)
    fields = {"trigger_angle_rad": good.trigger_angle_rad, "stop_deceleration_rad_s2": good.stop_deceleration_rad_s2,
              field: value}
    with pytest.raises(InputError, match=field):
        TriggeredSchedule(good.t_s, good.drum_speed_rad_s, params=DEFAULT, limits=LIMITS, **fields)


def test_numpy_numbers_in_range_are_taken_as_a_trigger():
    good = to_hold(1800.0, 10.0, 0.3, 0.05, 400.0)
    again = TriggeredSchedule(good.t_s, good.drum_speed_rad_s, np.float32(0.05), np.float64(good.stop_deceleration_rad_s2),
                              DEFAULT, LIMITS)
    assert again.trigger_angle_rad == pytest.approx(0.05)
