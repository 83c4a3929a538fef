"""The corridor file format: the validated :class:`Corridor`, loading, checking and writing.

A corridor is one loading configuration (segment + ram location) of the leg or thigh
three-point-bending experiments the seed paper calibrates against (Ivarsson et al. 2004,
2005): a quantity (``moment`` in Nm, or ``force``, the ram/impactor force in N) against an
abscissa (``deflection`` in mm of ram travel since first contact, or ``time`` in ms since
first contact). On disk it is a pair of files with the configuration's name as stem:

``<name>.csv``
    columns ``<abscissa>_<unit>, mean_<unit>, lower_<unit>, upper_<unit>``: for the classic
    (and shipped) moment-deflection corridor ``deflection_mm, mean_Nm, lower_Nm, upper_Nm``;
    a force-time corridor has ``time_ms, mean_N, lower_N, upper_N``. x >= 0 and strictly
    increasing (the shipped and reconstructed corridors start at 0, where all moments are
    0; an imported corridor starts at the first x common to its three digitised curves);
    ``lower <= mean <= upper`` on every row; at least 3 rows.
``<name>.toml``
    the sidecar: ``configuration``, ``segment``, ``location``, ``ram_speed_m_s``,
    ``ram_position`` (fraction of the support span from the proximal support),
    ``failure_moment_Nm``, ``risk50_moment_Nm``, ``bottoming_out_mm``, ``citation``,
    ``provenance`` (``digitized`` | ``reconstructed`` | ``synthetic`` | ``built``); optional
    ``quantity`` (``moment`` | ``force``; absent means ``moment``) and ``abscissa``
    (``deflection`` | ``time``; absent means ``deflection``), which the CSV header must
    match, ``notes``, a ``[sources]`` table (key -> where the number came from) and, for
    ``built`` corridors (required there), a ``[build]`` table: method, parameters,
    reference subject and every specimen with its scale factor; ``trust_units = true`` when
    the units failed the plausibility check and ``--trust-units`` overrode it (loading then
    does not refuse them; the notes say what the check said).

The units are checked for plausibility (:func:`~pedopt.corridors.units.check_plausible`):
a time corridor's duration times its ``ram_speed_m_s`` must be a plausible ram travel.

The failure and 50%-risk values are segment moments whatever the corridor's quantity (the
injury criterion reads moments), and ``bottoming_out_mm`` is a deflection; for a time
corridor it must lie within the ram travel ``ram_speed_m_s x last time``.

Every rule broken raises :class:`CorridorError`, whose message names the file, the row
(1-based data row, or ``header``) or sidecar key, the column, and the rule.
"""

from __future__ import annotations

import csv
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w

from pedopt.corridors.units import (
    ABSCISSAE,
    DEFAULT_ABSCISSA,
    DEFAULT_QUANTITY,
    QUANTITIES,
    check_plausible,
    value_columns,
    x_column,
)
from pedopt.errors import UserError
from pedopt.io import atomic_write_csv, atomic_write_text
from pedopt.vocab import CONFIGURATIONS, LOCATIONS, PROVENANCES, SEGMENTS

KNOWN_CONFIGURATIONS = CONFIGURATIONS
NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]+")
"""Configuration names are file stems: any such identifier (studies name their own)."""
RAM_POSITION = LOCATIONS
COLUMNS: tuple[str, ...] = ("deflection_mm", "mean_Nm", "lower_Nm", "upper_Nm")
"""Columns of a moment-deflection corridor (the shipped kind); see :func:`columns_for`."""
BUILD_METHODS: tuple[str, ...] = ("pointwise", "arclength")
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
OPTIONAL_KEYS: tuple[str, ...] = (
    "quantity",
    "abscissa",
    "notes",
    "sources",
    "build",
    "trust_units",
)
TRUST_UNITS_NOTE = "units not checked (--trust-units)"
"""How a corridor's notes begin each unit refusal that ``--trust-units`` overrode."""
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
    "built": "built by pedopt from specimen curves",
}
_PLOT_LABELS: dict[str, str] = {
    "reconstructed": RECONSTRUCTED_PLOT_LABEL,
    "synthetic": "SYNTHETIC \u2014 generated data, not experimental corridors",
    "digitized": "digitized from published corridor figures",
    "built": "built by pedopt from specimen curves",
}
_CSV_FLOAT_FORMAT = "%.10g"


# --------------------------------------------------------------------------- errors


class CorridorError(UserError):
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


def columns_for(
    quantity: str = DEFAULT_QUANTITY, abscissa: str = DEFAULT_ABSCISSA
) -> tuple[str, ...]:
    """CSV columns of a corridor of ``quantity`` against ``abscissa`` (units in the names)."""
    return (x_column(abscissa), *value_columns(quantity))


_ARRAYS: tuple[str, ...] = ("x", "mean", "lower", "upper")


@dataclass(frozen=True, eq=False)
class Corridor:
    """One validated corridor plus its sidecar metadata.

    ``x`` holds the abscissa in mm (deflection) or ms (time), ``mean``/``lower``/``upper``
    the quantity in Nm (moment) or N (force); all read-only float arrays. Construction
    validates everything (:class:`CorridorError` on failure), so any ``Corridor`` in hand
    obeys the format rules. ``name`` is the configuration name (a key of
    :data:`KNOWN_CONFIGURATIONS`). ``deflection_mm``/``mean_Nm``/``lower_Nm``/``upper_Nm``
    are the moment-deflection names of the same arrays, kept for the callers written for
    that kind (for a time corridor ``deflection_mm`` is the ram travel at each time).
    ``trust_units``: its units failed the plausibility check and the user vouched for them
    (``--trust-units``), so loading does not refuse them (sidecar ``trust_units = true``).
    """

    name: str
    segment: str
    location: str
    x: np.ndarray
    mean: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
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
    quantity: str = DEFAULT_QUANTITY
    abscissa: str = DEFAULT_ABSCISSA
    build: dict[str, Any] = field(default_factory=dict)
    trust_units: bool = False

    def __post_init__(self) -> None:
        for name in _ARRAYS:
            object.__setattr__(self, name, _as_readonly(getattr(self, name)))
        if self.source_path is not None:
            object.__setattr__(self, "source_path", Path(self.source_path))
        object.__setattr__(self, "sources", dict(self.sources))
        object.__setattr__(self, "build", dict(self.build))
        meta = _check_sidecar(self._sidecar_display(), self.sidecar_dict())
        for key in _NUMERIC_KEYS:
            object.__setattr__(self, key, float(meta[key]))
        _check_arrays(
            self._csv_display(),
            dict(zip(self.columns, (getattr(self, a) for a in _ARRAYS), strict=True)),
            columns=self.columns,
            first_row=1,
        )
        _check_cross(self._sidecar_display(), meta, self.x)

    # -- display names used in error messages
    def _csv_display(self) -> str:
        return str(self.source_path) if self.source_path else f"<corridor {self.name}>.csv"

    def _sidecar_display(self) -> str:
        if self.source_path:
            return str(self.source_path.with_suffix(".toml"))
        return f"<corridor {self.name}>.toml"

    # -- what it holds
    @property
    def columns(self) -> tuple[str, ...]:
        """The CSV columns of this corridor's kind."""
        return columns_for(self.quantity, self.abscissa)

    @property
    def x_unit(self) -> str:
        """'mm' or 'ms'."""
        return ABSCISSAE[self.abscissa]

    @property
    def unit(self) -> str:
        """'Nm' or 'N'."""
        return QUANTITIES[self.quantity]

    @property
    def kind(self) -> str:
        """E.g. 'moment vs deflection'."""
        return f"{self.quantity} vs {self.abscissa}"

    @property
    def x_si(self) -> np.ndarray:
        """The abscissa in SI units: m of deflection or s of time."""
        return self.x / 1000.0

    # -- moment-deflection names (see the class docstring)
    @property
    def deflection_mm(self) -> np.ndarray:
        """Deflection (mm) at each corridor point: x, or ram speed x time for time corridors."""
        if self.abscissa == "deflection":
            return self.x
        return self.x * self.ram_speed_m_s  # m/s x ms = mm

    @property
    def mean_Nm(self) -> np.ndarray:
        """The average (the corridor's unit: Nm, or N for a force corridor)."""
        return self.mean

    @property
    def lower_Nm(self) -> np.ndarray:
        """The lower bound (the corridor's unit)."""
        return self.lower

    @property
    def upper_Nm(self) -> np.ndarray:
        """The upper bound (the corridor's unit)."""
        return self.upper

    # -- derived quantities
    @property
    def deflection_m(self) -> np.ndarray:
        """Deflection in metres at each corridor point."""
        return self.deflection_mm / 1000.0

    @property
    def max_x(self) -> float:
        """Last corridor x (mm or ms)."""
        return float(self.x[-1])

    @property
    def max_deflection_mm(self) -> float:
        """Ram travel at the corridor's end (mm); for a time corridor ram speed x last time."""
        return float(self.deflection_mm[-1])

    @property
    def max_deflection_m(self) -> float:
        """Ram travel at the corridor's end (m)."""
        return self.max_deflection_mm / 1000.0

    @property
    def bottoming_out_m(self) -> float:
        """Bottoming-out deflection (m): where the simulator fixes the skin's second point."""
        return self.bottoming_out_mm / 1000.0

    @property
    def peak_mean(self) -> float:
        """Largest value of the corridor average (Nm or N)."""
        return float(np.max(self.mean))

    @property
    def peak_mean_Nm(self) -> float:
        """Largest value of the corridor average (the corridor's unit)."""
        return self.peak_mean

    @property
    def n_rows(self) -> int:
        """Number of corridor points."""
        return int(self.x.size)

    def mean_at(self, x: Any) -> np.ndarray:
        """Corridor average linearly interpolated at ``x`` (mm or ms; no extrapolation)."""
        return np.interp(np.asarray(x, dtype=float), self.x, self.mean)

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
        """The sidecar content as a plain dict (TOML-ready).

        ``quantity`` and ``abscissa`` are written only when they differ from the default
        moment vs deflection, so the shipped sidecars stay byte-identical.
        """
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
        }
        if self.quantity != DEFAULT_QUANTITY or self.abscissa != DEFAULT_ABSCISSA:
            out["quantity"] = self.quantity
            out["abscissa"] = self.abscissa
        out["notes"] = self.notes
        if self.sources:
            out["sources"] = dict(self.sources)
        if self.build:
            out["build"] = dict(self.build)
        if self.trust_units:  # written only when set: other sidecars stay byte-identical
            out["trust_units"] = True
        return out

    def to_frame(self) -> pd.DataFrame:
        """The corridor points as a DataFrame with the CSV columns."""
        return pd.DataFrame(
            {c: np.asarray(getattr(self, a)) for c, a in zip(self.columns, _ARRAYS, strict=True)}
        )


# --------------------------------------------------------------------------- validation


def _check_arrays(
    display: str,
    arrays: Mapping[str, np.ndarray],
    *,
    columns: tuple[str, ...] = COLUMNS,
    first_row: int = 1,
) -> None:
    """Row rules: enough rows, finite, x >= 0 and strictly increasing, band order.

    ``arrays`` is keyed by ``columns`` (x, mean, lower, upper in that order).
    """
    xc, mc, lc, uc = columns
    d, m, lo, up = (np.asarray(arrays[c], dtype=float) for c in columns)
    what = xc.rsplit("_", 1)[0]
    n = d.size
    for name, arr in ((mc, m), (lc, lo), (uc, up)):
        if arr.size != n:
            raise CorridorError(
                display,
                f"{arr.size} values but {n} x values; expected one value per {what}",
                column=name,
            )
    if n < MIN_ROWS:
        raise CorridorError(
            display,
            f"only {n} data row(s); expected at least {MIN_ROWS}",
            row=max(n, 1) + first_row - 1 if n else "header",
            column=xc,
        )
    order = f"expected {lc} <= {mc} <= {uc}"
    for i in range(n):
        row = i + first_row
        for name, arr in ((xc, d), (mc, m), (lc, lo), (uc, up)):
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
                f"negative {what} ({_fmt(d[i])}); expected {xc} >= 0",
                row=row,
                column=xc,
            )
        if i > 0 and not d[i] > d[i - 1]:
            raise CorridorError(
                display,
                f"{xc} ({_fmt(d[i])}) <= previous row's ({_fmt(d[i - 1])}); "
                f"expected strictly increasing {what}",
                row=row,
                column=xc,
            )
        if lo[i] > m[i]:
            raise CorridorError(
                display,
                f"{lc} ({_fmt(lo[i])}) > {mc} ({_fmt(m[i])}); {order}",
                row=row,
                column=lc,
            )
        if m[i] > up[i]:
            raise CorridorError(
                display,
                f"{mc} ({_fmt(m[i])}) > {uc} ({_fmt(up[i])}); {order}",
                row=row,
                column=uc,
            )


def _check_build(display: str, build: Any, provenance: str) -> None:
    """The ``[build]`` table: required for built corridors, naming method and specimens."""
    if provenance == "built" and not build:
        raise CorridorError(
            display,
            "a built corridor needs a [build] table (method, parameters, reference, "
            "specimens); expected the sidecar written by pedopt corridors build",
            key="build",
        )
    if not build:
        return
    if not isinstance(build, Mapping):
        raise CorridorError(display, "expected a table", key="build")
    method = build.get("method")
    if method not in BUILD_METHODS:
        raise CorridorError(
            display, f"method {method!r}; expected one of {', '.join(BUILD_METHODS)}", key="build"
        )
    specimens = build.get("specimens")
    if not isinstance(specimens, list) or not specimens:
        raise CorridorError(display, "expected a non-empty [[build.specimens]] list", key="build")
    for i, sp in enumerate(specimens, start=1):
        if not isinstance(sp, Mapping) or "id" not in sp or "scale_factor" not in sp:
            raise CorridorError(
                display, f"specimen {i}: expected a table with id and scale_factor", key="build"
            )


def _check_shipped_geometry(display: str, data: Mapping[str, Any], name: str) -> None:
    """A shipped configuration's name fixes its segment, location and ram position."""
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
    _check_position(display, data, location)


def _check_position(display: str, data: Mapping[str, Any], location: str) -> None:
    """A three-point location fixes the ram's fraction of the span."""
    expected_pos = RAM_POSITION[location]
    if abs(float(data["ram_position"]) - expected_pos) > RAM_POSITION_TOLERANCE:
        raise CorridorError(
            display,
            f"ram_position {_fmt(float(data['ram_position']))} does not match location "
            f"'{location}'; expected {_fmt(expected_pos)} (fraction of span from the proximal "
            "support)",
            key="ram_position",
        )


def _check_sidecar(display: str, data: Mapping[str, Any]) -> dict[str, Any]:  # noqa: C901
    # a flat list of independent format rules, one raise each: the count is the rules'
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
    if "trust_units" in data and not isinstance(data["trust_units"], bool):
        raise CorridorError(
            display, f"{data['trust_units']!r}; expected true or false", key="trust_units"
        )
    for key, allowed in (("quantity", QUANTITIES), ("abscissa", ABSCISSAE)):
        if key in data and data[key] not in allowed:
            raise CorridorError(
                display, f"{data[key]!r}; expected one of {', '.join(allowed)}", key=key
            )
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
    if not NAME_PATTERN.fullmatch(name):
        raise CorridorError(
            display,
            f"configuration '{name}' is not a file-name-safe identifier; expected letters, "
            "digits, '_', '-' or '.'",
            key="configuration",
        )
    prov = data["provenance"]
    if prov not in PROVENANCES:
        raise CorridorError(
            display,
            f"bad provenance '{prov}'; expected one of {', '.join(PROVENANCES)}",
            key="provenance",
        )
    _check_build(display, data.get("build"), prov)
    if name in KNOWN_CONFIGURATIONS:
        _check_shipped_geometry(display, data, name)
    elif data["location"] in RAM_POSITION:
        _check_position(display, data, data["location"])
    elif not 0 < float(data["ram_position"]) < 1:
        raise CorridorError(
            display,
            f"ram_position {_fmt(float(data['ram_position']))}; expected a fraction of the "
            "span in (0, 1)",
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


def _kind(meta: Mapping[str, Any]) -> tuple[str, str]:
    return meta.get("quantity", DEFAULT_QUANTITY), meta.get("abscissa", DEFAULT_ABSCISSA)


def _check_cross(display: str, meta: Mapping[str, Any], x: np.ndarray) -> None:
    """Rules linking sidecar and points: bottoming out lies inside the corridor's travel."""
    b = float(meta["bottoming_out_mm"])
    lo, hi = float(x[0]), float(x[-1])
    if _kind(meta)[1] == "time":
        speed = float(meta["ram_speed_m_s"])
        lo, hi = lo * speed, hi * speed  # m/s x ms = mm
        what = "ram travel (ram_speed_m_s x time)"
    else:
        what = "deflection range"
    if not lo <= b <= hi:
        raise CorridorError(
            display,
            f"bottoming_out_mm ({_fmt(b)}) outside the corridor's {what} "
            f"[{_fmt(lo)}, {_fmt(hi)}] mm",
            key="bottoming_out_mm",
        )


def _parse_csv_text(
    text: str, display: str, columns: tuple[str, ...] = COLUMNS, kind_note: str = ""
) -> dict[str, np.ndarray]:
    """Read corridor CSV text; header and value rules. Row numbers are 1-based data rows.

    ``columns`` are the columns the sidecar's kind expects; ``kind_note`` says where that
    kind came from, for messages.
    """
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise CorridorError(
            display, f"empty header; expected columns {', '.join(columns)}", row="header"
        )
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    seen: set[str] = set()
    for h in header:
        if h in seen:
            raise CorridorError(display, f"duplicate column '{h}'", row="header", column=h)
        seen.add(h)
    for c in columns:
        if c not in header:
            raise CorridorError(
                display,
                f"missing column '{c}'; expected columns {', '.join(columns)}{kind_note}",
                row="header",
                column=c,
            )
    for h in header:
        if h not in columns:
            raise CorridorError(
                display,
                f"unexpected column '{h}'; expected exactly {', '.join(columns)}{kind_note}",
                row="header",
                column=h,
            )
    index = {c: header.index(c) for c in columns}
    values: dict[str, list[float]] = {c: [] for c in columns}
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
        for c in columns:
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
    _check_arrays(display, arrays, columns=columns)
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


def shipped_corridor_dir() -> Path:
    """The repository's ``corridors/`` folder (the shipped reconstructions)."""
    return Path(__file__).resolve().parents[2] / "corridors"


def default_corridor_dir() -> Path:
    """The corridor folder: ``$PEDOPT_CORRIDORS`` if set, else the repository's ``corridors/``."""
    env = os.environ.get(ENV_CORRIDORS, "").strip()
    if env:
        return Path(env)
    return shipped_corridor_dir()


def refuse_shipped_dir(out_dir: str | os.PathLike[str]) -> Path:
    """``out_dir`` unless it is (or lies inside) the shipped ``corridors/`` folder.

    Imports and builds never write there: the shipped files are the reconstruction, tested
    byte for byte against ``corridors/build_reconstructed.py``.
    """
    out = Path(out_dir)
    shipped = shipped_corridor_dir().resolve()
    resolved = out.resolve()
    if resolved == shipped or shipped in resolved.parents:
        raise UserError(
            f"--out-dir {out} is the shipped corridors/ folder ({shipped}); expected a folder "
            "of your own (e.g. --out-dir my_corridors): imports and builds never overwrite "
            "the shipped reconstructions"
        )
    return out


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
    quantity, abscissa = _kind(meta)
    columns = columns_for(quantity, abscissa)
    stated = "quantity" in meta or "abscissa" in meta
    note = (
        f" (the sidecar says {quantity} vs {abscissa})"
        if stated
        else f" (moment vs deflection: {toml_path.name} has no quantity/abscissa keys)"
    )
    arrays = _parse_csv_text(csv_path.read_text(encoding="utf-8"), str(csv_path), columns, note)
    # the units first: a corridor in metres breaks every later rule, for that one reason
    # (unless the user vouched for them: trust_units, written by --trust-units)
    check_plausible(
        csv_path,
        arrays[columns[0]],
        arrays[columns[1]],
        quantity,
        abscissa,
        ram_speed_m_s=float(meta["ram_speed_m_s"]),
        stored=True,
        trust=bool(meta.get("trust_units", False)),
    )
    _check_cross(str(toml_path), meta, arrays[columns[0]])
    return Corridor(
        name=meta["configuration"],
        segment=meta["segment"],
        location=meta["location"],
        x=arrays[columns[0]],
        mean=arrays[columns[1]],
        lower=arrays[columns[2]],
        upper=arrays[columns[3]],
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
        quantity=quantity,
        abscissa=abscissa,
        build=dict(meta.get("build", {})),
        trust_units=bool(meta.get("trust_units", False)),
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
        if not p.with_suffix(".toml").is_file():
            raise CorridorError(p, f"CSV without sidecar; expected {p.stem}.toml next to it")
    for p in tomls:
        if not p.with_suffix(".csv").is_file():
            raise CorridorError(p, f"sidecar without CSV; expected {p.stem}.csv next to it")
    if not csvs:
        raise CorridorError(directory, "no corridor files (*.csv + *.toml) found")
    return [load_corridor(p) for p in csvs]


def segment_configurations(segment: str) -> list[str]:
    """The configuration names of ``segment``, sorted."""
    return sorted(n for n, (seg, _) in KNOWN_CONFIGURATIONS.items() if seg == segment)


def load_corridors(
    directory: str | os.PathLike[str] | None = None, segment: str | None = None
) -> dict[str, Corridor]:
    """Load corridors from ``directory`` (default :func:`default_corridor_dir`), sorted by name.

    With ``segment`` ('leg' or 'thigh') the segment's configurations present in the folder
    are loaded (any non-empty subset; a sidecar without its CSV is an error, and so is a
    folder with none of them); without, every corridor in the folder is validated and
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
    names = segment_configurations(segment)
    out: dict[str, Corridor] = {}
    for name in names:
        path = directory / f"{name}.csv"
        if path.is_file():
            out[name] = load_corridor(path)
        elif path.with_suffix(".toml").is_file():
            raise CorridorError(
                path.with_suffix(".toml"), f"sidecar without CSV; expected {name}.csv next to it"
            )
    if not out:
        raise CorridorError(
            directory,
            f"no {segment} corridors; expected at least one of "
            + ", ".join(f"{n}.csv" for n in names)
            + " (each with its .toml sidecar)",
        )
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
    arrays = _parse_csv_text(text, str(csv_path), corridor.columns)
    _check_cross(
        str(csv_path.with_suffix(".toml")), corridor.sidecar_dict(), arrays[corridor.columns[0]]
    )
    check_plausible(
        csv_path,
        arrays[corridor.columns[0]],
        arrays[corridor.columns[1]],
        corridor.quantity,
        corridor.abscissa,
        ram_speed_m_s=corridor.ram_speed_m_s,
        stored=True,
        trust=corridor.trust_units,
    )
    atomic_write_csv(csv_path, frame, float_format=_CSV_FLOAT_FORMAT, lineterminator="\n")
    atomic_write_text(csv_path.with_suffix(".toml"), _sidecar_text(corridor))
    return load_corridor(csv_path)


def synthetic_corridor(
    name: str,
    x: Any,
    values: Any,
    *,
    band_fraction: float = 0.1,
    template: Corridor,
) -> Corridor:
    """A ``synthetic`` corridor with average ``values`` at ``x`` and a +-``band_fraction`` band.

    ``x`` and ``values`` are in the template's units (its quantity and abscissa). Sidecar
    values (ram speed and position, failure and 50%-risk moments, bottoming-out
    deflection) are copied from ``template``; ``name`` must be a known configuration of the
    same segment and location as the template's. Used e.g. to build corridors from a
    simulated known design for parameter-recovery tests.
    """
    if not band_fraction >= 0:
        raise UserError(f"band_fraction must be >= 0, got {band_fraction}")
    if name in KNOWN_CONFIGURATIONS and KNOWN_CONFIGURATIONS[name] != (
        template.segment,
        template.location,
    ):
        raise UserError(
            f"synthetic corridor '{name}' needs a template of the same configuration, "
            f"got '{template.name}'"
        )
    m = np.asarray(values, dtype=float).reshape(-1)
    half = band_fraction * np.abs(m)
    return Corridor(
        name=name,
        segment=template.segment,
        location=template.location,
        x=np.asarray(x, dtype=float),
        mean=m,
        lower=m - half,
        upper=m + half,
        quantity=template.quantity,
        abscissa=template.abscissa,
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


def provenance_warnings(corridors: Any) -> list[str]:
    """One warning line per kind of non-experimental corridor among ``corridors``."""
    out = []
    for prov in ("reconstructed", "synthetic"):
        names = [c.name for c in corridors if c.provenance == prov]
        if names:
            out.append(
                f"WARNING: {len(names)} corridor(s) are {_PROVENANCE_LABELS[prov]}: "
                f"{', '.join(names)}"
            )
    return out
