"""`make rare-failures` (studies/rare_failures.py) on small budgets: its output contract, its worst case replayed
from the case file it wrote (the same margin), and its bad flags."""
import json

import pytest

import studies.rare_failures as study
from analysis import counts_consistent
from robustness.margins import MARGIN_REQUIREMENTS

#: The least budgets: searches of 12 runs, the estimate's shared first level of 10 chains (p0 = 0.5) and one more
#: level for two requirements, the validation's first level of 100.
TINY = {"search": {"angle": 12, "nmpc": 12}, "screen": {"angle": 20, "nmpc": 20}, "level": {"angle": 20, "nmpc": 20},
        "p0": {"angle": 0.5, "nmpc": 0.5}, "simulations": {"angle": 60, "nmpc": 20}, "validation_mc": 20,
        "validation_screen": 100, "validation_level": 100, "validation_simulations": 100, "degraded_instants": 1,
        "degraded_bridges": 1}
CONTROLLER_KEYS = {"name", "method", "probability", "cov", "simulations", "interlock_refusals", "worst_case",
                   "monte_carlo_worst_margin"}


SLOW = pytest.mark.slow  # the study runs every part: ~200 closed-loop runs


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("rare") / "rare_failures"
    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(study.BUDGETS, "quick", TINY)
        assert study.main(["--quick", "--serial", "--controllers", "angle_engine", "--out", str(out)]) == 0
    return out, json.loads((out / "summary.json").read_text())


@SLOW
def test_the_summary_follows_its_contract(written):
    out, summary = written
    assert {"controllers", "degraded", "validation", "seed"} <= set(summary)
    (row,) = summary["controllers"]
    assert CONTROLLER_KEYS <= set(row) and row["name"] == "angle_engine"
    assert {"margin", "case_file", "found_after"} <= set(row["worst_case"])
    assert [q["requirement"] for q in row["requirements"]] == [r for r in MARGIN_REQUIREMENTS if r != "engine"]
    assert [w["requirement"] for w in row["watched"]] == ["engine"] and row["watched"][0]["least_margin"] > 0.99
    assert all(len(q["moves"]) <= len(q["levels"]) and all(0.0 <= m <= 1.0 for m in q["moves"])
               for q in row["requirements"])
    assert row["probability"] == pytest.approx(min(1.0, sum(q["probability"] for q in row["requirements"])))
    assert row["simulations"] <= TINY["simulations"]["angle"] and "## Failure probabilities" in (out / "report.md").read_text()
    assert row["worst_case"]["margin"] <= min(row["worst_case"]["search_margin"], row["monte_carlo_worst_margin"])
    assert 0 <= row["monte_carlo_failures"] <= row["monte_carlo_started"] <= TINY["search"]["angle"]
    assert row["consistent_with_monte_carlo"] == counts_consistent(row["probability"], row["monte_carlo_failures"],
                                                                   row["monte_carlo_started"])
    assert {"case", "crude_mc_probability", "crude_mc_ci95", "rare_event_probability", "rare_event_ci95",
            "agree"} <= set(summary["validation"])
    faults = {(d["fault"], d["drive"]) for d in summary["degraded"]}
    assert ("load_pin dropout", "engine") in faults and ("load_pin dropout + span_inclinometer dropout",
                                                         "hydraulic") in faults
    for d in summary["degraded"]:
        assert {"fault", "drive", "runs", "landed_fraction", "slack_runs", "over_limit_runs", "mode"} <= set(d)
    assert {p.name for p in out.iterdir()} >= {"summary.json", "report.md", "margins.png", "worst_case.png",
                                               "search.png", "cases"}
    assert "## Degraded modes" in (out / "report.md").read_text()


@SLOW
def test_the_worst_case_replays_with_the_same_margin(written, tmp_path):
    from studies.closed_loop import main as closed_loop

    out, summary = written
    worst = summary["controllers"][0]["worst_case"]
    assert closed_loop(["--case", str(out / worst["case_file"]), "--out", str(tmp_path / "replay")]) == 0
    replayed = json.loads((tmp_path / "replay" / "summary.json").read_text())["case"]
    assert replayed["margin"] == pytest.approx(worst["margin"], abs=1e-6)


@SLOW
def test_the_nmpc_is_searched_with_a_fault_and_its_degraded_matrix_lands_every_single_fault(tmp_path):
    """The fail-operational NMPC: its search draws a fault, and its matrix rows (controller "nmpc") land every
    single fault in its mode on the drawn bridge, never slack, within every limit; two faults stop."""
    out = tmp_path / "rare_nmpc"
    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(study.BUDGETS, "quick", TINY)
        assert study.main(["--quick", "--serial", "--controllers", "nmpc_engine", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    worst = summary["controllers"][0]["worst_case"]["case_file"]
    assert json.loads((out / worst).read_text())["fault"]["sensor"]  # searched with a fault
    rows = [d for d in summary["degraded"] if d.get("controller") == "nmpc"]
    single = [d for d in rows if "+" not in d["fault"]]
    assert len(single) == 8 and all(d["drive"] == "engine" for d in rows)
    modes = {"load_pin": "load_pin_lost", "span_inclinometer": "inclinometer_lost", "drum_encoder": "encoder_lost",
             "chassis_level": "chassis_lost"}
    for d in single:
        assert (d["runs"], d["landed_fraction"], d["slack_runs"], d["over_limit_runs"]) == (1, 1.0, 0, 0), d
        assert d["mode"] == modes[d["fault"].split()[0]], d
    assert all(d["mode"] == "stopped" and d["slack_runs"] == 0 for d in rows if "+" in d["fault"])


@pytest.mark.parametrize("flags, message", [
    (["--controllers", "angle_engine", "angle_engine"], "angle_engine given more than once"),
    (["--seed", "-1"], "--seed: at least 0"), (["--controllers", "pid"], "invalid choice: 'pid'")])
def test_bad_flags_are_refused_before_any_work(flags, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_:
        study.main(flags + ["--out", str(tmp_path / "out")])
    assert exit_.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@SLOW
def test_an_estimate_its_monte_carlo_contradicts_is_flagged_in_the_report(written):
    """A controller whose plain runs saw failures its estimate makes improbable is marked not to be signed, with the
    counts; one they do not contradict is not."""
    from studies.reports.rare_failures import report

    _, summary = written
    flagged = {**summary, "controllers": [{**summary["controllers"][0], "consistent_with_monte_carlo": False,
                                           "monte_carlo_failures": 3, "monte_carlo_started": 11}]}
    assert ("not to be signed" in report(summary, [])) == (not summary["controllers"][0]["consistent_with_monte_carlo"])
    text = report(flagged, [])
    assert "not to be signed" in text and "saw 3 failures in 11 started runs" in text


@SLOW
def test_a_failure_among_the_estimates_runs_is_flagged_with_whether_its_requirement_covers_it(written):
    from studies.reports.rare_failures import report

    _, summary = written
    row = summary["controllers"][0]
    broken = row["requirements"][0]

    def with_failure(last_level):
        requirements = [{**broken, "levels": broken["levels"][:-1] + [last_level]}] + row["requirements"][1:]
        worst = {"margin": -0.01, "binding": broken["requirement"], "case_file": "cases/x_rare_worst.json"}
        return report({**summary, "controllers": [{**row, "requirements": requirements, "rare_event_worst": worst}]},
                      [])

    inside, outside = with_failure(0.2), with_failure(-0.02)
    assert "the estimate's runs include a failure" in inside and f"inside the {broken['requirement']}'s" in inside
    assert f"outside the {broken['requirement']}'s levels" in outside and "not to be signed" in outside
    assert ("include a failure" in report(summary, [])) == (row["rare_event_worst"]["margin"] < 0.0)
