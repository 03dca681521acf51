"""Every way a user can make a study fail: a one-line named error, the documented exit code (2 bad input,
3 a solver failure), nothing written and an earlier result in --out intact (docs/reliability.md)."""
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

import numpy as np

from analysis import max_workers
from dynamics import DEFAULT, RPM_TO_RAD_S
from ocp import Diagnosis, Limits, RpmSchedule, SolveFailed
from studies import closed_loop, common, envelope, min_time, paper_baseline, results, sensitivity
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
        with results.results_folder(earlier, "paper_baseline") as folder:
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


# --- checkpoints, batch flags, parameter files, markers and SIGTERM of the batch studies ---------------------------

ENVELOPE_CALM = ["--winds", "0", "--slopes", "0", "--grounds", "rigid", "--no-site-class", "--serial"]


def _refused(main, flags, capsys):
    """Run a study's main; its exit code (SystemExit's for a bad flag) and its stderr."""
    try:
        code = main(flags)
    except SystemExit as exit_:
        code = exit_.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize("fresh", [[], ["--fresh"]])
def test_a_checkpoint_folder_of_a_users_files_is_refused_and_kept(tmp_path, capsys, fresh):
    folder = tmp_path / "X.checkpoint"
    folder.mkdir()
    (folder / "notes.txt").write_text("n")
    code, err = _refused(envelope.main, ENVELOPE_CALM + fresh + ["--out", str(tmp_path / "X")], capsys)
    assert code == 2 and f"checkpoint {folder}: is a folder of other files" in err and "nothing written" in err
    assert (folder / "notes.txt").read_text() == "n" and not (tmp_path / "X").exists()


@pytest.mark.parametrize("fresh", [[], ["--fresh"]])
def test_a_checkpoint_path_that_is_a_file_is_refused_naming_it(tmp_path, capsys, fresh):
    (tmp_path / "X.checkpoint").write_text("mine")
    code, err = _refused(closed_loop.main, ["--serial", "--out", str(tmp_path / "X")] + fresh, capsys)
    assert code == 2 and f"checkpoint {tmp_path / 'X.checkpoint'}: is a file" in err
    assert (tmp_path / "X.checkpoint").read_text() == "mine"


@dataclasses.dataclass(frozen=True)
class _FakeSite:
    """The envelope's site task without the solve: every site lowers in 30 s."""

    base: object
    limits: object

    def __call__(self, item):
        return {"feasible": True, "lowering_time_s": 30.0, "binding": [], "reason": "", "start_tension_N": 1e5}


@dataclasses.dataclass(frozen=True)
class _StopAtInterlock:
    """The interlock's task of a run interrupted once the sites are checkpointed."""

    base: object
    limits: object

    def __call__(self, item):
        raise KeyboardInterrupt


def test_an_edited_checkpoint_record_is_refused_and_fresh_runs_it_again(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(envelope, "SiteTask", _FakeSite)
    monkeypatch.setattr(envelope, "InterlockTask", _StopAtInterlock)
    monkeypatch.setattr(envelope, "render", lambda result, out: common.write_json(out / "summary.json",
                                                                                   result.summary))
    out = tmp_path / "X"
    assert envelope.main(ENVELOPE_CALM + ["--out", str(out)]) == 130
    path = tmp_path / "X.checkpoint" / "envelope.jsonl"
    header, line = path.read_text().splitlines()
    path.write_text(header + "\n" + line.replace('"lowering_time_s": 30.0', '"lowering_time_s": 1.0') + "\n")
    capsys.readouterr()
    assert envelope.main(ENVELOPE_CALM + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"checkpoint {path}: line 2: record 0: changed after it was written" in err and "--fresh" in err
    monkeypatch.setattr(envelope, "InterlockTask", lambda base, limits: lambda item: {
        "interlock_refused": False, "interlock_reason": "start allowed"})
    assert envelope.main(ENVELOPE_CALM + ["--fresh", "--out", str(out)]) == 0
    (site,) = json.loads((out / "summary.json").read_text())["sites"]
    assert site["lowering_time_s"] == 30.0 and not (tmp_path / "X.checkpoint").exists()


@pytest.fixture
def unused_port():
    """A local port nothing listens on (bound, then released)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.parametrize("study, flags, words", [
    (envelope, ["--scheduler", "localhost"], "--scheduler: an address tcp://HOST:PORT"),
    (closed_loop, ["--workers", "100000"], f"--workers: at most {max_workers()} (4 per core"),
    (sensitivity, ["--workers", "100000"], f"--workers: at most {max_workers()} (4 per core"),
    (closed_loop, ["--bridges", "300000000"], "--bridges: at most 100000 (at most 100000 runs a sweep"),
    (closed_loop, ["--faults", "300000000"], "--faults: at most 100000"),
    (envelope, ["--gusts", "1000000000"], "--gusts: at most 100000"),
    (sensitivity, ["--mc-samples", "1000000000"], "--mc-samples: at most 100000"),
    (sensitivity, ["--sobol-samples", str(2 ** 20)], "--sobol-samples: at most 12500 (at most 100000 runs a sweep, 8 "),
    (sensitivity, ["--morris-trajectories", "1000000"], "--morris-trajectories: at most 14285"),
    (envelope, ["--serial", "--workers", "2"], "--serial runs in this process, without Dask: --workers would be"),
    (sensitivity, ["--serial", "--scheduler", "tcp://127.0.0.1:1"], "--serial runs in this process, without Dask: "
                                                                   "--scheduler"),
    (closed_loop, ["--cases", "angle_engine", "angle_engine"], "--cases: angle_engine given more than once"),
])
def test_batch_flags_and_sizes_are_bounded_before_any_work(study, flags, words, tmp_path, capsys):
    code, err = _refused(study.main, flags + ["--out", str(tmp_path / "o")], capsys)
    assert code == 2 and words in err and "Traceback" not in err
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.checkpoint").exists()


def test_a_scheduler_nobody_answers_is_refused_before_any_work(tmp_path, capsys, unused_port):
    code, err = _refused(closed_loop.main, ["--scheduler", f"tcp://127.0.0.1:{unused_port}", "--out",
                                            str(tmp_path / "o")], capsys)
    assert code == 2 and f"--scheduler tcp://127.0.0.1:{unused_port}: nothing answers there within 3 s" in err


@pytest.mark.parametrize("study, flags, words", [
    (envelope, ENVELOPE_CALM, "(give them with --limits FILE.toml)"),
    (min_time, ["--no-grid"], "(give them with --limits FILE.toml)"),
    (closed_loop, ["--serial"], "(this study runs on the default limits)"),
    (sensitivity, ["--serial"], "(this study runs on the default limits)"),
])
def test_a_limits_table_in_a_parameter_file_is_refused(study, flags, words, tmp_path, capsys):
    (tmp_path / "p.toml").write_text("[parameters]\nm_b = 6000.0\n\n[limits]\ntension_max_N = 150000.0\n")
    code, err = _refused(study.main, flags + ["--params", str(tmp_path / "p.toml"), "--out", str(tmp_path / "o")],
                         capsys)
    assert code == 2 and f"--params: {tmp_path / 'p.toml'} has a [limits] table; a parameter file holds " \
                         "[parameters] only, and limits are not read from it " in err
    assert words in err and not (tmp_path / "o").exists()


def test_an_interrupt_casadi_reported_as_another_error_exits_as_an_interrupt_and_a_bug_keeps_its_traceback(
        tmp_path, monkeypatch, capsys):
    """CasADi's SWIG layer turns a Ctrl-C inside its Python code into a TypeError caused by the KeyboardInterrupt:
    the study exits 130 with its message and writes nothing; a TypeError of its own is a bug and is raised."""
    def interrupted(runner, name, task, items, **kwargs):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise TypeError("Implicit conversion of symbolic CasADi type to numeric matrix not supported.") from exc

    monkeypatch.setattr(envelope, "run_batch", interrupted)
    assert envelope.main(ENVELOPE_CALM + ["--out", str(tmp_path / "o")]) == 130
    err = capsys.readouterr().err
    assert "interrupted: nothing written" in err and "Traceback" not in err and not (tmp_path / "o").exists()

    def bug(runner, name, task, items, **kwargs):
        raise TypeError("a bug")
    monkeypatch.setattr(envelope, "run_batch", bug)
    with pytest.raises(TypeError, match="a bug"):
        envelope.main(ENVELOPE_CALM + ["--out", str(tmp_path / "o")])


def test_the_envelopes_limits_file_reaches_every_site(tmp_path, monkeypatch):
    (tmp_path / "lim.toml").write_text("[limits]\ntension_max_N = 170000.0\n")
    seen = []

    def stop(runner, name, task, items, **kwargs):
        seen.append((task.limits, kwargs["context"]["limits"]))
        raise KeyboardInterrupt
    monkeypatch.setattr(envelope, "run_batch", stop)
    assert envelope.main(ENVELOPE_CALM + ["--limits", str(tmp_path / "lim.toml"), "--out", str(tmp_path / "o")]) == 130
    ((limits, in_fingerprint),) = seen
    assert limits.tension_max_N == 170000.0 and in_fingerprint["tension_max_N"] == 170000.0


def test_closed_loop_refuses_a_parameter_file_that_sets_the_site(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(closed_loop, "MinimumTimeLowering", None)  # refused before the optimum
    (tmp_path / "p.toml").write_text("[parameters]\nwind_speed_m_s = 5.0\n")
    assert closed_loop.main(["--serial", "--params", str(tmp_path / "p.toml"), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "sets the site (wind_speed_m_s = 5); the closed-loop study draws the sites itself" in err
    assert not (tmp_path / "c").exists()


def test_a_study_refuses_to_replace_another_studys_result(earlier, capsys):
    (earlier / results.MARKER).write_text("written by tmm3m-lowering at 2026-12-20 10:00:00\nstudy: closed_loop\n")
    code, err = _refused(envelope.main, ENVELOPE_CALM + ["--out", str(earlier)], capsys)
    assert code == 2 and "holds a result of the closed_loop study" in err and "a different --out" in err
    assert intact(earlier)
    assert results.checked_out(earlier, "closed_loop") == earlier


def test_the_marker_names_the_study_and_an_older_marker_is_replaced(earlier):
    assert results.marker_study(earlier) is None  # "an earlier result": no study line, as before the change
    with results.results_folder(earlier, "paper_baseline") as folder:
        (folder / "summary.json").write_text("{}\n")
    lines = (earlier / results.MARKER).read_text().splitlines()
    assert lines[0].startswith("written by tmm3m-lowering at ") and lines[1] == "study: paper_baseline"
    assert results.marker_study(earlier) == "paper_baseline"


def _sigterm(*args):
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5)  # the handler interrupts the sleep
    raise AssertionError("SIGTERM did not interrupt the run")


def _swallowed_sigterm(config):
    """A solver that catches the exception raised in it, as CasADi's do, and reports a failed solve."""
    try:
        _sigterm()
    except KeyboardInterrupt:
        return {"solved": False}


@pytest.mark.parametrize("where", ["run", "render", "swallowed"])
def test_sigterm_writes_nothing_says_so_and_exits_143(earlier, monkeypatch, capsys, where):
    monkeypatch.setattr(paper_baseline, "run", {"run": _sigterm, "swallowed": _swallowed_sigterm}.get(
        where, lambda config: {"new": True}))
    monkeypatch.setattr(paper_baseline, "render", _sigterm if where == "render" else
                        lambda result, out: common.write_json(out / "summary.json", result))
    before = signal.getsignal(signal.SIGTERM)
    assert paper_baseline.main(["--out", str(earlier)]) == 143
    err = capsys.readouterr().err
    assert "terminated (SIGTERM): nothing written; an earlier result in --out is unchanged" in err
    assert intact(earlier) and signal.getsignal(signal.SIGTERM) is before


def test_a_value_outside_the_parameters_table_is_refused(tmp_path, capsys):
    (tmp_path / "p.toml").write_text("k_c = 1.0e8\n\n[parameters]\nm_b = 6000.0\n")
    assert paper_baseline.main(["--params", str(tmp_path / "p.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "'k_c' is outside the [parameters] table, where it would be ignored" in capsys.readouterr().err
