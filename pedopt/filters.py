"""SAE J211 channel-frequency-class (CFC) filtering of measured signals.

J211-1 specifies a 2-pole Butterworth low-pass run forward and backward (so
4-pole, phaseless) with the analogue corner at 2.0775 x CFC; CFC 180 is
3 dB down near 300 Hz.

The ends are padded as a test channel is: the record is taken to have been at rest at
its first value before it starts (J211 practice filters through pre-time-zero data of
the specimen at rest, so a channel that starts at zero does not start the filtered
curve away from zero), and to carry on its last trend after it ends (an odd reflection
over :data:`END_PAD_TIME_CONSTANTS` of the filter's time constants).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter, lfilter_zi

from pedopt.errors import UserError

J211_CLASSES: tuple[int, ...] = (60, 180, 600, 1000)
"""The channel frequency classes SAE J211-1 defines (Table 1); another number is a typo."""
END_PAD_TIME_CONSTANTS = 5.0
"""Length of the odd reflection after the record, in time constants of one pass's poles
(assumption: their envelope has fallen to e^-5, under 1 %, by the record's end)."""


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


def time_constant_samples(a: np.ndarray) -> float:
    """Decay time of one pass's pole pair, in samples (the envelope falls by e per this)."""
    return float(-1.0 / np.log(np.sqrt(a[2])))


def cfc_filter(signal: np.ndarray, dt: float, cfc: float, axis: int = -1) -> np.ndarray:
    """Phaseless CFC filtering along ``axis`` (``cfc = 0`` returns the signal unchanged).

    The forward pass starts in its steady state at the first value, which is exactly what
    a pre-run of any length at rest at that value gives; the record is extended past its
    end by an odd reflection about its last value, and the backward pass starts in its
    steady state at the end of that extension.
    """
    x = np.asarray(signal, dtype=float)
    if cfc == 0:
        return x
    b, a = cfc_coefficients(cfc, dt)
    x = np.moveaxis(x, axis, -1)
    n = x.shape[-1]
    if n < 2:
        return np.moveaxis(x.copy(), -1, axis)
    m = int(min(n - 1, np.ceil(END_PAD_TIME_CONSTANTS * time_constant_samples(a))))
    tail = 2.0 * x[..., -1:] - x[..., ::-1][..., 1 : m + 1]
    extended = np.concatenate([x, tail], axis=-1)
    zi = lfilter_zi(b, a)
    forward, _ = lfilter(b, a, extended, zi=zi * extended[..., :1])
    backward, _ = lfilter(b, a, forward[..., ::-1], zi=zi * forward[..., -1:])
    return np.moveaxis(backward[..., ::-1][..., :n], -1, axis)
