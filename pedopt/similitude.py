"""Equal-stress equal-velocity (EESV) similitude: ground floor, imports only :mod:`pedopt.errors`.

The one place for the scaling rules (Eppinger, Marcus and Morgan 1984, SAE 840885; docs/
corridor-methods.md section 1, docs/rigs-and-studies.md "Scaling a model to a subject").
Two geometrically similar subjects of one material (same density, same stress-strain law)
tested at the same speed differ by a single length factor lambda_L: every quantity scales
with lambda_L to the power :data:`EXPONENT` gives it.

Direction: here lambda_L = L_subject / L_reference, it maps the REFERENCE (the model file)
onto the SUBJECT. The corridor builder's :func:`pedopt.corridors.units.length_ratio` is the
inverse (specimen -> reference), because it normalises measured curves onto the reference.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

from pedopt.errors import UserError

# The three base rules: length ~ lambda (geometry), stress ~ 1 (same material), velocity ~ 1
# (same test speed). Everything else follows from them:
EXPONENT: dict[str, int] = {
    "length": 1,  # base rule: geometric similarity
    "velocity": 0,  # base rule: the same test speed
    "stress": 0,  # base rule: the same material, so the same stress at the same strain
    "time": 1,  # length / velocity
    "angle": 0,  # length / length: the same strain gives the same angles
    "angular_velocity": -1,  # angle / time
    "acceleration": -1,  # velocity / time: gravity cannot follow (it stays 9.81 m/s^2)
    "dimensionless": 0,  # friction coefficients, fractions of the span, counts
    "area": 2,  # length^2
    "force": 2,  # stress x area
    "moment": 3,  # force x length
    "energy": 3,  # force x length
    "mass": 3,  # density (same) x volume
    "inertia": 5,  # mass x length^2
    "stiffness": 1,  # N/m: force / length
    "rotational_stiffness": 3,  # Nm/rad: moment / angle
    "linear_damping": 2,  # N s/m: force / velocity
    "rotational_damping": 4,  # Nm s/rad: moment / angular velocity (lambda^3 / lambda^-1)
    "stress_damping": 0,  # Pa s/m: stress / velocity (skin contact damping)
}
"""Quantity -> power of lambda_L with which it scales under EESV similitude."""

_UNIT_QUANTITY: dict[str, str] = {
    "rad": "angle",
    "Nm": "moment",
    "Nms": "rotational_damping",
    "Nm/rad": "rotational_stiffness",
    "m": "length",
    "Pa": "stress",
    "Pa s/m": "stress_damping",
    "-": "dimensionless",  # pad_stress_scale multiplies a stress table
}

BASES = ("mass", "length")
_BASIS_UNIT = {"mass": "kg", "length": "mm"}


def unit_exponent(unit: str) -> int:
    """The power of lambda_L for a decision variable's unit (``ParameterSpace.units``).

    A fitted value on a scaled model maps back to the reference subject as
    ``x_ref = x / lambda_L ** unit_exponent(unit)``.
    """
    if unit not in _UNIT_QUANTITY:
        raise UserError(
            f"unit {unit!r} has no scaling rule; expected one of {', '.join(_UNIT_QUANTITY)}"
        )
    return EXPONENT[_UNIT_QUANTITY[unit]]


@dataclass(frozen=True)
class SubjectScale:
    """A subject's size against the reference subject's, by mass (kg) or by length (mm)."""

    basis: str
    subject: float
    reference: float
    reference_source: str

    def __post_init__(self) -> None:
        if self.basis not in BASES:
            raise UserError(f"scaling basis {self.basis!r}; expected 'mass' or 'length'")
        unit = _BASIS_UNIT[self.basis]
        for name in ("subject", "reference"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise UserError(f"{name} {self.basis} {value!r}; expected a number in {unit}")
            if not (math.isfinite(value) and value > 0):
                raise UserError(f"{name} {self.basis} {value!r} {unit}; expected a number > 0")

    @property
    def unit(self) -> str:
        """kg for a mass basis, mm for a length basis."""
        return _BASIS_UNIT[self.basis]

    @property
    def length(self) -> float:
        """lambda_L = (m_subject / m_reference)^(1/3) by mass, L_subject / L_reference by length.

        Reference -> subject (the inverse of the corridor builder's ``length_ratio``).
        """
        ratio = self.subject / self.reference
        return ratio ** (1.0 / 3.0) if self.basis == "mass" else ratio

    @property
    def mass(self) -> float:
        """lambda_m = lambda_L^3 (the same density)."""
        return self.length**3

    def factor(self, quantity: str) -> float:
        """The factor a ``quantity`` (a key of :data:`EXPONENT`) is multiplied by."""
        if quantity not in EXPONENT:
            raise UserError(
                f"quantity {quantity!r} has no scaling rule; expected one of {', '.join(EXPONENT)}"
            )
        return self.length ** EXPONENT[quantity]

    def as_dict(self) -> dict[str, Any]:
        """The scale as plain values (the ``[scaled_from]`` table, JSON)."""
        return {
            "basis": self.basis,
            "unit": self.unit,
            "subject": float(self.subject),
            "reference": float(self.reference),
            "reference_source": self.reference_source,
            "length_factor": self.length,
            "mass_factor": self.mass,
        }
