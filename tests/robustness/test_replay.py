"""Case files: a bad field refused by name, with its unit and range; a case written, read and written again is the
same, with the limits, turbulence and landing tolerance it was written with (the replay itself is tested through
the study, tests/studies/test_closed_loop_study.py)."""
import json

import pytest

from analysis import uniform_samples
from dynamics.parameters import DEFAULT
from dynamics.wind import Turbulence
from ocp import Limits
from robustness import FACTORS, item_maker
from robustness.closed_loop import CLOSED_LOOP_SITES, LANDING_RAD
from robustness.replay import CaseError, read_case, write_case


def case_item(k: int, site: bool = True) -> dict:
    """The k-th of a few drawn bridges, on its drawn site or on the paper's."""
    make = item_maker(FACTORS, DEFAULT)
    row, gusts = uniform_samples(FACTORS, 4, 11)[k], CLOSED_LOOP_SITES.gust_items(4, 11)[k]
    return {**make(row), "seed": k, **({"site": gusts} if site else {})}


def _good() -> dict:
    return {"format": "tmm3m-lowering closed-loop case", "version": 1, "case": "angle_engine",
            "bridge": {"x": case_item(0)["x"]}, "site": case_item(0)["site"], "seed": 3,
            "fault": {"sensor": "span_inclinometer", "kind": "stuck", "start_s": 12.0}}


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(version=2), "version: 1"),
    (lambda d: d.update(version=True), "version: 1"),
    (lambda d: d.update(format="a case"), "format: 'tmm3m-lowering closed-loop case'"),
    (lambda d: d.update(limits={"tension_max_N": -1.0}), "limits: tension_max_N [N], allowed (0.0, inf): got -1.0"),
    (lambda d: d.update(limits={"colour": 1.0}), "limits: unknown limit(s) ['colour']"),
    (lambda d: d.update(limits=[1.0]), "limits: an object of Limits fields"),
    (lambda d: d.update(turbulence={"intensity": 2.0}), "turbulence: intensity [-], allowed (0.0, 1.0]: got 2.0"),
    (lambda d: d.update(landing_rad=0.0), "landing_rad [rad], allowed (0, 1.5708]: got 0.0"),
    (lambda d: d.update(case="nmpc"), "case: one of time_schedule, angle_engine"),
    (lambda d: d.pop("seed"), "seed: missing"),
    (lambda d: d.update(seed=-1), "seed [-]: a whole number ≥ 0, got -1"),
    (lambda d: d.update(colour="red"), "colour: unknown"),
    (lambda d: d["bridge"]["x"].update(k_c=9.0), "bridge.x.k_c [-], allowed [0.7, 1.3]: got 9.0"),
    (lambda d: d["bridge"].update(overrides={"k_c": 1.0}), "bridge.overrides: not those its x makes"),
    (lambda d: d["bridge"].update(x=None, overrides={"m_b": -5.0}), "bridge.x: an object with every factor"),
    (lambda d: d.update(bridge={"overrides": {"m_b": -5.0}}), "bridge.overrides: m_b [kg], allowed"),
    (lambda d: d.update(bridge={"overrides": {"slope_rad": 0.05}}), "bridge.overrides: the bridge's parameters, not"),
    (lambda d: d.update(parameters={"wind_speed_m_s": 3.0}), "parameters: the nominal bridge on the paper's level"),
    (lambda d: d["site"].update(slope_deg=20.0), "site.slope_deg [°], allowed [-11.4592, 11.4592]: got 20.0"),
    (lambda d: d["site"].update(wind_speed_m_s="calm"), "site.wind_speed_m_s [m/s], allowed [-40, 40]"),
    (lambda d: d["site"].update(ground="ice"), "site.ground: one of"),
    (lambda d: d["fault"].update(start_s=-1.0), "fault.start_s [s], allowed [0, inf): got -1.0"),
    (lambda d: d["fault"].update(kind="spike"), "fault.kind: for span_inclinometer one of"),
    (lambda d: d.update(case="time_schedule"), "fault: only the cases angle_engine, angle_hydraulic"),
])
def test_a_bad_case_file_is_refused_naming_its_field(tmp_path, change, message):
    data = _good()
    change(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CaseError) as error:
        read_case(path)
    assert message in str(error.value) and str(path) in str(error.value)


def test_a_case_file_round_trips_and_write_case_refuses_a_bad_item_before_writing(tmp_path):
    path = tmp_path / "good.json"
    path.write_text(json.dumps(_good()))
    case = read_case(path)
    made = item_maker(FACTORS, DEFAULT)([case_item(0)["x"][f.name] for f in FACTORS])["overrides"]
    assert case.item["overrides"] == made
    assert (case.limits, case.turbulence, case.landing_rad) == (Limits(), CLOSED_LOOP_SITES.turbulence, LANDING_RAD)
    again = write_case(tmp_path / "again.json", case.case, case.item, case.base)
    assert read_case(tmp_path / "again.json") == again == case
    own = (Limits(tension_max_N=150e3), Turbulence(intensity=0.1), 2 * LANDING_RAD)  # what another study ran on
    written = write_case(tmp_path / "own.json", case.case, case.item, case.base, *own)
    assert (written.limits, written.turbulence, written.landing_rad) == own
    assert read_case(tmp_path / "own.json") == written
    with pytest.raises(CaseError, match="seed"):
        write_case(tmp_path / "never.json", "angle_engine", {"overrides": {}})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again.json", "good.json", "own.json"]  # nothing partial
    (tmp_path / "not.json").write_text("{")
    with pytest.raises(CaseError, match="not a readable JSON file"):
        read_case(tmp_path / "not.json")
