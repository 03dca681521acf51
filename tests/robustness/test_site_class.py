"""The site class: its corners, its gusty sites, and the gust check against the steady wind."""
import numpy as np
import pytest

from dynamics.errors import InputError
from dynamics.parameters import DEFAULT
from dynamics.wind import Turbulence
from ocp import Limits, MinimumTimeLowering
from ocp.robust import TriggeredSchedule, verify_triggered
from robustness.envelope import site_parameters
from robustness.site_class import GustTask, SiteClass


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
