"""The TMM-3M span-lowering parameters: Table 1 of the paper plus every documented assumption.

One frozen dataclass, SI units, validated on construction; loads from and saves to TOML so a
user can describe another bridge without editing code. Table 1 fields keep the paper's symbols
(the names engineers read in the paper); the assumptions carry their unit in their name.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields
from dataclasses import replace as _dataclass_replace
from pathlib import Path
from typing import Any

import tomli_w


class ParameterError(ValueError):
    """A parameter is missing, unknown, not a number or outside its allowed range."""


def _p(unit: str, low: float, high: float, doc: str, *, low_open: bool = False) -> Any:
    """Field metadata: unit, allowed closed range [low, high] (or (low, high] if low_open), a reason."""
    return field(metadata={"unit": unit, "low": low, "high": high, "low_open": low_open, "doc": doc})


_POS = dict(low=0.0, high=math.inf, low_open=True)
_NONNEG = dict(low=0.0, high=math.inf)


@dataclass(frozen=True)
class Parameters:
    """Table 1 of the paper and the assumptions the paper leaves out, in SI units."""

    # --- geometry (Table 1, Fig. 2) ---
    e: float = _p("m", **_POS, doc="Table 1: G2 to rear outriggers, along the chassis")
    f: float = _p("m", **_POS, doc="Table 1: G2 to front suspension, along the chassis")
    l1: float = _p("m", **_POS, doc="Table 1: G2F, chassis centroid to span hinge F")
    l2: float = _p("m", **_POS, doc="Table 1: G2G3, chassis centroid to lifting-frame centroid")
    l3: float = _p("m", **_POS, doc="Table 1: G2H, chassis centroid to cable sheave H")
    l4: float = _p("m", **_POS, doc="Table 1: NF, cable anchor N on the span to hinge F")
    l5: float = _p("m", **_POS, doc="Table 1: FGb, hinge F to span centroid Gb")
    l6: float = _p("m", **_POS, doc="Table 1: FH, hinge F to cable sheave H")
    gamma1: float = _p("rad", -math.pi, math.pi, doc="Table 1: angle F-G2-L")
    gamma2: float = _p("rad", -math.pi, math.pi, doc="Table 1: angle G3-G2-L")
    gamma3: float = _p("rad", -math.pi, math.pi, doc="Table 1: angle H-G2-L")
    gamma5: float = _p("rad", -math.pi, math.pi, doc="Table 1: angle N-F-Gb")
    gamma6: float = _p("rad", 0.0, math.pi, doc="Table 1: angle H-F-G2")
    # --- stiffness and damping (Table 1) ---
    k_ft: float = _p("N/m", **_POS, doc="Table 1: front tyre stiffness")
    k_fs: float = _p("N/m", **_POS, doc="Table 1: front suspension stiffness")
    k_ro: float = _p("N/m", **_POS, doc="Table 1: rear outrigger stiffness")
    k_c: float = _p("N/m", **_POS, doc="Table 1: cable stiffness")
    b_ft: float = _p("N*s/m", **_NONNEG, doc="Table 1: front tyre damping")
    b_fs: float = _p("N*s/m", **_NONNEG, doc="Table 1: front suspension damping")
    b_ro: float = _p("N*s/m", **_NONNEG, doc="Table 1: rear outrigger damping")
    b_c: float = _p("N*s/m", **_NONNEG, doc="Table 1: cable damping")
    # --- masses and inertias (Table 1) ---
    m1: float = _p("kg", **_POS, doc="Table 1: front axle (unsprung) mass")
    m2: float = _p("kg", **_POS, doc="Table 1: chassis mass")
    m3: float = _p("kg", **_POS, doc="Table 1: lifting frame mass")
    m_b: float = _p("kg", **_POS, doc="Table 1: bridge span mass")
    J2: float = _p("kg*m^2", **_POS, doc="Table 1: chassis pitch inertia about G2")
    J3: float = _p("kg*m^2", **_POS, doc="Table 1: lifting frame inertia")
    J_b: float = _p("kg*m^2", **_POS, doc="Table 1: span inertia about its centroid Gb")
    R_t: float = _p("m", **_POS, doc="Table 1: cable drum radius")
    phi0: float = _p("rad", -math.inf, math.inf, doc="Table 1: initial drum angle")
    # --- assumptions (not in the paper; see docs/assumptions.md) ---
    omega0_rad: float = _p("rad", 0.0, math.pi, doc="initial span angle, paper section 2.2.4")
    gravity_m_s2: float = _p("m/s^2", **_POS, doc="standard gravity")
    transmission_ratio: float = _p(
        "-", **_POS, doc="engine to drum speed ratio; calibrated so t(1800 rpm) = 52 s (paper, eq. 18)"
    )
    end_centroid_angle_rad: float = _p(
        "rad", -0.5, 0.5,
        doc="lowering ends when phi + omega - gamma1 - gamma5 reaches this (span centroid line horizontal)",
    )
    drum_inertia_kg_m2: float = _p(
        "kg*m^2", **_NONNEG,
        doc="drum J_l (not in Table 1): steel drum R 0.12 m with wound cable, ~200 kg -> ~1.5, rounded up",
    )
    slack_smoothing_N: float = _p(
        "N", **_POS, doc="width of the smooth max(0, T) of the unilateral cable; small against 5 kN slack margin"
    )

    def __post_init__(self) -> None:
        for f_ in fields(self):
            _check_field(f_, getattr(self, f_.name))

    # --- persistence ---
    def to_dict(self) -> dict[str, float]:
        """All fields as a flat name -> value dict."""
        return asdict(self)

    def replace(self, **changes: float) -> "Parameters":
        """A copy with some fields changed (validated); unknown names raise ParameterError."""
        _reject_unknown(changes)
        return _dataclass_replace(self, **changes)

    @classmethod
    def from_toml(cls, path: str | Path) -> "Parameters":
        """Load from a TOML file; keys not given keep their defaults, unknown keys are an error."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"{path}: not valid TOML ({exc})") from exc
        except OSError as exc:
            raise ParameterError(f"{path}: cannot read parameter file ({exc.strerror})") from exc
        values = data.get("parameters", data)
        if not isinstance(values, dict):
            raise ParameterError(f"{path}: expected a [parameters] table of name = number")
        return DEFAULT.replace(**values)

    def to_toml(self, path: str | Path) -> None:
        """Write all fields to a TOML file as a [parameters] table (with units in comments lost)."""
        Path(path).write_text(tomli_w.dumps({"parameters": self.to_dict()}))


def describe(name: str) -> str:
    """'name [unit], allowed range' for messages and docs."""
    meta = _FIELDS[name].metadata
    left = "(" if meta["low_open"] else "["
    return f"{name} [{meta['unit']}], allowed {left}{meta['low']}, {meta['high']}]"


def _check_field(f_: Any, value: Any) -> None:
    meta = f_.metadata
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{describe(f_.name)}: got {value!r}, which is not a number")
    if not math.isfinite(value):
        raise ParameterError(f"{describe(f_.name)}: got {value!r}, which is not finite")
    low_ok = value > meta["low"] if meta["low_open"] else value >= meta["low"]
    if not (low_ok and value <= meta["high"]):
        raise ParameterError(f"{describe(f_.name)}: got {value!r}, outside the allowed range")


def _reject_unknown(values: dict[str, Any]) -> None:
    unknown = sorted(set(values) - set(_FIELDS))
    if unknown:
        raise ParameterError(f"unknown parameter(s) {unknown}; known: {sorted(_FIELDS)}")


_FIELDS = {f_.name: f_ for f_ in fields(Parameters)}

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
