"""Synthetic raw test channels for the corridor-building tests: nothing here is measured.

A force-displacement channel that starts before contact with a known offset and noise,
rises from a known onset along a known curve, fractures at a known travel and runs on
after it; :func:`write_folder` writes a specimen folder of such channels with its
``metadata.csv``. Used by ``test_build_prepare.py`` (and any test of the raw-file route).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

STEP_MM = 0.05  # sample spacing of the displacement channel
FAIL_U_MM = 15.0  # travel from contact to fracture
NOISE_N = 5.0
THRESHOLD_N = 100.0


def shape(u: np.ndarray) -> np.ndarray:
    """Known loading curve (fraction of the peak) against travel since contact u (mm)."""
    v = np.clip(u, 0.0, None) / FAIL_U_MM
    rise = 0.5 * v + 0.5 * v**2
    after = 0.35 * np.exp(-(np.clip(u, FAIL_U_MM, None) - FAIL_U_MM) / 2.0)
    return np.where(u <= FAIL_U_MM, rise, after)


def raw_channel(
    rng: np.random.Generator, onset: float, offset: float, peak: float, *, spike: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Displacement from the trigger (mm) and force (N) with offset, noise, fracture."""
    x = np.arange(0.0, onset + FAIL_U_MM + 6.0, STEP_MM)
    y = offset + peak * shape(x - onset) + NOISE_N * rng.normal(size=x.size)
    if spike:  # a start-up artefact well above the threshold, before contact
        y[3:9] += 3.0 * THRESHOLD_N
    return x, y


def write_folder(
    folder: Path,
    channels: dict[str, tuple[np.ndarray, ...]],
    *,
    header: str = "displacement_mm,force_N",
    meta_extra: dict[str, str] | None = None,
    meta_name: str = "metadata.csv",
) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    extra_cols = f",{meta_extra['__header__']}" if meta_extra else ""
    meta = [f"specimen,mass_kg{extra_cols}"]
    for sid, cols in channels.items():
        rows = [header] + [",".join(f"{v:.6f}" for v in r) for r in zip(*cols, strict=True)]
        (folder / f"{sid}.csv").write_text("\n".join(rows) + "\n")
        meta.append(f"{sid},75" + (f",{meta_extra[sid]}" if meta_extra else ""))
    (folder / meta_name).write_text("\n".join(meta) + "\n")
    return folder
