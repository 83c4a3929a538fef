"""Specimen curves and their metadata, read from a folder, and scaled to a reference subject.

A specimen folder holds one curve file per specimen (``<id>.csv``, ``.txt`` or ``.tsv``; any
dialect :mod:`pedopt.corridors.readers` reads; rows in test order, which is kept) and a
metadata table (default ``metadata.csv`` in the folder) with a header and one row per
specimen:

``specimen``
    the curve file's stem (required; also read from ``specimen_id`` or ``id``);
``mass_kg`` / ``length_mm``
    body mass, or a measured length (e.g. segment length), for scaling: required for
    every included specimen by the scaling basis in use (aliases in :data:`ALIASES`;
    the unit-less ``mass`` and ``length`` are read as kg and mm only inside a plausible
    range, and the reading is stated);
``sex``, ``age``
    optional, recorded in the corridor's sidecar;
``exclude``
    optional flag (``yes``/``true``/``1``/``x`` excludes; ``no``/``false``/``0``/empty
    keeps); excluded specimens are listed in the sidecar but not used.

Other columns are ignored (and named in the notes), but kept as text per specimen
(:attr:`Specimen.metadata`) for ``--group-by``. A file named ``metadata.csv`` in the
folder is never read as a curve, even when ``--metadata`` names another table. Scaling is
equal-stress equal-velocity (:func:`pedopt.corridors.units.eesv_factors`) to a reference
subject stated as a mass or a length (:class:`Reference`).
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pedopt.corridors.format import CorridorError
from pedopt.corridors.readers import Dialect, read_xy
from pedopt.corridors.units import (
    DEFAULT_RAM_SPEED_M_S,
    check_plausible,
    eesv_factors,
    length_ratio,
)
from pedopt.errors import UserError

METADATA_NAME = "metadata.csv"
CURVE_SUFFIXES: tuple[str, ...] = (".csv", ".txt", ".tsv")
METADATA_COLUMNS: tuple[str, ...] = ("specimen", "mass_kg", "length_mm", "sex", "age", "exclude")
ALIASES: dict[str, str] = {
    "specimen_id": "specimen",
    "id": "specimen",
    "body_mass_kg": "mass_kg",
    "weight_kg": "mass_kg",
    "mass": "mass_kg",
    "segment_length_mm": "length_mm",
    "bone_length_mm": "length_mm",
    "length": "length_mm",
    "age_yr": "age",
    "age_years": "age",
    "gender": "sex",
    "excluded": "exclude",
}
"""Other header names read as a metadata column (case-insensitive). Each use is stated."""
UNITLESS_RANGE: dict[str, tuple[float, float]] = {"mass": (1.0, 500.0), "length": (10.0, 2000.0)}
"""Values a unit-less ``mass`` (kg) or ``length`` (mm) column may hold; outside, the unit is
more likely g, m or cm, and the column is refused (assumption: whole bodies of 1-500 kg,
long bones and segments of 10-2000 mm)."""
_TRUE = {"1", "yes", "y", "true", "x", "excluded", "exclude"}
_FALSE = {"", "0", "no", "n", "false"}
BASES: tuple[str, ...] = ("mass", "length", "none")


@dataclass(frozen=True)
class Specimen:
    """One specimen: its curve in the corridor's units (user scale factors applied)."""

    id: str
    path: Path
    x: np.ndarray
    y: np.ndarray
    mass_kg: float | None
    length_mm: float | None
    sex: str
    age: float | None
    excluded: bool
    dialect: Dialect
    t: np.ndarray | None = None  # time (ms) of each sample, with --time-column
    metadata: dict[str, str] = field(default_factory=dict)  # every metadata cell as text


@dataclass(frozen=True)
class Reference:
    """The subject specimens are scaled to: a mass (kg) or a length (mm), or no scaling."""

    basis: str
    value: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if self.basis not in BASES:
            raise UserError(f"scaling basis '{self.basis}'; expected one of {', '.join(BASES)}")
        if self.basis != "none" and not (
            self.value is not None and math.isfinite(self.value) and self.value > 0
        ):
            raise UserError(
                f"reference {self.basis} {self.value!r}; expected a positive number "
                f"({'kg' if self.basis == 'mass' else 'mm'})"
            )

    def as_dict(self) -> dict[str, object]:
        """The sidecar's ``[build.reference]`` table."""
        out: dict[str, object] = {"basis": self.basis}
        if self.basis == "mass":
            out["mass_kg"] = self.value
        elif self.basis == "length":
            out["length_mm"] = self.value
        if self.description:
            out["description"] = self.description
        return out

    def ratio(self, specimen: Specimen) -> float:
        """lambda of ``specimen`` (1 without scaling)."""
        if self.basis == "none":
            return 1.0
        have = specimen.mass_kg if self.basis == "mass" else specimen.length_mm
        column = "mass_kg" if self.basis == "mass" else "length_mm"
        if have is None:
            raise UserError(
                f"specimen {specimen.id} ({specimen.path.name}) has no {column} in the "
                f"metadata; expected one for every included specimen when scaling by "
                f"{self.basis}"
            )
        assert self.value is not None
        return length_ratio(specimen=have, reference=self.value, basis=self.basis)


def _metadata_dialect(header_line: str) -> str:
    for sep in (";", "\t", ","):
        if sep in header_line:
            return sep
    return " "


def _number(path: Path, lineno: int, column: str, text: str, decimal: str) -> float | None:
    text = text.strip()
    if not text:
        return None
    try:
        v = float(text.replace(",", ".") if decimal == "," else text)
    except ValueError:
        raise CorridorError(
            path, f"'{text}' is not a number", row=f"line {lineno}", column=column
        ) from None
    if not (math.isfinite(v) and v > 0):
        raise CorridorError(
            path,
            f"{column} {text}; expected a positive number",
            row=f"line {lineno}",
            column=column,
        )
    return v


def _canonical_header(path: Path, header: list[str]) -> tuple[list[str], list[str]]:
    """Header with aliases replaced by their metadata column, and a note per alias used.

    An alias beside its column itself (``id`` beside ``specimen``) stays an other column.
    """
    out, notes = [], []
    for h in header:
        name = h if h in METADATA_COLUMNS or ALIASES.get(h, h) in header else ALIASES.get(h, h)
        if name != h:
            if name in out:
                first = header[out.index(name)]
                raise CorridorError(
                    path,
                    f"columns '{first}' and '{h}' both give {name}; expected one",
                    row="header",
                )
            unit = " (kg assumed: the header names no unit)" if h == "mass" else ""
            unit = " (mm assumed: the header names no unit)" if h == "length" else unit
            notes.append(f"metadata column '{h}' read as {name}{unit}")
        out.append(name)
    return out, notes


def _check_unitless(path: Path, header: list[str], rows: dict[str, dict[str, object]]) -> None:
    for alias, (lo, hi) in UNITLESS_RANGE.items():
        if alias not in header:
            continue
        column = ALIASES[alias]
        unit = column.split("_")[-1]
        bad = [(sid, r[column]) for sid, r in rows.items() if r[column] is not None]
        bad = [(sid, v) for sid, v in bad if not lo <= float(v) <= hi]  # type: ignore[arg-type]
        if bad:
            sid, v = bad[0]
            raise CorridorError(
                path,
                f"column '{alias}' has no unit and specimen {sid} holds {v:g}, outside "
                f"{lo:g}-{hi:g} {unit}; expected a column '{column}' in {unit}",
                column=alias,
            )


def read_metadata(
    path: str | os.PathLike[str],
) -> tuple[dict[str, dict[str, object]], list[str], list[str]]:
    """Rows of the metadata table keyed by specimen id, the ignored column names, and a
    note per alias read (:data:`ALIASES`)."""
    path = Path(path)
    if not path.is_file():
        raise CorridorError(
            path,
            "specimen metadata table not found; expected a CSV with columns "
            + ", ".join(METADATA_COLUMNS)
            + " (--metadata FILE)",
        )
    text = path.read_bytes().decode("utf-8-sig", errors="replace")
    lines = [(n, s) for n, s in enumerate(text.splitlines(), start=1) if s.strip()]
    if not lines:
        raise CorridorError(path, "empty metadata table; expected a header and one row a specimen")
    sep = _metadata_dialect(lines[0][1])
    rows = (
        [s.split() for _, s in lines]
        if sep == " "
        else list(csv.reader([s for _, s in lines], delimiter=sep))
    )
    written = [h.strip().lower() for h in rows[0]]
    header, renamed = _canonical_header(path, written)
    if "specimen" not in header:
        raise CorridorError(
            path,
            f"no 'specimen' column (header {', '.join(written)}); expected columns "
            + ", ".join(METADATA_COLUMNS)
            + f" (also read: {', '.join(ALIASES)})",
            row="header",
        )
    ignored = [h for h in header if h not in METADATA_COLUMNS]
    decimal = "," if sep != "," and any("," in c for r in rows[1:] for c in r) else "."
    out: dict[str, dict[str, object]] = {}
    for (lineno, _), cells in zip(lines[1:], rows[1:], strict=True):
        if len(cells) != len(header):
            raise CorridorError(
                path,
                f"{len(cells)} values; expected {len(header)} ({', '.join(header)})",
                row=f"line {lineno}",
            )
        row = {h: c.strip() for h, c in zip(header, cells, strict=True)}
        sid = str(row["specimen"])
        if not sid:
            raise CorridorError(path, "empty specimen id", row=f"line {lineno}", column="specimen")
        if sid in out:
            raise CorridorError(
                path, f"specimen '{sid}' listed twice", row=f"line {lineno}", column="specimen"
            )
        flag = str(row.get("exclude", "")).lower()
        if flag not in _TRUE | _FALSE:
            raise CorridorError(
                path,
                f"exclude '{flag}'; expected yes/no (also true/false, 1/0, x or empty)",
                row=f"line {lineno}",
                column="exclude",
            )
        out[sid] = {
            "mass_kg": _number(path, lineno, "mass_kg", str(row.get("mass_kg", "")), decimal),
            "length_mm": _number(path, lineno, "length_mm", str(row.get("length_mm", "")), decimal),
            "age": _number(path, lineno, "age", str(row.get("age", "")), decimal),
            "sex": str(row.get("sex", "")),
            "excluded": flag in _TRUE,
            "cells": {**row, **{h: c.strip() for h, c in zip(written, cells, strict=True)}},
        }
    if not out:
        raise CorridorError(path, "no specimen rows; expected one row per specimen curve")
    _check_unitless(path, written, out)
    return out, ignored, renamed


def read_specimens(  # noqa: C901, PLR0913 - one check a line, in reading order
    directory: str | os.PathLike[str],
    *,
    quantity: str,
    abscissa: str,
    metadata: str | os.PathLike[str] | None = None,
    x_scale: float = 1.0,
    y_scale: float = 1.0,
    decimal: str | None = None,
    separator: str | None = None,
    columns: tuple[str, str] | None = None,
    time_column: str | None = None,
    time_scale: float = 1.0,
    ram_speed_m_s: float = DEFAULT_RAM_SPEED_M_S,
    trust_units: list[str] | None = None,
) -> tuple[list[Specimen], list[str], list[str]]:
    """Every specimen of ``directory`` with its metadata, the ignored metadata columns and
    a note per metadata alias read.

    Each curve file must have a metadata row and each row a curve file; curves of included
    specimens are checked for plausible units (after ``x_scale``/``y_scale``; a time curve
    by the travel it implies at ``ram_speed_m_s``). With ``trust_units`` (a list) nothing
    is refused: each refusal's message is appended to it instead (``--trust-units``). With
    ``time_column`` (a header name, needs ``columns``) each specimen also carries the
    time of every sample in ms (after ``time_scale``); the abscissa must then be the
    deflection.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise CorridorError(directory, "specimen folder not found")
    if time_column is not None and (columns is None or abscissa != "deflection"):
        raise UserError(
            f"--time-column {time_column} needs --columns DISPLACEMENT,Y and --abscissa "
            "deflection (with --abscissa time the x column is the time)"
        )
    meta_path = Path(metadata) if metadata is not None else directory / METADATA_NAME
    table, ignored, renamed = read_metadata(meta_path)
    # the folder's own metadata.csv is a table, never a curve, whichever table is read
    skip = {meta_path.resolve(), (directory / METADATA_NAME).resolve()}
    files = sorted(
        p
        for p in directory.iterdir()
        if p.suffix.lower() in CURVE_SUFFIXES and p.resolve() not in skip
    )
    by_id: dict[str, Path] = {}
    for p in files:
        if p.stem in by_id:
            raise CorridorError(
                p, f"second curve file for specimen '{p.stem}' ({by_id[p.stem].name})"
            )
        if p.stem not in table:
            raise CorridorError(
                p, f"specimen '{p.stem}' has no row in {meta_path.name}; expected one per curve"
            )
        by_id[p.stem] = p
    for sid in table:
        if sid not in by_id:
            raise CorridorError(
                meta_path,
                f"specimen '{sid}' has no curve file; expected {sid}.csv in {directory}",
            )
    out = []
    for sid, path in by_id.items():
        row = table[sid]
        label = f"specimen {sid} curve"
        x, y, dialect = read_xy(
            path,
            label=label,
            decimal=decimal,
            separator=separator,
            columns=columns,
            min_points=3,
        )
        t = None
        if time_column is not None:
            assert columns is not None
            t, _, _ = read_xy(
                path,
                label=label,
                decimal=decimal,
                separator=separator,
                columns=(time_column, columns[0]),
                min_points=3,
            )
            t = t * time_scale
            if np.any(np.diff(t) <= 0):
                i = int(np.argmax(np.diff(t) <= 0))
                raise CorridorError(
                    path,
                    f"time {t[i + 1]:g} ms after {t[i]:g} ms; expected increasing times "
                    "in test order",
                    column=time_column,
                )
        x, y = x * x_scale, y * y_scale
        if not row["excluded"]:
            problem = check_plausible(
                path,
                x,
                y,
                quantity,
                abscissa,
                ram_speed_m_s=ram_speed_m_s,
                x_scale=x_scale,
                y_scale=y_scale,
                trust=trust_units is not None,
            )
            if problem and trust_units is not None:
                trust_units.append(problem)
        out.append(
            Specimen(
                sid,
                path,
                x,
                y,
                row["mass_kg"],  # type: ignore[arg-type]
                row["length_mm"],  # type: ignore[arg-type]
                str(row["sex"]),
                row["age"],  # type: ignore[arg-type]
                bool(row["excluded"]),
                dialect,
                t,
                dict(row["cells"]),  # type: ignore[call-overload]
            )
        )
    return out, ignored, renamed


def scale(
    specimen: Specimen, reference: Reference, quantity: str, abscissa: str
) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """(x, y, lambda, x factor, y factor) of a specimen scaled to ``reference``."""
    lam = reference.ratio(specimen)
    fx, fy = eesv_factors(lam, quantity, abscissa)
    return specimen.x * fx, specimen.y * fy, lam, fx, fy
