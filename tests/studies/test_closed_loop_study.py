"""The closed-loop study end to end on two bridges, and its input checks."""
import json

import numpy as np
import pytest

from controllers import AngleSchedule
from studies import closed_loop


def test_two_bridges_write_the_contract_and_the_angle_schedule_lands_them(tmp_path):
    out = tmp_path / "closed_loop"
    assert closed_loop.main(["--bridges", "2", "--faults", "2", "--cases", "time_schedule", "angle_hydraulic",
                             "--serial", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["cases"]) == {"time_schedule", "angle_hydraulic"}
    angle = summary["cases"]["angle_hydraulic"]
    timed = summary["cases"]["time_schedule"]
    assert [r["overrides"] for r in angle] == [r["overrides"] for r in timed]  # the same bridges
    started = [r for r in angle if not r["interlock_refused"]]
    assert started  # the seed's first bridges include one the interlock lets start
    assert all(r["landed"] and r["sway_ok"] and not r["slack"] for r in started)
    assert all(abs(r["end_error_rad"]) <= summary["landing_rad"] for r in started)
    for r in angle:  # a refused start names its rule, and its drum never turned
        assert r["interlock_refused"] == r["interlock_reason"].startswith("start refused: ")
        assert not r["interlock_refused"] or (not r["landed"] and r["peak_tension_N"] == pytest.approx(
            r["start_tension_N"], rel=0.05))
    schedule = AngleSchedule.from_json(out / "angle_schedule.json")
    assert schedule.span_angle_rad[-1] == 0.0 and np.all(np.diff(schedule.span_angle_rad) < 0)
    assert (out / "angle_schedule.csv").read_text().startswith("span_angle_rad,drum_speed_rad_s,engine_rpm\n")
    report = (out / "report.md").read_text()
    refused = sum(r["interlock_refused"] for r in angle)
    assert f"| (b) angle schedule, hydraulic + damping | {refused} | 0 (0.0 %" in report
    assert (out / "landing.png").stat().st_size > 1000 and (out / "worst.png").stat().st_size > 1000
    assert all("site" in r for r in angle)  # on sites drawn in the class, in gusts
    (first, second) = summary["faults"]
    for run in (first, second):  # each named by the safety layer (or refused at the start), and stopped safely
        if run["interlock_refused"]:
            assert run["log"][0]["fault"].startswith("interlock: ")
            continue
        assert run["log"] and run["log"][0]["sensor"] == run["fault"]["sensor"] or run["fault"]["kind"] == "lost_counts"
        assert run["stopped"] and not run["slack"] and run["braking_ok"]
    assert "## Instrument faults" in report
    assert not (tmp_path / "closed_loop.checkpoint").exists()


@pytest.mark.parametrize("flags, message", [(["--bridges", "0"], "--bridges: at least 1, got 0"),
                                            (["--cases", "nmpc"], "invalid choice: 'nmpc'"),
                                            (["--faults", "-1"], "--faults: at least 0, got -1"),
                                            (["--faults", "3", "--cases", "time_schedule"],
                                             "faults are injected into the automation's instruments")])
def test_bad_flags_are_refused_before_any_work(tmp_path, capsys, flags, message):
    with pytest.raises(SystemExit) as exit_:
        closed_loop.main(flags + ["--out", str(tmp_path / "c")])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err and not (tmp_path / "c").exists()


def test_the_worst_bridge_is_one_the_interlock_let_start():
    """A refused start never lowered the span: its 'landing error' is the whole start angle, not a landing."""
    from studies.reports.closed_loop import _worst
    refused = {"interlock_refused": True, "end_error_rad": 1.324, "overrides": {}}
    started = [{"interlock_refused": False, "end_error_rad": e, "overrides": {}} for e in (2e-4, -9e-4)]
    assert _worst([refused, *started]) is started[1]
    assert _worst([refused]) is None
