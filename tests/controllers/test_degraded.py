"""The safety layer's degraded modes: one lost instrument lands on its substitute within every limit, two stop
safely, the faulty reading never reaches the drive, the substitute span angle tracks the true one, and the
calibration's recursion is the batch least squares it stands for."""
import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from analysis import uniform_samples
from controllers.actuators import ENGINE, HYDRAULIC
from controllers.instruments import SENSORS
from controllers.angle_schedule import AngleSchedule
from controllers.automation import AutomationDrive, verify_automation
from controllers.errors import DesignError
from controllers.faults import FAULT_KINDS, Fault
from controllers.loop import Prestart
from controllers.redundancy import (CALIBRATION, INCLINOMETER_LOST_LANDING_MAX_RAD, INCLINOMETER_LOST_LANDING_RAD,
                                    RedundancyConfig, calibration_update, initial_calibration)
from controllers.safety import (CONFIG_FIELDS, MEMORY_FIELDS, MODE_EVENTS, MODES, READING_INSTRUMENTS, STOP_CHECKS,
                                initial_memory, safety_function)
from dynamics import compiled
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator
from dynamics.wind import RECORD_S
from robustness import FACTORS, item_maker
from ocp import run_figures
from robustness.closed_loop import CLOSED_LOOP_SITES, FAULT_MAGNITUDES, LANDING_RAD, run_landing_rad
from robustness.envelope import site_parameters
from robustness.margins import STOPPED_AT_START_RAD, run_margins
from robustness.site_class import gusty_start

pytestmark = pytest.mark.skipif(not compiled.available(), reason="the runs tick in C (a C compiler)")

#: The study's draw of bridges and sites (studies/closed_loop.py SEED).
SEED = 20261215
#: The mode each single instrument's faults degrade to.
MODE_OF = {"load_pin": "load_pin_lost", "span_inclinometer": "inclinometer_lost", "drum_encoder": "encoder_lost",
           "chassis_level": "chassis_lost"}
#: Every single-instrument fault the instruments can have.
KINDS = [(sensor, kind) for sensor, kinds in FAULT_KINDS.items() for kind in kinds]
#: The loss instants of the matrix over the whole lowering (and `BEFORE_LANDING_S` before each run's landing).
INSTANTS_S = (2.0, 15.0, 30.0, 45.0, 55.0)
#: The span inclinometer's loss instants: from the study's first fault instant (1 s,
#: `robustness.rare_failures.FAULT_WINDOW_S`), where the substitute latches a wider landing tolerance, to the end.
INCLINOMETER_INSTANTS_S = (1.0, 2.0, 3.0, 5.0, 8.0, 15.0, 30.0, 45.0, 55.0)
#: The estimate is honest: every landing error at most this fraction of the tolerance its run latched (a 4σ
#: tolerance whose landing errors stay within 3.2σ; docs/degraded_modes.md gives the ratios measured).
HONEST_RATIO_MAX = 0.8
#: The last loss instant: this long before the run's own landing without a fault [s].
BEFORE_LANDING_S = 0.5
#: The faults a check cannot see just before the stop: a frozen reading is suspicious only with the drum turning
#: (`controllers.faults.TURNING_RAD_S`), lost counts only at the next index mark, which a stopping drum may not
#: reach; then unseen, and the run lands as without them (the landing uses neither).
UNSEEN_NEAR_THE_STOP = ("freeze", "stuck", "lost_counts")
#: The safe stop's requirements (the margins of a run that does not land: never slack, no overload or braking
#: breach, the tension within its limit or no higher than at the start).
SAFE_STOP = ("slack", "overload", "braking", "tension")


@pytest.fixture(scope="module")
def tasks(angle_tasks):
    return angle_tasks


def _items(n: int) -> list[dict]:
    """The study's first n drawn bridges and sites."""
    make = item_maker(FACTORS, DEFAULT)
    return [{**make(row), "seed": k, "site": site} for k, (row, site) in
            enumerate(zip(uniform_samples(FACTORS, n, SEED), CLOSED_LOOP_SITES.gust_items(n, SEED)))]


def _started(task) -> dict:
    """The first of the study's drawn bridges and sites the interlock lets start."""
    return next(i for i in _items(4) if not task({**i, "fault": None})["interlock_refused"])


def _nominal_record(task, item: dict) -> dict:
    """The record of the task's drive on the nominal bridge and site (which the study's site class's interlock
    range does not take: the drive's own, unbounded range), as `ClosedLoopTask` makes it."""
    actuator = HYDRAULIC if task.case == "angle_hydraulic" else ENGINE
    faults = () if item.get("fault") is None else (Fault(**item["fault"]),)
    drive = AutomationDrive(Simulator(DEFAULT), task.angle, actuator, gains=None if actuator is ENGINE else task.gains,
                            seed=0, faults=faults)
    run, verification = verify_automation(drive)
    own = None if actuator.engine_path else actuator.drum_limits(DEFAULT.transmission_ratio)
    landing_rad = run_landing_rad(drive.result.landing_tolerance_rad, LANDING_RAD)
    return {**run_figures(run, verification, landing_rad), "mode": drive.result.mode,
            "landing_tolerance_rad": landing_rad,
            "log": [{"t_s": e.t_s, "sensor": e.sensor, "fault": e.fault} for e in drive.log],
            **run_margins(run, verification, drive.limits, landing_rad, own), "interlock_refused": drive.result.refused}


def _fault(sensor: str, kind: str, start_s: float) -> dict:
    return {"sensor": sensor, "kind": kind, "start_s": start_s, "magnitude": FAULT_MAGNITUDES.get(kind, 0.0)}


def _lands_in_its_mode(record: dict, sensor: str, kind: str) -> None:
    """Landed within every limit (margin ≥ 0, the landing's within the run's own tolerance) in the fault's mode,
    the log naming the fault, then the mode."""
    mode = MODE_OF[sensor]
    if not record["log"] and kind in UNSEEN_NEAR_THE_STOP:
        assert record["mode"] == "nominal" and record["landed"] and record["margin"] >= 0.0
        return
    assert record["mode"] == mode and record["landed"], (record["mode"], record["end_error_rad"])
    assert record["margin"] >= 0.0, (record["binding"], record["margins"])
    events = [(e["sensor"], e["fault"]) for e in record["log"]]
    assert events[0] == (sensor, kind) and events[1] == MODE_EVENTS[MODES.index(mode) - 1], events


@pytest.mark.parametrize("case, sensor, kind, start_s", [
    ("angle_engine", "span_inclinometer", "stuck", 30.0), ("angle_engine", "drum_encoder", "lost_counts", 15.0),
    ("angle_hydraulic", "load_pin", "dropout", 2.0), ("angle_hydraulic", "span_inclinometer", "dropout", 55.0)])
def test_one_lost_instrument_lands_in_its_mode_within_every_limit(tasks, case, sensor, kind, start_s):
    item = _started(tasks[case])
    _lands_in_its_mode(tasks[case]({**item, "fault": _fault(sensor, kind, start_s)}), sensor, kind)


@pytest.mark.parametrize("case", ["angle_engine", "angle_hydraulic"])
def test_a_latent_fault_from_the_release_lands_or_stops_the_span_at_its_start(tasks, case):
    """Faults already there when the brake releases (as a latent one is): a frozen load pin and a stuck chassis
    inclinometer land in their modes; a stuck span inclinometer, seen before the span has moved, stops with the
    span within 0.1° of its start and every safe-stop requirement held: a stop at the start, whose landing and
    residual-sway margins are its distance to `STOPPED_AT_START_RAD`."""
    task = tasks[case]
    item = _started(task)
    for sensor, kind in (("load_pin", "freeze"), ("chassis_level", "stuck")):
        _lands_in_its_mode(task({**item, "fault": _fault(sensor, kind, 0.0)}), sensor, kind)
    stuck = {**item, "fault": _fault("span_inclinometer", "stuck", 0.0)}
    record = task(stuck)
    assert record["mode"] == "stopped" and all(record["margins"][m] >= 0.0 for m in SAFE_STOP), record["margins"]
    run, _, _ = task.simulate(stuck)
    angle_rad = run.trajectory["centroid_angle_rad"]
    moved = abs(angle_rad[run.stop_index] - angle_rad[0])
    assert moved < math.radians(0.1) and record["stopped_at_start"] and record["margin"] >= 0.0
    assert record["margins"]["landing"] == record["margins"]["residual_sway"] == pytest.approx(
        1.0 - moved / STOPPED_AT_START_RAD, rel=1e-12)


@pytest.mark.parametrize("case", ["angle_engine", "angle_hydraulic"])
def test_two_lost_instruments_stop_safely(tasks, case):
    """A load-pin dropout and a stuck inclinometer at once: the controlled stop, never slack, no breach."""
    item = _started(tasks[case])
    faults = (Fault("load_pin", "dropout", 20.0), Fault("span_inclinometer", "stuck", 20.0))
    _, _, landed = tasks[case].simulate({**item, "fault": None})
    drive = dataclasses.replace(landed, faults=faults)
    run, verification = verify_automation(drive, *_site_start(tasks[case], item))
    assert not drive.result.refused and drive.result.mode == "stopped", [(e.sensor, e.fault) for e in drive.log]
    assert ("safety_layer", "controlled stop") in [(e.sensor, e.fault) for e in drive.log]
    judged = run_margins(run, verification, drive.limits, INCLINOMETER_LOST_LANDING_RAD,
                         None if drive.actuator.engine_path else
                         drive.actuator.drum_limits(run.trajectory.params.transmission_ratio), stopped=True)
    margins = judged["margins"]
    assert margins["landing"] < 0.0 and not judged["stopped_at_start"]  # short of horizontal, in mid-air
    angle_rad = run.trajectory["centroid_angle_rad"]
    from_start = 1.0 - abs(angle_rad[run.stop_index] - angle_rad[0]) / STOPPED_AT_START_RAD
    short = 1.0 - abs(run.end_error_rad) / INCLINOMETER_LOST_LANDING_RAD
    assert margins["landing"] == pytest.approx(max(from_start, short), rel=1e-12)  # the nearer of its two ends
    assert all(margins[name] >= 0.0 for name in SAFE_STOP), margins


def _site_start(task, item):
    """(wind, initial state, prestart) of an item's site, as the task runs it."""
    site = item["site"]
    params = site_parameters(task.base.replace(**item["overrides"]), site["wind_speed_m_s"], site["slope_deg"],
                             site["ground"])
    held, wind, record = gusty_start(Simulator(params), site["wind_speed_m_s"], task.turbulence, int(site["seed"]),
                                     float(task.angle.start_t_s[-1]) + 120.0)
    return wind, held.states[-1], Prestart.held(held, record, RECORD_S)


@pytest.fixture(scope="module")
def schedule(nominal_optimum):
    return AngleSchedule.from_solution(nominal_optimum[1])


def test_the_faulty_reading_never_reaches_the_drive_and_the_damping_loop_goes_without_a_step(tasks):
    """Hydraulic drive with its damping loop, the load pin lost early (its correction largest): at the tick the
    fault is seen the last command is held; after it the command never rises faster than the schedule's ramp."""
    task = tasks["angle_hydraulic"]
    drive = AutomationDrive(Simulator(DEFAULT), task.angle, HYDRAULIC, gains=task.gains, seed=1,
                            faults=(Fault("load_pin", "spike", 2.0, 50e3),))
    verify_automation(drive)
    result, decel = drive.result, drive.safety().stop_decel_rad_s2
    seen = next(e.t_s for e in result.log if e.fault == "spike")
    t, safe = result["t_s"], result["safe_command_rad_s"]
    k = int(np.flatnonzero(t == seen)[0])
    assert safe[k] == safe[k - 1]  # held
    after = (t > seen) & (t < seen + 5.0)
    assert np.max(np.diff(safe)[after[1:]]) <= decel * 0.005 * (1 + 1e-9)
    assert result.mode == "load_pin_lost"
    tension = 3 * list(READING_INSTRUMENTS).index("tension")  # its value, valid and fresh (`reading_vector`)
    assert np.all(result.ticks["supervised"][t > seen, tension:tension + 3] == 0.0)  # no load pin: no damping loop
    assert np.all(result.ticks["readings"][t > seen + 0.1, tension + 1] == 1.0)  # though the spike's pin reads on


def test_the_substitute_span_angle_tracks_the_true_one(schedule):
    """On the odd and the nominal bridge the inclinometer lost at 15 s: the angle the law gets (the substitute)
    is within the degraded tolerance of the true centroid angle at every tick to the drum's stop (the slow test
    does the drawn bridges and sites)."""
    odd = DEFAULT.replace(transmission_ratio=DEFAULT.transmission_ratio * 0.99, k_c=DEFAULT.k_c * 0.7)
    for params in (DEFAULT, odd):
        _substitute_tracks(AutomationDrive(Simulator(params), schedule, ENGINE, seed=2,
                                           faults=(Fault("span_inclinometer", "dropout", 15.0),)))


def _substitute_tracks(drive, wind=None, start=None, prestart=None) -> float:
    """The substitute's largest error [rad] against the true centroid angle at the ticks from the loss to the
    drum's stop (its noise included), checked within the landing tolerance its run latched."""
    run, _ = verify_automation(drive, wind, start, prestart)
    result = drive.result
    assert result.mode == "inclinometer_lost"
    lost = next(e.t_s for e in result.log if e.sensor == "span_inclinometer")
    t = result["t_s"]
    during = (t > lost) & (t <= run.stop_time_s)
    true = np.interp(t[during], run.trajectory.t_s, run.trajectory["centroid_angle_rad"])
    error = np.abs(result.ticks["supervised"][during, 0] - true)
    assert np.max(error) <= result.landing_tolerance_rad, (np.max(error), result.landing_tolerance_rad)
    return float(np.max(error))


def _stops_safely(drive, why: tuple = ()) -> None:
    """The controlled stop, logged last but for why (the failed checks' `STOP_CHECKS`), never slack, no overload or
    braking breach."""
    run, verification = verify_automation(drive)
    events = [(e.sensor, e.fault) for e in drive.log]
    assert drive.result.mode == "stopped" and events[len(events) - len(why) - 1:] == [
        ("safety_layer", "controlled stop"), *why], events
    assert not run.trajectory.slack[run.window].any()
    assert all(verification.worst[name].relative_violation == 0.0 for name in ("overload", "braking", "slack"))


def test_a_substitute_that_fails_its_check_stops(schedule):
    """The inclinometer lost at 0.1 s (before the span has moved: its calibration's 4σ at the landing wider than
    `INCLINOMETER_LOST_LANDING_MAX_RAD`) and an encoder that loses counts again after its re-reference: each a
    controlled stop, safe, the failed check logged after it."""
    for faults, why in (((Fault("span_inclinometer", "dropout", 0.1),), "landing_tolerance"),
                        ((Fault("drum_encoder", "lost_counts", 5.0, 100.0),
                          Fault("drum_encoder", "lost_counts", 25.0, 100.0)), "index_mark")):
        _stops_safely(AutomationDrive(Simulator(DEFAULT), schedule, ENGINE, seed=1, faults=faults),
                      (STOP_CHECKS[why],))


@pytest.mark.parametrize("faults", [
    (Fault("span_inclinometer", "dropout", 15.0), Fault("chassis_level", "stuck", 16.0)),
    (Fault("chassis_level", "dropout", 15.0), Fault("span_inclinometer", "stuck", 20.0))],
    ids=["chassis_stuck_after_the_inclinometer", "inclinometer_stuck_after_the_chassis"])
def test_a_chassis_level_lost_with_the_span_inclinometer_stops_safely(schedule, faults):
    """The span angle's substitute reads the chassis inclinometer: losing both, in either order, is two lost
    instruments, each fault logged, the controlled stop, safe (the first case landed 7.2 mrad past horizontal in
    inclinometer_lost before the chassis level was supervised)."""
    drive = AutomationDrive(Simulator(DEFAULT), schedule, ENGINE, seed=0, faults=faults)
    _stops_safely(drive)
    logged = [(e.sensor, e.fault) for e in drive.log if (e.sensor, e.fault) not in MODE_EVENTS]
    assert logged == [(f.sensor, f.kind) for f in faults], logged


@pytest.mark.parametrize("actuator", [ENGINE, HYDRAULIC], ids=["engine", "hydraulic"])
@pytest.mark.parametrize("kind", FAULT_KINDS["chassis_level"])
def test_a_chassis_level_lost_alone_lands_in_its_mode_as_nominal(tasks, actuator, kind):
    """The angle law does not read the chassis inclinometer: lost alone, the lowering lands in chassis_lost within
    every limit and the nominal tolerance, at the nominal run's speed (no limit in that mode)."""
    task = tasks["angle_engine" if actuator is ENGINE else "angle_hydraulic"]
    record = _nominal_record(task, {"fault": _fault("chassis_level", kind, 15.0)})
    _lands_in_its_mode(record, "chassis_level", kind)
    assert record["landing_tolerance_rad"] == LANDING_RAD
    honest = _nominal_record(task, {"fault": None})
    assert record["lowering_time_s"] == pytest.approx(honest["lowering_time_s"], abs=0.05)


@pytest.mark.parametrize("actuator", [ENGINE, HYDRAULIC], ids=["engine", "hydraulic"])
def test_an_early_inclinometer_loss_lands_within_the_wider_tolerance_its_estimate_latched(tasks, actuator):
    """Lost at 1.5 s, before the calibration supports ±0.1°: the safety layer latches 4σ of its calibration at the
    landing, wider than the nominal and within the widest, the record is judged by it, and the true landing error
    is within it with room (`HONEST_RATIO_MAX`); the widest made the nominal, the same loss stops."""
    task = tasks["angle_engine" if actuator is ENGINE else "angle_hydraulic"]
    item = {"fault": _fault("span_inclinometer", "dropout", 1.5)}
    record = _nominal_record(task, item)
    _lands_in_its_mode(record, "span_inclinometer", "dropout")
    tolerance = record["landing_tolerance_rad"]
    assert INCLINOMETER_LOST_LANDING_RAD < tolerance <= INCLINOMETER_LOST_LANDING_MAX_RAD
    assert abs(record["end_error_rad"]) <= HONEST_RATIO_MAX * tolerance, (record["end_error_rad"], tolerance)
    assert record["margins"]["landing"] == pytest.approx(1.0 - abs(record["end_error_rad"]) / tolerance, rel=1e-12)
    drive = AutomationDrive(Simulator(DEFAULT), task.angle, actuator, gains=None if actuator is ENGINE else task.gains,
                            seed=0, faults=(Fault(**item["fault"]),))
    loop = drive.closed_loop()
    redundancy = dataclasses.replace(loop.safety.redundancy, landing_tolerance_max_rad=INCLINOMETER_LOST_LANDING_RAD)
    loop.safety = dataclasses.replace(loop.safety, redundancy=redundancy)
    result = loop.run(drive.horizon_s)
    assert result.mode == "stopped" and [(e.sensor, e.fault) for e in result.log[-2:]] == [
        ("safety_layer", "controlled stop"), STOP_CHECKS["landing_tolerance"]], result.log
    assert result.landing_tolerance_rad == INCLINOMETER_LOST_LANDING_RAD


def test_without_fail_operational_every_fault_stops_as_before(schedule):
    """Not fail-operational (`RedundancyConfig()`, the safety layer's default): one lost instrument is the
    controlled stop, unlogged as a mode (its log the fault alone)."""
    drive = AutomationDrive(Simulator(DEFAULT), schedule, ENGINE, seed=1, faults=(Fault("load_pin", "dropout", 20.0),))
    loop = drive.closed_loop()
    loop.safety = dataclasses.replace(loop.safety, redundancy=RedundancyConfig())
    result = loop.run(drive.horizon_s)
    assert result.mode == "stopped" and [(e.sensor, e.fault) for e in result.log] == [("load_pin", "dropout")]


def test_the_calibration_recursion_is_the_batch_weighted_least_squares_with_its_prior():
    """calibration_update over samples equals the normal equations (prior information plus each sample's
    regressor over its variance), solved by numpy."""
    params = DEFAULT
    k = RedundancyConfig.of_design(params, SENSORS, 1.2, 0.75, 0.75)
    sym = [ca.SX.sym(n) for n in ("angle", "drum", "tension", "chassis", "slope")]
    cal = ca.SX.sym("cal", len(CALIBRATION))
    new, _ = calibration_update(k, ca.vertsplit(cal), *sym)
    step = ca.Function("step", [cal, *sym], [ca.vertcat(*new)])
    rng = np.random.default_rng(0)
    state = np.array(initial_calibration(k), dtype=float)
    prior = np.diag(1.0 / np.array([k.length_prior_m, k.compliance_prior_rel, k.angle_prior_rad]) ** 2)
    info, rhs = prior.copy(), np.zeros(3)
    for _ in range(200):
        beta = rng.uniform(1.9, 3.1)
        omega = beta - k.cable_gamma6_rad
        chassis, slope = rng.normal(0.0, 0.01), 0.02
        angle = omega + chassis - k.centroid_offset_rad - slope
        tension, drum = rng.uniform(2e4, 1.5e5), rng.uniform(0.0, 60.0)
        state = np.array(step(state, angle, drum, tension, chassis, slope)).ravel()
        length = math.sqrt(k.cable_l6_m ** 2 + k.cable_l4_m ** 2 + 2 * k.cable_l4_m * k.cable_l6_m * math.cos(beta))
        lever = k.cable_l4_m * k.cable_l6_m * math.sin(beta) / length
        stretch = k.compliance_m_N * tension
        phi = np.array([1.0, stretch, -lever])
        variance = lever ** 2 * (k.angle_noise_rad ** 2 + k.chassis_noise_rad ** 2) + (
            k.compliance_m_N * k.tension_noise_N) ** 2 + k.model_error_m ** 2
        info += np.outer(phi, phi) / variance
        rhs += phi * (length - k.drum_radius_m * drum - stretch) / variance
    np.testing.assert_allclose(state[:3], np.linalg.solve(info, rhs), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(state[3:].reshape(3, 3), np.linalg.inv(info), rtol=1e-5, atol=1e-14)


@pytest.mark.slow
def test_the_degraded_matrix_lands_every_single_fault_within_every_limit(tasks):
    """Every single-instrument fault kind at instants over the whole lowering, on both drives, on the nominal
    bridge and the study's first drawn bridges and sites: landed in its mode, margin ≥ 0. Prints the matrix's
    figures (docs/degraded_modes.md): runs, landed, the worst margin per fault kind and drive."""
    figures, ratios = {}, {}
    for case in ("angle_engine", "angle_hydraulic"):
        nominal = lambda i, task=tasks[case]: _nominal_record(task, i)
        for item, simulate in [({"fault": None}, nominal)] + [(i, tasks[case]) for i in _items(8)]:
            honest = simulate({**item, "fault": None})
            if honest["interlock_refused"]:
                continue
            last_s = honest["lowering_time_s"] - BEFORE_LANDING_S
            for sensor, kind in KINDS:
                for start_s in (INCLINOMETER_INSTANTS_S if sensor == "span_inclinometer" else INSTANTS_S) + (last_s,):
                    record = simulate({**item, "fault": _fault(sensor, kind, start_s)})
                    row = figures.setdefault((case, sensor, kind), [0, 0, math.inf, 0.0, 0])
                    row[0] += 1
                    row[1] += bool(record["landed"] and record["mode"] == MODE_OF[sensor])
                    row[2] = min(row[2], record["margin"])
                    row[3] = max(row[3], abs(record["end_error_rad"] or math.inf))
                    row[4] += not record["log"]
                    _lands_in_its_mode(record, sensor, kind)
                    if record["mode"] == "inclinometer_lost":
                        at = start_s if start_s in INCLINOMETER_INSTANTS_S else "before the landing"
                        ratio = abs(record["end_error_rad"]) / record["landing_tolerance_rad"]
                        best = ratios.setdefault((case, at), [0.0, 0.0])
                        best[:] = max(best[0], ratio), max(best[1], record["landing_tolerance_rad"])
    for (case, sensor, kind), (runs, landed, worst, error, unseen) in sorted(figures.items()):
        print(f"{case} {sensor} {kind}: {runs} runs, {landed} landed in the mode, {unseen} unseen (landed), worst "
              f"margin {worst:.3f}, largest |landing error| {error * 1e3:.3f} mrad")
    for (case, at), (ratio, tolerance) in sorted(ratios.items(), key=lambda row: (row[0][0], str(row[0][1]).zfill(5))):
        print(f"{case} span inclinometer lost at {at}: widest latched tolerance {tolerance * 1e3:.3f} mrad, worst "
              f"|landing error| / tolerance {ratio:.3f}")
    assert max(ratio for ratio, _ in ratios.values()) <= HONEST_RATIO_MAX  # the estimate is honest, with room


@pytest.mark.slow
def test_the_substitute_tracks_the_true_angle_on_the_drawn_bridges(tasks):
    """The substitute's error to the drum's stop, on the study's first drawn bridges and sites, both drives, lost
    at instants over the lowering: within the degraded tolerance. Prints the largest."""
    worst = {}
    for case in ("angle_engine", "angle_hydraulic"):
        task = tasks[case]
        for item in _items(8):
            honest = task({**item, "fault": None})
            if honest["interlock_refused"]:
                continue
            for start_s in INCLINOMETER_INSTANTS_S + (honest["lowering_time_s"] - BEFORE_LANDING_S,):
                _, _, drive = task.simulate({**item, "fault": _fault("span_inclinometer", "dropout", start_s)})
                error = _substitute_tracks(drive, *_site_start(task, item))
                at = "just before the landing" if start_s not in INCLINOMETER_INSTANTS_S else f"at {start_s} s"
                worst[case, at] = max(worst.get((case, at), 0.0), error)
    for (case, at), error in sorted(worst.items()):
        print(f"{case} lost {at}: the substitute within {error * 1e3:.3f} mrad of the true angle")


#: Span-inclinometer losses before the study's first fault instant (1 s), after the span has begun to turn: the
#: calibration has seen a few tenths of a second of it, the latched tolerance is near the widest.
EARLY_INSTANTS_S = (0.6, 0.7, 0.8, 0.9)


@pytest.mark.slow
def test_an_inclinometer_lost_before_the_studys_window_lands_honestly_or_stops_safely(tasks):
    """Lost at 0.6-0.9 s on the study's first 24 drawn bridges and sites, both drives: each run lands in its mode
    within the tolerance it latched (|landing error| at most `HONEST_RATIO_MAX` of it, margin ≥ 0), or makes the
    controlled stop within every safe-stop limit (its tolerance then the nominal). Prints, per drive and instant,
    the runs, the stops, the widest tolerance latched and the worst |landing error| / tolerance."""
    for case in ("angle_engine", "angle_hydraulic"):
        task = tasks[case]
        for start_s in EARLY_INSTANTS_S:
            runs, stops, widest, worst = 0, 0, 0.0, 0.0
            for item in _items(24):
                if task({**item, "fault": None})["interlock_refused"]:
                    continue
                record = task({**item, "fault": _fault("span_inclinometer", "dropout", start_s)})
                runs += 1
                if record["mode"] == "stopped":
                    stops += 1
                    assert record["landing_tolerance_rad"] == LANDING_RAD, record["landing_tolerance_rad"]
                    assert all(record["margins"][name] >= 0.0 for name in SAFE_STOP), record["margins"]
                    continue
                _lands_in_its_mode(record, "span_inclinometer", "dropout")
                ratio = abs(record["end_error_rad"]) / record["landing_tolerance_rad"]
                assert ratio <= HONEST_RATIO_MAX, (case, start_s, item["seed"], ratio)
                widest, worst = max(widest, record["landing_tolerance_rad"]), max(worst, ratio)
            print(f"{case} span inclinometer lost at {start_s} s: {runs} runs, {stops} stopped, widest latched "
                  f"{widest * 1e3:.3f} mrad, worst |landing error| / tolerance {worst:.3f}")


@pytest.mark.parametrize("fields, message", [
    ({"compliance_prior_rel": -0.1}, r"compliance_prior_rel \[-\], allowed \[0, inf\)"),
    ({"inclinometer_lost_speed_rad_s": -1.0}, r"inclinometer_lost_speed_rad_s \[rad/s\], allowed \[0, inf\]"),
    ({"cable_l4_m": 0.0}, r"cable_l4_m \[m\], allowed \(0, inf\)"),
    ({"innovation_alpha": 0.0}, r"innovation_alpha \[-\], allowed \(0, 1\]"),  # 0: the mean never moves
    ({"landing_sigmas": 0.0}, r"landing_sigmas \[-\], allowed \(0, inf\)"),  # 0: the least whatever the fit
    ({"fail_operational": 1}, r"fail_operational: must be true or false"),
])
def test_a_bad_redundancy_configuration_is_refused_by_name(fields, message):
    with pytest.raises(DesignError, match=message):
        RedundancyConfig(**fields)


def test_a_safety_configuration_takes_only_a_redundancy_configuration(schedule):
    config = AutomationDrive(Simulator(DEFAULT), schedule, ENGINE).safety()
    with pytest.raises(DesignError, match=r"redundancy: a controllers.redundancy.RedundancyConfig"):
        dataclasses.replace(config, redundancy=0.75)


def test_the_reduced_speed_is_reached_on_the_schedules_ramp_never_a_step(schedule):
    """The span inclinometer lost at 15 s at the top speed: the command ramps down to 0.75 of it at the schedule's
    deceleration (no step), then holds there."""
    drive = AutomationDrive(Simulator(DEFAULT), schedule, ENGINE, seed=1,
                            faults=(Fault("span_inclinometer", "dropout", 15.0),))
    verify_automation(drive)
    result, config = drive.result, drive.safety()
    t, safe = result["t_s"], result["safe_command_rad_s"]
    lost = next(e.t_s for e in result.log if e.fault == "dropout")
    top = float(np.max(schedule.drum_speed_rad_s))
    ramp_s = (top - config.redundancy.inclinometer_lost_speed_rad_s) / config.stop_decel_rad_s2
    after = (t >= lost) & (t < lost + ramp_s + 5.0)
    assert np.max(np.abs(np.diff(safe[after]))) <= config.stop_decel_rad_s2 * drive.sample_time_s * (1 + 1e-9)
    held = (t > lost + ramp_s + 0.1) & (t < lost + ramp_s + 5.0)
    np.testing.assert_allclose(safe[held], config.redundancy.inclinometer_lost_speed_rad_s, rtol=1e-12)
    assert config.redundancy.inclinometer_lost_speed_rad_s == pytest.approx(0.75 * top, rel=1e-12)


def test_an_inclinometer_sampled_on_the_start_tick_still_has_its_substitute(schedule):
    """Instruments sampled every tick (noise-free, no delay): the inclinometer's first sample falls on the start
    tick, where the interlock decides the slope the calibration needs; the substitute is still calibrated."""
    every_tick = {k: dataclasses.replace(s, noise_std=0.0, resolution=0.0, delay_s=0.0, sample_time_s=0.005)
                  for k, s in SENSORS.items()}
    drive = AutomationDrive(Simulator(DEFAULT), schedule, ENGINE, sensors=every_tick,
                            faults=(Fault("span_inclinometer", "dropout", 20.0),))
    _substitute_tracks(drive)


@pytest.mark.parametrize("fail_operational", [0.0, 0.5, 1.0])
def test_one_threshold_reads_fail_operational_for_the_stop_and_the_mode_latches(schedule, fail_operational):
    """The PLC FMU takes fail_operational as a number in [0, 1]: one lost load pin either degrades the mode and
    latches it, or stops and latches nothing, never degrades unlatched (0.5 as 0: not fail-operational)."""
    config = AutomationDrive(Simulator(DEFAULT), schedule, ENGINE).safety().vector()
    config[CONFIG_FIELDS.index("fail_operational")] = fail_operational
    memory = initial_memory()
    for name in ("decided", "seen_load_pin_dropout", "angle_has", "tension_has", "cal_started"):
        memory[MEMORY_FIELDS.index(name)] = 1.0
    memory[MEMORY_FIELDS.index("measured_slope_rad")] = 0.0
    readings = np.zeros(3 * len(READING_INSTRUMENTS))
    for k, tag in enumerate(READING_INSTRUMENTS):
        readings[3 * k:3 * k + 3] = (0.5, 1.0, 0.0)
    _, after = safety_function()(1.0, readings, 0.5, 0.0, memory, config)
    after = np.asarray(after).ravel()
    mode = MODES[int(after[MEMORY_FIELDS.index("mode")])]
    latched = after[MEMORY_FIELDS.index(f"mode_{mode}")] > 0.5 if mode != "nominal" else False
    assert mode == ("load_pin_lost" if fail_operational == 1.0 else "stopped"), mode
    assert latched == (fail_operational == 1.0), (mode, latched)
