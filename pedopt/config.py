"""Locate and read the project's TOML files, rejecting unknown or missing keys early."""

from __future__ import annotations

import os
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from pedopt.errors import UserError
from pedopt.vocab import SEGMENTS


def repo_root() -> Path:
    """The checkout that holds ``configs/`` and ``corridors/`` (the package's parent)."""
    return Path(__file__).resolve().parent.parent


def config_dir() -> Path:
    """The model/optimiser config folder; ``PEDOPT_CONFIGS`` overrides it."""
    return Path(os.environ.get("PEDOPT_CONFIGS", repo_root() / "configs"))


def check_segment(segment: str) -> str:
    """Return ``segment`` if it is a known segment name, else raise a clear error."""
    if segment not in SEGMENTS:
        raise UserError(f"unknown segment {segment!r}; expected one of {', '.join(SEGMENTS)}")
    return segment


def load_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML file, naming the file in any parse error."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such config file")
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: invalid TOML: {exc}") from exc


def check_keys(
    table: Mapping[str, Any],
    where: str,
    required: Iterable[str],
    optional: Iterable[str] = (),
) -> None:
    """Raise if ``table`` lacks a required key or has one that is not expected."""
    required = list(required)
    allowed = set(required) | set(optional)
    missing = [k for k in required if k not in table]
    if missing:
        raise UserError(f"{where}: missing key(s) {', '.join(missing)}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise UserError(
            f"{where}: unknown key(s) {', '.join(unknown)}; "
            f"expected keys: {', '.join(sorted(allowed))}"
        )
