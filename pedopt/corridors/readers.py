"""Read x,y curve files as digitisers, spreadsheets and test rigs export them.

One job: turn a small delimited text file into numbers, whatever its dialect. The field
separator (``;``, tab, ``,`` or whitespace) and the decimal mark (``.`` or ``,``, as in
``12,5;103,2`` from European locales) are detected from the data lines, or set by the
caller. Header lines before the data, ``#`` comments, blank lines, quotes and a UTF-8 BOM
are tolerated. Several named curves side by side in one file (WebPlotDigitizer's "Export
all") are read by :func:`read_datasets`. Every failure is a :class:`CorridorError` naming
the file and line.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pedopt.corridors.format import CorridorError

SEPARATORS: dict[str, str] = {";": "semicolon", "\t": "tab", ",": "comma", " ": "whitespace"}
"""Field separators, keyed by the character (``" "`` means any run of whitespace)."""
DECIMALS: tuple[str, ...] = (".", ",")

_SIDE_BY_SIDE = (
    "; several curves side by side, as WebPlotDigitizer's 'Export all' writes them, are "
    "read by `pedopt corridors import --curves FILE`"
)
_NUMERIC_LINE = re.compile(r"^[\s\d.,;+\-eE\"']+$")
_COMMA_SPACE = re.compile(r",\s")


@dataclass(frozen=True)
class Dialect:
    """How a file writes its numbers."""

    separator: str
    decimal: str

    def describe(self) -> str:
        """E.g. 'semicolon-separated, decimal comma'."""
        mark = "decimal comma" if self.decimal == "," else "decimal point"
        return f"{SEPARATORS[self.separator]}-separated, {mark}"


@dataclass(frozen=True)
class Table:
    """The numeric rows of a file: ``values`` (rows, columns), the header if any."""

    path: Path
    header: list[str] | None
    values: np.ndarray  # NaN for the empty cells of a ``blank=True`` read
    line_numbers: list[int]
    dialect: Dialect
    titles: list[str]  # the other text lines above the data, in file order


def _decode(path: Path) -> str:
    data = path.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        # spreadsheet exports on Windows; every byte decodes, numbers are ASCII anyway
        return data.decode("cp1252", errors="replace")


def _is_numeric(line: str) -> bool:
    return bool(_NUMERIC_LINE.match(line)) and any(ch.isdigit() for ch in line)


def _detect_separator(lines: Sequence[str]) -> str:
    if any(";" in s for s in lines):
        return ";"
    if any("\t" in s for s in lines):
        return "\t"
    if any(_COMMA_SPACE.search(s) for s in lines):
        return ","
    if all(len(s.split()) >= 2 for s in lines):
        return " "
    if any("," in s for s in lines):
        return ","
    return " "


def _split(line: str, separator: str) -> list[str]:
    cells = line.split() if separator == " " else line.split(separator)
    return [c.strip().strip("\"'").strip() for c in cells]


def _detect_decimal(path: Path, rows: Sequence[tuple[int, list[str]]], separator: str) -> str:
    if separator == ",":
        return "."
    has_comma = any("," in c for _, cells in rows for c in cells)
    if not has_comma:
        return "."
    for lineno, cells in rows:
        for c in cells:
            if "," in c and "." in c:
                raise CorridorError(
                    path,
                    f"'{c}' mixes '.' and ','; expected one decimal mark (pass --decimal . or "
                    "--decimal , to say which)",
                    row=f"line {lineno}",
                )
    return ","


def _column_name(names: Sequence[str] | None, j: int) -> str:
    return names[j] if names is not None and j < len(names) else str(j + 1)


def _text_lines(path: Path) -> tuple[list[str], str | None, list[tuple[int, str]]]:
    """(title lines, the header line just above the data, numbered data lines)."""
    header_line: str | None = None
    titles: list[str] = []
    data: list[tuple[int, str]] = []
    for lineno, raw in enumerate(_decode(path).splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if data or _is_numeric(line):
            data.append((lineno, line))  # after the first numeric row every line is data
        else:
            if header_line is not None:
                titles.append(header_line)
            header_line = line
    return titles, header_line, data


def _numbers(
    path: Path,
    lineno: int,
    cells: Sequence[str],
    dialect: Dialect,
    column_names: Sequence[str] | None,
    blank: bool,
) -> np.ndarray:
    """One data row's cells as floats (NaN for an empty cell when ``blank``)."""
    row = np.empty(len(cells))
    for j, cell in enumerate(cells):
        where = {"row": f"line {lineno}", "column": _column_name(column_names, j)}
        if not cell:
            if blank:
                row[j] = math.nan
                continue
            raise CorridorError(
                path,
                f"an empty cell ({dialect.describe()}); expected a number in every "
                f"column{_SIDE_BY_SIDE}",
                **where,
            )
        text = cell.replace(",", ".") if dialect.decimal == "," else cell
        try:
            v = float(text)
        except ValueError:
            raise CorridorError(
                path,
                f"'{cell}' is not a number ({dialect.describe()}); expected numbers "
                "(set --decimal and --separator if the dialect was misread)",
                **where,
            ) from None
        if not math.isfinite(v):
            raise CorridorError(path, f"'{cell}' is not finite; expected a finite number", **where)
        row[j] = v
    return row


def read_table(
    path: str | os.PathLike[str],
    *,
    label: str,
    decimal: str | None = None,
    separator: str | None = None,
    column_names: Sequence[str] | None = None,
    blank: bool = False,
) -> Table:
    """All numeric rows of ``path`` with the header line just above them (if any).

    ``label`` names the file's role in messages (e.g. 'average curve'). ``separator`` is
    one of :data:`SEPARATORS` (``" "`` for whitespace); ``decimal`` ``'.'`` or ``','``.
    Every row must have the same number of fields; ``column_names`` name the columns in
    messages (default: their 1-based numbers). With ``blank`` empty cells (and missing
    trailing ones) read as NaN: curves of different lengths side by side.
    """
    path = Path(path)
    if separator is not None and separator not in SEPARATORS:
        raise CorridorError(
            path, f"separator {separator!r}; expected one of {', '.join(map(repr, SEPARATORS))}"
        )
    if decimal is not None and decimal not in DECIMALS:
        raise CorridorError(path, f"decimal mark {decimal!r}; expected '.' or ','")
    if not path.is_file():
        raise CorridorError(path, f"{label} file not found")
    titles, header_line, data = _text_lines(path)
    if not data:
        raise CorridorError(path, f"{label} file holds no rows of numbers")
    sep = separator or _detect_separator([s for _, s in data if _is_numeric(s)])
    if decimal == "," and sep == ",":
        raise CorridorError(
            path,
            "comma as both separator and decimal mark cannot be read; expected another "
            "separator (--separator ';' or tab or space)",
        )
    split_rows = [(n, _split(s, sep)) for n, s in data]
    dec = decimal or _detect_decimal(path, split_rows, sep)
    width = len(split_rows[0][1])
    if blank:
        width = max(len(cells) for _, cells in split_rows)
        split_rows = [(n, cells + [""] * (width - len(cells))) for n, cells in split_rows]
    values = np.empty((len(split_rows), width))
    dialect = Dialect(sep, dec)
    for i, (lineno, cells) in enumerate(split_rows):
        if len(cells) != width:
            raise CorridorError(
                path,
                f"{len(cells)} values but the first row has {width} ({dialect.describe()}); "
                "expected the same columns on every row",
                row=f"line {lineno}",
            )
        values[i] = _numbers(path, lineno, cells, dialect, column_names, blank)
    header = _split(header_line, sep) if header_line is not None else None
    if header is not None and len(header) != width:
        if blank and len(header) < width:
            header += [""] * (width - len(header))
        else:
            titles.append(header_line)
            header = None  # a title line, not column names
    return Table(path, header, values, [n for n, _ in data], dialect, titles)


def _width_problem(table: Table, width: int, option: str | None) -> str:
    """Why a curve file with ``width`` columns is not an x,y file, and what to pass.

    A header naming the columns means a wider export (time, force, displacement, ...):
    the fix is to pick two by name. A decimal comma is only a likely cause where commas
    separate the fields, so only then is ``--decimal`` named.
    """
    found = f"{width} values per row ({table.dialect.describe()}); expected two columns x,y"
    if table.header is not None and width > 2:
        names = ", ".join(table.header)
        if option is None:
            return f"{found}; the header names {width} columns ({names}): keep two of them"
        return (
            f"{found}; the header names {width} columns ({names}): pick two by name with "
            f"{option} X,Y, e.g. {option} {table.header[0]},{table.header[1]}"
        )
    pick = (
        f", or pick two by name with {option} X,Y after a header line naming them"
        if option is not None and width > 2
        else ""
    )
    if table.dialect.separator == "," and width % 2 == 0:
        return (
            f"{found}{pick} (if the numbers use decimal commas, pass --decimal , and the "
            f"--separator between them){_SIDE_BY_SIDE}"
        )
    return f"{found}{pick}{_SIDE_BY_SIDE if width % 2 == 0 and width > 2 else ''}"


def read_xy(
    path: str | os.PathLike[str],
    *,
    label: str,
    decimal: str | None = None,
    separator: str | None = None,
    columns: tuple[str, str] | None = None,
    min_points: int = 2,
    columns_option: str | None = "--columns",
) -> tuple[np.ndarray, np.ndarray, Dialect]:
    """(x, y, dialect) of a curve file, rows in file order.

    Without ``columns`` the file must have exactly two columns; with ``columns`` (x name,
    y name) the header names them (case-insensitive) and other columns are ignored.
    ``columns_option`` is the caller's option that picks two columns (named in the error
    for a wider file; None where there is none).
    """
    names = ("x", "y") if columns is None else None
    table = read_table(path, label=label, decimal=decimal, separator=separator, column_names=names)
    v = table.values
    if columns is None:
        if v.shape[1] != 2:
            raise CorridorError(
                table.path,
                _width_problem(table, v.shape[1], columns_option),
                row=f"line {table.line_numbers[0]}",
            )
        x, y = v[:, 0], v[:, 1]
    else:
        if table.header is None:
            raise CorridorError(
                table.path,
                f"no header line naming the columns; expected one with {columns[0]!r} and "
                f"{columns[1]!r}",
                row="header",
            )
        names = [h.lower() for h in table.header]
        idx = []
        for want in columns:
            if want.lower() not in names:
                raise CorridorError(
                    table.path,
                    f"no column {want!r}; expected one of {', '.join(table.header)}",
                    row="header",
                )
            idx.append(names.index(want.lower()))
        x, y = v[:, idx[0]], v[:, idx[1]]
    if x.size < min_points:
        raise CorridorError(
            table.path, f"{label} has {x.size} point(s); expected at least {min_points}"
        )
    return x.copy(), y.copy(), table.dialect


def read_datasets(
    path: str | os.PathLike[str],
    *,
    label: str,
    decimal: str | None = None,
    separator: str | None = None,
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], Dialect]:
    """Named x,y curves side by side in one file, as WebPlotDigitizer's 'Export all' writes.

    The layout: a row of dataset names over the first column of each pair, then a row of
    axis names (``X,Y,X,Y,...``), then the numbers, with empty cells below a curve that
    ends early. Returns ``{name: (x, y)}`` in file order (names as written) and the
    dialect. A row with only one of a pair's cells filled is refused.
    """
    table = read_table(path, label=label, decimal=decimal, separator=separator, blank=True)
    v = table.values
    filled = ~np.all(np.isnan(v), axis=0)
    width = int(np.nonzero(filled)[0].max()) + 1  # a trailing separator leaves empty columns
    if width < 2 or width % 2:
        raise CorridorError(
            table.path,
            f"{width} columns with numbers; expected x,y pairs, one per curve "
            "(WebPlotDigitizer 'Export all')",
        )
    if table.header is None or not table.titles:
        raise CorridorError(
            table.path,
            "expected a row of dataset names above a row of axis names (X,Y,X,Y...), as "
            "WebPlotDigitizer's 'Export all' writes them",
            row="header",
        )
    names_row = _split(table.titles[-1], table.dialect.separator) + [""] * width
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for j in range(0, width, 2):
        name = names_row[j]
        if not name:
            raise CorridorError(
                table.path, f"no dataset name over columns {j + 1}-{j + 2}", row="header"
            )
        if name.lower() in (n.lower() for n in curves):
            raise CorridorError(table.path, f"dataset name {name!r} appears twice", row="header")
        x, y = v[:, j], v[:, j + 1]
        half = np.isnan(x) != np.isnan(y)
        if half.any():
            lineno = table.line_numbers[int(np.argmax(half))]
            raise CorridorError(
                table.path,
                f"dataset {name!r} has an x without its y (or a y without its x); expected "
                "both cells of a pair filled, or both empty",
                row=f"line {lineno}",
            )
        keep = ~np.isnan(x)
        if keep.sum() < 2:
            raise CorridorError(
                table.path, f"dataset {name!r} has {int(keep.sum())} point(s); expected 2 or more"
            )
        curves[name] = (x[keep].copy(), y[keep].copy())
    return curves, table.dialect


def sorted_unique(
    path: str | os.PathLike[str], x: np.ndarray, y: np.ndarray, label: str
) -> tuple[np.ndarray, np.ndarray]:
    """Points sorted by x with duplicated x averaged (digitised curves come in any order)."""
    ux, inverse = np.unique(x, return_inverse=True)
    uy = np.bincount(inverse, weights=y) / np.bincount(inverse)
    if ux.size < 2:
        raise CorridorError(path, f"{label} has fewer than 2 distinct x values")
    return ux, uy
