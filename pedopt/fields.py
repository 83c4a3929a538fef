"""Reading the fields of pedopt's input files: ground floor, imports only :mod:`pedopt.errors`.

The model, rig and study readers take every value through these helpers, so each
rule is written once and each error has the form ``<file>: <field>: <rule>``.
Lengths are written in millimetres in every file; :func:`length_mm` checks each
against a plausible range for what it describes and says so when the value looks
like metres (or centimetres) instead.
"""

from __future__ import annotations

from difflib import get_close_matches
from pathlib import Path
from typing import Any

import numpy as np

from pedopt.errors import UserError

MM = 1e-3


class ModelFileError(UserError):
    """A model, rig or study file breaks a rule: ``<file>: <field>: <rule>``."""

    def __init__(self, path: str | Path, where: str, rule: str) -> None:
        self.path, self.where, self.rule = str(path), where, rule
        super().__init__(f"{path}: {where}: {rule}" if where else f"{path}: {rule}")


def did_you_mean(word: str, options: list[str] | tuple[str, ...]) -> str:
    """`` (did you mean 'x'?)`` for a near miss among ``options``, else ``''``."""
    close = get_close_matches(word, list(options), n=1, cutoff=0.75)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_fields(
    table: Any,
    path: Path | str,
    where: str,
    required: list[str],
    optional: list[str] | tuple[str, ...] = (),
) -> dict[str, Any]:
    """``table`` as a dict with every required field and no unknown one, else an error."""
    if not isinstance(table, dict):
        raise ModelFileError(path, where, f"expected a table, got {type(table).__name__}")
    missing = [k for k in required if k not in table]
    if missing:
        raise ModelFileError(path, where, f"missing field(s) {', '.join(missing)}")
    allowed = sorted(set(required) | set(optional))
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        named = ", ".join(f"{u}{did_you_mean(u, allowed)}" for u in unknown)
        raise ModelFileError(
            path, where, f"unknown field(s) {named}; expected {', '.join(allowed)}"
        )
    return table


def number(value: Any, path: Path | str, where: str, *, positive: bool = False) -> float:
    """A finite number (and > 0 when ``positive``), else an error naming the field."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ModelFileError(path, where, f"{value!r} is not a number")
    v = float(value)
    if not np.isfinite(v) or (positive and not v > 0):
        raise ModelFileError(
            path, where, f"{v:g} is invalid; expected a finite number{' > 0' if positive else ''}"
        )
    return v


def vector(value: Any, n: int, path: Path | str, where: str) -> np.ndarray:
    """``n`` finite numbers, else an error naming the field."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.empty(0)
    if (
        arr.shape != (n,)
        or not np.all(np.isfinite(arr))
        or any(isinstance(v, bool) or not isinstance(v, int | float) for v in value)
    ):
        raise ModelFileError(path, where, f"expected {n} finite numbers, got {value!r}")
    return arr


def numbers(value: Any, path: Path | str, where: str) -> np.ndarray:
    """A list (or table of rows) of finite numbers as floats, else an error naming the field."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelFileError(path, where, f"expected numbers, got {value!r}") from None
    if arr.ndim == 0 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ModelFileError(path, where, f"expected a list of finite numbers, got {value!r}")
    return arr


def choice(value: Any, options: tuple[str, ...], path: Path | str, where: str) -> str:
    """One of ``options``, else an error listing them (with a near miss named)."""
    if not isinstance(value, str) or value not in options:
        hint = did_you_mean(value, options) if isinstance(value, str) else ""
        raise ModelFileError(path, where, f"{value!r}{hint}; expected one of {', '.join(options)}")
    return value


def units_hint(value_mm: float, low_mm: float, high_mm: float) -> str:
    """Why a length outside ``[low_mm, high_mm]`` may be: it reads right in m or cm."""
    for unit, factor in (("metres", 1000.0), ("centimetres", 10.0)):
        if value_mm != 0 and low_mm <= abs(value_mm) * factor <= high_mm:
            return f" (it looks like {unit}: lengths in these files are in mm)"
    return ""


def length_mm(
    value: Any,
    path: Path | str,
    where: str,
    low_mm: float,
    high_mm: float,
    *,
    zero_ok: bool = False,
    signed: bool = False,
) -> float:
    """A length written in mm, checked against its plausible range, returned in metres.

    ``low_mm``-``high_mm`` bounds the magnitude (``signed``: either sign allowed);
    ``zero_ok`` admits exactly 0 (an inset or gap that is absent). The ranges are
    stated by each reader for what the length describes.
    """
    v = number(value, path, where)
    if v < 0 and not signed:
        raise ModelFileError(path, where, f"{v:g} mm; expected a length >= 0 mm")
    if (zero_ok and v == 0) or low_mm <= abs(v) <= high_mm:
        return v * MM
    what = f"{low_mm:g} to {high_mm:g} mm{' in magnitude' if signed else ''}"
    zero = " (or 0)" if zero_ok else ""
    raise ModelFileError(
        path,
        where,
        f"{v:g} mm is implausible; expected {what}{zero}{units_hint(v, low_mm, high_mm)}",
    )


def lengths_mm(
    value: Any,
    n: int,
    path: Path | str,
    where: str,
    low_mm: float,
    high_mm: float,
    *,
    zero_ok: bool = False,
) -> np.ndarray:
    """``n`` lengths in mm (each checked as :func:`length_mm`), returned in metres."""
    arr = vector(value, n, path, where)
    return np.array(
        [
            length_mm(float(v), path, f"{where}[{i}]", low_mm, high_mm, zero_ok=zero_ok)
            for i, v in enumerate(arr)
        ]
    )
