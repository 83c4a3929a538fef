"""Objectives on hand-made curves with known errors."""

from __future__ import annotations

import numpy as np
import pytest
from simcases import hand_made_result

from pedopt.corridors import load_corridors, synthetic_corridor
from pedopt.objectives import (
    ObjectiveSettings,
    combine,
    configuration_metrics,
    corridor_fit,
    measured_channel,
    metric_names,
    rate_designs,
    ratio_error,
    resample,
)
from pedopt.sim.types import DIVERGED, OK


@pytest.fixture(scope="module")
def corridor():
    template = load_corridors(segment="leg")["leg_mid_span"]
    d = np.linspace(0.0, 40.0, 81)
    return synthetic_corridor(
        "leg_mid_span", d, 200.0 * (d / 40.0) ** 2, template=template, band_fraction=0.1
    )


def test_resample_is_linear_interpolation():
    d = np.array([0.0, 1.0, 3.0])
    m = np.array([[0.0, 10.0, 30.0], [5.0, 5.0, 5.0]])
    out = resample(d, m, np.array([0.5, 2.0, 3.0, 4.0]))
    np.testing.assert_allclose(out[:, :3], [[5.0, 20.0, 30.0], [5.0, 5.0, 5.0]])
    assert np.all(np.isnan(out[:, 3]))  # beyond the history: not covered


def test_exact_curve_has_zero_error_and_is_inside(corridor):
    d = corridor.deflection_m
    fit = corridor_fit(d, corridor.mean_Nm[None, :], corridor)
    assert fit["nrms"][0] == pytest.approx(0.0, abs=1e-12)
    assert fit["inside"][0] == 1.0


def test_offset_curve_has_known_rms(corridor):
    d = np.linspace(0.0, 0.042, 400)
    mean = np.interp(d * 1e3, corridor.deflection_mm, corridor.mean_Nm)
    fit = corridor_fit(d, np.vstack([mean + 6.0, mean - 20.0]), corridor)
    np.testing.assert_allclose(fit["rms_Nm"], [6.0, 20.0], rtol=1e-3)
    np.testing.assert_allclose(fit["nrms"], [6.0 / 200.0, 20.0 / 200.0], rtol=1e-3)
    # band is +-10% of the mean: a -20 Nm offset leaves it wherever mean < 200 Nm
    assert fit["inside"][1] < 0.05


def test_ratio_error_at_peak_moment(corridor):
    s = 50
    d = np.linspace(0.0, 0.042, s)
    moment = np.tile(np.sin(np.linspace(0, 3.0, s)), (2, 1)) * 100  # peak at sample ~26
    peak = int(np.argmax(moment[0] * (d <= corridor.max_deflection_m)))
    elastic = np.zeros((2, s, 3))
    damping = np.zeros((2, s, 3))
    elastic[:, peak] = [[100.0, 50.0, 5.0], [100.0, 100.0, 100.0]]
    damping[:, peak] = [[69.0, 50.0, 100.0], [0.0, 69.0, 169.0]]
    res = hand_made_result(d, moment, elastic, damping, [OK, OK])
    out = ratio_error(res, corridor, ObjectiveSettings(ratio_min_share=0.1))
    # design 0: restraint 3 (5 Nm < 10% of 100 Nm) is ignored: |1.69-1.69|, |2.0-1.69|
    assert out["ratio_error"][0] == pytest.approx((0.0 + 0.31) / 2)
    assert out["ratio_error"][1] == pytest.approx((0.69 + 0.0 + 1.0) / 3)


def test_diverged_design_gets_finite_penalty(corridor):
    d = corridor.deflection_m
    s = len(d)
    moment = np.vstack([corridor.mean_Nm, corridor.mean_Nm])
    moment[1, 30:] = np.nan
    el = np.ones((2, s, 3))
    res = hand_made_result(d, moment, el, 0.69 * el, [OK, DIVERGED])
    settings = ObjectiveSettings(penalty=7.0)
    m = configuration_metrics(res, corridor, settings)
    assert m["nrms"][0] == pytest.approx(0.0, abs=1e-9)
    assert m["ratio_error"][0] == pytest.approx(0.0, abs=1e-9)
    assert m["nrms"][1] == 7.0 and m["ratio_error"][1] == 7.0 and m["inside"][1] == 0.0
    F = combine({"a": m, "b": m})
    assert np.all(np.isfinite(F)) and F.shape == (2, 2)


def test_incomplete_history_is_penalised(corridor):
    d = np.linspace(0.0, 0.030, 40)  # stops short of the corridor's 40 mm end
    mean = np.interp(d * 1e3, corridor.deflection_mm, corridor.mean_Nm)
    el = np.ones((1, 40, 3))
    res = hand_made_result(d, mean[None, :], el, 0.69 * el, [OK])
    m = configuration_metrics(res, corridor, ObjectiveSettings())
    assert m["failed"][0] and m["nrms"][0] == ObjectiveSettings().penalty


def test_settings_validation():
    with pytest.raises(ValueError, match="target_ratio"):
        ObjectiveSettings(target_ratio=0.0)
    with pytest.raises(ValueError, match="ratio_min_share"):
        ObjectiveSettings(ratio_min_share=1.5)


def test_objective_filters_the_measured_moment(corridor):
    """Ringing well above CFC 180 is not scored; the same ringing unfiltered is."""
    d = np.linspace(0.0, 0.042, 421)  # samples 0.1 mm (1e-4 s) apart
    t = np.arange(len(d)) * 1e-4
    mean = np.interp(d * 1e3, corridor.deflection_mm, corridor.mean_Nm)
    ringing = 30.0 * np.sin(2 * np.pi * 1700.0 * t + 0.3)
    moment = (mean + ringing)[None, :]
    el = np.ones((1, len(d), 3))
    res = hand_made_result(d, moment, el, 0.69 * el, [OK])
    res.time = t
    raw = configuration_metrics(res, corridor, ObjectiveSettings(moment_filter_cfc=0))
    filtered = configuration_metrics(res, corridor, ObjectiveSettings(moment_filter_cfc=180))
    assert raw["nrms"][0] > 0.09  # 30 / sqrt(2) / 200
    assert filtered["nrms"][0] < 0.01


# ----------------------------------------------------------------- quantities and ratings


def _force_time_corridor(t_ms, force_N, template):
    from pedopt.corridors import Corridor

    return Corridor(
        name="leg_mid_span",
        segment="leg",
        location="mid_span",
        x=t_ms,
        mean=force_N,
        lower=0.9 * force_N,
        upper=1.1 * force_N,
        quantity="force",
        abscissa="time",
        ram_speed_m_s=1.5,
        ram_position=0.5,
        failure_moment_Nm=template.failure_moment_Nm,
        risk50_moment_Nm=template.risk50_moment_Nm,
        bottoming_out_mm=24.0,
        citation="test",
        provenance="synthetic",
    )


def test_force_time_corridor_compares_the_ram_force(corridor):
    # 1.5 m/s: 40 mm in 26.7 ms; the force history is not the moment history
    t = np.arange(0, 300) * 1e-4
    d = 1.5 * t
    force = 4000.0 * (t / t[-1]) ** 1.5
    moment = 200.0 * (d / 0.04) ** 2
    el = np.ones((1, t.size, 3))
    res = hand_made_result(d, moment[None, :], el, 0.69 * el, [OK])
    res.time = t
    res.ram_force = force[None, :]
    t_ms = np.linspace(0.0, 26.0, 53)
    c = _force_time_corridor(t_ms, np.interp(t_ms, t * 1e3, force), corridor)
    assert c.columns == ("time_ms", "mean_N", "lower_N", "upper_N")
    assert c.max_deflection_mm == pytest.approx(39.0)  # ram travel at 26 ms
    m = configuration_metrics(res, c, ObjectiveSettings())
    assert m["nrms"][0] == pytest.approx(0.0, abs=1e-9) and m["inside"][0] == 1.0
    res.ram_force = 1.2 * force[None, :]
    m = configuration_metrics(res, c, ObjectiveSettings())
    assert m["nrms"][0] > 0.05 and m["inside"][0] < 1.0
    x, values = measured_channel(res, "force", "time", 0.0)
    np.testing.assert_array_equal(x, t)
    np.testing.assert_array_equal(values, res.ram_force)


@pytest.fixture(scope="module")
def package():
    return pytest.importorskip("objective_rating_metrics.rating")


def test_rating_of_hand_made_curves(corridor, package):
    """Identical curve 1.0; 10 % magnitude error lowers magnitude, corridor and slope only."""
    d = np.linspace(0.0, 0.042, 421)
    mean = np.interp(d * 1e3, corridor.deflection_mm, corridor.mean_Nm)
    el = np.ones((3, d.size, 3))
    moment = np.vstack([mean, 1.1 * mean, mean])
    res = hand_made_result(d, moment, el, 0.69 * el, [OK, OK, DIVERGED])
    table = rate_designs(res, corridor, ObjectiveSettings())
    same, bigger, failed = (table.iloc[i] for i in range(3))
    for col in ("iso18571", "iso18571_corridor", "iso18571_phase", "iso18571_magnitude"):
        assert same[col] == pytest.approx(1.0, abs=1e-9)
    assert same["iso18571_slope"] == pytest.approx(1.0, abs=1e-9)
    assert same["iso18571_grade"] == "excellent"
    # same shape: the phase is untouched; the slope score is 1 - e/2 with e the relative
    # L1 error of the derivatives, which scale by 1.1 too (e = 0.1)
    assert bigger["iso18571_phase"] == pytest.approx(1.0)
    assert bigger["iso18571_slope"] == pytest.approx(0.95, abs=1e-9)
    assert bigger["iso18571_magnitude"] < 1.0 and bigger["iso18571_corridor"] < 1.0
    assert bigger["iso18571"] < same["iso18571"]
    assert np.isnan(failed["iso18571"]) and failed["iso18571_grade"] == ""
    # as f1: 1 - rating, a failed design the penalty
    settings = ObjectiveSettings(f1="iso18571", penalty=7.0)
    assert metric_names(settings)[-1] == "iso18571"
    m = configuration_metrics(res, corridor, settings)
    np.testing.assert_allclose(m["iso18571"][:2], table["iso18571"][:2])
    F = combine({"a": m, "b": m}, settings)
    assert F[0, 0] == pytest.approx(0.0, abs=1e-9)
    assert F[1, 0] == pytest.approx(1.0 - bigger["iso18571"])
    assert F[2, 0] == 7.0
    # the default f1 is untouched by the rating
    assert combine({"a": m}, ObjectiveSettings())[1, 0] == pytest.approx(m["nrms"][1])


def test_missing_rating_package_leaves_columns_empty(corridor, monkeypatch):
    import warnings

    from pedopt import rating

    monkeypatch.setattr(rating, "_iso_class", lambda: None)
    monkeypatch.setattr(rating, "_missing_reported", False)
    d = np.linspace(0.0, 0.042, 421)
    mean = np.interp(d * 1e3, corridor.deflection_mm, corridor.mean_Nm)
    el = np.ones((2, d.size, 3))
    res = hand_made_result(d, np.vstack([mean, mean]), el, 0.69 * el, [OK, OK])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = rate_designs(res, corridor, ObjectiveSettings())
        rate_designs(res, corridor, ObjectiveSettings())
    said = [w for w in caught if issubclass(w.category, rating.RatingUnavailableWarning)]
    assert len(said) == 1 and "not installed" in str(said[0].message)
    assert first["iso18571"].isna().all() and (first["iso18571_grade"] == "").all()


def test_f1_and_rating_points_are_checked():
    with pytest.raises(ValueError, match="f1 = 'rms'; expected one of nrms, iso18571"):
        ObjectiveSettings(f1="rms")
    with pytest.raises(ValueError, match="rating_points = 50; expected an integer in 100..4000"):
        ObjectiveSettings(rating_points=50)
