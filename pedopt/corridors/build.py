"""Build a corridor from specimen curves: read, scale, average, write with full provenance.

:func:`build_corridor` reads a specimen folder (:mod:`pedopt.corridors.specimens`), scales
every included curve to the stated reference subject (equal-stress equal-velocity), builds
the corridor by the point-wise (:mod:`pedopt.corridors.pointwise`) or arc-length
(:mod:`pedopt.corridors.arclength`) method and writes it as a ``built`` corridor whose
sidecar ``[build]`` table records the method and its parameters, the reference subject and
every specimen with its scale factors. The data behind it go to ``<out_dir>/build/<name>/``
(outside the corridor folder's own file list): the scaled specimen curves, the corridor
points with their SD and curve counts and, for arc-length corridors, the 2-D average,
spread and envelope.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pedopt.corridors import arclength, pointwise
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


def _specimen_record(sp: Specimen, factors: tuple[float, float, float] | None) -> dict[str, Any]:
    rec: dict[str, Any] = {"id": sp.id, "file": sp.path.name}
    for key in ("mass_kg", "length_mm", "age"):
        value = getattr(sp, key)
        if value is not None:
            rec[key] = value
    if sp.sex:
        rec["sex"] = sp.sex
    if factors is not None:
        rec["scale_factor"], rec["x_factor"], rec["y_factor"] = factors
    return rec


def build_corridor(  # noqa: C901, PLR0913 - one keyword per option of `corridors build`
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
    ram_speed_m_s: float = 1.5,
    failure_moment_Nm: float | None = None,
    risk50_moment_Nm: float | None = None,
    bottoming_out_mm: float | None = None,
    notes: str = "",
    segment: str | None = None,
    location: str | None = None,
    ram_position: float | None = None,
    provenance: str = "built",
    trust_units: bool = False,
) -> Built:
    """Build one configuration's corridor from the specimen curves in ``specimen_dir``.

    ``reference`` states the subject scaled to (mass or length, or none). Defaults, each
    recorded in the notes: ``failure_moment_Nm`` the mean of the scaled specimens' peak
    moments (a force corridor must give it), ``risk50_moment_Nm`` the failure moment,
    ``bottoming_out_mm`` :func:`estimate_bottoming_out_mm` of the average. ``out_dir``
    must be neither the shipped ``corridors/`` folder nor the specimen folder. A shipped
    configuration name fixes ``segment``, ``location`` and ``ram_position``; any other
    (a study's own test) must state them. ``provenance`` is ``built`` for measured
    specimen curves, ``synthetic`` for generated ones (examples, tests). ``trust_units``
    (``--trust-units``) turns the unit plausibility refusals into notes
    (:data:`~pedopt.corridors.format.TRUST_UNITS_NOTE`) and marks the sidecar.
    """
    if provenance not in ("built", "synthetic"):
        raise UserError(f"provenance {provenance!r}; expected 'built' or 'synthetic'")
    method = method or Method()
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
    out_dir = refuse_shipped_dir(out_dir)
    if Path(out_dir).resolve() == Path(specimen_dir).resolve():
        raise UserError(
            f"--out-dir {out_dir} is the specimen folder; expected another folder (its "
            "specimen CSVs are not corridor files)"
        )
    if quantity != "moment" and failure_moment_Nm is None:
        raise UserError(
            f"a {quantity} corridor needs the failure moment (--failure-moment, a segment "
            f"moment in Nm): the peak of a {quantity} curve is not a moment"
        )
    untrusted: list[str] | None = [] if trust_units else None
    specimens, ignored = read_specimens(
        specimen_dir,
        quantity=quantity,
        abscissa=abscissa,
        metadata=metadata,
        x_scale=x_scale,
        y_scale=y_scale,
        decimal=decimal,
        separator=separator,
        columns=columns,
        ram_speed_m_s=ram_speed_m_s,
        trust_units=untrusted,
    )
    used = [s for s in specimens if not s.excluded]
    if len(used) < 2:
        raise UserError(
            f"{len(used)} included specimen(s) in {specimen_dir}; expected at least 2 for a "
            "corridor (check the exclude column)"
        )
    scaled: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    factors: dict[str, tuple[float, float, float]] = {}
    for sp in used:
        x, y, lam, fx, fy = scale(sp, reference, quantity, abscissa)
        scaled[sp.id], factors[sp.id] = (x, y), (lam, fx, fy)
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
        raise UserError(f"{specimen_dir}: cannot build a {method.name} corridor: {exc}") from None
    grid = _points(method.name, result)
    keep = grid["x"] >= 0
    dropped = int(np.sum(~keep))
    grid = {k: v[keep] for k, v in grid.items()}
    unit, x_unit = QUANTITIES[quantity], ABSCISSAE[abscissa]
    extra: list[str] = []
    if dropped:
        extra.append(f"{dropped} average point(s) at negative {abscissa} left out of the CSV.")
    if method.name == "pointwise":
        if result.truncated:
            ids = [used[i].id for i in result.truncated]
            extra.append(
                f"curves cut at their largest {abscissa} (x runs back after it): {', '.join(ids)}."
            )
        extra.append(
            f"Curves contributing per point: {int(result.count.max())} down to "
            f"{int(result.count.min())} (build/{configuration}/corridor_points.csv)."
        )
    elif method.registration:
        reg = result.registration
        extra.append(
            f"Registration raised the mean pairwise correlation from "
            f"{reg['mean_correlation_before']:.4f} to {reg['mean_correlation_after']:.4f}."
        )
    if failure_moment_Nm is None:
        peaks = np.array([np.max(y) for _, y in curves])
        failure_moment_Nm = float(peaks.mean())
        extra.append(
            f"failure_moment_Nm defaulted to the mean of the scaled specimens' peak moments "
            f"(SD {_fmt(float(peaks.std(ddof=1)))} Nm)."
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
        + (f" ({len(excluded)} excluded: {', '.join(excluded)})" if excluded else "")
        + f", scaled by {reference.basis} to the reference subject"
        + (f" ({reference.description})" if reference.description else "")
        + f": scale factors lambda {lam.min():.4g}-{lam.max():.4g}; x in {x_unit}, y in {unit}"
        + (f" after x x {x_scale:g}, y x {y_scale:g}" if (x_scale, y_scale) != (1, 1) else "")
        + "."
    )
    if ignored:
        extra.append(f"Ignored metadata columns: {', '.join(ignored)}.")
    if untrusted == []:  # --trust-units: the corridor too, a shared extent can be shorter
        problem = plausibility_problem(
            f"{configuration} corridor",
            grid["x"],
            grid["mean"],
            quantity,
            abscissa,
            ram_speed_m_s=ram_speed_m_s,
        )
        untrusted += [problem] if problem else []
    extra += [f"{TRUST_UNITS_NOTE}: {problem}." for problem in untrusted or []]
    build_table = {
        "method": method.name,
        "tool": "pedopt corridors build",
        "specimen_dir": str(specimen_dir),
        "parameters": method.parameters(),
        "reference": reference.as_dict(),
        "data": f"{BUILD_SUBDIR}/{configuration}/",
        "specimens": [_specimen_record(s, factors[s.id]) for s in used],
    }
    if excluded:
        build_table["excluded"] = [_specimen_record(s, None) for s in specimens if s.excluded]
    all_notes = " ".join(s for s in [notes.strip(), summary, *extra] if s)
    try:
        corridor = Corridor(
            name=configuration,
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
            f"the {method.name} corridor built from {specimen_dir} is invalid: {exc}"
        ) from None
    data_dir = Path(out_dir) / BUILD_SUBDIR / configuration
    files = _write_data(data_dir, method, result, grid, scaled, quantity, abscissa)
    written = write_corridor(corridor, out_dir)
    return Built(written, specimens, scaled, factors, result, data_dir, files, extra)
