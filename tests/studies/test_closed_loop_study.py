"""The closed-loop study end to end on two bridges, one case replayed from its case file, and its input checks."""
import dataclasses
import json

import numpy as np
import pytest

from controllers import AngleSchedule
from robustness.closed_loop import LANDING_RAD, closed_loop_tasks
from robustness.replay import REPLAY_BUDGET, write_case
from studies import closed_loop
from tests.robustness.test_replay import case_item


@pytest.fixture(scope="module")
def solution(nominal_optimum):
    return nominal_optimum[1]


def _task(solution, case: str):
    """The study's task of one case (only angle_hydraulic's designs the damping loop, the costly part)."""
    return closed_loop_tasks(solution, (case,))[case]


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
    for r in angle + timed + summary["faults"]:  # every record's margin: none for a refused start, else the least
        assert r["refused"] == r["interlock_refused"] and (r["margin"] is None) == r["refused"]
        if not r["refused"]:
            assert r["margin"] == min(r["margins"].values()) == r["margins"][r["binding"]]
            assert (r["margins"]["landing"] >= 0) == r["landed"] and (r["margins"]["slack"] < 0) >= r["slack"]
    assert all(r["margin"] >= 0 for r in started)  # they landed within every limit
    schedule = AngleSchedule.from_json(out / "angle_schedule.json")
    assert schedule.span_angle_rad[-1] == 0.0 and np.all(np.diff(schedule.span_angle_rad) < 0)
    assert (out / "angle_schedule.csv").read_text().startswith("span_angle_rad,drum_speed_rad_s,engine_rpm\n")
    report = (out / "report.md").read_text()
    refused = sum(r["interlock_refused"] for r in angle)
    assert f"| (b) angle schedule, hydraulic + damping | {refused} | 0 (0.0 %" in report
    least = min(started, key=lambda r: r["margin"])
    assert f"| {least['margin']:+.3f} ({least['binding']}) |" in report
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


def _replayed(tmp_path, case: str, item: dict, original: dict, **study) -> dict:
    """The study's --case run of the item's case file (`write_case`'s study keywords), checked against the
    original run's record."""
    path = tmp_path / "case.json"
    write_case(path, case, item, **study)
    assert closed_loop.main(["--case", str(path), "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    replayed = summary["case"]
    assert replayed["controller"] == case and summary["replan_budget"] == REPLAY_BUDGET
    assert not original["refused"] and replayed["refused"] is False
    assert replayed["margin"] == pytest.approx(original["margin"], abs=1e-6)
    assert replayed["binding"] == original["binding"] and replayed["failed"] == original["failed"]
    assert replayed["margins"] == pytest.approx(original["margins"], abs=1e-6)
    report = (tmp_path / "out" / "report.md").read_text()
    assert f"Margin {original['margin']:+.4f} (binding: {original['binding']})" in report
    assert sorted(p.name for p in (tmp_path / "out").iterdir() if not p.name.startswith(".")) == [
        "report.md", "summary.json"]
    return replayed


def test_an_angle_schedule_run_with_a_fault_replays_to_its_margin(tmp_path, solution):
    """On a site, with a fault and the case file's own landing tolerance (twice the study's: a replay that took
    the study's instead would give another landing margin)."""
    (tmp_path / "out.checkpoint").mkdir()  # an interrupted batch's: a case run leaves it
    (tmp_path / "out.checkpoint" / ".tmm3m-checkpoint").write_text("")
    item = {**case_item(2), "fault": {"sensor": "load_pin", "kind": "spike", "start_s": 25.0, "magnitude": 50e3}}
    original = dataclasses.replace(_task(solution, "angle_engine"), landing_rad=2 * LANDING_RAD)(item)
    replayed = _replayed(tmp_path, "angle_engine", item, original, landing_rad=2 * LANDING_RAD)
    assert replayed["fault"] == item["fault"] and replayed["log"]  # the safety layer saw it again
    assert (tmp_path / "out.checkpoint" / ".tmm3m-checkpoint").exists()


@pytest.mark.slow
def test_an_angle_schedule_run_without_a_fault_replays_to_its_margin(tmp_path, solution):
    item = case_item(1, site=False)
    replayed = _replayed(tmp_path, "angle_hydraulic", item, _task(solution, "angle_hydraulic")(item))
    assert "site" not in replayed and replayed.get("fault") is None


@pytest.mark.slow
def test_an_nmpc_run_replays_to_its_margin(tmp_path, solution):
    item = case_item(2)
    original = dataclasses.replace(_task(solution, "nmpc_engine"), replan_budget=REPLAY_BUDGET)(item)
    assert original["replans"] > 0
    _replayed(tmp_path, "nmpc_engine", item, original)


def test_an_nmpc_bridge_refused_at_the_start_gets_neither_re_plans_nor_its_own_optimum(solution):
    """A mean head wind of 5.5 m/s, above the automation's 4 m/s: the start is refused, so there is no lowering to
    re-plan or to compare with the bridge's own optimum."""
    item = case_item(2)
    item["site"] = {**item["site"], "wind_speed_m_s": -5.5}
    record = _task(solution, "nmpc_engine")(item)
    assert record["interlock_refused"] and "head_wind" in record["interlock_reason"]
    assert (record["replans"], record["own_optimum_s"], record["margin"]) == (0, None, None)


def test_a_bad_case_file_writes_nothing_and_names_its_field(tmp_path, capsys):
    path = tmp_path / "case.json"
    write_case(path, "angle_engine", case_item(0))
    path.write_text(path.read_text().replace('"ground": "', '"ground": "ice'))
    assert closed_loop.main(["--case", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "site.ground: one of" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_a_case_runs_alone(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        closed_loop.main(["--case", str(tmp_path / "c.json"), "--bridges", "3", "--out", str(tmp_path / "o")])
    assert exit_.value.code == 2 and "--bridges would be ignored" in capsys.readouterr().err
