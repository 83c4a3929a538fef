"""Import digitised corridor curves (WebPlotDigitizer and similar x,y exports).

The average, upper and lower curves of a published corridor figure are digitised one by
one, so each comes with its own x points (40-160 is typical) and a little noise in y
(0.2-0.4 % of the axis range). The import reads each file in its own dialect
(:mod:`pedopt.corridors.readers`), converts units by stated factors, refuses implausible
units (:func:`pedopt.corridors.units.check_plausible`), resamples the three curves onto
one grid and enforces ``lower <= average <= upper`` with a stated tolerance: a bound that
crosses the average by no more than ``order_tolerance`` x the average's peak is set to the
average, and every such repair is reported (:class:`OrderRepairs`), never done silently.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pedopt.corridors.format import (
    KNOWN_CONFIGURATIONS,
    RAM_POSITION,
    TRUST_UNITS_NOTE,
    Corridor,
    CorridorError,
    _fmt,
    refuse_shipped_dir,
    write_corridor,
)
from pedopt.corridors.readers import Dialect, read_datasets, read_xy, sorted_unique
from pedopt.corridors.units import (
    ABSCISSAE,
    DEFAULT_ABSCISSA,
    DEFAULT_QUANTITY,
    DEFAULT_RAM_SPEED_M_S,
    QUANTITIES,
    check_kind,
    check_plausible,
    plausibility_problem,
)
from pedopt.errors import UserError

DEFAULT_ORDER_TOLERANCE = 0.02
"""Largest crossing of a bound over the average that is repaired, as a fraction of the
average's peak. Digitising scatters each curve by ~0.2-0.4 % of the axis range about the
true line, and near a common origin the true band is narrower than that (~0.01 Nm), so
independently digitised curves cross there. In 400 simulated imports per noise level
(three curves of 40-160 random x points, Gaussian y noise of SD 0.2, 0.3, 0.4 % of the
peak, moment-deflection shape of the shipped leg corridor, 0.5 mm grid) the largest
crossing exceeded 1 % of the peak in 0.25 %, 5 % and 25 % of the imports and 2 % in 0 %,
0.25 % and 0 %: 2 % admits digitising noise, while a swapped, shifted or mislabelled
curve crosses by far more and is still refused."""
DEFAULT_GRID_STEP = 0.5
"""Grid step of an imported corridor, in its x unit (mm or ms)."""


@dataclass(frozen=True)
class Repair:
    """One grid point where a bound crossed the average and was set to it."""

    x: float
    side: str  # 'lower' or 'upper'
    before: float
    after: float

    @property
    def amount(self) -> float:
        return abs(self.before - self.after)


@dataclass(frozen=True)
class OrderRepairs:
    """Every ordering repair of one import, with the tolerance that allowed it."""

    repairs: list[Repair]
    tolerance: float  # absolute, in the corridor's unit
    fraction: float  # the tolerance as a fraction of the average's peak
    n_points: int
    unit: str
    x_unit: str

    @property
    def count(self) -> int:
        return len(self.repairs)

    def summary(self) -> str:
        """One line: how many points, where, the largest repair and the tolerance."""
        tol = (
            f"order tolerance {_fmt(self.tolerance)} {self.unit} = {self.fraction * 100:g} % "
            "of the peak average"
        )
        if not self.repairs:
            return f"no ordering repairs ({tol})"
        xs = [r.x for r in self.repairs]
        sides = {s: sum(r.side == s for r in self.repairs) for s in ("lower", "upper")}
        which = ", ".join(f"{s} at {n}" for s, n in sides.items() if n)
        biggest = max(self.repairs, key=lambda r: r.amount)
        return (
            f"repaired {self.count} of {self.n_points} grid points where a bound crossed the "
            f"average ({which}; set to the average), at {_fmt(min(xs))}-{_fmt(max(xs))} "
            f"{self.x_unit}, largest {_fmt(biggest.amount)} {self.unit} at "
            f"{_fmt(biggest.x)} {self.x_unit} ({tol})"
        )


@dataclass(frozen=True)
class Imported:
    """What an import wrote, and what it had to do to get there."""

    corridor: Corridor
    repairs: OrderRepairs
    dialects: dict[str, Dialect] = field(default_factory=dict)


def _common_grid(start: float, end: float, step: float) -> np.ndarray:
    """Multiples of ``step`` strictly inside (start, end), plus both ends exactly."""
    k0 = math.floor(start / step) + 1
    k1 = math.ceil(end / step) - 1
    inner = np.arange(k0, k1 + 1, dtype=float) * step
    tol = 1e-9 * max(1.0, step)
    inner = inner[(inner > start + tol) & (inner < end - tol)]
    return np.concatenate(([start], inner, [end]))


def estimate_bottoming_out_mm(deflection_mm: Any, mean_Nm: Any) -> float:
    """Estimate the flesh 'bottoming-out' deflection from a corridor average.

    Fits a continuous two-segment straight line (low-stiffness flesh phase, high-stiffness
    bone phase) by least squares and returns the knot, searched over the interior points.
    A heuristic: the paper chose the point by examining the corridors; give it explicitly
    where known.
    """
    d = np.asarray(deflection_mm, dtype=float)
    m = np.asarray(mean_Nm, dtype=float)
    best, best_sse = float(d[len(d) // 2]), math.inf
    for k in range(1, len(d) - 1):
        basis = np.column_stack([np.ones_like(d), d, np.maximum(0.0, d - d[k])])
        coef, *_ = np.linalg.lstsq(basis, m, rcond=None)
        if coef[2] <= 0:  # the bone phase must be the stiffer one
            continue
        sse = float(np.sum((basis @ coef - m) ** 2))
        if sse < best_sse:
            best, best_sse = float(d[k]), sse
    return best


def repair_order(
    x: np.ndarray,
    mean: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    fraction: float,
    paths: dict[str, Path],
    unit: str = "Nm",
    x_unit: str = "mm",
) -> tuple[np.ndarray, np.ndarray, OrderRepairs]:
    """Enforce ``lower <= mean <= upper``: repair crossings within the tolerance, refuse others.

    The tolerance is ``fraction`` x the peak |mean|. ``paths`` (keys 'lower', 'upper')
    name the files in the error for a crossing beyond it.
    """
    if not (math.isfinite(fraction) and fraction >= 0):
        raise UserError(f"order tolerance {fraction!r}; expected a fraction >= 0 (e.g. 0.01)")
    tol = fraction * float(np.max(np.abs(mean)))
    lower, upper = lower.copy(), upper.copy()
    repairs: list[Repair] = []
    for i, xi in enumerate(x):
        for side, bound in (("lower", lower), ("upper", upper)):
            crossing = bound[i] - mean[i] if side == "lower" else mean[i] - bound[i]
            if crossing <= 0:
                continue
            if crossing > tol:
                raise CorridorError(
                    paths[side],
                    f"after resampling, at {_fmt(xi)} {x_unit}: lower {_fmt(lower[i])} {unit}, "
                    f"average {_fmt(mean[i])} {unit}, upper {_fmt(upper[i])} {unit}; the {side} "
                    f"curve crosses the average by {_fmt(crossing)} {unit}, more than the order "
                    f"tolerance {_fmt(tol)} {unit} ({fraction * 100:g} % of the peak average); "
                    "expected lower <= average <= upper (check the digitised curves, or raise "
                    "--order-tolerance if this is digitising noise)",
                    row=f"grid point {i + 1}",
                    column=f"{side}_{unit}",
                )
            repairs.append(Repair(float(xi), side, float(bound[i]), float(mean[i])))
            bound[i] = mean[i]
    return lower, upper, OrderRepairs(repairs, tol, fraction, int(x.size), unit, x_unit)


def _read_curves(
    paths: dict[str, Path],
    datasets: Sequence[str] | None,
    *,
    decimal: str | None,
    separator: str | None,
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], dict[str, Dialect]]:
    """The three raw curves, from three x,y files or from one file of named curves."""
    if datasets is None:
        curves, dialects = {}, {}
        for label, path in paths.items():
            x, y, dialects[label] = read_xy(
                path,
                label=f"{label} curve",
                decimal=decimal,
                separator=separator,
                columns_option=None,
            )
            curves[label] = (x, y)
        return curves, dialects
    if len(datasets) != 3 or len(set(paths.values())) != 1:
        raise UserError(
            f"datasets = {list(datasets)!r}; expected three names (average, upper, lower) "
            "of curves in one file"
        )
    path = paths["average"]
    found, dialect = read_datasets(path, label="curves", decimal=decimal, separator=separator)
    by_name = {name.lower(): name for name in found}
    curves = {}
    for label, want in zip(paths, datasets, strict=True):
        if want.lower() not in by_name:
            raise CorridorError(
                path,
                f"no dataset named {want!r} for the {label} curve; the file has "
                f"{', '.join(map(repr, found))} (name them with --datasets AVERAGE,UPPER,LOWER)",
            )
        curves[label] = found[by_name[want.lower()]]
    return curves, dict.fromkeys(paths, dialect)


def import_digitized(  # noqa: PLR0913 - one keyword per option of `corridors import`
    average_csv: str | os.PathLike[str],
    upper_csv: str | os.PathLike[str],
    lower_csv: str | os.PathLike[str],
    *,
    configuration: str,
    out_dir: str | os.PathLike[str],
    citation: str,
    quantity: str = DEFAULT_QUANTITY,
    abscissa: str = DEFAULT_ABSCISSA,
    x_scale: float = 1.0,
    y_scale: float = 1.0,
    decimal: str | None = None,
    separator: str | None = None,
    order_tolerance: float = DEFAULT_ORDER_TOLERANCE,
    risk50_moment_Nm: float | None = None,
    bottoming_out_mm: float | None = None,
    grid_step: float = DEFAULT_GRID_STEP,
    provenance: str = "digitized",
    failure_moment_Nm: float | None = None,
    ram_speed_m_s: float = DEFAULT_RAM_SPEED_M_S,
    notes: str = "",
    datasets: Sequence[str] | None = None,
    segment: str | None = None,
    location: str | None = None,
    ram_position: float | None = None,
    trust_units: bool = False,
) -> Imported:
    """Import three digitised curves (average, upper, lower) as one corridor in ``out_dir``.

    Each input is a two-column x,y export, header optional, in any separator and decimal
    mark (detected unless ``separator``/``decimal`` are given), x in any order and spacing,
    duplicated x averaged. x and y are multiplied by ``x_scale`` and ``y_scale`` into the
    corridor's units (mm or ms; Nm or N) and then checked for plausible units. The curves
    are resampled linearly onto one grid of ``grid_step`` from max(0, first x common to all
    three) to the last x common to all three (both ends included), and the band order is
    enforced by :func:`repair_order`. ``failure_moment_Nm`` defaults to the peak of a
    moment average (a force corridor must give it); ``risk50_moment_Nm`` defaults to the
    failure moment and ``bottoming_out_mm`` to :func:`estimate_bottoming_out_mm` - both
    defaults, the dialects, the scale factors and every repair are recorded in the notes.
    ``out_dir`` must not be the shipped ``corridors/`` folder. Writes CSV and sidecar
    atomically. With ``datasets`` (average, upper, lower names) the three curves come from
    one file of named curves side by side (:func:`~pedopt.corridors.readers.read_datasets`),
    given as all three paths. A shipped configuration name fixes ``segment``, ``location``
    and ``ram_position``; any other (a study's own test) must state them. A time curve's
    units are judged at ``ram_speed_m_s``; ``trust_units`` (``--trust-units``) turns the
    unit refusals into notes (:data:`~pedopt.corridors.format.TRUST_UNITS_NOTE`) and
    marks the sidecar ``trust_units = true``.
    """
    check_kind(quantity, abscissa)
    if configuration in KNOWN_CONFIGURATIONS:
        segment, location = KNOWN_CONFIGURATIONS[configuration]
        ram_position = RAM_POSITION[location]
    elif segment is None or location is None or ram_position is None:
        raise UserError(
            f"configuration '{configuration}' is not one of the paper's "
            f"({', '.join(KNOWN_CONFIGURATIONS)}); give --segment, --location and "
            "--ram-position for a test of your own, or --study STUDY.toml to take them from "
            "the study's configuration of that name"
        )
    out_dir = refuse_shipped_dir(out_dir)
    for name, v in (("grid_step", grid_step), ("x_scale", x_scale), ("y_scale", y_scale)):
        if not (math.isfinite(v) and v > 0):
            raise UserError(f"{name} = {v!r}; expected a positive number")
    unit, x_unit = QUANTITIES[quantity], ABSCISSAE[abscissa]
    if quantity != "moment" and failure_moment_Nm is None:
        raise UserError(
            f"a {quantity} corridor needs the failure moment (--failure-moment, a segment "
            f"moment in Nm): the peak of a {quantity} curve is not a moment"
        )
    paths = {"average": Path(average_csv), "upper": Path(upper_csv), "lower": Path(lower_csv)}
    raw, dialects = _read_curves(paths, datasets, decimal=decimal, separator=separator)
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    untrusted: list[str] = []
    for label, path in paths.items():
        x, y = raw[label]
        x, y = sorted_unique(path, x * x_scale, y * y_scale, f"{label} curve")
        problem = check_plausible(
            path,
            x,
            y,
            quantity,
            abscissa,
            ram_speed_m_s=ram_speed_m_s,
            x_scale=x_scale,
            y_scale=y_scale,
            trust=trust_units,
        )
        untrusted += [problem] if problem else []
        curves[label] = (x, y)
    start = max(0.0, max(float(x[0]) for x, _ in curves.values()))
    end = min(float(x[-1]) for x, _ in curves.values())
    if not end > start:
        raise CorridorError(
            paths["average"],
            f"the average, upper and lower curves share no {abscissa} range (common range "
            f"starts at {_fmt(start)} {x_unit}, ends at {_fmt(end)} {x_unit})",
        )
    grid = _common_grid(start, end, grid_step)
    res = {k: np.interp(grid, x, y) for k, (x, y) in curves.items()}
    lower, upper, repairs = repair_order(
        grid,
        res["average"],
        res["lower"],
        res["upper"],
        fraction=order_tolerance,
        paths=paths,
        unit=unit,
        x_unit=x_unit,
    )
    extra: list[str] = []
    if failure_moment_Nm is None:
        failure_moment_Nm = float(np.max(res["average"]))
        extra.append("failure_moment_Nm defaulted to the peak of the digitised average.")
    if risk50_moment_Nm is None:
        risk50_moment_Nm = float(failure_moment_Nm)
        extra.append("risk50_moment_Nm not given: set equal to failure_moment_Nm (assumption).")
    if bottoming_out_mm is None:
        travel = grid if abscissa == "deflection" else grid * ram_speed_m_s
        bottoming_out_mm = estimate_bottoming_out_mm(travel, res["average"])
        extra.append(
            "bottoming_out_mm not given: estimated as the knot of a two-line fit to the "
            "average (pedopt.corridors.estimate_bottoming_out_mm)."
        )
    if trust_units and not untrusted:  # the common range can be shorter than each curve
        problem = plausibility_problem(
            f"{configuration} corridor",
            grid,
            res["average"],
            quantity,
            abscissa,
            ram_speed_m_s=ram_speed_m_s,
        )
        untrusted += [problem] if problem else []
    extra += [f"{TRUST_UNITS_NOTE}: {problem}." for problem in untrusted]
    src_note = "Imported with pedopt.corridors.import_digitized from " + ", ".join(
        f"{k}={p.name} ({dialects[k].describe()})" for k, p in paths.items()
    )
    scale_note = (
        f"Input x multiplied by {x_scale:g} and y by {y_scale:g} into {x_unit} and {unit}."
        if (x_scale, y_scale) != (1.0, 1.0)
        else ""
    )
    all_notes = " ".join(
        s for s in [notes.strip(), src_note + ".", scale_note, repairs.summary() + ".", *extra] if s
    )
    corridor = Corridor(
        name=configuration,
        segment=segment,
        location=location,
        x=grid,
        mean=res["average"],
        lower=lower,
        upper=upper,
        quantity=quantity,
        abscissa=abscissa,
        ram_speed_m_s=float(ram_speed_m_s),
        ram_position=float(ram_position),
        failure_moment_Nm=float(failure_moment_Nm),
        risk50_moment_Nm=float(risk50_moment_Nm),
        bottoming_out_mm=float(bottoming_out_mm),
        citation=citation,
        provenance=provenance,
        notes=all_notes,
        trust_units=bool(untrusted),
    )
    return Imported(write_corridor(corridor, out_dir), repairs, dialects)
