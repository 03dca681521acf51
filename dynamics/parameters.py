"""The TMM-3M span-lowering parameters: Table 1 of the paper plus every documented assumption.

One frozen dataclass, SI units, validated on construction; loads from and saves to TOML so a
user can describe another bridge without editing code. Table 1 fields keep the paper's symbols
(the names engineers read in the paper); the assumptions carry their unit in their name.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from .errors import ParameterError, ValidationError
from .validated import Validated, document_quantities, quantity


_POS = dict(low=0.0, high=math.inf, low_open=True)

#: The fields that describe the site (docs/site.md); all zero on the paper's level, rigid, windless site.
SITE_FIELDS: tuple[str, ...] = ("slope_rad", "tyre_ground_compliance_m_N", "outrigger_ground_compliance_m_N",
                                "wind_speed_m_s")
_NONNEG = dict(low=0.0, high=math.inf)


@document_quantities
@dataclass(frozen=True)
class Parameters(Validated):
    """Table 1 of the paper and the assumptions the paper leaves out, in SI units.

    Every field is a keyword with its unit and allowed range (the Parameters section below is made from
    the fields' declarations); a value outside its range raises `ParameterError` naming them.
    """

    error: ClassVar[type[ValidationError]] = ParameterError
    toml_table: ClassVar[str] = "parameters"
    kind: ClassVar[str] = "parameter"

    # --- geometry (Table 1, Fig. 2) ---
    e: float = quantity("m", **_POS, doc="Table 1: G2 to rear outriggers, along the chassis")
    f: float = quantity("m", **_POS, doc="Table 1: G2 to front suspension, along the chassis")
    l1: float = quantity("m", **_POS, doc="Table 1: G2F, chassis centroid to span hinge F")
    l2: float = quantity("m", **_POS, doc="Table 1: G2G3, chassis centroid to lifting-frame centroid")
    l3: float = quantity("m", **_POS, doc="Table 1: G2H, chassis centroid to cable sheave H")
    l4: float = quantity("m", **_POS, doc="Table 1: NF, cable anchor N on the span to hinge F")
    l5: float = quantity("m", **_POS, doc="Table 1: FGb, hinge F to span centroid Gb")
    l6: float = quantity("m", **_POS, doc="Table 1: FH, hinge F to cable sheave H")
    gamma1: float = quantity("rad", -math.pi, math.pi, doc="Table 1: angle F-G2-L")
    gamma2: float = quantity("rad", -math.pi, math.pi, doc="Table 1: angle G3-G2-L")
    gamma3: float = quantity("rad", -math.pi, math.pi, doc="Table 1: angle H-G2-L")
    gamma5: float = quantity("rad", -math.pi, math.pi, doc="Table 1: angle N-F-Gb")
    gamma6: float = quantity("rad", 0.0, math.pi, doc="Table 1: angle H-F-G2")
    # --- stiffness and damping (Table 1) ---
    k_ft: float = quantity("N/m", **_POS, doc="Table 1: front tyre stiffness")
    k_fs: float = quantity("N/m", **_POS, doc="Table 1: front suspension stiffness")
    k_ro: float = quantity("N/m", **_POS, doc="Table 1: rear outrigger stiffness")
    k_c: float = quantity("N/m", **_POS, doc="Table 1: cable stiffness")
    b_ft: float = quantity("N*s/m", **_NONNEG, doc="Table 1: front tyre damping")
    b_fs: float = quantity("N*s/m", **_NONNEG, doc="Table 1: front suspension damping")
    b_ro: float = quantity("N*s/m", **_NONNEG, doc="Table 1: rear outrigger damping")
    b_c: float = quantity("N*s/m", **_NONNEG, doc="Table 1: cable damping")
    # --- masses and inertias (Table 1) ---
    m1: float = quantity("kg", **_POS, doc="Table 1: front axle (unsprung) mass")
    m2: float = quantity("kg", **_POS, doc="Table 1: chassis mass")
    m3: float = quantity("kg", **_POS, doc="Table 1: lifting frame mass")
    m_b: float = quantity("kg", **_POS, doc="Table 1: bridge span mass")
    J2: float = quantity("kg*m^2", **_POS, doc="Table 1: chassis pitch inertia about G2")
    J3: float = quantity("kg*m^2", **_POS, doc="Table 1: lifting frame inertia")
    J_b: float = quantity("kg*m^2", **_POS, doc="Table 1: span inertia about its centroid Gb")
    R_t: float = quantity("m", **_POS, doc="Table 1: cable drum radius")
    phi0: float = quantity("rad", -math.inf, math.inf, doc="Table 1: initial drum angle")
    # --- assumptions (not in the paper; see docs/assumptions.md) ---
    omega0_rad: float = quantity("rad", 0.0, math.pi, doc="initial span angle, paper section 2.2.4")
    gravity_m_s2: float = quantity("m/s^2", **_POS, doc="gravitational acceleration as the paper uses it (9.81)")
    transmission_ratio: float = quantity(
        "-", **_POS, doc="engine to drum speed ratio; calibrated so t(1800 rpm) = 52 s (paper, eq. 18)"
    )
    end_centroid_angle_rad: float = quantity(
        "rad", -0.5, 0.5,
        doc="lowering ends when phi + omega - gamma1 - gamma5 reaches this (span centroid line horizontal)",
    )
    drum_inertia_kg_m2: float = quantity(
        "kg*m^2", **_NONNEG,
        doc="drum J_l (not in Table 1): steel drum R 0.12 m with wound cable, ~200 kg: 1.4 (solid) to 2.9 (shell)",
    )
    slack_smoothing_N: float = quantity(
        "N", **_POS, doc="width of the smooth max(0, T) of the unilateral cable; small against 5 kN slack margin"
    )
    # --- the site: slope, ground, wind (zero = the paper's level, rigid, windless site; docs/site.md) ---
    slope_rad: float = quantity(
        "rad", -0.2, 0.2, default=0.0,
        doc="longitudinal ground slope, + rising towards the gap the span is lowered over; the planar model has no "
            "lateral slope; ±0.2 rad (±11.5°) covers the ±10° of the operating envelope")
    tyre_ground_compliance_m_N: float = quantity(
        "m/N", 0.0, 1e-6, default=0.0,
        doc="ground compliance under the front tyres, in series with k_ft (dynamics.ground: 0 rigid, "
            "~1.5e-7 soft clay)")
    outrigger_ground_compliance_m_N: float = quantity(
        "m/N", 0.0, 1e-6, default=0.0,
        doc="ground compliance under the rear outrigger pads, in series with k_ro (dynamics.ground: 0 rigid, "
            "~7e-8 soft clay)")
    wind_speed_m_s: float = quantity(
        "m/s", -40.0, 40.0, default=0.0,
        doc="steady along-wind speed at the span, + blowing towards the gap (pushes the span down); gusts add to it "
            "(dynamics.wind); ±40 m/s is past every in-service wind of lifting appliances (EN 13001-2)")
    air_density_kg_m3: float = quantity(
        "kg/m^3", 0.9, 1.5, default=1.25, doc="air density, EN 1991-1-4 §4.5 recommended value")
    span_force_coefficient: float = quantity(
        "-", 0.0, 3.0, low_open=True, default=1.8,
        doc="normal-force coefficient of the span as a flat plate across the flow: EN 1991-1-4 §7.4.3 (signboards, "
            "c_f = 1.80)")
    span_length_m: float = quantity(
        "m", 0.0, 30.0, low_open=True, default=10.5,
        doc="span length from the hinge F along the centroid line (TMM-3M technical data: 10.5 m spans; "
            "2 l5 = 10.5 m)")
    span_width_m: float = quantity(
        "m", 0.0, 10.0, low_open=True, default=3.8,
        doc="span width facing the wind (TMM-3M technical data: 3.8 m roadway)")

    @property
    def paper_site(self) -> bool:
        """The paper's site: level, rigid and windless (every `SITE_FIELDS` entry zero)."""
        return all(getattr(self, name) == 0.0 for name in SITE_FIELDS)

    def bridge_differences(self, other: "Parameters") -> list[str]:
        """The fields outside `SITE_FIELDS` in which `other` differs: empty when it is this bridge on some site.

        Parameters
        ----------
        other : Parameters
            The bridge compared.

        Returns
        -------
        list of str
            The differing field names, sorted.
        """
        mine, theirs = self.to_dict(), other.to_dict()
        return sorted(k for k in mine if k not in SITE_FIELDS and mine[k] != theirs.get(k))

    def __post_init__(self) -> None:
        super().__post_init__()
        dead_centre = self.omega0_rad + self.gamma6
        if dead_centre >= math.pi:  # sin(β) = 0: the cable has no lever arm and the start no equilibrium
            raise ParameterError(
                f"omega0_rad + gamma6 [rad], allowed < pi: got {self.omega0_rad:g} + {self.gamma6:g} = "
                f"{dead_centre:.4f} rad, at or past the cable's dead centre (pi = 3.1416): the cable cannot hold "
                "the span at the start")

    @classmethod
    def defaults(cls) -> "Parameters":
        """The nominal bridge, `DEFAULT`: what a TOML file's missing keys keep.

        Returns
        -------
        Parameters
            `DEFAULT`.
        """
        return DEFAULT


#: Table 1 of the paper and the documented assumptions.
DEFAULT = Parameters(
    e=2.24, f=5.62, l1=8.51, l2=7.46, l3=9.21, l4=9.5, l5=5.25, l6=7.0,
    gamma1=0.0872, gamma2=0.543, gamma3=0.7306, gamma5=0.07, gamma6=1.6246,
    k_ft=800000.0, k_fs=295000.0, k_ro=1e8, k_c=2300000.0,
    b_ft=500.0, b_fs=24000.0, b_ro=500.0, b_c=500.0,
    m1=910.0, m2=8390.0, m3=950.0, m_b=5600.0, J2=39252.0, J3=13912.0, J_b=38587.0,
    R_t=0.12, phi0=0.0,
    omega0_rad=1.5, gravity_m_s2=9.81, transmission_ratio=150.18158,
    end_centroid_angle_rad=0.0, drum_inertia_kg_m2=2.0, slack_smoothing_N=200.0,
)
