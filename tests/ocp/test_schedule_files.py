"""Schedule files: what a drive may follow loads back exactly; what it must not is refused with a
ScheduleError naming the file, the row and the limit (docs/reliability.md)."""
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dynamics import DEFAULT, RPM_TO_RAD_S
from ocp import EngineRpmSchedule, Limits, RpmSchedule, ScheduleError

LIMITS = Limits(engine_rpm_max=1800.0, engine_rpm_rate_max=500.0)
PER_RPM = RPM_TO_RAD_S / DEFAULT.transmission_ratio


def trapezoid(top_rpm: float, ramp_s: float, cruise_s: float) -> RpmSchedule:
    t = np.array([0.0, ramp_s, ramp_s + cruise_s, 2 * ramp_s + cruise_s])
    return RpmSchedule(t, np.array([0.0, top_rpm, top_rpm, 0.0]) * PER_RPM, DEFAULT, LIMITS)


trapezoids = st.builds(lambda top, cruise: trapezoid(top, top / 400.0, cruise),
                       st.floats(min_value=100.0, max_value=1800.0), st.floats(min_value=0.5, max_value=60.0))
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@SETTINGS
@given(trapezoids)
def test_a_followable_schedule_round_trips_through_csv_and_json(tmp_path, schedule):
    schedule.to_csv(tmp_path / "s.csv")
    schedule.to_json(tmp_path / "s.json")
    for loaded in (RpmSchedule.from_csv(tmp_path / "s.csv", DEFAULT, LIMITS), RpmSchedule.from_json(tmp_path / "s.json")):
        np.testing.assert_allclose(loaded.t_s, schedule.t_s, atol=1e-6)
        np.testing.assert_allclose(loaded.engine_rpm, schedule.engine_rpm, atol=1e-3)
        assert loaded.limits == LIMITS


def _csv_rows(schedule: RpmSchedule) -> list[list[str]]:
    return [[f"{t:.6f}", f"{n:.4f}", f"{w:.9f}"] for t, n, w in zip(schedule.t_s, schedule.engine_rpm,
                                                                    schedule.drum_speed_rad_s)]


def _write_csv(path, rows, header="t_s,engine_rpm,drum_speed_rad_s"):
    path.write_text("\n".join([header] + [",".join(r) for r in rows]) + "\n")


def _speed_row(engine_rpm: float, t: float) -> list[str]:
    return [f"{t:.6f}", f"{engine_rpm:.4f}", f"{engine_rpm * PER_RPM:.9f}"]


@SETTINGS
@given(trapezoids, st.data())
def test_every_kind_of_bad_csv_row_is_refused_with_file_row_and_limit(tmp_path, schedule, data):
    rows = _csv_rows(schedule)
    k = data.draw(st.integers(min_value=1, max_value=len(rows) - 2), label="row")  # an inner row
    t = float(rows[k][0])
    kind = data.draw(st.sampled_from(["hoist", "overspeed", "rate", "cut", "edited", "nan", "time"]), label="kind")
    if kind == "hoist":
        rows[k], words = _speed_row(-300.0, t), [f"row {k + 1}", "hoist"]
    elif kind == "overspeed":
        rows[k], words = _speed_row(3 * 1800.0, t), [f"row {k + 1}", "engine_rpm_max = 1800"]
    elif kind == "rate":  # the top speed 1 ms after the start
        rows, words = [rows[0], _speed_row(float(rows[1][1]), 0.001)] + rows[2:], ["rows 1-2", "engine_rpm_rate_max"]
    elif kind == "cut":  # the file cut at a row boundary, the drum still turning
        rows, words = rows[:k + 1], [f"row {k + 1}", "at its end", "at rest"]
    elif kind == "edited":  # engine rpm edited by hand, drum speed left: the rpm column is the truth
        rows[k][1], words = f"{float(rows[k][1]) * 0.5:.4f}", [f"row {k + 1}", "disagrees with engine_rpm"]
    elif kind == "nan":
        rows[k][1], words = "nan", [f"row {k + 1}", "not finite"]
    else:
        rows[k][0], words = rows[k - 1][0], [f"row {k + 1}", "increase strictly"]
    _write_csv(tmp_path / "bad.csv", rows)
    with pytest.raises(ScheduleError) as info:
        RpmSchedule.from_csv(tmp_path / "bad.csv", DEFAULT, LIMITS)
    assert str(tmp_path / "bad.csv") in str(info.value)
    for word in words:
        assert word in str(info.value), (kind, str(info.value))


@pytest.mark.parametrize("content, words", [
    ("t_s,engine_rpm,drum_speed_rad_s\n", ["0 data row"]),
    ("", ["row 0", "header", "an empty file"]),
    ("t_s,engine_rpm,drum_speed_rad_s\n0,0,0\n1,inf,0\n", ["row 2", "not finite"]),
    ("t_s,engine_rpm,drum_speed_rad_s\n0,0,0\n1,100\n", ["row 2", "2 values"]),
    ("time,rpm\n0,1\n", ["header"]),
])
def test_malformed_csv_files_are_schedule_errors_with_the_file_name(tmp_path, content, words):
    (tmp_path / "x.csv").write_text(content)
    with pytest.raises(ScheduleError) as info:
        RpmSchedule.from_csv(tmp_path / "x.csv", DEFAULT, LIMITS)
    assert str(tmp_path / "x.csv") in str(info.value) and all(w in str(info.value) for w in words)


@pytest.mark.parametrize("edit, words", [
    (lambda d: d["model"].update(cable="elastic"), ["cable: must be one of"]),
    (lambda d: d["model"].update(unilateral="no"), ["unilateral: must be true or false"]),
    (lambda d: d.update(engine_rpm=[0.0, 900.0, 900.0, 0.0]), ["engine_rpm", "disagrees with drum_speed_rad_s"]),
    (lambda d: d.update(drum_speed_rad_s=[0.0, -1.0, -1.0, 0.0], engine_rpm=[0.0, -1 / PER_RPM, -1 / PER_RPM, 0.0]),
     ["row 2", "hoist"]),
    (lambda d: d["limits"].update(engine_rpm_max=1000.0), ["engine_rpm_max = 1000"]),
    (lambda d: d.update(disabled_constraints=["wind"]), ["unknown constraint(s) ['wind']"]),
    (lambda d: d.update(t_s=[1000 * t for t in d["t_s"]]), ["row 4", "longer than 3600 s"]),
])
def test_bad_json_schedules_are_refused(tmp_path, edit, words):
    trapezoid(1500.0, 3.75, 20.0).to_json(tmp_path / "s.json")
    data = json.loads((tmp_path / "s.json").read_text())
    edit(data)
    (tmp_path / "s.json").write_text(json.dumps(data))
    with pytest.raises(ScheduleError) as info:
        RpmSchedule.from_json(tmp_path / "s.json")
    assert all(w in str(info.value) for w in words), str(info.value)


def test_one_switched_off_constraint_given_as_a_string_is_one_name(tmp_path):
    trapezoid(1500.0, 3.75, 20.0).to_json(tmp_path / "s.json")
    data = json.loads((tmp_path / "s.json").read_text())
    data["disabled_constraints"] = "slack"
    (tmp_path / "s.json").write_text(json.dumps(data))
    assert RpmSchedule.from_json(tmp_path / "s.json").disabled == ("slack",)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.021, 2.0), st.floats(0.0, 1800.0)), min_size=1, max_size=12),
       st.floats(0.021, 2.0))
def test_a_table_realised_on_the_cycle_never_ramps_faster_than_the_table_and_ends_at_rest(rows, last_step_s):
    """Each tick's value is the table's own there: no segment between ticks is steeper than the table's steepest."""
    t = np.cumsum([0.0] + [step for step, _ in rows] + [last_step_s])
    rpm = np.array([0.0] + [n for _, n in rows] + [0.0])
    ticked = EngineRpmSchedule(tuple(t), tuple(rpm), cycle_s=0.01)
    ticks, on_ticks = ticked.times_s(), ticked.rpm_on_ticks()
    steepest = np.max(np.abs(np.diff(rpm) / np.diff(t)))
    assert np.max(np.abs(np.diff(on_ticks) / np.diff(ticks))) <= steepest * (1 + 1e-9) + 1e-9
    assert on_ticks[-1] == 0.0 and ticks[-1] >= t[-1] - 1e-12 and on_ticks[0] == 0.0
