"""What a corridor holds: its quantity and abscissa, their units, plausible ranges and scaling.

A corridor is a quantity (``moment`` in Nm or ``force`` in N, the ram/impactor force)
against an abscissa (``deflection`` in mm, the ram travel since first contact, or ``time``
in ms since first contact). The units are fixed per kind and carried in the CSV column
names (``deflection_mm``, ``time_ms``, ``mean_Nm``, ``mean_N``), so a file says what it
holds. Input curves in other units are converted with a stated factor (``--x-scale``,
``--y-scale``); :func:`check_plausible` refuses a curve whose range only makes sense in
another unit and names the factor that fixes it.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from pedopt.errors import UserError

QUANTITIES: dict[str, str] = {"moment": "Nm", "force": "N"}
"""Quantity -> unit of the corridor values."""
ABSCISSAE: dict[str, str] = {"deflection": "mm", "time": "ms"}
"""Abscissa -> unit of the corridor x values."""
DEFAULT_QUANTITY = "moment"
DEFAULT_ABSCISSA = "deflection"

QUANTITY_LABELS: dict[str, str] = {"moment": "Bending moment", "force": "Ram force"}
ABSCISSA_LABELS: dict[str, str] = {"deflection": "Deflection", "time": "Time"}

# Plausible ranges for dynamic bending of a human leg or thigh segment. Deflection: the
# Ivarsson corridors span ~40 mm; a span under 1 mm or over 200 mm is a unit mistake
# (metres, micrometres), not a bending test. Time: at 1-10 m/s those deflections take
# 4-200 ms; under 1 ms or over 1000 ms is seconds or microseconds. Moments: failure
# moments of 100-500 Nm; a peak under 0.1 Nm or over 10,000 Nm is kNm or Nmm. Forces:
# failure forces of 1-10 kN; a peak under 10 N or over 100 kN is kN or a force in mN/dN.
PLAUSIBLE_SPAN: dict[str, tuple[float, float]] = {"deflection": (1.0, 200.0), "time": (1.0, 1000.0)}
PLAUSIBLE_PEAK: dict[str, tuple[float, float]] = {"moment": (0.1, 1.0e4), "force": (10.0, 1.0e5)}

# factor -> what an input in that unit most likely was (the factor converts it)
_X_UNITS: dict[str, dict[float, str]] = {
    "deflection": {1000.0: "metres", 10.0: "centimetres", 0.001: "micrometres"},
    "time": {1000.0: "seconds", 0.001: "microseconds"},
}
_Y_UNITS: dict[str, dict[float, str]] = {
    "moment": {1000.0: "kNm", 0.001: "Nmm"},
    "force": {1000.0: "kN", 0.001: "mN"},
}

EESV_EXPONENT: dict[str, int] = {"deflection": 1, "time": 1, "force": 2, "moment": 3}
"""Equal-stress equal-velocity scaling: a quantity scales with lambda to this power
(Eppinger, Marcus and Morgan 1984, SAE 840885; corridor-methods.md section 1)."""


def check_kind(quantity: str, abscissa: str) -> None:
    """Raise one clear line for an unknown quantity or abscissa."""
    if quantity not in QUANTITIES:
        raise UserError(f"quantity '{quantity}'; expected one of {', '.join(QUANTITIES)}")
    if abscissa not in ABSCISSAE:
        raise UserError(f"abscissa '{abscissa}'; expected one of {', '.join(ABSCISSAE)}")


def x_column(abscissa: str) -> str:
    """CSV column of the abscissa, e.g. ``deflection_mm``."""
    return f"{abscissa}_{ABSCISSAE[abscissa]}"


def value_columns(quantity: str) -> tuple[str, str, str]:
    """CSV columns of the average and the band, e.g. ``mean_Nm, lower_Nm, upper_Nm``."""
    unit = QUANTITIES[quantity]
    return (f"mean_{unit}", f"lower_{unit}", f"upper_{unit}")


def axis_label(kind: str) -> str:
    """Axis label with unit, e.g. 'Deflection (mm)' or 'Ram force (N)'."""
    if kind in ABSCISSAE:
        return f"{ABSCISSA_LABELS[kind]} ({ABSCISSAE[kind]})"
    return f"{QUANTITY_LABELS[kind]} ({QUANTITIES[kind]})"


def _suggest(value: float, low: float, high: float, names: dict[float, str]) -> float:
    """The power of ten (preferring a named unit) that brings ``value`` into [low, high]."""
    for factor in sorted(names, key=lambda f: abs(math.log10(f))):
        if low <= value * factor <= high:
            return factor
    exp = (
        math.ceil(math.log10(low / value)) if value < low else -math.ceil(math.log10(value / high))
    )
    return 10.0**exp


def _factor_text(factor: float) -> str:
    return f"{factor:g}"


def check_plausible(
    path: str | os.PathLike[str],
    x: np.ndarray,
    y: np.ndarray,
    quantity: str,
    abscissa: str,
    *,
    stored: bool = False,
) -> None:
    """Refuse a curve whose x span or peak |y| is implausible for its kind, naming the fix.

    ``x`` and ``y`` are already multiplied by any user scale factors; the message names
    the file, the range found, the likely unit mistake and the ``--x-scale``/``--y-scale``
    that fixes it (``stored``: a corridor file, whose columns are to be converted).
    """
    name = Path(path).name

    def fix(option: str, factor: float) -> str:
        if stored:  # a corridor file: its columns are in the stated units already
            return (
                f"multiply that column by {_factor_text(factor)}, or import the curves again "
                f"with {option} {_factor_text(factor)}"
            )
        return f"use {option} {_factor_text(factor)} (for {name})"

    x_unit, y_unit = ABSCISSAE[abscissa], QUANTITIES[quantity]
    lo, hi = PLAUSIBLE_SPAN[abscissa]
    span = float(np.max(x) - np.min(x))
    if not lo <= span <= hi:
        factor = _suggest(span, lo, hi, _X_UNITS[abscissa]) if span > 0 else 1.0
        guess = _X_UNITS[abscissa].get(factor)
        looks = f"looks like {guess}" if guess else "looks like another unit"
        raise UserError(
            f"{path}: x spans {float(np.min(x)):.6g}-{float(np.max(x)):.6g} ({span:.3g} "
            f"{x_unit}); expected {abscissa} in {x_unit} spanning {lo:g}-{hi:g} {x_unit}: "
            f"{looks}; {fix('--x-scale', factor)}"
        )
    lo, hi = PLAUSIBLE_PEAK[quantity]
    peak = float(np.max(np.abs(y)))
    if not lo <= peak <= hi:
        if peak == 0:
            raise UserError(f"{path}: y is zero everywhere; expected a {quantity} curve")
        factor = _suggest(peak, lo, hi, _Y_UNITS[quantity])
        guess = _Y_UNITS[quantity].get(factor)
        looks = f"looks like {guess}" if guess else "looks like another unit"
        raise UserError(
            f"{path}: peak |y| is {peak:.6g} {y_unit}; expected a {quantity} in {y_unit} "
            f"peaking at {lo:g}-{hi:g} {y_unit}: {looks}; {fix('--y-scale', factor)}"
        )


def eesv_factors(lam: float, quantity: str, abscissa: str) -> tuple[float, float]:
    """(x factor, y factor) of equal-stress equal-velocity scaling with length ratio ``lam``."""
    return lam ** EESV_EXPONENT[abscissa], lam ** EESV_EXPONENT[quantity]


def length_ratio(*, specimen: float, reference: float, basis: str) -> float:
    """lambda of one specimen: (m_ref / m)^(1/3) for ``basis='mass'``, L_ref / L for 'length'."""
    if not (math.isfinite(specimen) and specimen > 0):
        raise UserError(f"specimen {basis} {specimen!r}; expected a positive number")
    if not (math.isfinite(reference) and reference > 0):
        raise UserError(f"reference {basis} {reference!r}; expected a positive number")
    if basis == "mass":
        return (reference / specimen) ** (1.0 / 3.0)
    if basis == "length":
        return reference / specimen
    raise UserError(f"scaling basis '{basis}'; expected 'mass' or 'length'")
