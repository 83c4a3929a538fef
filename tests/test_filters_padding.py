"""The CFC filter's ends: at rest before the record (as J211 pre-time-zero data), trend after.

A channel that is zero at t = 0 must not start its filtered curve away from zero: scipy's
default odd padding (9 samples) started a fast CFC 1000 force rise about 8 % of its peak
below zero, as a tibia fit once did at about -300 N.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import filtfilt

from pedopt.filters import cfc_coefficients, cfc_filter, time_constant_samples

PRE_RINGING = 0.04
"""Largest dip below zero allowed, as a fraction of the signal's peak: the phaseless 4-pole
Butterworth itself dips 3.4 % of a step's height before it, whatever the padding."""

# (CFC, sample interval): the objective's default and a short, fast test's channel
CASES = [(180, 1e-4), (1000, 1e-5), (60, 1e-4)]


def _tau(cfc: float, dt: float) -> int:
    return int(np.ceil(time_constant_samples(cfc_coefficients(cfc, dt)[1])))


def _at_rest_reference(x: np.ndarray, dt: float, cfc: float) -> np.ndarray:
    """scipy's filtfilt on the record with a long stretch at rest before it (50 time
    constants: its own padding is then far from the samples compared)."""
    lead = 50 * _tau(cfc, dt)
    padded = np.concatenate([np.full(lead, x[0]), x])
    b, a = cfc_coefficients(cfc, dt)
    return filtfilt(b, a, padded)[lead:]


@pytest.mark.parametrize(("cfc", "dt"), CASES)
def test_start_is_what_a_long_pre_run_at_rest_gives(cfc, dt):
    rng = np.random.default_rng(3)
    x = np.concatenate([[0.0], np.cumsum(rng.normal(size=1999))])
    y = cfc_filter(x, dt, cfc)
    ref = _at_rest_reference(x, dt, cfc)
    # the ends differ (the reference sees scipy's end padding); 1800 samples, at least 100
    # time constants, leave no trace of them at the start
    start = slice(0, 200)
    assert np.max(np.abs(y[start] - ref[start])) <= 1e-9 * np.ptp(x)


@pytest.mark.parametrize(("cfc", "dt"), CASES)
def test_step_after_rest_starts_at_zero_and_dips_only_as_the_filter_does(cfc, dt):
    n, at = 600, 8 * _tau(cfc, dt)
    x = np.where(np.arange(n) >= at, 1000.0, 0.0)
    y = cfc_filter(x, dt, cfc)
    assert abs(y[0]) <= 1e-3 * 1000.0
    assert y.min() >= -PRE_RINGING * 1000.0
    assert y[-1] == pytest.approx(1000.0, rel=1e-6)


@pytest.mark.parametrize(("cfc", "dt"), CASES)
@pytest.mark.parametrize("rise", [3, 10, 30])
def test_fast_rise_from_zero_with_a_fracture_never_starts_below_zero(cfc, dt, rise):
    # a force rising from zero at contact to its peak in `rise` samples, then a fracture
    # dropping it to a tenth within two samples (the 6 m/s tibia tests' shape)
    k = np.arange(max(4 * rise, 60))
    x = 1000.0 * np.where(k <= rise, k / rise, np.maximum(1.0 - (k - rise) / 2.0, 0.1))
    y = cfc_filter(x, dt, cfc)
    assert y.min() >= -PRE_RINGING * 1000.0, f"dips to {y.min():.1f} N"
    # the start: between the raw start and the most the raw signal reaches within one
    # filter time constant (the filter cannot report at t = 0 what comes later)
    reach = x[: _tau(cfc, dt) + 1].max()
    assert 0.0 <= y[0] <= reach, f"starts at {y[0]:.1f} N"


@pytest.mark.parametrize(("cfc", "dt"), CASES)
def test_fast_ramp_with_ringing_starts_within_its_first_time_constant(cfc, dt):
    k = np.arange(300)
    rise = 10
    x = np.minimum(k / rise, 1.0) * 1000.0 * (1 + 0.3 * np.sin(2 * np.pi * 3000.0 * k * dt))
    y = cfc_filter(x, dt, cfc)
    assert y.min() >= -PRE_RINGING * 1000.0
    assert 0.0 <= y[0] <= x[: _tau(cfc, dt) + 1].max()


def test_end_follows_the_trend():
    # a straight line leaves the filter unchanged away from its start (where it left rest)
    # and at its end (scipy's 9-sample odd padding ended this one 2.4 % of its range low)
    dt, cfc = 1e-4, 60
    x = np.linspace(0.0, 1.0, 400)
    y = cfc_filter(x, dt, cfc)
    assert y[-1] == pytest.approx(1.0, abs=1e-3)
    tau = _tau(cfc, dt)
    inside = slice(10 * tau, 400 - 5 * tau)  # the kink at rest has decayed by e^-10 there
    np.testing.assert_allclose(y[inside], x[inside], atol=1e-5)


def test_axis_and_short_records():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(3, 120))
    np.testing.assert_array_equal(
        cfc_filter(x, 1e-4, 180, axis=1), cfc_filter(x.T, 1e-4, 180, axis=0).T
    )
    np.testing.assert_array_equal(cfc_filter(np.array([2.5]), 1e-4, 180), [2.5])
    assert cfc_filter(np.zeros(2), 1e-4, 180).shape == (2,)
