"""The closed loop's robustness margin against the run check's own pass/fail, on runs that fail each requirement
(each limit tightened in turn, past the middle of the runs' figures, the landing too, and faults that end in the
safety layer's controlled stop)."""
import dataclasses

import numpy as np
import pytest

from analysis import uniform_samples
from dynamics.parameters import DEFAULT
from ocp import RunCheck, run_figures
from robustness import FACTORS, item_maker
from controllers.redundancy import INCLINOMETER_LOST_LANDING_RAD
from robustness.closed_loop import CLOSED_LOOP_SITES, LANDING_RAD
from robustness.margins import MARGIN_REQUIREMENTS, run_margins

#: Each requirement's pass in the check's own words: the record's flags and failed list.
PASSES = {"landing": lambda f: f["landed"], "slack": lambda f: "slack" not in f["failed"],
          "overload": lambda f: f["overload_ok"], "braking": lambda f: f["braking_ok"],
          "residual_sway": lambda f: f["sway_ok"], "engine": lambda f: "engine" not in f["failed"]}


@pytest.fixture(scope="module")
def runs(tasks):
    """(run, the drive's own drum limits, the schedule's breaches) of every drive on a few drawn bridges and
    sites, two faults the safety layer stops the drum on (two instruments lost at once) and two it lands on in a
    degraded mode (the span inclinometer lost early and late)."""
    make = item_maker(FACTORS, DEFAULT)
    items = [{**make(row), "seed": k, "site": site} for k, (row, site) in
             enumerate(zip(uniform_samples(FACTORS, 5, 7), CLOSED_LOOP_SITES.gust_items(5, 7)))]
    two = [{"sensor": "load_pin", "kind": "dropout", "start_s": 5.0},
           {"sensor": "span_inclinometer", "kind": "stuck", "start_s": 5.0}]
    faults = [{**items[0], "faults": two}, {**items[1], "faults": two},
              {**items[2], "fault": {"sensor": "span_inclinometer", "kind": "dropout", "start_s": 1.5}},
              {**items[2], "fault": {"sensor": "span_inclinometer", "kind": "dropout", "start_s": 30.0}}]
    out = []
    for case, item in ([(c, i) for c in ("time_schedule", "angle_engine", "angle_hydraulic") for i in items]
                       + [("angle_engine", faults[0]), ("angle_hydraulic", faults[1]), ("angle_hydraulic", faults[2]),
                          ("angle_engine", faults[3])]):
        run, _, drive = tasks[case].simulate(item)
        if drive is not None and drive.result.decision is not None and drive.result.decision.refused:
            continue
        own = None if drive is None or drive.actuator.engine_path else drive.actuator.drum_limits(
            run.trajectory.params.transmission_ratio)
        out.append((run, own))
    return out


def _checked(run, own, limits, landing_rad=LANDING_RAD):
    """The record's figures and the margins of a run checked against limits."""
    stop = run.stop_time_s if run.stop_time_s is not None else np.inf
    verification = RunCheck(run.trajectory.params, limits).verify(run, stop, [], own)
    return run_figures(run, verification, landing_rad), run_margins(run, verification, limits, landing_rad, own)


def _tightened(runs, base):
    """One Limits per requirement, its limit moved past the middle of the runs' figures (a landing tolerance
    too), so that some runs break it and some keep it."""
    figures = [_checked(run, own, base)[0] for run, own in runs]
    middle = lambda key: float(np.median([f[key] for f in figures if f[key] is not None]))
    rpm = float(np.median([np.max(run.trajectory.engine_rpm) for run, own in runs if own is None]))  # engine path
    return [(dataclasses.replace(base, slack_threshold_N=middle("min_tension_N")), LANDING_RAD),
            (dataclasses.replace(base, overload_max_N=middle("overload_N")), LANDING_RAD),
            (dataclasses.replace(base, brake_factor=1.0), LANDING_RAD),
            (dataclasses.replace(base, residual_sway_max_rad=middle("residual_sway_rad")), LANDING_RAD),
            (dataclasses.replace(base, tension_max_N=middle("peak_tension_N")), LANDING_RAD),
            (dataclasses.replace(base, engine_rpm_max=0.98 * rpm), LANDING_RAD),
            (base, float(np.median([abs(f["end_error_rad"]) for f in figures])))]


def test_each_margin_has_the_sign_of_its_own_check_and_the_least_that_of_the_whole(runs, tasks):
    base = tasks["angle_engine"].angle.limits
    seen = {name: set() for name in MARGIN_REQUIREMENTS}
    for limits, landing_rad in [(base, LANDING_RAD), *_tightened(runs, base)]:
        for run, own in runs:
            figures, margins = _checked(run, own, limits, landing_rad)
            assert set(margins["margins"]) == set(MARGIN_REQUIREMENTS) and not margins["refused"]
            for name, passes in PASSES.items():
                assert (margins["margins"][name] >= 0.0) == passes(figures), (name, margins, figures)
                seen[name].add(passes(figures))
            # the tension against the larger of its limit and the tension at rest at the start
            over = figures["peak_tension_N"] > max(limits.tension_max_N, figures["start_tension_N"])
            assert (margins["margins"]["tension"] < 0.0) == over
            assert figures["tension_ok"] or figures["start_tension_N"] > limits.tension_max_N or over
            seen["tension"].add(not over)
            # the whole: failed, less the optimiser's 1 mrad end check and a tension no higher than at the start
            broken = set(figures["failed"]) - {"end_reached"} - (set() if over else {"tension"})
            assert (margins["margin"] < 0.0) == bool(broken or not figures["landed"]), (margins, figures)
            assert margins["margin"] == margins["margins"][margins["binding"]] == min(margins["margins"].values())
            if figures["slack"]:  # the cable in compression is below any threshold
                assert margins["margins"]["slack"] < 0.0
            if not figures["landed"] and figures["stopped"]:  # how far from horizontal it stopped, normalised
                assert margins["margins"]["landing"] == pytest.approx(
                    1.0 - abs(figures["end_error_rad"]) / landing_rad, rel=1e-12)
    assert {n: s for n, s in seen.items() if s != {True, False}} == {}  # each kind passed and failed


def test_a_drum_that_never_stops_is_short_of_a_landing_by_at_least_a_tolerance(runs, tasks):
    """The run as if its drum had never stopped (no stop index): no landing and no sway window."""
    run, own = runs[0]
    turning = dataclasses.replace(run, stop_index=None, window=slice(0, run.trajectory.t_s.size))
    figures, margins = _checked(turning, own, tasks["angle_engine"].angle.limits)
    tr = run.trajectory
    short = -1.0 - abs(tr["centroid_angle_rad"][-1] - tr.params.end_centroid_angle_rad) / LANDING_RAD
    assert not figures["landed"] and not figures["sway_ok"] and margins["margin"] < 0.0
    assert margins["margins"]["landing"] == margins["margins"]["residual_sway"] == pytest.approx(short, rel=1e-12)


def test_a_refused_start_has_no_margin_and_a_bad_tolerance_is_refused(runs, tasks):
    run, own = runs[0]
    verification = RunCheck(run.trajectory.params, tasks["angle_engine"].angle.limits).verify(run, 1.0, [], own)
    assert run_margins(run, verification, tasks["angle_engine"].angle.limits, LANDING_RAD, own, refused=True) == {
        "refused": True, "stopped_at_start": False, "margin": None, "margins": None, "binding": None}
    with pytest.raises(ValueError, match=r"landing_rad \[rad\], allowed \(0, inf\)"):
        run_margins(run, verification, tasks["angle_engine"].angle.limits, 0.0)


def test_a_run_in_a_degraded_mode_is_judged_by_the_tolerance_its_safety_layer_latched(tasks):
    """The record's mode and tolerance: a run that lost its span inclinometer at 1.5 s is judged by the wider
    tolerance its safety layer latched (`LoopResult.landing_tolerance_rad`), a run without a fault by the study's;
    a case file's own landing tolerance (here twice the study's) widens both alike."""
    make = item_maker(FACTORS, DEFAULT)
    items = [{**make(row), "seed": k, "site": site} for k, (row, site) in
             enumerate(zip(uniform_samples(FACTORS, 5, 7), CLOSED_LOOP_SITES.gust_items(5, 7)))]
    task = tasks["angle_engine"]
    item = next(i for i in items if not task({**i, "fault": None})["interlock_refused"])
    early = {**item, "fault": {"sensor": "span_inclinometer", "kind": "dropout", "start_s": 1.5}}
    lost, honest = task(early), task({**item, "fault": None})
    latched = task.simulate(early)[2].result.landing_tolerance_rad
    assert (lost["mode"], honest["mode"]) == ("inclinometer_lost", "nominal")
    assert latched > INCLINOMETER_LOST_LANDING_RAD
    assert lost["landing_tolerance_rad"] == pytest.approx(latched, rel=1e-12)
    assert honest["landing_tolerance_rad"] == LANDING_RAD
    assert lost["margins"]["landing"] == pytest.approx(1.0 - abs(lost["end_error_rad"]) / latched, rel=1e-12)
    wide = dataclasses.replace(task, landing_rad=2.0 * LANDING_RAD)
    assert wide(early)["landing_tolerance_rad"] == pytest.approx(2.0 * latched, rel=1e-12)
    assert wide({**item, "fault": None})["landing_tolerance_rad"] == 2.0 * LANDING_RAD


def test_a_hydraulic_drive_holds_its_engine_margin_by_construction(nominal_optimum):
    """The drive's model clips the drum at its own top speed and acceleration, the limits its engine margin is
    measured against: a schedule asking 1.5 times the nominal speed, above the drive's top, still runs at an engine
    margin of at least 1 (the rare-failure estimate watches it, `HELD_BY_THE_DRIVE`)."""
    from controllers import HYDRAULIC, AngleSchedule, AutomationDrive, verify_automation
    from dynamics.simulate import Simulator
    from robustness.margins import engine_margin
    from robustness.rare_failures import HELD_BY_THE_DRIVE

    nominal = AngleSchedule.from_solution(nominal_optimum[1])
    fast = dataclasses.replace(nominal, drum_speed_rad_s=1.5 * nominal.drum_speed_rad_s,
                               start_drum_speed_rad_s=1.5 * nominal.start_drum_speed_rad_s)
    own = HYDRAULIC.drum_limits(DEFAULT.transmission_ratio)
    assert np.max(fast.drum_speed_rad_s) > own[0]  # it asks past the drive's top speed
    drive = AutomationDrive(Simulator(DEFAULT), fast, HYDRAULIC, seed=3)
    run, _ = verify_automation(drive)
    assert np.max(run.trajectory.drum_speed_rad_s) == pytest.approx(own[0], rel=1e-9)  # the clip acted
    assert engine_margin(run, drive.limits, own) >= 1.0 - 1e-12
    assert "engine" in HELD_BY_THE_DRIVE["angle_hydraulic"] and "engine" in HELD_BY_THE_DRIVE["nmpc_hydraulic"]
