"""The site class: its corners, its gusty sites, and the gust check against the steady wind."""
import dataclasses

import numpy as np
import pytest

from controllers import OperatingRange
from dynamics.errors import InputError
from dynamics.parameters import DEFAULT
from dynamics.wind import Turbulence
from ocp import END_ANGLE_TOLERANCE_RAD, VERIFY_TOLERANCE, Limits, MinimumTimeLowering
from ocp.robust import TriggeredSchedule, verify_triggered
from robustness.envelope import site_parameters
from robustness.site_class import GustTask, SiteClass, gust_head_limit, operating_range


def test_the_corners_are_every_wind_slope_and_ground_with_calm_level_first():
    corners = SiteClass(head_wind_m_s=8.0, tail_wind_m_s=1.5, slope_min_deg=0.0, slope_max_deg=5.0,
                        grounds=("rigid", "soft")).corner_sites()
    assert len(corners) == 3 * 2 * 2
    assert corners[0] == {"wind_speed_m_s": 0.0, "slope_deg": 0.0, "ground": "rigid"}
    assert {c["wind_speed_m_s"] for c in corners} == {-8.0, 0.0, 1.5}
    assert SiteClass(slope_min_deg=2.0, slope_max_deg=4.0).slopes_deg == (2.0, 4.0)  # level is not in the class


def test_gusty_sites_are_drawn_in_the_class_and_reproducible():
    site_class = SiteClass()
    items = site_class.gust_items(50, seed=3)
    assert items == site_class.gust_items(50, seed=3) and items != site_class.gust_items(50, seed=4)
    winds = np.array([i["wind_speed_m_s"] for i in items])
    assert winds.min() >= -site_class.head_wind_m_s and winds.max() <= site_class.tail_wind_m_s
    assert len({i["seed"] for i in items}) == 50
    with pytest.raises(InputError, match=r"count \[-\]: a whole number ≥ 1"):
        site_class.gust_items(0)


def test_without_gusts_the_gust_check_is_the_steady_wind_verification():
    """A turbulence of intensity 1e-9 is a steady wind: held 30 s first, the bridge is still at its start, so the
    gust check's figures are the steady verification's (the spin-up and the wind's origin plumbed right)."""
    site = {"wind_speed_m_s": -5.0, "slope_deg": 2.0, "ground": "firm", "seed": 7}
    params = site_parameters(DEFAULT, -5.0, 2.0, "firm")
    schedule = TriggeredSchedule(np.array([0.0, 3.6, 48.0]), np.array([0.0, 1.255, 1.255]), 0.044, 0.3486, DEFAULT,
                                 Limits())
    still = Turbulence(intensity=1e-9)
    checked = GustTask(schedule, DEFAULT, Limits(), still)(site)
    _, steady = verify_triggered(MinimumTimeLowering(params), schedule)
    assert checked["passed"] == steady.passed
    assert checked["lowering_time_s"] == pytest.approx(steady.lowering_time_s, abs=1e-6)
    assert checked["peak_tension_N"] == pytest.approx(float(np.max(steady.trajectory.tension_N)), rel=1e-6)
    assert checked["held_overload_N"] < 1.0  # held in a steady wind at its equilibrium: no overload at all


@pytest.mark.parametrize("fields, message", [
    ({"head_wind_m_s": 30.0}, r"head_wind_m_s \[m/s\], allowed \[0, 25\]"),
    ({"tail_wind_m_s": -1.0}, r"tail_wind_m_s \[m/s\], allowed \[0, 25\]"),
    ({"slope_min_deg": 3.0, "slope_max_deg": 1.0}, r"slope_min_deg \[°\] must not exceed slope_max_deg"),
    ({"grounds": ("sand",)}, r"grounds: one or more of \['firm', 'rigid', 'soft'\]"),
])
def test_a_bad_site_class_is_refused_by_name(fields, message):
    with pytest.raises(InputError, match=message):
        SiteClass(**fields)


HAND_SCHEDULE = TriggeredSchedule(np.array([0.0, 3.6, 48.0]), np.array([0.0, 1.255, 1.255]), 0.044, 0.3486, DEFAULT,
                                  Limits())


def _within_limits(record: dict, limits: Limits) -> bool:
    """Every figure of a gusty site's record within its limit (VERIFY_TOLERANCE), both phases: held, then lowered."""
    tol = 1 + VERIFY_TOLERANCE
    return (record["lowering_time_s"] is not None
            and max(record["peak_tension_N"], record["held_peak_tension_N"]) <= limits.tension_max_N * tol
            and min(record["min_tension_N"], record["held_min_tension_N"]) >= limits.slack_threshold_N / tol
            and max(record["overload_N"], record["held_overload_N"]) <= limits.overload_max_N * tol
            and abs(record["end_error_rad"]) <= END_ANGLE_TOLERANCE_RAD * tol
            and record["residual_sway_rad"] <= limits.residual_sway_max_rad * tol)


@pytest.mark.parametrize("site", [
    {"wind_speed_m_s": -7.843, "slope_deg": 4.066, "ground": "rigid", "seed": 1},  # gusts past the overload, held
    {"wind_speed_m_s": -1.949, "slope_deg": 1.349, "ground": "rigid", "seed": 0},
])
def test_a_gusty_site_passes_only_if_every_limit_holds_while_held_too(site):
    """One definition of passing for both phases: a site whose gusts break the overload limit while the drum is
    held before the lowering fails, named "overload (held)", and passing means every figure is within its limit."""
    record = GustTask(HAND_SCHEDULE, DEFAULT, Limits(), Turbulence())(site)
    assert record["passed"] == (record["failed"] == []) == _within_limits(record, Limits()), record
    if site["seed"] == 1:
        assert record["held_overload_N"] > 4 * Limits().overload_max_N and "overload (held)" in record["failed"]
    else:
        assert record["passed"]


def _gust(wind: float, passed: bool, seed: int = 0) -> dict:
    return {"wind_speed_m_s": wind, "passed": passed, "seed": seed}


@pytest.mark.parametrize("gusts, limit, words", [
    ([_gust(-2.0, True), _gust(0.5, True)], 8.0, ["every one of the 2 gusty sites passes"]),
    ([_gust(-5.17, True), _gust(-3.0, True), _gust(-6.3, False), _gust(-5.9, True), _gust(-7.0, False)], 5.9,
     ["mean head wind of 6.30 m/s or more", "5.90 m/s, rounded down"]),
    ([_gust(-5.17, True), _gust(-6.3, False), _gust(0.8, False)], None, ["calm air or a tail wind (up to +0.80 m/s"]),
    ([_gust(-7.0, True), _gust(-1.0, False), _gust(0.5, True)], None,
     ["no gusty site in a head wind below the weakest failing one (1.00 m/s mean) passes"]),
])
def test_the_gust_limit_is_derived_or_its_absence_explained(gusts, limit, words):
    found = gust_head_limit(SiteClass(), gusts)
    assert found["head_wind_max_m_s"] == limit and found["sites"] == len(gusts)
    assert found["failing"] == sum(not g["passed"] for g in gusts)
    assert all(w in found["reason"] for w in words), found["reason"]


@pytest.mark.parametrize("limit, head", [(5.1, 5.1), (None, 8.0), (8.0, 8.0)])
def test_the_operating_range_is_the_class_narrowed_by_the_gust_limit_as_the_interlock_reads_it(limit, head):
    site_class = SiteClass()
    span = operating_range(site_class, {"head_wind_max_m_s": limit, "reason": "a reason"})
    expected = OperatingRange.of_site_class(dataclasses.replace(site_class, head_wind_m_s=head))
    assert {k: v for k, v in span.items() if k not in ("source", "grounds")} == \
        {k: v for k, v in dataclasses.asdict(expected).items() if k != "source"}
    assert OperatingRange(**{k: v for k, v in span.items() if k != "grounds"}).head_wind_max_m_s == head
    assert span["grounds"] == ["rigid", "soft"]
    if limit is None:
        assert "no gust limit derived (a reason)" in span["source"]


def test_a_calm_class_has_no_gusts_and_no_signed_zero():
    calm = SiteClass(head_wind_m_s=0.0, tail_wind_m_s=-0.0 + 0.0, slope_min_deg=-0.0, slope_max_deg=0.0)
    assert calm.calm and "no gusts" in calm.describe() and "intensity" not in calm.describe()
    assert "-0" not in calm.describe() and "-0" not in SiteClass.site_name(calm.corner_sites()[0])
    assert SiteClass(head_wind_m_s=-0.0, tail_wind_m_s=0.0).winds_m_s == (0.0,)
    assert "-0" not in SiteClass.site_name(SiteClass(head_wind_m_s=0.0).corner_sites()[-1])
    assert not SiteClass().calm and "intensity 0.217" in SiteClass().describe()
