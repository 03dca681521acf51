"""The minimum-time study end to end: its output contract, and infeasible limits that write nothing."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from dynamics.parameters import DEFAULT
from ocp.limits import Limits
from ocp.sweep import limit_grid, solve_cases
from studies import min_time

ROOT = Path(__file__).resolve().parents[2]


def test_study_writes_the_contract(tmp_path):
    out = tmp_path / "min_time"
    assert min_time.main(["--rpm-max", "1800", "--no-grid", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= {"baseline", "optimal", "limits"}
    assert len(summary["baseline"]) == 10
    for key in ("rpm", "lowering_time_s", "peak_tension_N", "min_tension_N", "end_tension_N"):
        assert key in summary["baseline"][0]
    (optimal,) = summary["optimal"]
    for key in ("rpm_max", "lowering_time_s", "kinematic_bound_s", "peak_tension_N", "min_tension_N",
                "solve_time_s", "iterations", "max_constraint_violation"):
        assert key in optimal
    assert optimal["verified"] and optimal["round_trip_lowering_time_s"] == pytest.approx(optimal["lowering_time_s"])
    with open(out / "schedule_1800rpm.csv") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["t_s", "engine_rpm", "drum_speed_rad_s"] and float(rows[-1][0]) == pytest.approx(
        optimal["lowering_time_s"], abs=1e-5)
    report = (out / "report.md").read_text()
    assert "| **optimal, rpm_max 1800** |" in report
    pngs = sorted(out.glob("*.png"))
    assert {p.name for p in pngs} == {"schedules.png", "tension.png", "overload_braking.png"}  # no grid: no trade-off
    for png in pngs:
        assert f"]({png.name})" in report
    assert summary["parameters"] == DEFAULT.to_dict()


def test_a_limits_files_rpm_ceiling_is_not_overridden_by_the_flags_default(tmp_path):
    """engine_rpm_max from --limits sets the ceiling when --rpm-max is not given (defaults < file < flags)."""
    (tmp_path / "lim.toml").write_text("[limits]\nengine_rpm_max = 1900.0\n")
    args = min_time.parse(["--limits", str(tmp_path / "lim.toml"), "--rpm-rate-max", "400"])
    base, per_rpm = min_time.limits_of(args)
    assert [lim.engine_rpm_max for lim in per_rpm] == [1900.0] and base.engine_rpm_rate_max == 400.0
    args = min_time.parse(["--limits", str(tmp_path / "lim.toml"), "--rpm-max", "1700"])
    assert [lim.engine_rpm_max for lim in min_time.limits_of(args)[1]] == [1700.0]
    assert [lim.engine_rpm_max for lim in min_time.limits_of(min_time.parse([]))[1]] == [1800.0, 2100.0]


BAD_LIMITS = [
    (["--tension-max-N", "150000"], ["tension", "infeasible from t = 0", "raise tension_max_N"]),
    (["--slack-threshold-N", "60000"], ["slack", "lower slack_threshold_N"]),
    (["--rpm-max", "2500"], ["engine_rpm_max [rpm], allowed (0.0, 2100.0]"]),
]


@pytest.mark.parametrize("flags, words", BAD_LIMITS)
def test_infeasible_or_bad_limits_exit_2_and_write_nothing(tmp_path, capsys, flags, words):
    out = tmp_path / "out"
    assert min_time.main([*flags, "--no-grid", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    for word in words:
        assert word in err
    assert not out.exists() and not list(tmp_path.glob(".out-*"))


# the same as a script (a fresh interpreter each): one case by default, the others slow
@pytest.mark.parametrize("flags, words", [BAD_LIMITS[0]] + [pytest.param(*case, marks=pytest.mark.slow)
                                                            for case in BAD_LIMITS[1:]])
def test_infeasible_or_bad_limits_exit_nonzero_and_write_nothing(tmp_path, flags, words):
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, str(ROOT / "studies" / "min_time.py"), *flags, "--no-grid",
                             "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    for word in words:
        assert word in result.stderr
    assert not out.exists() and not list(tmp_path.glob(".out-*"))


def test_sweep_records_infeasible_cases_with_their_reason():
    cases = [Limits(engine_rpm_max=1800.0), Limits(tension_max_N=150e3)]
    records = solve_cases(DEFAULT, cases)
    assert records[0]["status"] == "solved" and records[0]["verified"]
    assert records[1]["status"] == "infeasible" and "tension" in records[1]["reasons"][0]


@pytest.mark.slow
def test_the_27_case_grid_solves_every_case_from_cold_start():
    records = solve_cases(DEFAULT, limit_grid(Limits(), **min_time.GRID))
    assert len(records) == 27
    for record in records:
        assert record["status"] == "solved" and record["verified"], record
        assert record["lowering_time_s"] >= record["kinematic_bound_s"] * (1 - 1e-3)
