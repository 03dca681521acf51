"""The rare-failure space against the closed-loop study's own draws and the case file's checks, and the
degraded-mode matrix's counts against hand counts."""
import json

import numpy as np
import pytest

from controllers import FAULT_KINDS, DesignError
from dynamics.parameters import DEFAULT
from robustness import FACTORS, item_maker
from robustness.closed_loop import CLOSED_LOOP_SITES, FAULT_MAGNITUDES
from robustness.margins import MARGIN_REQUIREMENTS
from robustness.rare_failures import (REQUIREMENT_MARGIN, SEARCH_FAULT_WINDOW_S, SINGLE_FAULTS, TWO_FAULTS,
                                      RareFailureSpace, RequirementMargin, degraded_items, degraded_rows, replayable)
from robustness.replay import REPLAY_BUDGET, read_case, write_case


def test_the_corners_of_the_cube_are_the_ends_of_every_range():
    space = RareFailureSpace(fault=True)
    low, high = space.item(np.zeros(space.dimension)), space.item(np.ones(space.dimension))
    s = CLOSED_LOOP_SITES
    assert low["x"] == {f.name: f.low for f in FACTORS} and high["x"] == pytest.approx({f.name: f.high for f in FACTORS})
    assert low["overrides"] == item_maker(FACTORS, DEFAULT)(np.array([f.low for f in FACTORS]))["overrides"]
    assert (low["site"]["wind_speed_m_s"], high["site"]["wind_speed_m_s"]) == pytest.approx((-s.head_wind_m_s,
                                                                                              s.tail_wind_m_s))
    assert (low["site"]["slope_deg"], high["site"]["slope_deg"]) == pytest.approx((s.slope_min_deg, s.slope_max_deg))
    assert (low["site"]["ground"], high["site"]["ground"]) == (s.grounds[0], s.grounds[-1])
    assert (low["fault"]["start_s"], high["fault"]["start_s"]) == SEARCH_FAULT_WINDOW_S == (0.0, 56.0)
    assert (low["fault"]["sensor"], low["fault"]["kind"]) == SINGLE_FAULTS[0]
    assert (high["fault"]["sensor"], high["fault"]["kind"]) == SINGLE_FAULTS[-1]


def test_every_fault_and_ground_is_equally_likely():
    space = RareFailureSpace(fault=True)
    rng = np.random.default_rng(3)
    draws = [space.item(u) for u in rng.random((6000, space.dimension))]
    faults = [(d["fault"]["sensor"], d["fault"]["kind"]) for d in draws]
    assert set(faults) == {(s, k) for s, kinds in FAULT_KINDS.items() for k in kinds}
    expected = 6000 / len(SINGLE_FAULTS)
    for choice in set(faults):  # 5 sigma of a binomial is within 5·√expected
        assert abs(faults.count(choice) - expected) < 5 * expected ** 0.5
    for d in draws:
        assert d["fault"]["magnitude"] == FAULT_MAGNITUDES.get(d["fault"]["kind"], 0.0)
    grounds = [d["site"]["ground"] for d in draws]
    assert {g: grounds.count(g) for g in CLOSED_LOOP_SITES.grounds} == pytest.approx(
        {g: 6000 / len(CLOSED_LOOP_SITES.grounds) for g in CLOSED_LOOP_SITES.grounds}, rel=0.1)


def test_every_point_is_a_case_the_case_file_accepts(tmp_path):
    """The case file checks each field against its own unit and range: a drawn point never breaks one."""
    space = RareFailureSpace(fault=True)
    for k, u in enumerate(np.random.default_rng(4).random((40, space.dimension))):
        item = space.item(u)
        path = tmp_path / f"c{k}.json"
        write_case(path, "angle_engine", item)
        back = read_case(path)
        assert back.item["site"] == item["site"] and back.item["fault"] == item["fault"]
        assert json.loads(path.read_text())["seed"] == item["seed"]


def test_a_point_outside_the_cube_names_the_coordinates():
    space = RareFailureSpace()
    with pytest.raises(DesignError, match=r"u \[-\]: 11 numbers in \[0, 1\] \(k_c, m_b"):
        space.item(np.full(space.dimension, 1.5))
    with pytest.raises(DesignError, match="11 numbers"):
        space.item(np.zeros(3))


def test_replayable_bounds_only_the_nmpc_by_its_iterations(tasks):
    angle = tasks["angle_engine"]
    assert replayable(angle) is angle
    nmpc = replayable(type(angle)(**{**angle.__dict__, "case": "nmpc_engine"}))
    assert nmpc.replan_budget == REPLAY_BUDGET and not nmpc.own_optimum


def test_the_degraded_matrix_counts_by_hand():
    def record(case, fault, landed, slack, margins, mode):
        return {"case": case, "fault": fault, "landed": landed, "slack": slack, "margins": margins,
                "margin": None if margins is None else min(margins.values()), "mode": mode}
    pin = {"sensor": "load_pin", "kind": "dropout", "start_s": 10.0}
    rows = degraded_rows([
        record("angle_engine", pin, True, False, {"landing": 0.5, "slack": 0.2, "tension": 0.1}, "load_pin_lost"),
        record("angle_engine", pin, False, True, {"landing": -1.0, "slack": -0.1, "tension": 0.1}, "load_pin_lost"),
        record("angle_engine", pin, True, False, {"landing": 0.4, "slack": 0.3, "braking": -0.01}, "stopped"),
        record("angle_hydraulic", pin, True, False, {"landing": 0.4, "slack": 0.3, "tension": 0.2}, "load_pin_lost"),
        {**record("angle_hydraulic", pin, False, False, None, "nominal"), "refused": True},  # never met its fault
        {**record("angle_hydraulic", None, False, False, {"landing": -3.0, "slack": 0.3, "tension": 0.2,
                                                         "residual_sway": -0.2}, "stopped"),
         "faults": [pin, {"sensor": "span_inclinometer", "kind": "dropout", "start_s": 10.0}]},
        record("nmpc_engine", pin, True, False, {"landing": 0.9, "slack": 0.3, "tension": 0.2}, "load_pin_lost"),
        {**record("angle_hydraulic", pin, False, False, {"landing": 0.6, "slack": 0.05, "tension": 0.2}, "stopped"),
         "stopped_at_start": True},  # left where it was: apart, its margin still the least if it is
        {**record("angle_engine", dict(pin, kind="freeze"), False, False, {"landing": 0.6, "slack": -0.05,
                                                                           "tension": -0.1}, "stopped"),
         "stopped_at_start": True}])  # its cable's limits still count
    by = {(r["fault"], r["drive"]): r for r in rows if r["controller"] == "angle"}
    (nmpc,) = [r for r in rows if r["controller"] == "nmpc"]  # the NMPC's runs apart from the angle law's
    assert (nmpc["drive"], nmpc["runs"], nmpc["landed_fraction"], nmpc["worst_margin"]) == ("engine", 1, 1.0, 0.2)
    engine = by[("load_pin dropout", "engine")]
    assert engine["runs"] == 3 and engine["landed_fraction"] == pytest.approx(2 / 3)
    assert (engine["slack_runs"], engine["over_limit_runs"], engine["mode"]) == (1, 1, "load_pin_lost")
    assert engine["worst_margin"] == -1.0
    hydraulic = by[("load_pin dropout", "hydraulic")]
    assert (hydraulic["runs"], hydraulic["refused"], hydraulic["landed_fraction"]) == (1, 1, 1.0)
    assert (hydraulic["stopped_at_start"], hydraulic["worst_margin"], engine["stopped_at_start"]) == (1, 0.05, 0)
    frozen = by[("load_pin freeze", "engine")]
    assert (frozen["runs"], frozen["stopped_at_start"], frozen["mode"]) == (0, 1, "stopped")
    assert (frozen["slack_runs"], frozen["over_limit_runs"], frozen["worst_margin"]) == (1, 1, -0.1)
    assert engine["refused"] == 0
    two = by[("load_pin dropout + span_inclinometer dropout", "hydraulic")]
    assert (two["landed_fraction"], two["mode"], two["over_limit_runs"]) == (0.0, "stopped", 0)


def test_the_degraded_matrix_has_every_fault_and_pair_at_every_instant():
    items = degraded_items(RareFailureSpace(fault=True), 2, 3, seed=5)
    singles = [i for i in items if "fault" in i]
    pairs = [i for i in items if "faults" in i]
    assert len(singles) == 2 * len(SINGLE_FAULTS) * 3 and len(pairs) == 2 * len(TWO_FAULTS) * 3
    assert {i["fault"]["start_s"] for i in singles} == {0.0, 28.0, 56.0} == set(np.linspace(*SEARCH_FAULT_WINDOW_S, 3))
    assert {(i["fault"]["sensor"], i["fault"]["kind"]) for i in singles} == set(SINGLE_FAULTS)
    for item in pairs:
        a, b = item["faults"]
        assert a["start_s"] == b["start_s"] and a["sensor"] != b["sensor"]
    assert len({json.dumps(i["site"], sort_keys=True) for i in items}) == 2  # two bridges, each on its own site
    assert degraded_items(RareFailureSpace(), 1, 1, seed=5)[0]["fault"]["start_s"] == SEARCH_FAULT_WINDOW_S[0]


def test_a_requirement_s_margin_is_the_run_s_own_and_none_for_a_refused_start(tasks):
    """On a real run of the angle schedule, each requirement's `REQUIREMENT_MARGIN` is the record's margin of it (the
    least of them the run's margin); a refused start gives None; an unknown requirement is refused by name."""
    task = replayable(tasks["angle_engine"])
    item = RareFailureSpace().item(np.full(RareFailureSpace().dimension, 0.5))
    record = task(item)
    assert record["margin"] is not None
    values = {name: RequirementMargin(task, name)(item)[REQUIREMENT_MARGIN] for name in MARGIN_REQUIREMENTS}
    assert values == record["margins"] and min(values.values()) == record["margin"]
    refused = RequirementMargin(lambda _: {"margin": None, "margins": None}, "overload")({})
    assert refused[REQUIREMENT_MARGIN] is None
    with pytest.raises(DesignError, match="requirement: one of landing"):
        RequirementMargin(task, "stress")


def test_the_estimates_points_are_the_space_with_streams_for_the_seeds_and_their_case_files_replay(tmp_path, tasks):
    from analysis import StreamPoints
    from robustness.rare_failures import STREAMS, estimate_inputs, estimate_item

    space = RareFailureSpace()
    inputs = estimate_inputs(space)
    assert inputs["dimension"] == space.dimension - 2 and inputs["streams"] == STREAMS
    u = np.random.default_rng(6).random(inputs["dimension"])
    streams = {"gusts": ((3, 0.6), (4, 0.8)), "noise": ((7, 1.0),)}
    item = space.stream_item(u, streams)
    full = list(u)
    for name in ("gust_seed", "noise_seed"):
        full.insert(space.names.index(name), 0.0)
    expected = space.item(full)
    expected["site"]["seed"], expected["seed"] = [[3, 0.6], [4, 0.8]], [[7, 1.0]]
    assert item == expected
    (row,) = StreamPoints(inputs["dimension"], STREAMS).encode(u[None, :], [[streams["gusts"], streams["noise"]]])
    assert estimate_item(space, row) == item
    path = tmp_path / "stream.json"
    write_case(path, "angle_engine", item)
    case = read_case(path)
    assert case.item["seed"] == item["seed"] and case.item["site"]["seed"] == item["site"]["seed"]
    task = tasks["angle_engine"]
    assert task(case.item)["margin"] == task(item)["margin"] != task(space.item(full))["margin"]  # the seeds' 0 run
