"""Build a corridor from specimen curves: read, scale, average, write with full provenance.

:func:`build_corridor` reads a specimen folder (:mod:`pedopt.corridors.specimens`), scales
every included curve to the stated reference subject (equal-stress equal-velocity), builds
the corridor by the point-wise (:mod:`pedopt.corridors.pointwise`) or arc-length
(:mod:`pedopt.corridors.arclength`) method and writes it as a ``built`` corridor whose
sidecar ``[build]`` table records the method and its parameters, the reference subject and
every specimen with its scale factors. The data behind it go to ``<out_dir>/build/<name>/``
(outside the corridor folder's own file list): the scaled specimen curves, the corridor
points with their SD and curve counts and, for arc-length corridors, the 2-D average,
spread and envelope; with a time column, the mean displacement-time table of the test
(``motion_table.csv``, for a rig's ``[motion] table_ms_mm``).

Before scaling, each included curve is prepared (:mod:`pedopt.corridors.prepare`, options
in :class:`Preparation`): signs checked (and flipped on request), aligned at first contact,
cut at failure. :func:`build_groups` builds one corridor per value of a metadata column.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pedopt.corridors import arclength, pointwise, prepare
from pedopt.corridors.digitized import estimate_bottoming_out_mm
from pedopt.corridors.format import (
    BUILD_METHODS,
    KNOWN_CONFIGURATIONS,
    RAM_POSITION,
    TRUST_UNITS_NOTE,
    Corridor,
    CorridorError,
    _fmt,
    refuse_shipped_dir,
    write_corridor,
)
from pedopt.corridors.prepare import Contact, Curve, Failure
from pedopt.corridors.specimens import Reference, Specimen, read_specimens, scale
from pedopt.corridors.units import (
    ABSCISSAE,
    DEFAULT_ABSCISSA,
    DEFAULT_QUANTITY,
    QUANTITIES,
    check_kind,
    plausibility_problem,
    value_columns,
    x_column,
)
from pedopt.errors import UserError
from pedopt.io import atomic_write_csv

BUILD_SUBDIR = "build"


@dataclass(frozen=True)
class Method:
    """How the corridor is built, with every parameter the sidecar records."""

    name: str = "pointwise"
    k: float = 1.0
    n_points: int = 200
    extent: str = "shared"  # pointwise
    min_curves: int = 2  # pointwise
    registration: bool = False  # arclength
    n_controls: int = arclength.DEFAULT_N_CONTROLS
    penalty: float = arclength.DEFAULT_PENALTY
    min_width: float = 0.0  # arclength, fraction of the mean range

    def __post_init__(self) -> None:
        if self.name not in BUILD_METHODS:
            raise UserError(f"method '{self.name}'; expected one of {', '.join(BUILD_METHODS)}")
        if not (math.isfinite(self.k) and self.k > 0):
            raise UserError(f"k = {self.k!r}; expected a positive number of SDs")
        if not (isinstance(self.n_points, int) and 10 <= self.n_points <= 5000):
            raise UserError(f"n_points = {self.n_points!r}; expected an integer in 10..5000")
        if self.extent not in pointwise.EXTENTS:
            raise UserError(
                f"extent '{self.extent}'; expected one of {', '.join(pointwise.EXTENTS)}"
            )
        if not (isinstance(self.min_curves, int) and self.min_curves >= 2):
            raise UserError(f"min_curves = {self.min_curves!r}; expected an integer >= 2")
        if not (isinstance(self.n_controls, int) and 1 <= self.n_controls <= 10):
            raise UserError(f"n_controls = {self.n_controls!r}; expected an integer in 1..10")
        if not (math.isfinite(self.penalty) and self.penalty >= 0):
            raise UserError(f"registration penalty {self.penalty!r}; expected >= 0")
        if not (math.isfinite(self.min_width) and 0 <= self.min_width < 1):
            raise UserError(
                f"min_width = {self.min_width!r}; expected a fraction of the range in [0, 1)"
            )

    def parameters(self) -> dict[str, Any]:
        """The parameters that apply to this method (the sidecar's ``[build.parameters]``)."""
        out: dict[str, Any] = {"k": self.k, "n_points": self.n_points}
        if self.name == "pointwise":
            out |= {"extent": self.extent, "min_curves": self.min_curves}
        else:
            out |= {"registration": self.registration, "min_width": self.min_width}
            if self.registration:
                out |= {"n_controls": self.n_controls, "penalty": self.penalty}
        return out


@dataclass(frozen=True)
class Preparation:
    """How each raw curve is prepared before scaling (:mod:`pedopt.corridors.prepare`)."""

    contact_threshold: float | None = None  # y unit after --y-scale
    contact_baseline: str = prepare.DEFAULT_BASELINE
    flip_y: tuple[str, ...] | str = ()  # ids, or "all"
    cut_at_failure: str | None = None  # "peak" or "drop:K"
    moment_arm_mm: float | None = None  # force corridors: M = F A / 1000
    rig: str | os.PathLike[str] | None = None  # or the arm from this rig file

    def __post_init__(self) -> None:
        if self.contact_threshold is not None:
            if not (math.isfinite(self.contact_threshold) and self.contact_threshold > 0):
                raise UserError(
                    f"--contact-threshold {self.contact_threshold!r}; expected a positive "
                    "number in the curve's y unit (after --y-scale)"
                )
        if self.contact_baseline not in prepare.BASELINES:
            raise UserError(
                f"--contact-baseline {self.contact_baseline!r}; expected one of "
                f"{', '.join(prepare.BASELINES)}"
            )
        prepare.parse_failure(self.cut_at_failure)
        if self.moment_arm_mm is not None and self.rig is not None:
            raise UserError("give --moment-arm-mm or --rig, not both")
        if self.moment_arm_mm is not None and not (
            math.isfinite(self.moment_arm_mm) and self.moment_arm_mm > 0
        ):
            raise UserError(f"--moment-arm-mm {self.moment_arm_mm!r}; expected a positive length")


@dataclass
class Prepared:
    """What preparation did to one specimen, and its curve in the corridor's units."""

    full: Curve  # every sample, flipped/shifted/baseline-removed, scaled (for the plot)
    used: Curve  # the part given to the corridor method, scaled
    flipped: bool = False
    contact: Contact | None = None
    failure: Failure | None = None  # unscaled
    used_range: tuple[float, float] | None = None  # pointwise: x range inside the corridor


@dataclass
class Built:
    """A built corridor and everything it was made from."""

    corridor: Corridor
    specimens: list[Specimen]
    scaled: dict[str, tuple[np.ndarray, np.ndarray]]
    factors: dict[str, tuple[float, float, float]]  # id -> (lambda, x factor, y factor)
    result: pointwise.PointwiseResult | arclength.ArcLengthResult
    data_dir: Path
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    prepared: dict[str, Prepared] = field(default_factory=dict)
    failure: dict[str, Any] = field(default_factory=dict)  # the sidecar's [build.failure]
    extent_lines: list[str] = field(default_factory=list)
    curve_ends: np.ndarray | None = None  # pointwise --extent all: x where curves end
    motion_table: Path | None = None

    @property
    def used(self) -> list[Specimen]:
        return [s for s in self.specimens if not s.excluded]


def _points(built_method: str, result: Any) -> dict[str, np.ndarray]:
    if built_method == "pointwise":
        return {"x": result.x, "mean": result.mean, "lower": result.lower, "upper": result.upper}
    return arclength.to_grid(result)


def _write_data(
    data_dir: Path,
    method: Method,
    result: Any,
    grid: dict[str, np.ndarray],
    scaled: dict[str, tuple[np.ndarray, np.ndarray]],
    quantity: str,
    abscissa: str,
) -> list[Path]:
    xc = x_column(abscissa)
    mc, lc, uc = value_columns(quantity)
    unit = QUANTITIES[quantity]
    files = []
    long = pd.DataFrame(
        [
            {"specimen": sid, xc: float(xv), f"value_{unit}": float(yv)}
            for sid, (x, y) in scaled.items()
            for xv, yv in zip(x, y, strict=True)
        ]
    )
    files.append(atomic_write_csv(data_dir / "specimens_scaled.csv", long, float_format="%.10g"))
    points = pd.DataFrame({xc: grid["x"], mc: grid["mean"], lc: grid["lower"], uc: grid["upper"]})
    if method.name == "pointwise":
        points[f"sd_{unit}"] = result.sd
        points["n_curves"] = result.count
        if method.extent == "all":
            # how many curves end between the previous grid point and this one: the mean
            # and band step there (not smoothed; marked here and on specimens.png)
            points["curves_ended"] = _curves_ended(result.count)
    files.append(atomic_write_csv(data_dir / "corridor_points.csv", points, float_format="%.10g"))
    if method.name == "arclength":
        xu = ABSCISSAE[abscissa]
        avg = pd.DataFrame(
            {
                "s": result.s,
                f"mean_x_{xu}": result.mean_x,
                f"mean_y_{unit}": result.mean_y,
                f"sd_x_{xu}": result.sd_x,
                f"sd_y_{unit}": result.sd_y,
                f"semi_x_{xu}": result.semi_x,
                f"semi_y_{unit}": result.semi_y,
            }
        )
        files.append(atomic_write_csv(data_dir / "average_2d.csv", avg, float_format="%.10g"))
        env = pd.concat(
            [
                pd.DataFrame({"side": side, f"x_{xu}": pts[:, 0], f"y_{unit}": pts[:, 1]})
                for side, pts in (("left", result.left), ("right", result.right))
            ]
        )
        files.append(atomic_write_csv(data_dir / "envelope_2d.csv", env, float_format="%.10g"))
    return files


def _curves_ended(count: np.ndarray) -> np.ndarray:
    """Curves that end between each grid point and the one before (0 at the first)."""
    return np.concatenate(([0], np.clip(-np.diff(count.astype(int)), 0, None)))


def _specimen_record(
    sp: Specimen,
    factors: tuple[float, float, float] | None,
    prep: Prepared | None = None,
    units: tuple[str, str] = ("mm", "Nm"),
) -> dict[str, Any]:
    rec: dict[str, Any] = {"id": sp.id, "file": sp.path.name}
    for key in ("mass_kg", "length_mm", "age"):
        value = getattr(sp, key)
        if value is not None:
            rec[key] = value
    if sp.sex:
        rec["sex"] = sp.sex
    if factors is not None:
        rec["scale_factor"], rec["x_factor"], rec["y_factor"] = factors
    if prep is None:
        return rec
    xu, yu = units
    if prep.flipped:
        rec["flipped"] = True
    if prep.contact is not None:
        c = prep.contact
        # in the curve's own units (after --x-scale/--y-scale), before EESV scaling
        rec[f"contact_shift_{xu}"] = c.x_shift
        rec[f"baseline_offset_{yu}"] = c.baseline
        rec["pre_contact_samples"] = c.onset_index
        if c.time_shift is not None:
            rec["contact_time_ms"] = c.time_shift
    if prep.used_range is not None:
        rec[f"used_{xu}"] = list(prep.used_range)
        rec[f"curve_{xu}"] = [float(prep.used.x[0]), float(np.max(prep.used.x))]
    return rec


def prepare_curves(
    used: list[Specimen], prep: Preparation, label: str
) -> tuple[dict[str, Curve], dict[str, Curve], dict[str, Prepared]]:
    """Signs, contact and failure of every included curve, unscaled: (full, used, records)."""
    raw = {s.id: Curve(s.x, s.y, s.t) for s in used}
    files = {s.id: s.path.name for s in used}
    signed, flipped = prepare.check_signs(raw, files, prep.flip_y)
    rule = prepare.parse_failure(prep.cut_at_failure)
    full, part, out = {}, {}, {}
    for sid, curve in signed.items():
        rec = Prepared(curve, curve, flipped=sid in flipped)
        whole = curve
        if prep.contact_threshold is not None:
            curve, rec.contact = prepare.align_contact(
                curve,
                prep.contact_threshold,
                prep.contact_baseline,
                label=f"{label}/{files[sid]}",
            )
            c = rec.contact
            whole = Curve(
                whole.x - c.x_shift,
                whole.y - c.baseline,
                None if whole.t is None else whole.t - (c.time_shift or 0.0),
            )
        full[sid] = whole
        if rule is not None:
            curve, rec.failure = prepare.cut_at_failure(curve, rule)
        part[sid] = curve
        out[sid] = rec
    return full, part, out


def _scaled(curve: Curve, lam: float, fx: float, fy: float) -> Curve:
    # EESV: time scales like a length (exponent 1)
    return Curve(curve.x * fx, curve.y * fy, None if curve.t is None else curve.t * lam)


def _failure_table(
    prepared: dict[str, Prepared],
    factors: dict[str, tuple[float, float, float]],
    rule: tuple[str, float],
    quantity: str,
    abscissa: str,
    arm: tuple[float, str] | None,
) -> dict[str, Any]:
    """The sidecar's ``[build.failure]`` table (failure points scaled like the curves)."""
    points = []
    for sid, rec in prepared.items():
        f = rec.failure
        if f is None:
            continue
        lam, fx, fy = factors[sid]
        point: dict[str, Any] = {"specimen": sid, "x": f.x * fx, "y": f.y * fy}
        if abscissa == "time":
            point["time_ms"] = f.x * fx
        elif f.time is not None:
            point["time_ms"] = f.time * lam
        point["moment_Nm"] = point["y"] if arm is None else point["y"] * arm[0] / 1000.0
        points.append(point)
    missing = [sid for sid, rec in prepared.items() if rec.failure is None]
    if len(points) < 2:
        raise UserError(
            f"--cut-at-failure {prepare.describe_failure(rule).split(':')[0]}: failure points "
            f"found in {len(points)} specimen(s) (none in {', '.join(missing)}); expected at "
            "least 2 for their SD (a smaller drop, or --cut-at-failure peak)"
        )
    moments = np.array([p["moment_Nm"] for p in points])
    if arm is None:
        how = "the moment at failure: y of the moment curve at the failure point (scaled)"
    else:
        how = (
            f"M = F x {arm[0]:.6g} mm / 1000 from the scaled failure force; arm {arm[1]} "
            "(quasi-static beam statics, the arm of the rig unscaled)"
        )
    return {
        "method": prepare.describe_failure(rule),
        "moment_method": how,
        "n": len(points),
        "moment_mean_Nm": float(moments.mean()),
        "moment_sd_Nm": float(moments.std(ddof=1)),
        "points": points,
    }


def _arm(prep: Preparation, quantity: str, ram_position: float) -> tuple[float, str] | None:
    if prep.moment_arm_mm is None and prep.rig is None:
        return None
    if quantity == "moment":
        raise UserError(
            "--moment-arm-mm/--rig turn a force into a moment; a moment corridor's y is the "
            "moment already (expected them only with --quantity force)"
        )
    if prep.moment_arm_mm is not None:
        return float(prep.moment_arm_mm), "given (--moment-arm-mm)"
    assert prep.rig is not None
    arm, formula = prepare.moment_arm_from_rig(prep.rig, ram_position)
    return arm, f"from {Path(prep.rig).name}, {formula}"


def _extent(
    result: pointwise.PointwiseResult,
    prepared: dict[str, Prepared],
    x_unit: str,
    extent: str,
) -> tuple[list[str], list[float]]:
    """One line per curve on how much of it lies inside the corridor, and the fraction
    left out of each (records each ``used_range``)."""
    lines, fractions = [], []
    for (sid, rec), row in zip(prepared.items(), result.curves, strict=True):
        inside = result.x[np.isfinite(row)]
        lo, hi = (float(inside.min()), float(inside.max())) if inside.size else (0.0, 0.0)
        rec.used_range = (lo, hi)
        x0, x1 = float(rec.used.x[0]), float(np.max(rec.used.x))
        length = x1 - x0
        fractions.append(1.0 - (hi - lo) / length if length > 0 else 0.0)
        dropped = 100.0 * fractions[-1]
        lines.append(
            f"  {sid}: {hi - lo:.3g} of {length:.3g} {x_unit} used ({dropped:.0f} % dropped "
            f"by --extent {extent})"
        )
    return lines, fractions


def build_corridor(  # noqa: C901, PLR0912, PLR0913, PLR0915 - one keyword per option of `corridors build`
    specimen_dir: str | os.PathLike[str],
    *,
    configuration: str,
    out_dir: str | os.PathLike[str],
    reference: Reference,
    citation: str,
    method: Method | None = None,
    quantity: str = DEFAULT_QUANTITY,
    abscissa: str = DEFAULT_ABSCISSA,
    metadata: str | os.PathLike[str] | None = None,
    x_scale: float = 1.0,
    y_scale: float = 1.0,
    decimal: str | None = None,
    separator: str | None = None,
    columns: tuple[str, str] | None = None,
    time_column: str | None = None,
    time_scale: float = 1.0,
    ram_speed_m_s: float = 1.5,
    failure_moment_Nm: float | None = None,
    risk50_moment_Nm: float | None = None,
    bottoming_out_mm: float | None = None,
    notes: str = "",
    segment: str | None = None,
    location: str | None = None,
    ram_position: float | None = None,
    provenance: str = "built",
    preparation: Preparation | None = None,
    group: tuple[str, str] | None = None,
    trust_units: bool = False,
) -> Built:
    """Build one configuration's corridor from the specimen curves in ``specimen_dir``.

    ``reference`` states the subject scaled to (mass or length, or none). Defaults, each
    recorded in the notes: ``failure_moment_Nm`` the mean of the failure points' moments
    with ``--cut-at-failure``, else the mean of the scaled specimens' peak moments (a
    force corridor must give it, or a moment arm), ``risk50_moment_Nm`` the median of the
    failure points' moments, else the failure moment, ``bottoming_out_mm``
    :func:`estimate_bottoming_out_mm` of the average. ``out_dir`` must be neither the
    shipped ``corridors/`` folder nor the specimen folder. A shipped configuration name
    fixes ``segment``, ``location`` and ``ram_position``; any other (a study's own test)
    must state them. ``provenance`` is ``built`` for measured specimen curves,
    ``synthetic`` for generated ones (examples, tests). ``preparation`` says how each raw
    curve is prepared (:class:`Preparation`); ``group`` (column, value) keeps only the
    specimens whose metadata column holds that value and names the corridor
    ``<configuration>_<value>`` (sanitised, :func:`pedopt.corridors.prepare.sanitise`).
    ``trust_units`` (``--trust-units``) turns the unit plausibility refusals into notes
    (:data:`~pedopt.corridors.format.TRUST_UNITS_NOTE`) and marks the sidecar.
    """
    if provenance not in ("built", "synthetic"):
        raise UserError(f"provenance {provenance!r}; expected 'built' or 'synthetic'")
    method = method or Method()
    prep = preparation or Preparation()
    check_kind(quantity, abscissa)
    if configuration in KNOWN_CONFIGURATIONS:
        segment, location = KNOWN_CONFIGURATIONS[configuration]
        ram_position = RAM_POSITION[location]
    elif segment is None or location is None or ram_position is None:
        raise UserError(
            f"configuration '{configuration}' is not one of the paper's "
            f"({', '.join(KNOWN_CONFIGURATIONS)}); give --segment, --location and "
            "--ram-position for a test of your own"
        )
    name = configuration if group is None else f"{configuration}_{prepare.sanitise(group[1])}"
    out_dir = refuse_shipped_dir(out_dir)
    if Path(out_dir).resolve() == Path(specimen_dir).resolve():
        raise UserError(
            f"--out-dir {out_dir} is the specimen folder; expected another folder (its "
            "specimen CSVs are not corridor files)"
        )
    rule = prepare.parse_failure(prep.cut_at_failure)
    arm = _arm(prep, quantity, float(ram_position))
    if quantity != "moment" and failure_moment_Nm is None and (rule is None or arm is None):
        raise UserError(
            f"a {quantity} corridor needs the failure moment (--failure-moment, a segment "
            f"moment in Nm, or --cut-at-failure with --moment-arm-mm or --rig): the peak of "
            f"a {quantity} curve is not a moment"
        )
    if rule is not None and quantity != "moment" and arm is None:
        raise UserError(
            "--cut-at-failure on a force corridor needs the lever arm that turns the force "
            "at failure into a moment: --moment-arm-mm A (M = F A / 1000) or --rig RIG.toml"
        )
    untrusted: list[str] | None = [] if trust_units else None
    specimens, ignored, renamed = read_specimens(
        specimen_dir,
        quantity=quantity,
        abscissa=abscissa,
        metadata=metadata,
        x_scale=x_scale,
        y_scale=y_scale,
        decimal=decimal,
        separator=separator,
        columns=columns,
        time_column=time_column,
        time_scale=time_scale,
        ram_speed_m_s=ram_speed_m_s,
        trust_units=untrusted,
    )
    if group is not None:
        specimens = [s for s in specimens if s.metadata.get(group[0], "") == group[1]]
    used = [s for s in specimens if not s.excluded]
    where = f"{specimen_dir}" + (f" with {group[0]} = {group[1]}" if group else "")
    if len(used) < 2:
        raise UserError(
            f"{len(used)} included specimen(s) in {where}; expected at least 2 for a "
            "corridor (check the exclude column)"
        )
    full, parts, prepared = prepare_curves(used, prep, str(specimen_dir))
    scaled: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    factors: dict[str, tuple[float, float, float]] = {}
    for sp in used:
        _, _, lam, fx, fy = scale(sp, reference, quantity, abscissa)
        factors[sp.id] = (lam, fx, fy)
        rec = prepared[sp.id]
        rec.full = _scaled(full[sp.id], lam, fx, fy)
        rec.used = _scaled(parts[sp.id], lam, fx, fy)
        scaled[sp.id] = (rec.used.x, rec.used.y)
    curves = list(scaled.values())
    try:
        if method.name == "pointwise":
            result: Any = pointwise.pointwise_corridor(
                curves,
                k=method.k,
                n_points=method.n_points,
                extent=method.extent,
                min_curves=method.min_curves,
            )
        else:
            result = arclength.arclength_corridor(
                curves,
                n_points=method.n_points,
                k=method.k,
                registration=method.registration,
                n_controls=method.n_controls,
                penalty=method.penalty,
                min_width=method.min_width,
            )
    except ValueError as exc:
        raise UserError(f"{where}: cannot build a {method.name} corridor: {exc}") from None
    grid = _points(method.name, result)
    keep = grid["x"] >= 0
    dropped = int(np.sum(~keep))
    grid = {k: v[keep] for k, v in grid.items()}
    unit, x_unit = QUANTITIES[quantity], ABSCISSAE[abscissa]
    extra: list[str] = []
    extra += prepare.raw_hints(
        {sid: rec.full for sid, rec in prepared.items()},
        aligned=prep.contact_threshold is not None,
        cut=rule is not None,
        unit=unit,
    )
    if dropped:
        extra.append(f"{dropped} average point(s) at negative {abscissa} left out of the CSV.")
    flipped = [sid for sid, r in prepared.items() if r.flipped]
    if flipped:
        extra.append(f"y flipped (--flip-y) for {', '.join(flipped)}.")
    if prep.contact_threshold is not None:
        extra.append(_contact_note(prep, prepared, x_unit, unit))
    extent_lines: list[str] = []
    curve_ends = None
    if method.name == "pointwise":
        if result.truncated:
            ids = [used[i].id for i in result.truncated]
            extra.append(
                f"curves cut at their largest {abscissa} (x runs back after it): {', '.join(ids)}."
            )
        extra.append(
            f"Curves contributing per point: {int(result.count.max())} down to "
            f"{int(result.count.min())} (build/{name}/corridor_points.csv)."
        )
        extent_lines, fractions = _extent(result, prepared, x_unit, method.extent)
        extra.append(
            f"--extent {method.extent}: the corridor runs {_fmt(float(result.x[0]))}-"
            f"{_fmt(float(result.x[-1]))} {x_unit}; {100 * min(fractions):.0f}-"
            f"{100 * max(fractions):.0f} % of each curve's {abscissa} range left out "
            "(per curve: used_* in [[build.specimens]])."
        )
        if method.extent == "all":
            ended = _curves_ended(result.count)
            curve_ends = result.x[ended > 0]
            if curve_ends.size:
                jumps = np.abs(np.diff(result.mean))[(ended > 0)[1:]]
                extra.append(
                    f"--extent all: {int(ended.sum())} curve(s) end inside the corridor, at "
                    f"{', '.join(_fmt(float(v)) for v in curve_ends)} {x_unit}; the mean "
                    f"steps there by up to {_fmt(float(jumps.max()))} {unit} (not smoothed: "
                    "marked in corridor_points.csv column curves_ended and on specimens.png)."
                )
    elif method.registration:
        reg = result.registration
        extra.append(
            f"Registration raised the mean pairwise correlation from "
            f"{reg['mean_correlation_before']:.4f} to {reg['mean_correlation_after']:.4f}."
        )
    failure: dict[str, Any] = {}
    if rule is not None:
        failure = _failure_table(prepared, factors, rule, quantity, abscissa, arm)
        failure["option"] = prep.cut_at_failure  # the rule as given: a specimen's fit re-applies it
        missing = [sid for sid, r in prepared.items() if r.failure is None]
        extra.append(
            f"Cut at failure ({failure['method']}): {failure['n']} failure point(s), moment "
            f"{_fmt(failure['moment_mean_Nm'])} +- {_fmt(failure['moment_sd_Nm'])} Nm (mean "
            "+- SD, ddof 1; [build.failure])"
            + (f"; no failure found in {', '.join(missing)} (kept whole)" if missing else "")
            + "."
        )
        if arm is not None:
            extra.append(f"Failure moments from the force: {failure['moment_method']}.")
    if failure_moment_Nm is None and failure:
        failure_moment_Nm = float(failure["moment_mean_Nm"])
        extra.append("failure_moment_Nm defaulted to the mean of the failure points' moments.")
    if failure_moment_Nm is None:
        peaks = np.array([np.max(y) for _, y in curves])
        failure_moment_Nm = float(peaks.mean())
        extra.append(
            f"failure_moment_Nm defaulted to the mean of the scaled specimens' peak moments "
            f"(SD {_fmt(float(peaks.std(ddof=1)))} Nm)."
        )
    if risk50_moment_Nm is None and failure:
        risk50_moment_Nm = float(np.median([p["moment_Nm"] for p in failure["points"]]))
        extra.append(
            "risk50_moment_Nm defaulted to the median of the failure points' moments (the 50 % "
            "point of their empirical distribution; no risk function fitted)."
        )
    if risk50_moment_Nm is None:
        risk50_moment_Nm = float(failure_moment_Nm)
        extra.append("risk50_moment_Nm not given: set equal to failure_moment_Nm (assumption).")
    if bottoming_out_mm is None:
        travel = grid["x"] if abscissa == "deflection" else grid["x"] * ram_speed_m_s
        bottoming_out_mm = estimate_bottoming_out_mm(travel, grid["mean"])
        extra.append(
            "bottoming_out_mm not given: estimated as the knot of a two-line fit to the "
            "average (pedopt.corridors.estimate_bottoming_out_mm)."
        )
    excluded = [s.id for s in specimens if s.excluded]
    lam = np.array([f[0] for f in factors.values()])
    summary = (
        f"Built with pedopt corridors build ({method.name}, k = {method.k:g}) from "
        f"{len(used)} specimen curve(s) in {Path(specimen_dir).name}"
        + (f" with {group[0]} = {group[1]}" if group else "")
        + (f" ({len(excluded)} excluded: {', '.join(excluded)})" if excluded else "")
        + f", scaled by {reference.basis} to the reference subject"
        + (f" ({reference.description})" if reference.description else "")
        + f": scale factors lambda {lam.min():.4g}-{lam.max():.4g}; x in {x_unit}, y in {unit}"
        + (f" after x x {x_scale:g}, y x {y_scale:g}" if (x_scale, y_scale) != (1, 1) else "")
        + "."
    )
    ignored = [c for c in ignored if group is None or c != group[0]]
    if ignored:
        extra.append(f"Ignored metadata columns: {', '.join(ignored)}.")
    if renamed:
        extra.append("Metadata: " + "; ".join(renamed) + ".")
    data_dir = Path(out_dir) / BUILD_SUBDIR / name
    motion_path = None
    if time_column is not None:
        motion_path, motion_note = _write_motion(data_dir, prepared, method.n_points)
        extra.append(motion_note)
    if untrusted == []:  # --trust-units: the corridor too, a shared extent can be shorter
        problem = plausibility_problem(
            f"{name} corridor",
            grid["x"],
            grid["mean"],
            quantity,
            abscissa,
            ram_speed_m_s=ram_speed_m_s,
        )
        untrusted += [problem] if problem else []
    extra += [f"{TRUST_UNITS_NOTE}: {problem}." for problem in untrusted or []]
    build_table: dict[str, Any] = {
        "method": method.name,
        "tool": "pedopt corridors build",
        "specimen_dir": str(specimen_dir),
        "parameters": method.parameters(),
        "reference": reference.as_dict(),
        "data": f"{BUILD_SUBDIR}/{name}/",
        "specimens": [
            _specimen_record(s, factors[s.id], prepared[s.id], (x_unit, unit)) for s in used
        ],
    }
    if group is not None:
        build_table["group"] = {"column": group[0], "value": group[1]}
    if prep.contact_threshold is not None:
        build_table["contact"] = {
            "threshold": float(prep.contact_threshold),
            "unit": unit,
            "baseline": prep.contact_baseline,
            "rule": CONTACT_RULE,
        }
    if flipped:
        build_table["flipped"] = flipped
    if failure:
        build_table["failure"] = failure
    if motion_path is not None:
        build_table["motion_table"] = f"{BUILD_SUBDIR}/{name}/{motion_path.name}"
    if excluded:
        build_table["excluded"] = [_specimen_record(s, None) for s in specimens if s.excluded]
    all_notes = " ".join(s for s in [notes.strip(), summary, *extra] if s)
    try:
        corridor = Corridor(
            name=name,
            segment=segment,
            location=location,
            x=grid["x"],
            mean=grid["mean"],
            lower=grid["lower"],
            upper=grid["upper"],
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
            build=build_table,
            trust_units=bool(untrusted),
        )
    except CorridorError as exc:
        raise UserError(
            f"the {method.name} corridor built from {where} is invalid: {exc}"
        ) from None
    files = _write_data(data_dir, method, result, grid, scaled, quantity, abscissa)
    if motion_path is not None:
        files.append(motion_path)
    written = write_corridor(corridor, out_dir)
    return Built(
        written,
        specimens,
        scaled,
        factors,
        result,
        data_dir,
        files,
        extra,
        prepared,
        failure,
        extent_lines,
        curve_ends,
        motion_path,
    )


CONTACT_RULE = (
    "crossing: first sample of the last run at or above the threshold (signal less its "
    "baseline) that reaches the peak; onset: last sample at or before it at or below the "
    "baseline; x (and time) shifted to 0 there, earlier samples dropped"
)


def _contact_note(prep: Preparation, prepared: dict[str, Prepared], xu: str, yu: str) -> str:
    shifts = [r.contact.x_shift for r in prepared.values() if r.contact is not None]
    offsets = [r.contact.baseline for r in prepared.values() if r.contact is not None]
    never = [sid for sid, r in prepared.items() if r.contact and not r.contact.at_baseline]
    return (
        f"Aligned at first contact (--contact-threshold {prep.contact_threshold:g} {yu}, "
        f"--contact-baseline {prep.contact_baseline}): x shifted by "
        f"{_fmt(min(shifts))}-{_fmt(max(shifts))} {xu}, baseline offsets "
        f"{_fmt(min(offsets))}-{_fmt(max(offsets))} {yu} removed (per specimen in "
        "[[build.specimens]], before scaling)"
        + (
            f"; never at the baseline before the crossing, onset at the first sample: "
            f"{', '.join(never)}"
            if never
            else ""
        )
        + "."
    )


def _write_motion(data_dir: Path, prepared: dict[str, Prepared], n_points: int) -> tuple[Path, str]:
    """``motion_table.csv``: the mean displacement-time of the aligned, scaled curves."""
    histories = []
    for rec in prepared.values():
        c = rec.full if rec.contact is None else rec.full.take(slice(rec.contact.onset_index, None))
        assert c.t is not None
        # every history from its first (contact) sample: the table starts at (0, 0)
        histories.append((c.t - c.t[0], c.x - c.x[0]))
    t, d, changed = prepare.mean_motion(histories, n_points)
    table = pd.DataFrame({"time_ms": t, "displacement_mm": d})
    path = atomic_write_csv(data_dir / "motion_table.csv", table, float_format="%.10g")
    v = np.gradient(d, t)  # mm/ms = m/s
    note = (
        f"Motion: mean displacement-time of {len(histories)} specimen(s) (scaled; cut at "
        f"the earliest end, {_fmt(float(t[-1]))} ms) in build/{data_dir.name}/"
        f"{path.name}, speed {v[0]:.3g} m/s at contact to {v[-1]:.3g} m/s at the end"
        + (
            f"; {changed} point(s) held at the running maximum (no backward travel)"
            if changed
            else ""
        )
        + "."
    )
    return path, note


def group_values(
    specimen_dir: str | os.PathLike[str],
    column: str,
    metadata: str | os.PathLike[str] | None = None,
) -> list[str]:
    """The values of metadata ``column`` over the included specimens, in table order.

    Refuses an unknown column, an included specimen without a value, and two values that
    give one configuration name.
    """
    from pedopt.corridors.specimens import METADATA_NAME, read_metadata

    path = Path(metadata) if metadata is not None else Path(specimen_dir) / METADATA_NAME
    table, _, _ = read_metadata(path)
    key = column.strip().lower()
    cells = {sid: row["cells"] for sid, row in table.items() if not row["excluded"]}
    if not any(key in c for c in cells.values()):  # type: ignore[operator]
        known = next(iter(table.values()))["cells"]
        raise UserError(
            f"--group-by {column}: no such column in {path}; expected one of {', '.join(known)}"  # type: ignore[arg-type]
        )
    empty = [sid for sid, c in cells.items() if not c.get(key, "")]  # type: ignore[attr-defined]
    if empty:
        raise UserError(
            f"--group-by {column}: specimen(s) {', '.join(empty)} have no value in {path}; "
            "expected one for every included specimen (or exclude them)"
        )
    values = list(dict.fromkeys(c[key] for c in cells.values()))  # type: ignore[index]
    names: dict[str, str] = {}
    for v in values:
        n = prepare.sanitise(v)
        if not n or n in names:
            raise UserError(
                f"--group-by {column}: value {v!r} gives the name part {n!r}"
                + (f", as {names[n]!r} does" if n in names else "")
                + "; expected values that differ in letters or digits"
            )
        names[n] = v
    return values


def build_groups(
    specimen_dir: str | os.PathLike[str], *, configuration: str, group_by: str, **options: Any
) -> list[Built]:
    """One corridor per value of metadata column ``group_by``, named
    ``<configuration>_<value>``; ``options`` are :func:`build_corridor`'s."""
    values = group_values(specimen_dir, group_by, options.get("metadata"))
    return [
        build_corridor(
            specimen_dir,
            configuration=configuration,
            group=(group_by.strip().lower(), v),
            **options,
        )
        for v in values
    ]
