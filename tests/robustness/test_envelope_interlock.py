"""The envelope's pre-start interlock task on sites where the span cannot be held at all."""
import math

from dynamics import DEFAULT
from ocp import Limits
from robustness.envelope import InterlockTask, site_parameters, start_tension_N


def test_a_site_without_a_static_start_is_refused_by_name_not_an_error():
    """In a 25 m/s head wind the cable would have to push: no start to read the instruments in."""
    site = {"wind_speed_m_s": -25.0, "slope_deg": 0.0, "ground": "rigid", "range": None, "seed": 0,
            "binding": ["tension"]}
    assert not math.isfinite(start_tension_N(site_parameters(DEFAULT, -25.0, 0.0, "rigid")))
    decision = InterlockTask(DEFAULT, Limits())(site)
    assert decision["interlock_refused"] and "no static start" in decision["interlock_reason"]
