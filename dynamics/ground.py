"""The ground under the outrigger pads and the front tyres: a compliance in series with each support.

A rigid circular footing of radius a on an elastic half-space (soil modulus E, Poisson's ratio ν)
settles δ = F (1 − ν²) / (2 E a) under a vertical load F (Boussinesq's solution as given by Gazetas
1991, "Foundation vibrations", Foundation Engineering Handbook, Table 15.1; the static stiffness
2 E a / (1 − ν²)). A support of stiffness k standing on it acts as k / (1 + k c) with c that compliance.
Rigid ground is c = 0, the paper's model. Lateral slope and soil failure (bearing capacity) are outside it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ValidationError

__all__ = ["GROUNDS", "Ground", "footing_compliance_m_N"]


def footing_compliance_m_N(soil_modulus_Pa: float, poisson_ratio: float, contact_area_m2: float) -> float:
    """Static vertical compliance [m/N] of a rigid footing of a given area on an elastic half-space.

    c = (1 − ν²) / (2 E a), a = sqrt(area / π) the radius of the circle of the same area.

    Parameters
    ----------
    soil_modulus_Pa : float
        Young's modulus E of the soil [Pa], > 0.
    poisson_ratio : float
        Poisson's ratio ν of the soil [-], in [0, 0.5].
    contact_area_m2 : float
        Contact area of the pad or tyre [m²], > 0.

    Returns
    -------
    float
        The compliance c [m/N].

    Raises
    ------
    ValidationError
        If an argument is outside its range.
    """
    for name, unit, value, low, high in (("soil_modulus_Pa", "Pa", soil_modulus_Pa, 0.0, math.inf),
                                         ("contact_area_m2", "m²", contact_area_m2, 0.0, math.inf)):
        if not (isinstance(value, (int, float)) and low < value < high):
            raise ValidationError(f"{name} [{unit}], allowed (0, inf): got {value!r}")
    if not (isinstance(poisson_ratio, (int, float)) and 0.0 <= poisson_ratio <= 0.5):
        raise ValidationError(f"poisson_ratio [-], allowed [0, 0.5]: got {poisson_ratio!r}")
    radius_m = math.sqrt(contact_area_m2 / math.pi)
    return (1.0 - poisson_ratio**2) / (2.0 * soil_modulus_Pa * radius_m)


#: Outrigger pad area [m²]: a 0.7 m × 0.7 m float, the size class of mobile-crane outrigger pads for
#: support loads of ~100 kN (EN 13000:2010 asks the maker to state pad areas; not given by the paper).
OUTRIGGER_PAD_AREA_M2 = 0.49
#: Front tyre contact area [m²]: a 14.00-20 military truck tyre at rated load and pressure, about
#: 0.35 m × 0.30 m (tyre load tables give ~0.1 m²; not given by the paper).
TYRE_CONTACT_AREA_M2 = 0.10


@dataclass(frozen=True)
class Ground:
    """A ground class: its soil and the compliances it puts under the outriggers and the tyres.

    Parameters
    ----------
    name : str
        The class's name.
    soil_modulus_Pa : float
        Young's modulus of the soil [Pa]; inf: rigid.
    poisson_ratio : float
        Poisson's ratio of the soil [-].
    source : str
        Where the soil values come from.
    """

    name: str
    soil_modulus_Pa: float
    poisson_ratio: float
    source: str

    @property
    def outrigger_compliance_m_N(self) -> float:
        """Compliance under each rear outrigger pad [m/N] (0 on rigid ground)."""
        return self._compliance(OUTRIGGER_PAD_AREA_M2)

    @property
    def tyre_compliance_m_N(self) -> float:
        """Compliance under each front tyre [m/N] (0 on rigid ground)."""
        return self._compliance(TYRE_CONTACT_AREA_M2)

    def _compliance(self, area_m2: float) -> float:
        if math.isinf(self.soil_modulus_Pa):
            return 0.0
        return footing_compliance_m_N(self.soil_modulus_Pa, self.poisson_ratio, area_m2)


#: The three grounds of the operating envelope, from pavement to soft soil. Soil moduli from Bowles,
#: "Foundation Analysis and Design", 5th ed., Table 2-8 (dense sand and gravel 50-100+ MPa, medium clay
#: 15-50 MPa, soft clay 5-25 MPa); ν from the same table's ranges.
GROUNDS: dict[str, Ground] = {
    "rigid": Ground("rigid", math.inf, 0.3, "concrete or asphalt pavement: the paper's rigid support"),
    "firm": Ground("firm", 80e6, 0.3, "dense sand and gravel, Bowles Table 2-8"),
    "soft": Ground("soft", 15e6, 0.4, "soft to medium clay, Bowles Table 2-8"),
}
