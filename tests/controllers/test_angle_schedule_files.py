"""Angle-schedule files: what a drive may follow loads back; what it must not (an overspeed, a ramp too steep,
an edited column, a hoisting or a missing speed) is refused with a ScheduleError naming the file and the row, as
the rpm schedules' are (tests/ocp/test_schedule_files.py)."""
import dataclasses
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controllers import ENGINE, HYDRAULIC, AngleSchedule, AutomationDrive, verify_automation
from controllers.loop import SETPOINT_ALLOWANCE
from dynamics import DEFAULT, RPM_TO_RAD_S, Simulator
from ocp import Limits, ScheduleError

LIMITS = Limits(engine_rpm_max=1800.0, engine_rpm_rate_max=500.0)
PER_RPM = RPM_TO_RAD_S / DEFAULT.transmission_ratio  # drum rad/s per engine rpm


def angle_schedule(top_rpm: float, rows: int, ramp_rpm_s: float, slow_rad: float) -> AngleSchedule:
    """A followable schedule: a start ramp to top_rpm, then the top speed until slow_rad above horizontal, then
    linear in the angle to rest."""
    angle = 0.2 * (1.0 - np.linspace(0.0, 1.0, rows)) ** 2
    speed = top_rpm * PER_RPM * np.minimum(1.0, angle / slow_rad)
    start_t = np.linspace(0.0, top_rpm / ramp_rpm_s, 6)
    return AngleSchedule(angle, speed, start_t, start_t * ramp_rpm_s * PER_RPM, 0.01, DEFAULT, LIMITS)


schedules = st.builds(angle_schedule, st.floats(min_value=100.0, max_value=1800.0), st.integers(10, 300),
                      st.floats(min_value=50.0, max_value=500.0), st.floats(min_value=0.001, max_value=0.1))
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
KINDS = ("overspeed", "ramp", "edited", "hoist", "nan")


@SETTINGS
@given(schedules)
def test_a_followable_angle_schedule_round_trips_through_json_and_csv(tmp_path, schedule):
    schedule.to_json(tmp_path / "s.json")
    again = AngleSchedule.from_json(tmp_path / "s.json")
    for name in ("span_angle_rad", "drum_speed_rad_s", "start_t_s", "start_drum_speed_rad_s"):
        np.testing.assert_array_equal(getattr(again, name), getattr(schedule, name))
    assert again.limits == LIMITS and again.params == DEFAULT
    schedule.to_csv(tmp_path / "s.csv")
    table = AngleSchedule.from_csv(tmp_path / "s.csv", again)
    np.testing.assert_allclose(table.span_angle_rad, schedule.span_angle_rad, atol=1e-9)
    np.testing.assert_allclose(table.engine_rpm, schedule.engine_rpm, atol=1e-4)
    np.testing.assert_array_equal(table.start_t_s, schedule.start_t_s)


#: An edit of a row's engine rpm [rpm] well beyond the 0.1 % the loaders allow (of 1800 rpm, or of the top speed).
EDIT_RPM = 50.0

def _corrupt_json(data: dict, kind: str, row: int) -> list[str]:
    """Corrupt a to_json file's data in place; the words the refusal must hold."""
    speed, rpm = data["drum_speed_rad_s"], data["engine_rpm"]
    if kind == "overspeed":  # both columns, consistently: only the limit is broken
        speed[row], rpm[row] = 3 * 1800.0 * PER_RPM, 3 * 1800.0
        return [f"row {row + 1}:", "engine_rpm_max = 1800 rpm"]
    if kind == "ramp":  # the start ramp twenty times as steep: above 500 rpm/s from any drawn ramp
        data["start_t_s"] = [t / 20 for t in data["start_t_s"]]
        return ["start ramp rows 1-2", "engine_rpm_rate_max = 500 rpm/s"]
    if kind == "edited":  # engine rpm edited by hand, the drum speed (the JSON's truth) left
        rpm[row] += EDIT_RPM
        return [f"row {row + 1}:", "disagrees with drum_speed_rad_s"]
    if kind == "hoist":
        speed[row], rpm[row] = -1.0, -1.0 / PER_RPM
        return [f"row {row + 1}:", "hoist"]
    speed[row] = float("nan")
    return [f"row {row + 1}:", "not finite"]


@SETTINGS
@given(schedules, st.sampled_from(KINDS), st.data())
def test_every_kind_of_bad_json_row_is_refused_with_file_and_row(tmp_path, schedule, kind, data):
    schedule.to_json(tmp_path / "s.json")
    content = json.loads((tmp_path / "s.json").read_text())
    row = data.draw(st.integers(0, schedule.span_angle_rad.size - 2), label="row")  # a row where the drum turns
    words = _corrupt_json(content, kind, row)
    (tmp_path / "bad.json").write_text(json.dumps(content))
    with pytest.raises(ScheduleError) as info:
        AngleSchedule.from_json(tmp_path / "bad.json")
    message = str(info.value)
    assert message.startswith(f"{tmp_path / 'bad.json'}: ") and all(w in message for w in words), (kind, message)


def _corrupt_csv(lines: list[str], kind: str, row: int) -> tuple[list[str], list[str]]:
    """Corrupt data row `row` (0 = the first) of a to_csv file's lines; the words the refusal must hold."""
    angle, speed, rpm = lines[row + 1].split(",")
    if kind == "overspeed":
        speed, rpm, words = f"{3 * 1800.0 * PER_RPM:.9f}", "5400.0000", ["engine_rpm_max = 1800 rpm"]
    elif kind == "edited":  # engine rpm (the CSV's truth) edited, the drum speed left
        edited = float(rpm) - EDIT_RPM if float(rpm) >= EDIT_RPM else float(rpm) + EDIT_RPM  # no overspeed
        rpm, words = f"{edited:.4f}", ["disagrees with engine_rpm"]
    elif kind == "hoist":
        speed, rpm, words = f"{-300.0 * PER_RPM:.9f}", "-300.0000", ["hoist"]
    else:
        rpm, words = "nan", ["not finite"]
    lines[row + 1] = ",".join((angle, speed, rpm))
    return lines, [f"row {row + 1}:"] + words


@SETTINGS
@given(schedules, st.sampled_from(KINDS), st.data())
def test_every_kind_of_bad_csv_row_is_refused_with_file_and_row(tmp_path, schedule, kind, data):
    schedule.to_csv(tmp_path / "s.csv")
    like = schedule
    if kind == "ramp":  # the CSV holds no ramp: the schedule it is checked with has one too steep
        like = dataclasses.replace(schedule, start_t_s=schedule.start_t_s / 20)
        words = ["start ramp rows 1-2", "engine_rpm_rate_max = 500 rpm/s"]
    else:
        lines = (tmp_path / "s.csv").read_text().splitlines()
        row = data.draw(st.integers(0, schedule.span_angle_rad.size - 2), label="row")
        lines, words = _corrupt_csv(lines, kind, row)
        (tmp_path / "s.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ScheduleError) as info:
        AngleSchedule.from_csv(tmp_path / "s.csv", like)
    message = str(info.value)
    assert message.startswith(f"{tmp_path / 's.csv'}: ") and all(w in message for w in words), (kind, message)


def _scaled(data: dict, factor: float) -> None:
    for name in ("drum_speed_rad_s", "engine_rpm", "start_drum_speed_rad_s"):
        data[name] = [factor * v for v in data[name]]


@pytest.mark.parametrize("edit, words", [
    (lambda d: _scaled(d, 1.15), ["row 1:", "engine_rpm 2070 above engine_rpm_max = 1800 rpm"]),
    (lambda d: _scaled(d, 3.0), ["row 1:", "engine_rpm 5400 above"]),
    (lambda d: _scaled(d, 1000.0), ["row 1:", "engine_rpm 1.8e+06 above"]),
    (lambda d: d.update(start_t_s=[t / 10 for t in d["start_t_s"]]), ["start ramp rows 1-2", "engine_rpm_rate_max"]),
    (lambda d: d["limits"].update(engine_rpm_max=1000.0), ["row 1:", "above engine_rpm_max = 1000 rpm"]),
    (lambda d: d.update(span_angle_rad=d["span_angle_rad"][::-1]), ["row 2:", "decrease strictly"]),
    (lambda d: d.pop("engine_rpm"), ["not an angle schedule"]),
    (lambda d: d.update(start_t_s=[t * 1e6 for t in d["start_t_s"]]), ["start ramp row", "longer than 3600 s"]),
])
def test_unsafe_json_tables_are_refused_naming_the_row(tmp_path, edit, words):
    angle_schedule(1800.0, 50, 500.0, 0.05).to_json(tmp_path / "s.json")
    data = json.loads((tmp_path / "s.json").read_text())
    edit(data)
    (tmp_path / "s.json").write_text(json.dumps(data))
    with pytest.raises(ScheduleError) as info:
        AngleSchedule.from_json(tmp_path / "s.json")
    assert all(w in str(info.value) for w in words), str(info.value)


@pytest.mark.parametrize("content, words", [
    ("", ["row 0", "header", "an empty file"]),
    ("span_angle_rad,drum_speed_rad_s,engine_rpm\n0.1,0,0\n", ["1 data row"]),
    ("span_angle_rad,drum_speed_rad_s,engine_rpm\n0.1,1,1\n0,0\n", ["row 2", "2 values"]),
    ("t_s,engine_rpm,drum_speed_rad_s\n0,0,0\n1,0,0\n", ["header must be span_angle_rad"]),
])
def test_malformed_angle_csv_files_name_the_file_and_row(tmp_path, content, words):
    (tmp_path / "x.csv").write_text(content)
    with pytest.raises(ScheduleError) as info:
        AngleSchedule.from_csv(tmp_path / "x.csv", angle_schedule(1800.0, 50, 500.0, 0.05))
    assert str(tmp_path / "x.csv") in str(info.value) and all(w in str(info.value) for w in words), str(info.value)


def test_a_csv_cut_before_horizontal_is_refused_naming_its_last_row(tmp_path):
    schedule = angle_schedule(1800.0, 50, 500.0, 0.05)
    schedule.to_csv(tmp_path / "s.csv")
    lines = (tmp_path / "s.csv").read_text().splitlines()
    (tmp_path / "s.csv").write_text("\n".join(lines[:-5]) + "\n")  # the drum still turning at the last row
    with pytest.raises(ScheduleError, match="row 45: .* at the end; the table ends at horizontal"):
        AngleSchedule.from_csv(tmp_path / "s.csv", schedule)


@pytest.fixture(scope="module")
def optimum_angle_schedule(nominal_optimum):
    return AngleSchedule.from_solution(nominal_optimum[1])


@pytest.mark.parametrize("actuator", [ENGINE, HYDRAULIC], ids=lambda a: a.name)
def test_verify_automation_fails_an_overspeed_schedule(optimum_angle_schedule, actuator):
    """Built in memory (no loader to refuse it), a table 15 % over its limit is followed; the verification names
    the schedule's breach. On the engine path the loop's setpoint limiter holds the engine at engine_rpm_max, so the
    run itself keeps the limit; a hydraulic drive is clipped by its own top speed."""
    nominal = optimum_angle_schedule
    fast = dataclasses.replace(nominal, drum_speed_rad_s=1.15 * nominal.drum_speed_rad_s,
                               start_drum_speed_rad_s=1.15 * nominal.start_drum_speed_rad_s)
    run, verification = verify_automation(AutomationDrive(Simulator(DEFAULT), fast, actuator, seed=3))
    assert not verification.passed
    problems = verification.engine_problems
    assert any(p.startswith("row 1: engine_rpm 2070 above engine_rpm_max = 1800 rpm") for p in problems), problems
    if actuator is ENGINE:
        assert not any(p.startswith("t = ") and "engine_rpm_max" in p for p in problems), problems
        assert np.max(run.trajectory.engine_rpm) <= 1800.0 * (1.0 + SETPOINT_ALLOWANCE)


def test_verify_automation_passes_the_optimum_s_own_schedule(optimum_angle_schedule):
    _, verification = verify_automation(AutomationDrive(Simulator(DEFAULT), optimum_angle_schedule, ENGINE, seed=3))
    assert verification.passed and verification.engine_problems == []
