"""f1 and f2 on asymmetric hand-made curves whose answers are worked out by hand.

Constant offsets give the same number for an RMS and a mean absolute error, and
identical configurations give the same number for a mean and a max; every case
here is built so that the documented formula and its plausible slips differ.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from simcases import hand_made_result

from pedopt.corridors import load_corridors, synthetic_corridor
from pedopt.objectives import ObjectiveSettings, combine, corridor_fit, ratio_error

GRID_MM = np.arange(0.0, 41.0, 5.0)  # 0, 5, ..., 40 mm: 9 points
# 200 (d / 40)^2: 0, 3.125, 12.5, 28.125, 50, 78.125, 112.5, 153.125, 200 Nm
MEAN = 200.0 * (GRID_MM / 40.0) ** 2


@pytest.fixture(scope="module")
def corridor():
    template = load_corridors(segment="leg")["leg_mid_span"]
    return synthetic_corridor("leg_mid_span", GRID_MM, MEAN, template=template, band_fraction=0.1)


# ------------------------------------------------------------------ f1


def test_f1_is_the_rms_not_the_mean_absolute_error(corridor):
    # sampled on the corridor's own grid, so the resampling is exact
    error = np.array([0.0, 0.0, 3.0, -4.0, 0.0, 12.0, 0.0, 0.0, -2.0])
    fit = corridor_fit(GRID_MM / 1e3, (MEAN + error)[None, :], corridor)
    # RMS = sqrt((9 + 16 + 144 + 4) / 9) = sqrt(173 / 9) = 4.38432 Nm
    # (the mean absolute error would be 21 / 9 = 2.33333 Nm, the max 12 Nm)
    assert fit["rms_Nm"][0] == pytest.approx(math.sqrt(173 / 9), rel=1e-12)
    assert fit["rms_Nm"][0] == pytest.approx(4.384315, rel=1e-6)
    # normalised by the corridor's peak average moment, 200 Nm
    assert fit["nrms"][0] == pytest.approx(4.384315 / 200.0, rel=1e-6)
    # band +-10 % of the mean: +3 at 12.5 (+-1.25), -4 at 28.125 (+-2.8125) and +12 at
    # 78.125 (+-7.8125) fall outside; -2 at 200 (+-20) and the exact points are inside
    assert fit["inside"][0] == pytest.approx(6 / 9)


def test_f1_of_a_proportional_error_between_grid_points(corridor):
    # a history twice as fine as the grid: on it, +5 % of the mean at every point
    d = np.arange(0.0, 40.01, 2.5)
    sim = 1.05 * 200.0 * (d / 40.0) ** 2
    fit = corridor_fit(d / 1e3, sim[None, :], corridor)
    # the grid points are samples of the history: error 0.05 * MEAN, RMS 0.05 * RMS(MEAN)
    # sum(MEAN^2) = 85664.0625, so RMS(MEAN) = sqrt(85664.0625 / 9) = 97.5608
    assert fit["rms_Nm"][0] == pytest.approx(0.05 * math.sqrt(85664.0625 / 9), rel=1e-12)
    assert fit["inside"][0] == 1.0


def test_f1_and_f2_are_means_over_configurations_not_maxima():
    per_config = {
        "a": {"nrms": np.array([0.02, 0.30]), "ratio_error": np.array([0.10, 0.00])},
        "b": {"nrms": np.array([0.08, 0.06]), "ratio_error": np.array([0.40, 0.20])},
        "c": {"nrms": np.array([0.05, 0.09]), "ratio_error": np.array([0.10, 0.70])},
    }
    F = combine(per_config)
    # design 0: f1 (0.02 + 0.08 + 0.05) / 3 = 0.05 (max 0.08); f2 0.6 / 3 = 0.2 (max 0.4)
    # design 1: f1 (0.30 + 0.06 + 0.09) / 3 = 0.15 (max 0.30); f2 0.9 / 3 = 0.3 (max 0.7)
    np.testing.assert_allclose(F, [[0.05, 0.2], [0.15, 0.3]], rtol=1e-12)


# ------------------------------------------------------------------ f2


def test_f2_peak_is_taken_within_the_corridor_range(corridor):
    # a history running 4 mm past the corridor's 40 mm end, as the simulator's travel
    # margin does; the moment peaks at 25 mm in range and climbs higher beyond 40 mm
    d_mm = np.arange(0.0, 45.0, 1.0)
    moment = np.interp(d_mm, [0, 25, 40, 41, 44], [0, 150, 120, 200, 300])[None, :]
    s = len(d_mm)
    elastic = np.ones((1, s, 3))
    damping = 0.69 * elastic  # ratio 1.69 everywhere but the two samples below
    elastic[0, 25] = [100.0, 50.0, 20.0]
    damping[0, 25] = [69.0, 50.0, 20.0]  # ratios 1.69, 2.0, 2.0
    elastic[0, 44] = [100.0, 100.0, 100.0]
    damping[0, 44] = [0.0, 0.0, 0.0]  # ratios 1.0: 0.69 each, at the out-of-range maximum
    out = ratio_error(
        hand_made_result(d_mm / 1e3, moment, elastic, damping), corridor, ObjectiveSettings()
    )
    assert out["peak_index"][0] == 25
    # (|1.69 - 1.69| + |2.0 - 1.69| + |2.0 - 1.69|) / 3 = 0.62 / 3
    assert out["ratio_error"][0] == pytest.approx(0.62 / 3, rel=1e-12)


def test_f2_share_is_measured_against_the_largest_elastic_torque(corridor):
    s = 9
    d = GRID_MM / 1e3
    moment = np.tile(MEAN, (2, 1))  # peak at the last sample
    elastic = np.ones((2, s, 3))
    damping = 0.69 * elastic
    # design 0: 8 Nm is under 10 % of the largest (100 Nm) but over 10 % of the
    # mean torque (69.3 Nm): it must not count
    elastic[0, -1] = [100.0, 100.0, 8.0]
    damping[0, -1] = [69.0, 100.0, 8.0]  # ratios 1.69, 2.0, (2.0)
    # design 1, sagging (negative torques): -20 Nm is exactly 10 % of the largest
    # |-200| and counts ("at least"); -19.9 Nm is under it
    elastic[1, -1] = [-200.0, -20.0, -19.9]
    damping[1, -1] = [-138.0, -30.0, -100.0]  # ratios 1.69, 2.5, (6.03)
    settings = ObjectiveSettings(ratio_min_share=0.1)
    out = ratio_error(hand_made_result(d, moment, elastic, damping), corridor, settings)
    assert out["peak_index"].tolist() == [s - 1, s - 1]
    # design 0: (0 + 0.31) / 2 = 0.155 (counting the 8 Nm restraint gives 0.62 / 3)
    # design 1: (0 + |2.5 - 1.69|) / 2 = 0.405
    np.testing.assert_allclose(out["ratio_error"], [0.155, 0.405], rtol=1e-12)
    assert np.isnan(out["ratio"][0, 2]) and np.isnan(out["ratio"][1, 2])
    np.testing.assert_allclose(out["ratio"][1, :2], [1.69, 2.5], rtol=1e-12)
