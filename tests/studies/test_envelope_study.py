"""The envelope study end to end on a small grid, its input checks, and the wind limits it reads off."""
import json
import math

import numpy as np
import pytest

from controllers import SENSORS
from controllers.safety import PRESTART_WINDOW_S, measurement_uncertainty
from dynamics import DEFAULT, Simulator
from ocp import Limits, MinimumTimeLowering, ScheduleError
from ocp.robust import TriggeredSchedule, verify_triggered
from robustness.envelope import allowed_winds, feasible_wind_ranges, site_parameters
from robustness.site_class import load_robust_schedule
from studies import envelope


def _hand_start_tension_N(params):
    """The start's moment balance about the hinge, by hand: T h = m_b g l5 cos(θ + α) − wind moment."""
    sim = Simulator(params)
    out = sim.model.output_expressions(sim.start.state, 0.0, sim.start.parameter_vector)
    theta, omega = float(out["centroid_angle_rad"]), sim.start.state[3]
    beta = omega + params.gamma6
    lever = params.l4 * params.l6 * math.sin(beta) / math.sqrt(params.l4**2 + params.l6**2
                                                              + 2 * params.l4 * params.l6 * math.cos(beta))
    across = -params.wind_speed_m_s * math.sin(theta + params.slope_rad)
    load = 0.5 * 1.25 * 1.8 * 3.8 * across * (math.sqrt(across**2 + 0.05**2) - 0.05)
    return (params.m_b * 9.81 * params.l5 * math.cos(theta + params.slope_rad) - load * 10.5**2 / 2) / lever


def test_small_grid_finds_the_calm_optimum_and_rules_out_a_tail_wind(tmp_path, nominal_optimum):
    out = tmp_path / "envelope"
    assert envelope.main(["--winds", "-6", "0", "6", "--slopes", "0", "--grounds", "rigid", "--serial",
                          "--no-site-class", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    sites = {s["wind_speed_m_s"]: s for s in summary["sites"]}
    _, calm = nominal_optimum
    assert sites[0.0]["feasible"] and sites[0.0]["lowering_time_s"] == pytest.approx(calm.lowering_time_s, rel=1e-9)
    assert sites[-6.0]["feasible"]  # a head wind unloads the cable
    tail = sites[6.0]
    start = _hand_start_tension_N(site_parameters(DEFAULT, 6.0, 0.0, "rigid"))
    assert start > 162e3 and tail["start_tension_N"] == pytest.approx(start, rel=1e-6)
    assert not tail["feasible"] and tail["binding"] == ["tension"] and "infeasible from t = 0" in tail["reason"]
    (row,) = summary["allowed"]
    assert row["head_wind_max_m_s"] == 6.0 and row["tail_wind_max_m_s"] == 0.0
    report = (out / "report.md").read_text()
    assert row["wind_ranges_m_s"] == [[-6.0, 0.0]]
    assert row["head_at_grid_edge"] and not row["tail_at_grid_edge"]
    assert ("| rigid | 0° | 6 m/s or more (grid edge) | 0 (the next wind of the grid has none) | -6 to 0 m/s |"
            in report) and "](envelope_rigid.png)" in report
    assert (out / "envelope_rigid.png").stat().st_size > 1000
    assert not (tmp_path / "envelope.checkpoint").exists()
    # the pre-start interlock: the site without a schedule refused on its binding limit, the others allowed
    uncertainty = measurement_uncertainty(SENSORS["load_pin"], PRESTART_WINDOW_S)
    assert tail["interlock_refused"] and tail["interlock_reason"].startswith("start refused: start_tension (margin -")
    assert "binding: tension" in tail["interlock_reason"]
    for site in (sites[0.0], sites[-6.0]):
        assert site["start_tension_N"] < summary["limits"]["tension_max_N"] - 2 * uncertainty
        assert not site["interlock_refused"] and site["interlock_reason"] == "start allowed"
    assert "## The pre-start interlock" in report and "refuses 1 of the 3 starts" in report


@pytest.mark.parametrize("flags, message", [(["--winds", "50", "0"], "--winds [m/s], allowed [-40, 40]"),
                                            (["--winds", "-5", "5"], "--winds: must include 0"),
                                            (["--slopes", "11.46"], "--slopes [°], allowed [-11.46, 11.46] (0.2 rad)"),
                                            (["--grounds", "sand"], "invalid choice: 'sand'"),
                                            (["--class-head-wind", "-1"], "--class-head-wind [m/s], allowed [0, 25]"),
                                            (["--class-slopes", "5", "0"], "--class-slopes MIN [°] must not exceed --class-slopes MAX"),
                                            (["--class-slopes", "0", "12"], "--class-slopes MAX [°], allowed [-11.46, 11.46]"),
                                            (["--gusts", "0"], "--gusts: at least 1 gusty site")])
def test_bad_grids_are_refused_before_any_work(tmp_path, capsys, flags, message):
    with pytest.raises(SystemExit) as exit_:
        envelope.main(flags + ["--out", str(tmp_path / "e")])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err and not (tmp_path / "e").exists()


def test_allowed_winds_are_the_contiguous_run_around_calm_air():
    winds = np.array([-10.0, -5.0, 0.0, 5.0, 10.0])
    assert allowed_winds(winds, [False, True, True, False, True]) == (5.0, 0.0)
    assert allowed_winds(winds, [True, True, True, True, True]) == (10.0, 10.0)
    assert allowed_winds(winds, [True, True, False, True, True]) == (None, None)
    assert feasible_wind_ranges(winds, [True, False, True, True, False]) == [(-10.0, -10.0), (0.0, 5.0)]
    assert feasible_wind_ranges(winds, [False] * 5) == []


def test_a_parameter_file_that_sets_the_site_is_refused(tmp_path, capsys):
    """The grid sets the site; a wind in the file would be overridden without a word."""
    (tmp_path / "p.toml").write_text("[parameters]\nwind_speed_m_s = 5.0\n")
    assert envelope.main(["--params", str(tmp_path / "p.toml"), "--quick", "--out", str(tmp_path / "e")]) == 2
    assert "sets the site (wind_speed_m_s = 5)" in capsys.readouterr().err and not (tmp_path / "e").exists()


def test_start_limits_are_where_the_hand_balance_reaches_the_tension_limit():
    """The tail wind and the falling slope at which the start's tension is 162 kN, checked by the hand balance."""
    from ocp import Limits
    from robustness.envelope import start_limits
    edge = start_limits(DEFAULT, Limits(), "rigid")
    wind, slope = edge["tail_wind_m_s"], edge["falling_slope_deg"]
    assert 3.0 < wind < 4.0 and -1.0 < slope < 0.0
    for w, s in ((wind, 0.0), (0.0, slope)):
        assert _hand_start_tension_N(site_parameters(DEFAULT, w, s, "rigid")) == pytest.approx(162e3, rel=1e-5)


def test_the_site_class_schedule_is_written_reloads_and_lands_each_corner(tmp_path):
    """End to end on a small class: robust_schedule.json loads back checked, with summary.json's operating range and
    gust limit, and lands each corner as the study says; every gusty site summary.json counts as passing has every
    figure within its limit, held included; the report's count is summary.json's."""
    out = tmp_path / "envelope"
    assert envelope.main(["--winds", "0", "--slopes", "0", "--grounds", "rigid", "--class-head-wind", "4",
                          "--class-tail-wind", "0", "--class-slopes", "0", "0", "--class-grounds", "rigid",
                          "--gusts", "3", "--serial", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    site, limits = summary["site_class"], summary["limits"]
    assert [c["name"] for c in site["corners"]] == ["wind +0 m/s, slope 0°, rigid", "wind -4 m/s, slope 0°, rigid"]
    assert all(c["passed"] for c in site["corners"]) and len(site["gusts"]) == 3
    # the file a PLC would load, reloaded checked and re-simulated here: the study's figures again
    schedule = TriggeredSchedule.from_json(out / "robust_schedule.json")
    assert schedule.to_dict() == site["schedule"]
    saved = json.loads((out / "robust_schedule.json").read_text())
    assert saved["operating_range"] == site["operating_range"] and saved["gust_limit"] == site["gust_limit"]
    _, span, grounds = load_robust_schedule(out / "robust_schedule.json")
    assert span.head_wind_max_m_s == site["operating_range"]["head_wind_max_m_s"] and grounds == ("rigid",)
    saved["operating_range"]["head_wind_max_m_s"] = 30.0  # a range wider than the class and its gust limit
    (tmp_path / "widened.json").write_text(json.dumps(saved))
    with pytest.raises(ScheduleError, match="operating_range.head_wind_max_m_s 30 is not its site class's"):
        load_robust_schedule(tmp_path / "widened.json")
    for corner in site["corners"]:
        lowering = MinimumTimeLowering(site_parameters(DEFAULT, corner["wind_speed_m_s"], 0.0, "rigid"))
        _, verification = verify_triggered(lowering, schedule)
        assert verification.passed
        assert verification.lowering_time_s == pytest.approx(corner["lowering_time_s"], abs=1e-9)
        # one schedule costs little against the corner's own optimum
        assert abs(corner["lowering_time_s"] - corner["own_optimum_s"]) < 0.005 * corner["own_optimum_s"]
    for g in site["gusts"]:
        assert g["passed"] == _within_limits(g, limits) == (g["failed"] == []), g
    report = (out / "report.md").read_text()
    passed = sum(g["passed"] for g in site["gusts"])
    assert f"**every limit holds on {passed} of 3**" in report
    assert "## One schedule for a site class" in report and "](site_class.png)" in report
    assert (out / "site_class.png").stat().st_size > 1000


def test_a_site_class_no_schedule_can_serve_is_refused_before_the_grid(tmp_path, capsys):
    assert envelope.main(["--class-tail-wind", "5", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert "the corner 'wind +5 m/s, slope 0°, rigid' has no schedule whatever the drive" in err
    assert "--class-tail-wind" in err and "envelope: " not in err  # no site of the grid was run
    assert not (tmp_path / "e").exists() and not (tmp_path / "e.checkpoint").exists()


# --- the site class's report and robust_schedule.json against the summary, re-rendered from stored figures ---

def _gusty(wind, seed, failed, held_overload_kN, overload_kN, lever_arm_m, peak_kN=120.0, held_peak_kN=121.0):
    """A gusty site's record (`GustTask`'s fields) with the figures of the quick run's site of that seed."""
    return {"wind_speed_m_s": wind, "slope_deg": 2.0, "ground": "rigid", "seed": seed, "passed": not failed,
            "failed": failed, "lowering_time_s": 55.7, "end_error_rad": 4.4e-4, "peak_tension_N": 1e3 * peak_kN,
            "min_tension_N": 16e3, "overload_N": 1e3 * overload_kN, "residual_sway_rad": 1.4e-5, "peak_gust_m_s": -1.9,
            "held_peak_tension_N": 1e3 * held_peak_kN, "held_min_tension_N": 71e3,
            "held_overload_N": 1e3 * held_overload_kN, "lever_arm_min_m": lever_arm_m}


#: Six sites of the quick run (`--quick`, seeds 0, 1, 2, 5, 7, 14): seed 1 breaks the overload limit only while held.
QUICK_GUSTS = [_gusty(-1.949, 0, [], 1.1, 12.7, 0.447), _gusty(-7.843, 1, ["overload (held)"], 155.8, 16.8, 0.150),
               _gusty(0.671, 2, [], 0.1, 13.7, 0.451), _gusty(-7.681, 5, ["overload", "overload (held)"], 79.1, 37.2,
                                                          0.209),
               _gusty(-5.153, 7, [], 11.5, 13.1, 0.418), _gusty(-5.053, 14, [], 14.1, 14.6, 0.395)]


def _site_class_summary(gusts, site_class=None) -> dict:
    """A summary with a site class as check_site_class assembles it: the class, a followable schedule, one corner,
    the gusty sites, and the gust limit and operating range robustness derives from them."""
    import dataclasses
    from robustness.site_class import SiteClass, gust_head_limit, operating_range
    site_class = site_class or SiteClass()
    schedule = TriggeredSchedule(np.array([0.0, 3.6, 48.0]), np.array([0.0, 1.255, 1.255]), 0.044, 0.3486, DEFAULT,
                                 Limits())
    limit = gust_head_limit(site_class, gusts)
    corner = {"wind_speed_m_s": 0.0, "slope_deg": 0.0, "ground": "rigid", "name": "wind +0 m/s, slope 0°, rigid",
              "passed": True, "lowering_time_s": 55.90, "own_optimum_s": 55.92, "trigger_time_s": 52.3,
              "end_error_rad": 4.5e-4, "peak_tension_N": 156e3, "residual_sway_rad": 1.2e-5}
    return {"parameters": DEFAULT.to_dict(), "limits": Limits().to_dict(), "site_class": {
        "class": dataclasses.asdict(site_class), "description": site_class.describe(), "start_lever_arm_m": 0.451,
        "span_per_drum_rad_rad": 0.0192, "schedule": schedule.to_dict(),
        "rounds": [{"scenarios": [corner["name"]], "iterations": 92, "solve_time_s": 17.1, "failing": []}],
        "corners": [corner], "gusts": gusts, "gust_limit": limit, "operating_range": operating_range(site_class, limit),
        "elapsed_s": 30.0}}


def _report(summary) -> str:
    """The site class's section of report.md."""
    from studies.reports.site_class import site_class_section
    return "\n".join(site_class_section(summary["site_class"], summary["limits"]))


def _within_limits(g: dict, limits: dict) -> bool:
    """Every figure of a gusty site within its limit (1 %), the held phase included."""
    return (max(g["peak_tension_N"], g["held_peak_tension_N"]) <= 1.01 * limits["tension_max_N"]
            and min(g["min_tension_N"], g["held_min_tension_N"]) >= limits["slack_threshold_N"] / 1.01
            and max(g["overload_N"], g["held_overload_N"]) <= 1.01 * limits["overload_max_N"])


def test_the_site_class_report_says_what_its_summary_figures_say():
    """One definition of passing: the sites the report counts as passing are those whose every figure, held phase
    included, is within its limit; its statements on the failing and passing sites are the summary's figures."""
    summary = _site_class_summary(QUICK_GUSTS)
    limits, gusts = summary["limits"], QUICK_GUSTS
    report = _report(summary)
    within = [g for g in gusts if _within_limits(g, limits)]
    assert [g["passed"] for g in gusts] == [g in within for g in gusts]
    assert f"**every limit holds on {len(within)} of {len(gusts)}**" in report
    failed = [g for g in gusts if g not in within]
    held = [g for g in failed if g["held_overload_N"] > limits["overload_max_N"]]
    assert f"{len(held)} of the {len(failed)} already break the overload limit" in report
    assert f"lever arm about the hinge down to {min(g['lever_arm_min_m'] for g in failed):.3f} m on the failing" in report
    assert (f"Over the {len(within)} passing gusty sites" in report and
            f"{max(g['held_overload_N'] for g in within) / 1e3:.1f} kN held (limit ±30 kN)" in report)
    assert "Failures by limit" in report and "overload (held): 2" in report
    head = summary["site_class"]["operating_range"]["head_wind_max_m_s"]
    assert head == 5.1 and "lowering is allowed in mean winds up to 5.1 m/s head and 1.5 m/s tail" in report
    assert "on rigid and soft ground" in report and " to soft ground" not in report


def test_robust_schedule_json_carries_the_operating_range_the_plc_enforces_and_loads_back(tmp_path):
    from controllers import OperatingRange
    from studies.reports.robust_schedule import write_schedule
    summary = _site_class_summary(QUICK_GUSTS)
    write_schedule(summary, tmp_path / "robust_schedule.json")
    saved = json.loads((tmp_path / "robust_schedule.json").read_text())
    site = summary["site_class"]
    assert saved["operating_range"] == site["operating_range"] and saved["gust_limit"] == site["gust_limit"]
    span = OperatingRange(**{k: v for k, v in saved["operating_range"].items() if k != "grounds"})
    assert span.head_wind_max_m_s == 5.1 < saved["site_class"]["head_wind_m_s"] == 8.0
    assert saved["operating_range"]["grounds"] == ["rigid", "soft"]
    assert all(key in saved["what"] for key in ("operating_range", "gust_limit", "head_wind_max_m_s", "grounds"))
    loaded = TriggeredSchedule.from_json(tmp_path / "robust_schedule.json")
    assert loaded.to_dict() == site["schedule"] and loaded.limits == Limits()


@pytest.mark.parametrize("gusts, reason", [
    (QUICK_GUSTS + [_gusty(0.8, 20, ["overload"], 1.0, 31.0, 0.45)], "calm air or a tail wind (up to +0.80 m/s mean)"),
    ([g for g in QUICK_GUSTS if g["seed"] not in (7, 14, 0)], "no gusty site in a head wind below the weakest failing"),
])
def test_a_gust_limit_that_cannot_be_derived_is_said_so_with_its_reason(tmp_path, gusts, reason):
    from studies.reports.robust_schedule import write_schedule
    summary = _site_class_summary(gusts)
    report = _report(summary)
    assert "**For the operator's manual:** no gust limit was derived: " in report and reason in report
    assert "No gust limit was derived: " in report  # and again under the failures
    write_schedule(summary, tmp_path / "robust_schedule.json")
    saved = json.loads((tmp_path / "robust_schedule.json").read_text())
    assert saved["gust_limit"]["head_wind_max_m_s"] is None and reason in saved["gust_limit"]["reason"]
    assert saved["operating_range"]["head_wind_max_m_s"] == 8.0 and reason in saved["operating_range"]["source"]


def test_a_calm_class_is_reported_without_gusts_and_zero_without_a_sign():
    from robustness.site_class import SiteClass
    calm = SiteClass(head_wind_m_s=0.0, tail_wind_m_s=0.0, slope_min_deg=-0.0, slope_max_deg=0.0,
                     grounds=("soft", "firm", "rigid"))
    gusts = [{**_gusty(-0.0, k, [], 0.0, 12.0, 0.45), "peak_gust_m_s": 0.0, "slope_deg": -0.0} for k in range(3)]
    report = _report(_site_class_summary(gusts, calm))
    assert "no gusts" in report and "intensity" not in report
    assert "strongest tail-ward gust 0.00 m/s" in report
    assert "on soft, firm and rigid ground" in report and "soft to firm" not in report
    import re
    assert not re.search(r"(?<![\w.])-0(?:\.0+)?(?![\d.])", report), re.findall(r".{30}-0(?![\d.]).{10}", report)


def test_report_numbers_print_zero_without_a_sign_and_lists_read_as_prose():
    from studies.reports.text import listing, number
    assert [number(-0.0), number(-0.0, "+g"), number(0.0, "+g"), number(-1e-4, ".2f"), number(-1e-4, "+.3f")] == \
        ["0", "0", "0", "0.00", "0.000"]
    assert [number(-5.0, "+g"), number(2.5, "+.2f"), number(-0.004, ".2f")] == ["-5", "+2.50", "0.00"]
    assert [listing(["rigid"]), listing(["rigid", "soft"]), listing(["soft", "firm", "rigid"])] == \
        ["rigid", "rigid and soft", "soft, firm and rigid"]

