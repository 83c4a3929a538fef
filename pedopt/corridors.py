"""Moment-deflection corridors of dynamic three-point bending: format, loading, import, plots.

A corridor is one loading configuration (segment + ram location) of the leg or thigh
three-point-bending experiments the seed paper calibrates against (Ivarsson et al. 2004,
2005). On disk it is a pair of files with the configuration's name as stem:

``<name>.csv``
    columns ``deflection_mm, mean_Nm, lower_Nm, upper_Nm``; deflection >= 0 and strictly
    increasing (the shipped and reconstructed corridors start at 0, where all moments are 0;
    an imported corridor starts at the first deflection common to its three digitised
    curves); ``lower_Nm <= mean_Nm <= upper_Nm`` on every row; at least 3 rows.
``<name>.toml``
    the sidecar: ``configuration``, ``segment``, ``location``, ``ram_speed_m_s``,
    ``ram_position`` (fraction of the support span from the proximal support),
    ``failure_moment_Nm``, ``risk50_moment_Nm``, ``bottoming_out_mm``, ``citation``,
    ``provenance`` (``digitized`` | ``reconstructed`` | ``synthetic``); optional ``notes``
    and a ``[sources]`` table (key -> where the number came from).

Every rule broken raises :class:`CorridorError`, whose message names the file, the row
(1-based data row, or ``header``) or sidecar key, the column, and the rule.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import re
import sys
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w

from pedopt.io import atomic_savefig, atomic_write_csv, atomic_write_text

# --------------------------------------------------------------------------- constants

KNOWN_CONFIGURATIONS: dict[str, tuple[str, str]] = {
    "leg_proximal_third": ("leg", "proximal_third"),
    "leg_mid_span": ("leg", "mid_span"),
    "leg_distal_third": ("leg", "distal_third"),
    "thigh_distal_third": ("thigh", "distal_third"),
    "thigh_mid_span": ("thigh", "mid_span"),
}
"""Configuration name -> (segment, location): the five corridors of Ivarsson et al."""

RAM_POSITION: dict[str, float] = {"proximal_third": 1 / 3, "mid_span": 1 / 2, "distal_third": 2 / 3}
"""Ram location as a fraction of the support span, measured from the proximal support."""

SEGMENTS: tuple[str, ...] = ("leg", "thigh")
COLUMNS: tuple[str, ...] = ("deflection_mm", "mean_Nm", "lower_Nm", "upper_Nm")
PROVENANCES: tuple[str, ...] = ("digitized", "reconstructed", "synthetic")
MIN_ROWS = 3
RAM_POSITION_TOLERANCE = 1e-3
ENV_CORRIDORS = "PEDOPT_CORRIDORS"

REQUIRED_KEYS: tuple[str, ...] = (
    "configuration",
    "segment",
    "location",
    "ram_speed_m_s",
    "ram_position",
    "failure_moment_Nm",
    "risk50_moment_Nm",
    "bottoming_out_mm",
    "citation",
    "provenance",
)
OPTIONAL_KEYS: tuple[str, ...] = ("notes", "sources")
_NUMERIC_KEYS: tuple[str, ...] = (
    "ram_speed_m_s",
    "ram_position",
    "failure_moment_Nm",
    "risk50_moment_Nm",
    "bottoming_out_mm",
)
_STRING_KEYS: tuple[str, ...] = ("configuration", "segment", "location", "citation", "provenance")

RECONSTRUCTED_PLOT_LABEL = "RECONSTRUCTED \u2014 not the published Ivarsson et al. corridors"
_PROVENANCE_LABELS: dict[str, str] = {
    "reconstructed": "RECONSTRUCTED - not the published Ivarsson corridors",
    "synthetic": "SYNTHETIC - generated data, not experimental corridors",
    "digitized": "digitized from published corridor figures",
}
_PLOT_LABELS: dict[str, str] = {
    "reconstructed": RECONSTRUCTED_PLOT_LABEL,
    "synthetic": "SYNTHETIC \u2014 generated data, not experimental corridors",
    "digitized": "digitized from published corridor figures",
}
_CSV_FLOAT_FORMAT = "%.10g"


# --------------------------------------------------------------------------- errors


class CorridorError(ValueError):
    """A corridor file breaks a format rule.

    The message reads ``<file>, row <n>, column <c>: <rule>`` (or ``header`` instead of a
    row, or ``key <k>`` for a sidecar); the parts are also kept as attributes.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        rule: str,
        *,
        row: int | str | None = None,
        column: str | None = None,
        key: str | None = None,
    ) -> None:
        self.path = str(path)
        self.rule = rule
        self.row = row
        self.column = column
        self.key = key
        where = [self.path]
        if row is not None:
            where.append(row if isinstance(row, str) else f"row {row}")
        if column is not None:
            where.append(f"column {column}")
        if key is not None:
            where.append(f"key {key}")
        super().__init__(f"{', '.join(where)}: {rule}")


# --------------------------------------------------------------------------- the corridor


def _fmt(value: float) -> str:
    """Short, exact-enough number for messages."""
    return f"{value:.6g}"


def _as_readonly(values: Any) -> np.ndarray:
    arr = np.array(values, dtype=float, copy=True).reshape(-1)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Corridor:
    """One validated moment-deflection corridor plus its sidecar metadata.

    Arrays are read-only float arrays in mm and Nm. Construction validates everything
    (:class:`CorridorError` on failure), so any ``Corridor`` in hand obeys the format rules.
    ``name`` is the configuration name (a key of :data:`KNOWN_CONFIGURATIONS`).
    """

    name: str
    segment: str
    location: str
    deflection_mm: np.ndarray
    mean_Nm: np.ndarray
    lower_Nm: np.ndarray
    upper_Nm: np.ndarray
    ram_speed_m_s: float
    ram_position: float
    failure_moment_Nm: float
    risk50_moment_Nm: float
    bottoming_out_mm: float
    citation: str
    provenance: str
    notes: str = ""
    source_path: Path | None = None
    sources: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("deflection_mm", "mean_Nm", "lower_Nm", "upper_Nm"):
            object.__setattr__(self, name, _as_readonly(getattr(self, name)))
        if self.source_path is not None:
            object.__setattr__(self, "source_path", Path(self.source_path))
        object.__setattr__(self, "sources", dict(self.sources))
        meta = _check_sidecar(self._sidecar_display(), self.sidecar_dict())
        for key in _NUMERIC_KEYS:
            object.__setattr__(self, key, float(meta[key]))
        _check_arrays(
            self._csv_display(),
            {c: getattr(self, c) for c in COLUMNS},
            first_row=1,
        )
        _check_cross(self._sidecar_display(), meta, self.deflection_mm)

    # -- display names used in error messages
    def _csv_display(self) -> str:
        return str(self.source_path) if self.source_path else f"<corridor {self.name}>.csv"

    def _sidecar_display(self) -> str:
        if self.source_path:
            return str(self.source_path.with_suffix(".toml"))
        return f"<corridor {self.name}>.toml"

    # -- derived quantities
    @property
    def deflection_m(self) -> np.ndarray:
        """Deflection in metres."""
        return self.deflection_mm / 1000.0

    @property
    def max_deflection_mm(self) -> float:
        """Last corridor deflection (mm)."""
        return float(self.deflection_mm[-1])

    @property
    def max_deflection_m(self) -> float:
        """Last corridor deflection (m)."""
        return self.max_deflection_mm / 1000.0

    @property
    def bottoming_out_m(self) -> float:
        """Bottoming-out deflection (m): where the simulator fixes the skin's second point."""
        return self.bottoming_out_mm / 1000.0

    @property
    def peak_mean_Nm(self) -> float:
        """Largest moment of the corridor average (Nm)."""
        return float(np.max(self.mean_Nm))

    @property
    def n_rows(self) -> int:
        """Number of corridor points."""
        return int(self.deflection_mm.size)

    def mean_at(self, deflection_mm: Any) -> np.ndarray:
        """Corridor average linearly interpolated at ``deflection_mm`` (no extrapolation)."""
        return np.interp(np.asarray(deflection_mm, dtype=float), self.deflection_mm, self.mean_Nm)

    def is_reconstructed(self) -> bool:
        """True when this corridor is a reconstruction, not digitised published data."""
        return self.provenance == "reconstructed"

    def is_synthetic(self) -> bool:
        """True when this corridor was generated (e.g. from a simulated known design)."""
        return self.provenance == "synthetic"

    @property
    def provenance_label(self) -> str:
        """Human-readable provenance, e.g. 'RECONSTRUCTED - not the published Ivarsson ...'."""
        return _PROVENANCE_LABELS[self.provenance]

    @property
    def plot_label(self) -> str:
        """Provenance label for figures (uses an em dash)."""
        return _PLOT_LABELS[self.provenance]

    # -- serialisation
    def sidecar_dict(self) -> dict[str, Any]:
        """The sidecar content as a plain dict (TOML-ready)."""
        out: dict[str, Any] = {
            "configuration": self.name,
            "segment": self.segment,
            "location": self.location,
            "ram_speed_m_s": self.ram_speed_m_s,
            "ram_position": self.ram_position,
            "failure_moment_Nm": self.failure_moment_Nm,
            "risk50_moment_Nm": self.risk50_moment_Nm,
            "bottoming_out_mm": self.bottoming_out_mm,
            "citation": self.citation,
            "provenance": self.provenance,
            "notes": self.notes,
        }
        if self.sources:
            out["sources"] = dict(self.sources)
        return out

    def to_frame(self) -> pd.DataFrame:
        """The corridor points as a DataFrame with the CSV columns."""
        return pd.DataFrame({c: np.asarray(getattr(self, c)) for c in COLUMNS})


# --------------------------------------------------------------------------- validation


def _check_arrays(display: str, arrays: Mapping[str, np.ndarray], *, first_row: int = 1) -> None:
    """Row rules: enough rows, finite, deflection >= 0 and strictly increasing, band order."""
    d = np.asarray(arrays["deflection_mm"], dtype=float)
    m = np.asarray(arrays["mean_Nm"], dtype=float)
    lo = np.asarray(arrays["lower_Nm"], dtype=float)
    up = np.asarray(arrays["upper_Nm"], dtype=float)
    n = d.size
    for name, arr in (("mean_Nm", m), ("lower_Nm", lo), ("upper_Nm", up)):
        if arr.size != n:
            raise CorridorError(
                display,
                f"{arr.size} values but {n} deflections; expected one value per deflection",
                column=name,
            )
    if n < MIN_ROWS:
        raise CorridorError(
            display,
            f"only {n} data row(s); expected at least {MIN_ROWS}",
            row=max(n, 1) + first_row - 1 if n else "header",
            column="deflection_mm",
        )
    for i in range(n):
        row = i + first_row
        for name, arr in (("deflection_mm", d), ("mean_Nm", m), ("lower_Nm", lo), ("upper_Nm", up)):
            if not math.isfinite(arr[i]):
                raise CorridorError(
                    display,
                    f"{name} is {arr[i]}; expected a finite number",
                    row=row,
                    column=name,
                )
        if d[i] < 0:
            raise CorridorError(
                display,
                f"negative deflection ({_fmt(d[i])}); expected deflection_mm >= 0",
                row=row,
                column="deflection_mm",
            )
        if i > 0 and not d[i] > d[i - 1]:
            raise CorridorError(
                display,
                f"deflection_mm ({_fmt(d[i])}) <= previous row's ({_fmt(d[i - 1])}); "
                "expected strictly increasing deflection",
                row=row,
                column="deflection_mm",
            )
        if lo[i] > m[i]:
            raise CorridorError(
                display,
                f"lower_Nm ({_fmt(lo[i])}) > mean_Nm ({_fmt(m[i])}); "
                "expected lower_Nm <= mean_Nm <= upper_Nm",
                row=row,
                column="lower_Nm",
            )
        if m[i] > up[i]:
            raise CorridorError(
                display,
                f"mean_Nm ({_fmt(m[i])}) > upper_Nm ({_fmt(up[i])}); "
                "expected lower_Nm <= mean_Nm <= upper_Nm",
                row=row,
                column="upper_Nm",
            )


def _check_sidecar(display: str, data: Mapping[str, Any]) -> dict[str, Any]:
    """Sidecar rules: keys present and typed, known configuration, consistent geometry."""
    for key in REQUIRED_KEYS:
        if key not in data:
            raise CorridorError(
                display,
                f"missing required key '{key}'; expected keys {', '.join(REQUIRED_KEYS)}",
                key=key,
            )
    for key in data:
        if key not in REQUIRED_KEYS and key not in OPTIONAL_KEYS:
            raise CorridorError(
                display,
                f"unknown key '{key}'; expected only {', '.join(REQUIRED_KEYS + OPTIONAL_KEYS)}",
                key=key,
            )
    for key in _STRING_KEYS:
        if not isinstance(data[key], str) or not data[key].strip():
            raise CorridorError(display, f"{data[key]!r} is not a non-empty string", key=key)
    if "notes" in data and not isinstance(data["notes"], str):
        raise CorridorError(display, f"{data['notes']!r} is not a string", key="notes")
    if "sources" in data:
        src = data["sources"]
        if not isinstance(src, Mapping) or not all(isinstance(v, str) for v in src.values()):
            raise CorridorError(display, "expected a table of strings", key="sources")
    for key in _NUMERIC_KEYS:
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
            raise CorridorError(display, f"{v!r} is not a number", key=key)
        if not math.isfinite(float(v)):
            raise CorridorError(display, f"{v} is not finite; expected a finite number", key=key)
    name = data["configuration"]
    if name not in KNOWN_CONFIGURATIONS:
        raise CorridorError(
            display,
            f"unknown configuration '{name}'; expected one of {', '.join(KNOWN_CONFIGURATIONS)}",
            key="configuration",
        )
    prov = data["provenance"]
    if prov not in PROVENANCES:
        raise CorridorError(
            display,
            f"bad provenance '{prov}'; expected one of {', '.join(PROVENANCES)}",
            key="provenance",
        )
    segment, location = KNOWN_CONFIGURATIONS[name]
    if data["segment"] != segment:
        raise CorridorError(
            display,
            f"segment '{data['segment']}' does not match configuration '{name}'; "
            f"expected segment '{segment}'",
            key="segment",
        )
    if data["location"] != location:
        raise CorridorError(
            display,
            f"location '{data['location']}' does not match configuration '{name}'; "
            f"expected location '{location}'",
            key="location",
        )
    expected_pos = RAM_POSITION[location]
    if abs(float(data["ram_position"]) - expected_pos) > RAM_POSITION_TOLERANCE:
        raise CorridorError(
            display,
            f"ram_position {_fmt(float(data['ram_position']))} does not match location "
            f"'{location}'; expected {_fmt(expected_pos)} (fraction of span from the proximal "
            "support)",
            key="ram_position",
        )
    for key in ("ram_speed_m_s", "failure_moment_Nm", "risk50_moment_Nm"):
        if not float(data[key]) > 0:
            raise CorridorError(
                display, f"{key} is {_fmt(float(data[key]))}; expected > 0", key=key
            )
    if float(data["bottoming_out_mm"]) < 0:
        raise CorridorError(
            display,
            f"bottoming_out_mm is {_fmt(float(data['bottoming_out_mm']))}; expected >= 0",
            key="bottoming_out_mm",
        )
    return dict(data)


def _check_cross(display: str, meta: Mapping[str, Any], deflection_mm: np.ndarray) -> None:
    """Rules linking sidecar and points: bottoming out lies inside the corridor."""
    b = float(meta["bottoming_out_mm"])
    lo, hi = float(deflection_mm[0]), float(deflection_mm[-1])
    if not lo <= b <= hi:
        raise CorridorError(
            display,
            f"bottoming_out_mm ({_fmt(b)}) outside the corridor's deflection range "
            f"[{_fmt(lo)}, {_fmt(hi)}] mm",
            key="bottoming_out_mm",
        )


def _parse_csv_text(text: str, display: str) -> dict[str, np.ndarray]:
    """Read corridor CSV text; header and value rules. Row numbers are 1-based data rows."""
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise CorridorError(
            display, f"empty header; expected columns {', '.join(COLUMNS)}", row="header"
        )
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    seen: set[str] = set()
    for h in header:
        if h in seen:
            raise CorridorError(display, f"duplicate column '{h}'", row="header", column=h)
        seen.add(h)
    for c in COLUMNS:
        if c not in header:
            raise CorridorError(
                display,
                f"missing column '{c}'; expected columns {', '.join(COLUMNS)}",
                row="header",
                column=c,
            )
    for h in header:
        if h not in COLUMNS:
            raise CorridorError(
                display,
                f"unexpected column '{h}'; expected exactly {', '.join(COLUMNS)}",
                row="header",
                column=h,
            )
    index = {c: header.index(c) for c in COLUMNS}
    values: dict[str, list[float]] = {c: [] for c in COLUMNS}
    rows = list(csv.reader(lines[1:]))
    # trailing blank lines are tolerated; a blank line inside the data is not
    while rows and not any(cell.strip() for cell in rows[-1]):
        rows.pop()
    for i, cells in enumerate(rows, start=1):
        if len(cells) != len(header):
            raise CorridorError(
                display,
                f"{len(cells)} value(s); expected {len(header)} ({', '.join(header)})",
                row=i,
                column=header[min(len(cells), len(header) - 1)],
            )
        for c in COLUMNS:
            raw = cells[index[c]].strip()
            try:
                v = float(raw)
            except ValueError:
                raise CorridorError(
                    display, f"'{raw}' is not a number; expected a finite number", row=i, column=c
                ) from None
            if not math.isfinite(v):
                raise CorridorError(
                    display, f"'{raw}' is not finite; expected a finite number", row=i, column=c
                )
            values[c].append(v)
    arrays = {c: np.array(v, dtype=float) for c, v in values.items()}
    _check_arrays(display, arrays)
    return arrays


def _read_sidecar(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise CorridorError(
            path,
            f"missing sidecar; expected {path.name} next to {path.with_suffix('.csv').name}",
        )
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise CorridorError(path, f"not valid TOML ({exc})") from None


# --------------------------------------------------------------------------- loading


def default_corridor_dir() -> Path:
    """The corridor folder: ``$PEDOPT_CORRIDORS`` if set, else the repository's ``corridors/``."""
    env = os.environ.get(ENV_CORRIDORS, "").strip()
    if env:
        return Path(env)
    return Path(__file__).resolve().parent.parent / "corridors"


def load_corridor(csv_path: str | os.PathLike[str]) -> Corridor:
    """Load and validate ``<name>.csv`` and its ``<name>.toml`` sidecar.

    Raises :class:`CorridorError` naming file, row/key, column and rule. The file stem must
    be the sidecar's configuration name.
    """
    csv_path = Path(csv_path)
    if not csv_path.is_file():
        raise CorridorError(csv_path, "file not found")
    toml_path = csv_path.with_suffix(".toml")
    data = _read_sidecar(toml_path)
    meta = _check_sidecar(str(toml_path), data)
    if csv_path.stem != meta["configuration"]:
        raise CorridorError(
            toml_path,
            f"configuration '{meta['configuration']}' differs from the file name "
            f"'{csv_path.stem}'; expected the file to be named after its configuration",
            key="configuration",
        )
    arrays = _parse_csv_text(csv_path.read_text(encoding="utf-8"), str(csv_path))
    _check_cross(str(toml_path), meta, arrays["deflection_mm"])
    return Corridor(
        name=meta["configuration"],
        segment=meta["segment"],
        location=meta["location"],
        deflection_mm=arrays["deflection_mm"],
        mean_Nm=arrays["mean_Nm"],
        lower_Nm=arrays["lower_Nm"],
        upper_Nm=arrays["upper_Nm"],
        ram_speed_m_s=float(meta["ram_speed_m_s"]),
        ram_position=float(meta["ram_position"]),
        failure_moment_Nm=float(meta["failure_moment_Nm"]),
        risk50_moment_Nm=float(meta["risk50_moment_Nm"]),
        bottoming_out_mm=float(meta["bottoming_out_mm"]),
        citation=meta["citation"],
        provenance=meta["provenance"],
        notes=meta.get("notes", ""),
        source_path=csv_path,
        sources=dict(meta.get("sources", {})),
    )


def _is_sidecar_file(path: Path) -> bool:
    """A .toml in a corridor folder is a sidecar if named after a configuration or has one."""
    if path.stem in KNOWN_CONFIGURATIONS:
        return True
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        return False
    return "configuration" in data


def check_corridors(directory: str | os.PathLike[str]) -> list[Corridor]:
    """Validate every corridor in ``directory``; return them sorted by name.

    Raises :class:`CorridorError` on the first problem: a CSV whose name is not a known
    configuration, a CSV without sidecar or a sidecar without CSV, or any format rule. Other
    TOML files (no ``configuration`` key and not named after one, e.g. the reconstruction
    inputs) are ignored.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise CorridorError(directory, "corridor directory not found")
    csvs = sorted(directory.glob("*.csv"))
    tomls = sorted(p for p in directory.glob("*.toml") if _is_sidecar_file(p))
    for p in csvs:
        if p.stem not in KNOWN_CONFIGURATIONS:
            raise CorridorError(
                p,
                f"unknown configuration name '{p.stem}'; expected one of "
                f"{', '.join(KNOWN_CONFIGURATIONS)}",
            )
        if not p.with_suffix(".toml").is_file():
            raise CorridorError(p, f"CSV without sidecar; expected {p.stem}.toml next to it")
    for p in tomls:
        if not p.with_suffix(".csv").is_file():
            raise CorridorError(p, f"sidecar without CSV; expected {p.stem}.csv next to it")
    if not csvs:
        raise CorridorError(directory, "no corridor files (*.csv + *.toml) found")
    return [load_corridor(p) for p in csvs]


def load_corridors(
    directory: str | os.PathLike[str] | None = None, segment: str | None = None
) -> dict[str, Corridor]:
    """Load corridors from ``directory`` (default :func:`default_corridor_dir`), sorted by name.

    With ``segment`` ('leg' or 'thigh') only that segment's configurations are loaded, and
    each of them must be present; without, every corridor in the folder is validated and
    returned (as :func:`check_corridors`).
    """
    directory = Path(directory) if directory is not None else default_corridor_dir()
    if segment is None:
        return {c.name: c for c in check_corridors(directory)}
    if segment not in SEGMENTS:
        raise CorridorError(
            directory, f"unknown segment '{segment}'; expected one of {', '.join(SEGMENTS)}"
        )
    if not directory.is_dir():
        raise CorridorError(directory, "corridor directory not found")
    out: dict[str, Corridor] = {}
    for name in sorted(n for n, (seg, _) in KNOWN_CONFIGURATIONS.items() if seg == segment):
        path = directory / f"{name}.csv"
        if not path.is_file():
            raise CorridorError(
                path,
                f"configuration '{name}' of segment '{segment}' is missing; expected "
                f"{name}.csv and {name}.toml in {directory}",
            )
        out[name] = load_corridor(path)
    return out


# --------------------------------------------------------------------------- writing


def _csv_text(frame: pd.DataFrame) -> str:
    return frame.to_csv(index=False, float_format=_CSV_FLOAT_FORMAT, lineterminator="\n")


def _sidecar_text(corridor: Corridor) -> str:
    header = (
        f"# Corridor sidecar for {corridor.name}.csv, written by pedopt.corridors.write_corridor.\n"
        f"# provenance: {corridor.provenance_label}\n"
    )
    return header + tomli_w.dumps(corridor.sidecar_dict())


def write_corridor(corridor: Corridor, out_dir: str | os.PathLike[str]) -> Corridor:
    """Write ``<name>.csv`` and ``<name>.toml`` to ``out_dir`` atomically; return it reloaded.

    The content is validated in memory before anything is written, so a failure leaves
    existing files untouched.
    """
    out_dir = Path(out_dir)
    csv_path = out_dir / f"{corridor.name}.csv"
    frame = corridor.to_frame()
    text = _csv_text(frame)
    # validate exactly what will be on disk (after number formatting)
    arrays = _parse_csv_text(text, str(csv_path))
    _check_cross(
        str(csv_path.with_suffix(".toml")), corridor.sidecar_dict(), arrays["deflection_mm"]
    )
    atomic_write_csv(csv_path, frame, float_format=_CSV_FLOAT_FORMAT, lineterminator="\n")
    atomic_write_text(csv_path.with_suffix(".toml"), _sidecar_text(corridor))
    return load_corridor(csv_path)


def synthetic_corridor(
    name: str,
    deflection_mm: Any,
    moment_Nm: Any,
    *,
    band_fraction: float = 0.1,
    template: Corridor,
) -> Corridor:
    """A ``synthetic`` corridor with average ``moment_Nm`` and a +-``band_fraction`` band.

    Sidecar values (ram speed and position, failure and 50%-risk moments, bottoming-out
    deflection) are copied from ``template``; ``name`` must be a known configuration of the
    same segment and location as the template's. Used e.g. to build corridors from a
    simulated known design for parameter-recovery tests.
    """
    if not band_fraction >= 0:
        raise ValueError(f"band_fraction must be >= 0, got {band_fraction}")
    if name not in KNOWN_CONFIGURATIONS:
        raise CorridorError(
            f"<corridor {name}>",
            f"unknown configuration '{name}'; expected one of {', '.join(KNOWN_CONFIGURATIONS)}",
        )
    if KNOWN_CONFIGURATIONS[name] != (template.segment, template.location):
        raise ValueError(
            f"synthetic corridor '{name}' needs a template of the same configuration, "
            f"got '{template.name}'"
        )
    m = np.asarray(moment_Nm, dtype=float).reshape(-1)
    half = band_fraction * np.abs(m)
    return Corridor(
        name=name,
        segment=template.segment,
        location=template.location,
        deflection_mm=np.asarray(deflection_mm, dtype=float),
        mean_Nm=m,
        lower_Nm=m - half,
        upper_Nm=m + half,
        ram_speed_m_s=template.ram_speed_m_s,
        ram_position=template.ram_position,
        failure_moment_Nm=template.failure_moment_Nm,
        risk50_moment_Nm=template.risk50_moment_Nm,
        bottoming_out_mm=template.bottoming_out_mm,
        citation=(
            f"synthetic corridor generated by pedopt (sidecar values copied from the "
            f"{template.provenance} corridor {template.name}: {template.citation})"
        ),
        provenance="synthetic",
        notes=(
            f"SYNTHETIC: generated data with a +-{band_fraction:g} x |mean| band; "
            "not experimental corridors."
        ),
    )


# --------------------------------------------------------------------------- import


_SPLIT = re.compile(r"[,;\t ]+")


def _read_xy(path: Path, label: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a WebPlotDigitizer-style x,y export: optional header, sorted, duplicates averaged."""
    if not path.is_file():
        raise CorridorError(path, f"{label} curve file not found")
    xs: list[float] = []
    ys: list[float] = []
    seen_data = False
    for lineno, line in enumerate(path.read_text(encoding="utf-8-sig").splitlines(), start=1):
        if not line.strip():
            continue
        cells = [c for c in _SPLIT.split(line.strip()) if c]
        parsed: list[float] = []
        for c in cells[:2]:
            try:
                parsed.append(float(c))
            except ValueError:
                break
        if len(cells) < 2 or len(parsed) < 2:
            if not seen_data and not parsed:
                continue  # a header line before the data
            col = ("x", "y")[min(len(parsed), 1)]
            raise CorridorError(
                path,
                f"{line.strip()!r} is not an x,y pair of numbers (deflection mm, moment Nm)",
                row=f"line {lineno}",
                column=col,
            )
        if len(cells) > 2:
            raise CorridorError(
                path,
                f"{len(cells)} values; expected two columns x,y (deflection mm, moment Nm)",
                row=f"line {lineno}",
            )
        for col, v in zip(("x", "y"), parsed, strict=True):
            if not math.isfinite(v):
                raise CorridorError(
                    path,
                    f"{v} is not finite; expected a finite number",
                    row=f"line {lineno}",
                    column=col,
                )
        seen_data = True
        xs.append(parsed[0])
        ys.append(parsed[1])
    if len(xs) < 2:
        raise CorridorError(path, f"{label} curve has {len(xs)} point(s); expected at least 2")
    x = np.array(xs)
    y = np.array(ys)
    ux, inverse = np.unique(x, return_inverse=True)
    uy = np.bincount(inverse, weights=y) / np.bincount(inverse)
    if ux.size < 2:
        raise CorridorError(path, f"{label} curve has fewer than 2 distinct x values")
    return ux, uy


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


def import_digitized(
    average_csv: str | os.PathLike[str],
    upper_csv: str | os.PathLike[str],
    lower_csv: str | os.PathLike[str],
    *,
    configuration: str,
    out_dir: str | os.PathLike[str],
    citation: str,
    risk50_moment_Nm: float | None = None,
    bottoming_out_mm: float | None = None,
    grid_step_mm: float = 0.5,
    provenance: str = "digitized",
    failure_moment_Nm: float | None = None,
    ram_speed_m_s: float = 1.5,
    notes: str = "",
) -> Corridor:
    """Import three digitised curves (average, upper, lower) as one corridor in ``out_dir``.

    Each input is a two-column x,y export (deflection mm, moment Nm), header optional, x in
    any order and spacing, duplicated x averaged. The three are resampled by linear
    interpolation onto one grid of ``grid_step_mm`` from max(0, first x common to all three)
    to the last x common to all three (both ends included). Nothing is repaired: if
    ``lower <= mean <= upper`` fails on the grid a :class:`CorridorError` names the
    deflection. ``failure_moment_Nm`` defaults to the peak of the resampled average;
    ``risk50_moment_Nm`` defaults to the failure moment and ``bottoming_out_mm`` to
    :func:`estimate_bottoming_out_mm` - both defaults are recorded in the notes. Writes CSV
    and sidecar atomically and returns the validated, reloaded corridor.
    """
    if configuration not in KNOWN_CONFIGURATIONS:
        raise CorridorError(
            f"<import {configuration}>",
            f"unknown configuration '{configuration}'; expected one of "
            f"{', '.join(KNOWN_CONFIGURATIONS)}",
        )
    if not (math.isfinite(grid_step_mm) and grid_step_mm > 0):
        raise ValueError(f"grid_step_mm must be a positive number, got {grid_step_mm}")
    paths = {"average": Path(average_csv), "upper": Path(upper_csv), "lower": Path(lower_csv)}
    curves = {k: _read_xy(p, k) for k, p in paths.items()}
    start = max(0.0, max(float(x[0]) for x, _ in curves.values()))
    end = min(float(x[-1]) for x, _ in curves.values())
    if not end > start:
        raise CorridorError(
            paths["average"],
            f"the average, upper and lower curves share no deflection range (common range "
            f"starts at {_fmt(start)} mm, ends at {_fmt(end)} mm)",
        )
    grid = _common_grid(start, end, grid_step_mm)
    res = {k: np.interp(grid, x, y) for k, (x, y) in curves.items()}
    for i, d in enumerate(grid):
        lo, m, up = res["lower"][i], res["average"][i], res["upper"][i]
        if not lo <= m <= up:
            side = "lower" if lo > m else "upper"
            raise CorridorError(
                paths[side],
                f"after resampling, at deflection {_fmt(d)} mm: lower {_fmt(lo)} Nm, "
                f"average {_fmt(m)} Nm, upper {_fmt(up)} Nm; expected lower <= average <= upper "
                "(nothing is repaired: check the digitised curves)",
                row=f"grid point {i + 1}",
                column=f"{side}_Nm",
            )
    extra: list[str] = []
    if failure_moment_Nm is None:
        failure_moment_Nm = float(np.max(res["average"]))
        extra.append("failure_moment_Nm defaulted to the peak of the digitised average.")
    if risk50_moment_Nm is None:
        risk50_moment_Nm = float(failure_moment_Nm)
        extra.append("risk50_moment_Nm not given: set equal to failure_moment_Nm (assumption).")
    if bottoming_out_mm is None:
        bottoming_out_mm = estimate_bottoming_out_mm(grid, res["average"])
        extra.append(
            "bottoming_out_mm not given: estimated as the knot of a two-line fit to the "
            "average (pedopt.corridors.estimate_bottoming_out_mm)."
        )
    segment, location = KNOWN_CONFIGURATIONS[configuration]
    src_note = "Imported with pedopt.corridors.import_digitized from " + ", ".join(
        f"{k}={p.name}" for k, p in paths.items()
    )
    all_notes = " ".join(s for s in [notes.strip(), src_note + ".", *extra] if s)
    corridor = Corridor(
        name=configuration,
        segment=segment,
        location=location,
        deflection_mm=grid,
        mean_Nm=res["average"],
        lower_Nm=res["lower"],
        upper_Nm=res["upper"],
        ram_speed_m_s=float(ram_speed_m_s),
        ram_position=RAM_POSITION[location],
        failure_moment_Nm=float(failure_moment_Nm),
        risk50_moment_Nm=float(risk50_moment_Nm),
        bottoming_out_mm=float(bottoming_out_mm),
        citation=citation,
        provenance=provenance,
        notes=all_notes,
    )
    return write_corridor(corridor, out_dir)


# --------------------------------------------------------------------------- plotting

_PANEL = {
    "leg_proximal_third": (0, 0),
    "leg_mid_span": (0, 1),
    "leg_distal_third": (0, 2),
    "thigh_distal_third": (1, 0),
    "thigh_mid_span": (1, 1),
}


def draw_corridor(ax: Any, corridor: Corridor, *, color: str = "tab:gray") -> Any:
    """Draw ``corridor`` on a matplotlib axis: band, average, bottoming-out marker, labels.

    Units on the axis are deflection in mm and moment in Nm, so overlays must use the same.
    The provenance is in the title, and reconstructed/synthetic corridors also get a red
    label inside the axis. Returns ``ax``.
    """
    d = corridor.deflection_mm
    ax.fill_between(
        d, corridor.lower_Nm, corridor.upper_Nm, color=color, alpha=0.3, label="corridor band"
    )
    ax.plot(d, corridor.mean_Nm, color="black", lw=1.5, label="corridor average")
    b = corridor.bottoming_out_mm
    ax.axvline(b, color="tab:blue", ls=":", lw=1)
    ax.plot(
        [b],
        [float(corridor.mean_at(b))],
        marker="o",
        color="tab:blue",
        ls="none",
        label=f"bottoming out ({b:g} mm)",
    )
    ax.set_xlabel("Deflection (mm)")
    ax.set_ylabel("Bending moment (Nm)")
    ax.set_title(f"{corridor.name} [{corridor.provenance}]", fontsize=9)
    if corridor.provenance != "digitized":
        ax.text(
            0.02,
            0.98,
            corridor.plot_label.replace(" \u2014 ", " \u2014\n", 1),
            transform=ax.transAxes,
            color="red",
            fontsize=7,
            fontweight="bold",
            va="top",
            ha="left",
        )
    ax.set_xlim(left=0)
    ax.grid(True, alpha=0.3)
    return ax


def plot_corridors(corridors: Mapping[str, Corridor], path: str | os.PathLike[str]) -> Path:
    """Plot the corridors (2 x 3 grid, one panel per configuration) and save atomically."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(14, 8.5))
    axes = fig.subplots(2, 3)
    used: set[tuple[int, int]] = set()
    for c in corridors.values():
        r, k = _PANEL[c.name]
        draw_corridor(axes[r][k], c)
        used.add((r, k))
    for name, (r, k) in _PANEL.items():
        if (r, k) not in used:
            axes[r][k].text(0.5, 0.5, f"{name}: not loaded", ha="center", va="center")
            axes[r][k].set_axis_off()
    info = axes[1][2]
    info.set_axis_off()
    counts: dict[str, int] = {}
    for c in corridors.values():
        counts[c.provenance] = counts.get(c.provenance, 0) + 1
    summary = ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) or "none"
    lines = [f"Provenance: {summary}"]
    for c in corridors.values():
        lines.append(f"{c.name}: {c.provenance_label}")
    info.text(0.0, 1.0, "\n".join(lines), va="top", ha="left", fontsize=8, wrap=True)
    if used:
        r0, k0 = sorted(used)[0]
        handles, _ = axes[r0][k0].get_legend_handles_labels()
        labels = ["corridor band", "corridor average", "bottoming out (sidecar)"]
        info.legend(handles[:3], labels, loc="lower left", fontsize=8)
    title = f"Dynamic three-point-bending moment-deflection corridors (provenance: {summary})"
    fig.suptitle(title, fontsize=11)
    if any(c.is_reconstructed() for c in corridors.values()):
        fig.text(
            0.5,
            0.935,
            RECONSTRUCTED_PLOT_LABEL,
            ha="center",
            color="red",
            fontsize=12,
            fontweight="bold",
        )
    fig.subplots_adjust(top=0.88, hspace=0.35, wspace=0.25)
    return atomic_savefig(path, fig)


# --------------------------------------------------------------------------- CLI


def _dir_arg(args: argparse.Namespace) -> Path:
    return Path(args.dir) if args.dir else default_corridor_dir()


def _warning_lines(corridors: Sequence[Corridor]) -> list[str]:
    out = []
    for prov in ("reconstructed", "synthetic"):
        names = [c.name for c in corridors if c.provenance == prov]
        if names:
            out.append(
                f"WARNING: {len(names)} corridor(s) are {_PROVENANCE_LABELS[prov]}: "
                f"{', '.join(names)}"
            )
    return out


def _cmd_check(args: argparse.Namespace) -> int:
    corridors = check_corridors(_dir_arg(args))
    for c in corridors:
        print(f"OK  {c.source_path}  {c.name}  provenance={c.provenance}")
    for line in _warning_lines(corridors):
        print(line)
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    directory = _dir_arg(args)
    if args.name:
        if args.name not in KNOWN_CONFIGURATIONS:
            from pedopt.cli import UserError

            raise UserError(
                f"unknown configuration '{args.name}'; expected one of "
                f"{', '.join(KNOWN_CONFIGURATIONS)}"
            )
        corridors = [load_corridor(directory / f"{args.name}.csv")]
    else:
        corridors = check_corridors(directory)
    warnings = _warning_lines(corridors)
    if warnings:
        bar = "!" * 78
        print(bar)
        for line in warnings:
            print(line)
        print(bar)
    head = (
        "name",
        "segment",
        "location",
        "rows",
        "max_defl_mm",
        "peak_mean_Nm",
        "failure_Nm",
        "risk50_Nm",
        "bottoming_mm",
        "provenance",
    )
    rows = [
        (
            c.name,
            c.segment,
            c.location,
            str(c.n_rows),
            f"{c.max_deflection_mm:.2f}",
            f"{c.peak_mean_Nm:.1f}",
            f"{c.failure_moment_Nm:.1f}",
            f"{c.risk50_moment_Nm:.1f}",
            f"{c.bottoming_out_mm:.2f}",
            c.provenance,
        )
        for c in corridors
    ]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)).rstrip())
    for r in rows:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip())
    return 0


def _cmd_import(args: argparse.Namespace) -> int:
    out_dir = Path(args.out_dir) if args.out_dir else default_corridor_dir()
    existing = out_dir / f"{args.configuration}.csv"
    replaced = ""
    if existing.is_file():
        try:
            replaced = load_corridor(existing).provenance
        except CorridorError:
            replaced = "invalid"
    citation = args.citation
    if not citation:
        citation = (
            "citation not given: digitised by the user from "
            f"{Path(args.average).name}, {Path(args.upper).name}, {Path(args.lower).name}"
        )
        print("pedopt: warning: no --citation given; the sidecar says so", file=sys.stderr)
    c = import_digitized(
        args.average,
        args.upper,
        args.lower,
        configuration=args.configuration,
        out_dir=out_dir,
        grid_step_mm=args.grid_step_mm,
        provenance=args.provenance,
        citation=citation,
        failure_moment_Nm=args.failure_moment,
        risk50_moment_Nm=args.risk50,
        bottoming_out_mm=args.bottoming_out_mm,
        ram_speed_m_s=args.ram_speed_m_s,
        notes=args.notes,
    )
    csv_path = Path(str(c.source_path))
    print(f"wrote {csv_path} and {csv_path.with_suffix('.toml')}")
    if replaced:
        print(f"replaced the existing {replaced} corridor {c.name}")
    print(
        f"{c.name}: {c.n_rows} rows, 0..{c.max_deflection_mm:g} mm grid from "
        f"{c.deflection_mm[0]:g} mm, peak mean {c.peak_mean_Nm:.1f} Nm, failure "
        f"{c.failure_moment_Nm:.1f} Nm, risk50 {c.risk50_moment_Nm:.1f} Nm, bottoming out "
        f"{c.bottoming_out_mm:g} mm, provenance {c.provenance}"
    )
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    corridors = load_corridors(_dir_arg(args))
    out = plot_corridors(corridors, args.out)
    print(f"wrote {out}")
    for line in _warning_lines(list(corridors.values())):
        print(line)
    return 0


def register_cli(subparsers: Any) -> None:
    """Add ``pedopt corridors {check,show,import,plot}`` to the top-level subparsers."""
    p = subparsers.add_parser(
        "corridors",
        help="check, show, import and plot moment-deflection corridors",
        description="Moment-deflection corridors of dynamic three-point bending.",
    )
    sub = p.add_subparsers(dest="corridors_command", metavar="ACTION", required=True)
    dir_help = f"corridor folder (default: ${ENV_CORRIDORS} or the repository's corridors/)"

    q = sub.add_parser("check", help="validate every corridor file in a folder")
    q.add_argument("--dir", default=None, help=dir_help)
    q.set_defaults(func=_cmd_check)

    q = sub.add_parser("show", help="table of corridors with their key numbers and provenance")
    q.add_argument("name", nargs="?", default=None, help="one configuration (default: all)")
    q.add_argument("--dir", default=None, help=dir_help)
    q.set_defaults(func=_cmd_show)

    q = sub.add_parser(
        "import", help="import digitised average/upper/lower curves (e.g. WebPlotDigitizer)"
    )
    q.add_argument("--average", required=True, help="x,y CSV of the corridor average")
    q.add_argument("--upper", required=True, help="x,y CSV of the upper bound")
    q.add_argument("--lower", required=True, help="x,y CSV of the lower bound")
    q.add_argument("--configuration", required=True, choices=list(KNOWN_CONFIGURATIONS))
    q.add_argument("--out-dir", default=None, help=dir_help)
    q.add_argument("--grid-step-mm", type=float, default=0.5)
    q.add_argument("--citation", default=None, help="where the digitised figure comes from")
    q.add_argument(
        "--risk50",
        type=float,
        default=None,
        help="50%%-risk fracture moment, Nm (default: failure)",
    )
    q.add_argument(
        "--bottoming-out-mm",
        type=float,
        default=None,
        help="flesh bottoming-out deflection, mm (default: estimated from the average)",
    )
    q.add_argument(
        "--failure-moment",
        type=float,
        default=None,
        help="failure (peak) moment, Nm (default: peak of the average)",
    )
    q.add_argument("--ram-speed-m-s", type=float, default=1.5)
    q.add_argument("--provenance", choices=list(PROVENANCES), default="digitized")
    q.add_argument("--notes", default="")
    q.set_defaults(func=_cmd_import)

    q = sub.add_parser("plot", help="plot all corridors to a PNG")
    q.add_argument("--dir", default=None, help=dir_help)
    q.add_argument("--out", default=str(Path("runs") / "corridors.png"), help="output image")
    q.set_defaults(func=_cmd_plot)


__all__ = [
    "COLUMNS",
    "Corridor",
    "CorridorError",
    "KNOWN_CONFIGURATIONS",
    "PROVENANCES",
    "RAM_POSITION",
    "RECONSTRUCTED_PLOT_LABEL",
    "check_corridors",
    "default_corridor_dir",
    "draw_corridor",
    "estimate_bottoming_out_mm",
    "import_digitized",
    "load_corridor",
    "load_corridors",
    "plot_corridors",
    "register_cli",
    "synthetic_corridor",
    "write_corridor",
]
