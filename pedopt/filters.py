"""SAE J211 channel-frequency-class (CFC) filtering of measured signals.

J211-1 specifies a 2-pole Butterworth low-pass run forward and backward (so
4-pole, phaseless) with the analogue corner at 2.0775 x CFC; CFC 180 is
3 dB down near 300 Hz.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import filtfilt

from pedopt.errors import UserError

J211_CLASSES: tuple[int, ...] = (60, 180, 600, 1000)
"""The channel frequency classes SAE J211-1 defines (Table 1); another number is a typo."""


def check_cfc(cfc: object, where: str) -> float:
    """``cfc`` as 0 (no filtering) or one of the J211 classes, else a one-line error."""
    if isinstance(cfc, bool) or not isinstance(cfc, int | float) or cfc not in (0, *J211_CLASSES):
        classes = ", ".join(str(c) for c in J211_CLASSES)
        value = f"{where} {cfc:g}:" if where.startswith("--") else f"{where} = {cfc!r};"
        raise UserError(f"{value} expected an SAE J211 class ({classes}) or 0 (raw)")
    return float(cfc)


def cfc_coefficients(cfc: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Digital (b, a) of one pass of the J211 filter for sample interval ``dt``."""
    if not cfc > 0:
        raise UserError(f"cfc = {cfc!r}; expected a positive channel frequency class")
    if not 0 < dt < 1.0 / (4.0 * 2.0775 * cfc):
        raise UserError(
            f"sample interval {dt!r} s is too coarse for CFC {cfc:g}; expected "
            f"< {1.0 / (4.0 * 2.0775 * cfc):.3g} s"
        )
    wd = 2.0 * np.pi * cfc * 2.0775
    wa = np.tan(wd * dt / 2.0)
    s2 = np.sqrt(2.0)
    den = 1.0 + s2 * wa + wa * wa
    a0 = wa * wa / den
    b1 = -2.0 * (wa * wa - 1.0) / den
    b2 = (-1.0 + s2 * wa - wa * wa) / den
    return np.array([a0, 2.0 * a0, a0]), np.array([1.0, -b1, -b2])


def cfc_filter(signal: np.ndarray, dt: float, cfc: float, axis: int = -1) -> np.ndarray:
    """Phaseless CFC filtering along ``axis`` (``cfc = 0`` returns the signal unchanged)."""
    x = np.asarray(signal, dtype=float)
    if cfc == 0:
        return x
    b, a = cfc_coefficients(cfc, dt)
    return filtfilt(b, a, x, axis=axis)
