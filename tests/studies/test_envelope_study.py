"""The envelope study end to end on a small grid, its input checks, and the wind limits it reads off."""
import json
import math

import numpy as np
import pytest

from controllers import SENSORS
from controllers.safety import PRESTART_WINDOW_S, measurement_uncertainty
from dynamics import DEFAULT, Simulator
from ocp import Limits, MinimumTimeLowering
from ocp.robust import TriggeredSchedule, verify_triggered
from robustness.envelope import allowed_winds, feasible_wind_ranges, site_parameters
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
    assert ("| rigid | +0° | 6 m/s or more (grid edge) | 0 (the next wind of the grid has none) | -6 to +0 m/s |"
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
    out = tmp_path / "envelope"
    assert envelope.main(["--winds", "0", "--slopes", "0", "--grounds", "rigid", "--class-head-wind", "4",
                          "--class-tail-wind", "0", "--class-slopes", "0", "0", "--class-grounds", "rigid",
                          "--gusts", "3", "--serial", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    site = summary["site_class"]
    assert [c["name"] for c in site["corners"]] == ["wind +0 m/s, slope 0°, rigid", "wind -4 m/s, slope 0°, rigid"]
    assert all(c["passed"] for c in site["corners"]) and len(site["gusts"]) == 3
    # the file a PLC would load, reloaded and re-simulated here: the study's figures again
    saved = json.loads((out / "robust_schedule.json").read_text())
    schedule = TriggeredSchedule(np.array(saved["t_s"]), np.array(saved["drum_speed_rad_s"]),
                                 saved["trigger_angle_rad"], saved["stop_deceleration_rad_s2"], DEFAULT, Limits())
    for corner in site["corners"]:
        lowering = MinimumTimeLowering(site_parameters(DEFAULT, corner["wind_speed_m_s"], 0.0, "rigid"))
        _, verification = verify_triggered(lowering, schedule)
        assert verification.passed
        assert verification.lowering_time_s == pytest.approx(corner["lowering_time_s"], abs=1e-9)
        # one schedule costs little against the corner's own optimum
        assert abs(corner["lowering_time_s"] - corner["own_optimum_s"]) < 0.005 * corner["own_optimum_s"]
    report = (out / "report.md").read_text()
    assert "## One schedule for a site class" in report and "](site_class.png)" in report
    assert (out / "site_class.png").stat().st_size > 1000


def test_a_site_class_no_schedule_can_serve_is_refused_before_the_grid(tmp_path, capsys):
    assert envelope.main(["--class-tail-wind", "5", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert "the corner 'wind +5 m/s, slope 0°, rigid' has no schedule whatever the drive" in err
    assert "--class-tail-wind" in err and "envelope: " not in err  # no site of the grid was run
    assert not (tmp_path / "e").exists() and not (tmp_path / "e.checkpoint").exists()
