"""Every way a user can make a study fail: a one-line named error, the documented exit code (2 bad input,
3 a solver failure), nothing written and an earlier result in --out intact (docs/reliability.md)."""
import json
import os
import subprocess
import sys

import pytest

import numpy as np

from dynamics import DEFAULT, RPM_TO_RAD_S
from ocp import Diagnosis, Limits, RpmSchedule, SolveFailed
from studies import common, min_time, paper_baseline, results, sensitivity
from studies.reports.min_time import report


@pytest.fixture
def earlier(tmp_path):
    """An earlier result in --out: a folder with a file that must survive every failure."""
    out = tmp_path / "result"
    out.mkdir()
    (out / "summary.json").write_text('{"earlier": true}\n')
    (out / results.MARKER).write_text("an earlier result\n")
    return out


def intact(out) -> bool:
    return (out / "summary.json").read_text() == '{"earlier": true}\n' and not [
        p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}-")]


def test_out_that_is_a_file_is_refused_before_any_work(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    assert min_time.main(["--no-grid", "--rpm-max", "1800", "--out", str(afile)]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err and afile.read_text() == "mine"


def test_out_that_is_a_symlink_is_refused(earlier, capsys):
    link = earlier.parent / "link"
    link.symlink_to(earlier)
    assert paper_baseline.main(["--out", str(link)]) == 2
    assert "symbolic link" in capsys.readouterr().err and intact(earlier) and link.is_symlink()


def test_out_in_a_place_that_cannot_hold_a_folder_is_refused(tmp_path, capsys):
    (tmp_path / "plain").write_text("")
    assert paper_baseline.main(["--out", str(tmp_path / "plain" / "out")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err and not (tmp_path / "plain" / "out").exists()


def test_bad_parameter_file_leaves_the_earlier_result(earlier, tmp_path, capsys):
    (tmp_path / "p.toml").write_text("[parameters]\nk_c = -1.0\n")
    assert paper_baseline.main(["--params", str(tmp_path / "p.toml"), "--out", str(earlier)]) == 2
    err = capsys.readouterr().err
    assert "k_c [N/m]" in err and "nothing written" in err and intact(earlier)


def test_a_solver_failure_exits_3_with_ipopts_status(earlier, monkeypatch, capsys):
    def fail(args):
        raise SolveFailed([Diagnosis("slack", "violated", 1.0, "N", "lower slack_threshold_N")],
                          "Infeasible_Problem_Detected")
    monkeypatch.setattr(min_time, "run", fail)
    assert min_time.main(["--out", str(earlier)]) == 3
    err = capsys.readouterr().err
    assert "IPOPT failed (Infeasible_Problem_Detected)" in err and "lower slack_threshold_N" in err and intact(earlier)


def test_replacement_that_fails_puts_the_earlier_result_back(earlier, monkeypatch, capsys):
    """The new result is renamed in after the earlier one is renamed aside; if that fails, the earlier one
    goes back: at no moment is it deleted before the new one is in place. (The study's computation and figures
    are replaced by one file: only the replacement is under test.)"""
    monkeypatch.setattr(paper_baseline, "run", lambda config: {"new": True})
    monkeypatch.setattr(paper_baseline, "render", lambda result, out: common.write_json(out / "summary.json", result))
    real_rename, calls = os.rename, []

    def flaky(src, dst):
        calls.append((src, dst))
        if len(calls) == 2:  # the new folder into --out
            raise PermissionError(13, "Permission denied")
        return real_rename(src, dst)
    monkeypatch.setattr(results.os, "rename", flaky)
    assert paper_baseline.main(["--out", str(earlier)]) == 2
    assert "nothing written" in capsys.readouterr().err and intact(earlier)


def test_results_replace_the_earlier_one_follow_the_umask_and_clean_stale_scratch(earlier):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = earlier.parent / f".{earlier.name}-new-{dead}-abc"
    stale.mkdir()
    alive = earlier.parent / f".{earlier.name}-new-{os.getpid()}-xyz"  # a run still going: kept
    alive.mkdir()
    mask = os.umask(0o027)
    try:
        with results.results_folder(earlier) as folder:
            (folder / "summary.json").write_text("{}\n")
    finally:
        os.umask(mask)
    assert (earlier / "summary.json").read_text() == "{}\n"
    assert oct(earlier.stat().st_mode & 0o777) == oct(0o750)
    assert not stale.exists() and alive.exists()


@pytest.mark.parametrize("study, flags, words", [
    (sensitivity, ["--sobol-samples", "30"], "--sobol-samples: a power of 2"),
    (sensitivity, ["--workers", "0"], "--workers: at least 1"),
    (sensitivity, ["--mc-samples", "0"], "--mc-samples: at least 1"),
    (min_time, ["--intervals", "0"], "--intervals: at least 10"),
])
def test_sizes_are_checked_before_any_work(study, flags, words, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        study.main(flags + ["--out", str(tmp_path / "o")])
    assert info.value.code == 2 and words in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_no_constant_rpm_within_the_limits_is_drawn_and_reported_without_one(tmp_path):
    """A bridge on which even 600 rpm breaks the limits (transmission_ratio 50) still gets its figures and a
    report that says so, with no made-up comparison."""
    problem = min_time.MinimumTimeLowering(DEFAULT)
    runs = min_time.baseline_trajectories(DEFAULT, problem, None)
    assert list(runs) == ["constant 1800 rpm"]
    summary = {"limits": Limits().to_dict(), "brake_tension_limit_N": 2e5, "model": {}, "disabled_constraints": [],
               "baseline": [], "highest_constant_rpm": {"rpm": None, "lowering_time_s": None}, "braking_check": [],
               "grid": [], "optimal": [{"rpm_max": 1800.0, "lowering_time_s": 21.1, "kinematic_bound_s": 21.0,
                                        "above_bound": 0.005, "peak_tension_N": 1.5e5, "min_tension_N": 3e4,
                                        "max_overload_N": 1e4, "residual_sway_rad": 1e-5, "verified": True,
                                        "cold_s": 5.0, "warm_s": 0.6, "warm_iterations": 11, "intervals": 150,
                                        "refinements": 0, "max_constraint_violation": 0.0, "margins": {},
                                        "below_idle_intervals_s": []}]}
    text = report(summary, {})
    assert "No constant rpm from 600 to 2100 keeps the tension and slack limits" in text and "faster" not in text


def test_a_bad_limits_file_is_a_named_error_with_exit_2(tmp_path, earlier, capsys):
    (tmp_path / "lim.toml").write_text("[limits]\nengine_rpm_max = 2500.0\n")
    assert min_time.main(["--limits", str(tmp_path / "lim.toml"), "--out", str(earlier)]) == 2
    assert "engine_rpm_max [rpm], allowed (0.0, 2100.0]" in capsys.readouterr().err and intact(earlier)


# the same through `python -m` in a fresh interpreter: slow, as a study run as a script in a fresh interpreter is
# tested by default in test_min_time_study.py
@pytest.mark.slow
def test_no_traceback_for_a_bad_limits_file_on_the_command_line(tmp_path, earlier):
    (tmp_path / "lim.toml").write_text("[limits]\nengine_rpm_max = 2500.0\n")
    result = subprocess.run([sys.executable, "-m", "studies.min_time", "--limits", str(tmp_path / "lim.toml"),
                             "--out", str(earlier)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "engine_rpm_max [rpm], allowed (0.0, 2100.0]" in result.stderr and intact(earlier)


def test_sensitivity_refuses_a_bad_schedule_before_any_work(tmp_path, capsys):
    _trapezoid().to_json(tmp_path / "s.json")
    data = json.loads((tmp_path / "s.json").read_text())
    data["drum_speed_rad_s"][-1] = data["drum_speed_rad_s"][1]  # cut: ends at full speed
    data["engine_rpm"][-1] = data["engine_rpm"][1]
    (tmp_path / "s.json").write_text(json.dumps(data))
    assert sensitivity.main(["--serial", "--schedule", str(tmp_path / "s.json"), "--out", str(tmp_path / "o")]) == 2
    assert "at its end" in capsys.readouterr().err and not (tmp_path / "o").exists()


def _trapezoid():
    """A followable schedule: 1500 rpm reached at 400 rpm/s, held 20 s, back to rest."""
    speed = 1500.0 * RPM_TO_RAD_S / DEFAULT.transmission_ratio
    return RpmSchedule(np.array([0.0, 3.75, 23.75, 27.5]), np.array([0.0, speed, speed, 0.0]), DEFAULT, Limits())


def test_a_folder_of_other_files_or_the_working_folder_is_never_replaced(tmp_path, monkeypatch, capsys):
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    assert paper_baseline.main(["--out", str(mine)]) == 2
    assert "not an earlier result" in capsys.readouterr().err and (mine / "thesis.tex").exists()
    monkeypatch.chdir(mine)
    assert paper_baseline.main(["--out", "."]) == 2 and (mine / "thesis.tex").exists()


def test_a_result_renamed_aside_by_a_killed_run_is_put_back(earlier):
    """Killed between the two renames, a run leaves --out missing and the earlier result aside: the next run
    puts it back (and only then replaces it)."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    aside = earlier.parent / f".{earlier.name}-old-{dead}-0000"
    os.rename(earlier, aside)
    results._recover_and_clean(earlier)
    assert intact(earlier)


def test_a_top_level_rpm_ceiling_in_a_limits_file_is_respected(tmp_path):
    (tmp_path / "lim.toml").write_text("engine_rpm_max = 1900.0\n")  # no [limits] table: read as from_toml does
    args = min_time.parse(["--limits", str(tmp_path / "lim.toml")])
    assert [lim.engine_rpm_max for lim in min_time.limits_of(args)[1]] == [1900.0]


@pytest.mark.parametrize("flags, words", [(["--seed", "-1"], "--seed: at least 0"),
                                          (["--resolve-top", "0"], "--resolve-top: at least 1")])
def test_sensitivity_seed_and_resolve_top_are_checked(flags, words, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        sensitivity.main(flags + ["--out", str(tmp_path / "o")])
    assert info.value.code == 2 and words in capsys.readouterr().err


def test_a_deep_out_is_not_created_when_the_run_fails(tmp_path, capsys):
    (tmp_path / "p.toml").write_text("[parameters]\nk_c = -1.0\n")
    deep = tmp_path / "a" / "b" / "out"
    assert paper_baseline.main(["--params", str(tmp_path / "p.toml"), "--out", str(deep)]) == 2
    assert not (tmp_path / "a").exists()


def test_a_bad_flag_is_one_line_with_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        min_time.main(["--disable", "wind", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.startswith("error: studies/min_time.py: argument --disable") and "usage" not in err


def test_summaries_are_strict_json(tmp_path):
    common.write_json(tmp_path / "s.json", {"lower": float("-inf"), "x": [float("nan"), np.float32(1.5)]})
    assert json.loads((tmp_path / "s.json").read_text(), parse_constant=lambda c: 1 / 0) == {
        "lower": None, "x": [None, 1.5]}


def test_a_start_past_the_cables_dead_centre_is_a_named_parameter_error(tmp_path, capsys):
    (tmp_path / "p.toml").write_text("[parameters]\ngamma6 = 1.66\n")
    assert paper_baseline.main(["--params", str(tmp_path / "p.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "omega0_rad + gamma6 [rad], allowed < pi" in err and str(tmp_path / "p.toml") in err
