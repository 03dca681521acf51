"""The limits a minimum-time lowering must respect: cable, oscillation, brake, engine. All documented
assumptions (the paper gives only the 162 kN tension limit and the 900-1800 rpm range)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from dynamics.errors import ValidationError
from dynamics.validated import Validated, document_quantities, quantity


class LimitError(ValidationError):
    """A limit is unknown, not a number or outside its allowed range."""


@document_quantities
@dataclass(frozen=True)
class Limits(Validated):
    """Limits of the minimum-time problem, SI units except engine rpm (the operator's unit).

    Every field is a keyword with its unit, allowed range and default (the Parameters section below is made
    from the fields' declarations); a value outside its range raises `LimitError` naming them.
    """

    error: ClassVar[type[ValidationError]] = LimitError
    toml_table: ClassVar[str] = "limits"
    kind: ClassVar[str] = "limit"

    tension_max_N: float = quantity("N", 0.0, math.inf, "allowable cable tension, paper section 2.2.5",
                                    low_open=True, default=162000.0)
    slack_threshold_N: float = quantity("N", 0.0, math.inf,
                                        "least tension: the cable never goes slack, so it never snatches",
                                        default=5000.0)
    overload_max_N: float = quantity("N", 0.0, math.inf,
                                     "largest dynamic overload |T - T_static|: keeps the start-up "
                                     "oscillation of the paper's constant-rpm start (≈100 kN swings) out",
                                     low_open=True, default=30000.0)
    residual_sway_max_rad: float = quantity("rad", 0.0, 0.5,
                                            "span-angle amplitude left after the drum stops (soft landing): 0.1°",
                                            low_open=True, default=0.00175)
    brake_factor: float = quantity("-", 1.0, 10.0,
                                   "brake holding torque over the largest static load torque along the path; "
                                   "hoist practice asks 125-150 %", default=1.5)
    engine_rpm_max: float = quantity("rpm", 0.0, 2100.0,
                                     "highest engine speed of the schedule; YaMZ-238 rated speed is 2100 rpm",
                                     low_open=True, default=1800.0)
    engine_rpm_rate_max: float = quantity("rpm/s", 0.0, 5000.0,
                                          "engine speed ramp: a free YaMZ-238 runs idle→rated (1500 rpm) in "
                                          "~1.5-2 s; half that rate under the winch load, 900→1800 rpm in 1.8 s",
                                          low_open=True, default=500.0)
    engine_idle_rpm: float = quantity("rpm", 0.0, 2100.0,
                                      "YaMZ-238 idle; below it the drive needs a slipping clutch or a "
                                      "hydraulic drive (marked in schedules, not a constraint)", default=600.0)
