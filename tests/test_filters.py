"""SAE J211 CFC filter: passes slow signals, removes ringing, phaseless."""

from __future__ import annotations

import numpy as np
import pytest

from pedopt.filters import cfc_filter

DT = 1e-4


def _gain(freq_hz: float, cfc: float) -> float:
    t = np.arange(0, 0.2, DT)
    x = np.sin(2 * np.pi * freq_hz * t)
    y = cfc_filter(x, DT, cfc)
    mid = slice(len(t) // 4, 3 * len(t) // 4)  # away from the ends
    return float(np.std(y[mid]) / np.std(x[mid]))


def test_passes_low_frequencies_and_blocks_high():
    assert _gain(10.0, 180) == pytest.approx(1.0, abs=0.01)
    assert _gain(1500.0, 180) < 0.05


def test_corner_is_where_j211_puts_it():
    # J211: CFC 180 is about 3 dB down near 300 Hz (1.667 x CFC)
    assert 0.6 < _gain(300.0, 180) < 0.8


def test_phaseless_and_zero_cfc_is_identity():
    t = np.arange(0, 0.05, DT)
    x = np.exp(-(((t - 0.025) / 0.004) ** 2))
    y = cfc_filter(x, DT, 180)
    assert abs(np.argmax(y) - np.argmax(x)) <= 1
    np.testing.assert_array_equal(cfc_filter(x, DT, 0), x)


def test_bad_arguments():
    with pytest.raises(ValueError, match="cfc"):
        cfc_filter(np.zeros(50), DT, -1)
    with pytest.raises(ValueError, match="too coarse"):
        cfc_filter(np.zeros(50), 1e-2, 180)
