"""What a corridor holds: its quantity and abscissa, their units, plausible ranges and scaling.

A corridor is a quantity (``moment`` in Nm or ``force`` in N, the ram/impactor force)
against an abscissa (``deflection`` in mm, the ram travel since first contact, or ``time``
in ms since first contact). The units are fixed per kind and carried in the CSV column
names (``deflection_mm``, ``time_ms``, ``mean_Nm``, ``mean_N``), so a file says what it
holds. Input curves in other units are converted with a stated factor (``--x-scale``,
``--y-scale``); :func:`check_plausible` refuses a curve whose range only makes sense in
another unit and names the factor that fixes it. A time curve is judged by the test it
describes: its duration times the ram speed is a travel that must be a plausible
deflection; where no change of time unit fits that speed, the speed is named instead.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pedopt.errors import UserError
from pedopt.similitude import EXPONENT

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
# (metres, micrometres), not a bending test. Time has no fixed window: a test lasts as
# long as its ram takes to travel a plausible deflection, so a time span is judged by the
# travel it implies at the corridor's ram speed (span_ms x speed_m_s = mm, since
# m/s == mm/ms), against the deflection window: 0.6 ms at 6 m/s (3.6 mm) is a short
# four-point impact, 580 ms at 6 m/s (3.5 m) is no bending test. Moments: failure
# moments of 100-500 Nm; a peak under 0.1 Nm or over 10,000 Nm is kNm or Nmm. Forces:
# failure forces of 1-10 kN; a peak under 10 N or over 100 kN is kN or a force in mN/dN.
PLAUSIBLE_SPAN: dict[str, tuple[float, float]] = {"deflection": (1.0, 200.0)}
"""Plausible x span of a deflection corridor (mm); time spans are judged as travel."""
PLAUSIBLE_TRAVEL_MM: tuple[float, float] = PLAUSIBLE_SPAN["deflection"]
"""Plausible ram travel over a corridor (mm), whatever its abscissa."""
PLAUSIBLE_PEAK: dict[str, tuple[float, float]] = {"moment": (0.1, 1.0e4), "force": (10.0, 1.0e5)}
PLAUSIBLE_SPEED_M_S: tuple[float, float] = (0.001, 20.0)
"""Ram speeds a bending test may run at (m/s): quasi-static at ~1 mm/s up to vehicle
impact speeds (40 km/h is 11 m/s) with a margin. An assumption, used only to choose which
fix a time message offers, never to refuse a curve."""
DEFAULT_RAM_SPEED_M_S = 1.5
"""The default of ``--ram-speed-m-s``: the ram speed of the Ivarsson et al. (2004, 2005)
tests the shipped corridors describe. A time curve refused at this speed may simply be a
faster test whose speed was not given, and the message says so."""

# factor -> what an input in that unit most likely was (the factor converts it)
_X_UNITS: dict[str, dict[float, str]] = {
    "deflection": {1000.0: "metres", 10.0: "centimetres", 0.001: "micrometres"},
    "time": {1000.0: "seconds", 0.001: "microseconds"},
}
_Y_UNITS: dict[str, dict[float, str]] = {
    "moment": {1000.0: "kNm", 0.001: "Nmm"},
    "force": {1000.0: "kN", 0.001: "mN"},
}

EESV_EXPONENT: dict[str, int] = {
    "deflection": EXPONENT["length"],
    "time": EXPONENT["time"],
    "force": EXPONENT["force"],
    "moment": EXPONENT["moment"],
}
"""Equal-stress equal-velocity scaling: a quantity scales with lambda to this power
(Eppinger, Marcus and Morgan 1984, SAE 840885; corridor-methods.md section 1). The
exponents are :data:`pedopt.similitude.EXPONENT`'s, the one table of the rules."""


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


def _time_problem(
    path: str | os.PathLike[str],
    x: np.ndarray,
    span: float,
    speed: float,
    fix: Callable[[str, float], str],
    speed_fix: str,
    x_scale: float,
) -> str | None:
    """Why a time span is implausible at ``speed``, or None: it must be a plausible travel.

    The advice never names an x factor under which the curve would still disagree with its
    own speed: only a change of time unit (seconds, microseconds) that brings the travel
    into the window at this speed is offered; otherwise the speed is what is named. Another
    speed is offered beside a unit change only where it is a plausible test speed.
    """
    lo, hi = PLAUSIBLE_TRAVEL_MM
    travel = span * speed  # m/s x ms = mm
    if lo <= travel <= hi:
        return None
    default = (
        " (the default of --ram-speed-m-s, the Ivarsson tests' speed; is it this test's?)"
        if speed == DEFAULT_RAM_SPEED_M_S
        else ""
    )
    head = (
        f"{path}: x spans {float(np.min(x)):.6g}-{float(np.max(x)):.6g} ({span:.3g} ms), which "
        f"at {speed:g} m/s{default} is {travel:.3g} mm of ram travel (time x speed); "
        f"expected {lo:g}-{hi:g} mm of travel, i.e. {lo / speed:.3g}-{hi / speed:.3g} ms at "
        f"{speed:g} m/s"
    )
    if span <= 0:
        return f"{head}: x does not advance"
    fits = [f for f in _X_UNITS["time"] if lo <= travel * f <= hi]
    slow, fast = lo / span, hi / span
    speeds = f"{slow:.3g}-{fast:.3g} m/s"
    if not fits:
        return (
            f"{head}: no change of time unit fits a {speed:g} m/s test, so the speed looks "
            f"wrong: a {span:.3g} ms curve fits a ram speed of {speeds}; {speed_fix}"
        )
    factor = fits[0]
    scale_fix = fix("--x-scale", factor)
    # what the file's x most likely was: a unit, or already ms under a wrong --x-scale
    total = factor * x_scale
    looks = (
        f"looks like {_X_UNITS['time'][factor]}"
        if x_scale == 1.0
        else f"--x-scale {_factor_text(x_scale)} looks wrong"
        + (f" (the file looks like {_X_UNITS['time'][total]})" if total in _X_UNITS["time"] else "")
    )
    low, high = PLAUSIBLE_SPEED_M_S
    if not (slow <= high and fast >= low):  # no plausible test speed fits the curve as it is
        return f"{head}: {looks}; {scale_fix}"
    if default:
        return (
            f"{head}: {speed_fix} (the curve as it is fits {speeds}); or, if the test did run "
            f"at {speed:g} m/s, {looks}: {scale_fix}"
        )
    return f"{head}: {looks}; {scale_fix}; or, if the test ran at {speeds} instead, {speed_fix}"


def plausibility_problem(
    path: str | os.PathLike[str],
    x: np.ndarray,
    y: np.ndarray,
    quantity: str,
    abscissa: str,
    *,
    ram_speed_m_s: float,
    stored: bool = False,
    x_scale: float = 1.0,
    y_scale: float = 1.0,
) -> str | None:
    """Why a curve's units look wrong (one line naming the fix), or None when plausible.

    ``x`` and ``y`` are already multiplied by the user's ``x_scale``/``y_scale``, so a
    suggested factor is the total one (the given scale times the correction). A deflection
    span and a peak |y| are judged against fixed windows; a time span by the ram travel it
    implies at ``ram_speed_m_s`` (``stored``: a corridor file, whose columns are to be
    converted and whose sidecar states the speed).
    """
    name = Path(path).name
    scales = {"--x-scale": x_scale, "--y-scale": y_scale}

    def fix(option: str, factor: float) -> str:
        total = factor * scales[option]
        if stored:  # a corridor file: its columns are in the stated units already
            return (
                f"multiply that column by {_factor_text(factor)}, or import the curves again "
                f"with {option} {_factor_text(total)}"
            )
        instead = f" instead of {_factor_text(scales[option])}" if scales[option] != 1.0 else ""
        return f"use {option} {_factor_text(total)}{instead} (for {name})"

    span = float(np.max(x) - np.min(x))
    if abscissa == "time":
        speed_fix = (
            "correct ram_speed_m_s in the sidecar (or import the curves again with --ram-speed-m-s)"
            if stored
            else "give the test's speed with --ram-speed-m-s"
        )
        problem = _time_problem(path, x, span, float(ram_speed_m_s), fix, speed_fix, x_scale)
        if problem:
            return problem
    else:
        x_unit = ABSCISSAE[abscissa]
        lo, hi = PLAUSIBLE_SPAN[abscissa]
        if not lo <= span <= hi:
            factor = _suggest(span, lo, hi, _X_UNITS[abscissa]) if span > 0 else 1.0
            guess = _X_UNITS[abscissa].get(factor)
            looks = f"looks like {guess}" if guess else "looks like another unit"
            return (
                f"{path}: x spans {float(np.min(x)):.6g}-{float(np.max(x)):.6g} ({span:.3g} "
                f"{x_unit}); expected {abscissa} in {x_unit} spanning {lo:g}-{hi:g} {x_unit}: "
                f"{looks}; {fix('--x-scale', factor)}"
            )
    y_unit = QUANTITIES[quantity]
    lo, hi = PLAUSIBLE_PEAK[quantity]
    peak = float(np.max(np.abs(y)))
    if not lo <= peak <= hi:
        if peak == 0:
            return f"{path}: y is zero everywhere; expected a {quantity} curve"
        factor = _suggest(peak, lo, hi, _Y_UNITS[quantity])
        guess = _Y_UNITS[quantity].get(factor)
        looks = f"looks like {guess}" if guess else "looks like another unit"
        return (
            f"{path}: peak |y| is {peak:.6g} {y_unit}; expected a {quantity} in {y_unit} "
            f"peaking at {lo:g}-{hi:g} {y_unit}: {looks}; {fix('--y-scale', factor)}"
        )
    return None


def check_plausible(
    path: str | os.PathLike[str],
    x: np.ndarray,
    y: np.ndarray,
    quantity: str,
    abscissa: str,
    *,
    ram_speed_m_s: float,
    stored: bool = False,
    x_scale: float = 1.0,
    y_scale: float = 1.0,
    trust: bool = False,
) -> str | None:
    """Refuse a curve whose units look wrong (:func:`plausibility_problem`), naming the fix.

    With ``trust`` (``--trust-units``) nothing is refused: the message is returned for the
    caller to warn with and record. Returns None for a plausible curve.
    """
    problem = plausibility_problem(
        path,
        x,
        y,
        quantity,
        abscissa,
        ram_speed_m_s=ram_speed_m_s,
        stored=stored,
        x_scale=x_scale,
        y_scale=y_scale,
    )
    if problem and not trust:
        raise UserError(problem)
    return problem


def eesv_factors(lam: float, quantity: str, abscissa: str) -> tuple[float, float]:
    """(x factor, y factor) of equal-stress equal-velocity scaling with length ratio ``lam``."""
    return lam ** EESV_EXPONENT[abscissa], lam ** EESV_EXPONENT[quantity]


def length_ratio(*, specimen: float, reference: float, basis: str) -> float:
    """lambda of one specimen: (m_ref / m)^(1/3) for ``basis='mass'``, L_ref / L for 'length'.

    This lambda maps a specimen onto the reference (it normalises measured curves); the
    model scaling's :attr:`pedopt.similitude.SubjectScale.length` is its inverse,
    reference -> subject.
    """
    if not (math.isfinite(specimen) and specimen > 0):
        raise UserError(f"specimen {basis} {specimen!r}; expected a positive number")
    if not (math.isfinite(reference) and reference > 0):
        raise UserError(f"reference {basis} {reference!r}; expected a positive number")
    if basis == "mass":
        return (reference / specimen) ** (1.0 / 3.0)
    if basis == "length":
        return reference / specimen
    raise UserError(f"scaling basis '{basis}'; expected 'mass' or 'length'")
