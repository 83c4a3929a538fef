"""Shared test helpers."""

from __future__ import annotations

from pathlib import Path

from pedopt.optimise.driver import Progress, execute, start_run
from pedopt.optimise.settings import load_settings


def make_quick_run(root: Path, segment: str) -> Path:
    """A finished quick-profile calibration of ``segment`` under ``root``."""
    run = start_run(
        segment, load_settings("quick"), out_dir=root / segment, progress=Progress(False)
    )
    execute(run)
    return run.dir
