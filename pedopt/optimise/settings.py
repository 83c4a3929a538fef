"""Optimiser settings: read a profile of ``configs/optimise.toml`` into checked dataclasses.

The dataclasses and their checks live in :mod:`pedopt.run_settings`, below the run
directory that records them; they are re-exported here for the optimiser's callers.
"""

from __future__ import annotations

import os
from pathlib import Path

from pedopt.config import config_dir, load_toml
from pedopt.errors import UserError
from pedopt.run_settings import (
    MAX_SEED,
    DOESettings,
    NSGA2Settings,
    OptimiseSettings,
    SelectionSettings,
    SimulationSettings,
    TerminationSettings,
    check_settings,
    settings_from_dict,
)


def load_settings(
    profile: str = "default", path: str | os.PathLike | None = None
) -> OptimiseSettings:
    """Read profile ``profile`` of ``configs/optimise.toml`` (or ``path``)."""
    path = Path(path) if path is not None else config_dir() / "optimise.toml"
    data = load_toml(path)
    if profile not in data:
        available = ", ".join(data) or "none (the file has no profile tables)"
        raise UserError(f"{path}: no profile {profile!r}; available: {available}")
    return settings_from_dict(data[profile], profile, f"{path}: [{profile}]")


__all__ = [
    "MAX_SEED",
    "DOESettings",
    "NSGA2Settings",
    "OptimiseSettings",
    "SelectionSettings",
    "SimulationSettings",
    "TerminationSettings",
    "check_settings",
    "load_settings",
    "settings_from_dict",
]
