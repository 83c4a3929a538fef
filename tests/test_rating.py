"""Tests of pedopt.rating: ISO/TS 18571 scores, grades, resampling, coverage, missing package."""

from __future__ import annotations

import math
import sys
import warnings

import numpy as np
import pytest

from pedopt import rating as pr

L = 0.06  # reference range, m of deflection


def moment(x: np.ndarray) -> np.ndarray:
    """A smooth moment-deflection-like reference (Nm): stiffening rise, peak, drop."""
    return 300.0 * np.clip(x / 0.04, 0.0, None) ** 1.3 * np.exp(-((x / 0.05) ** 4))


X = np.linspace(0.0, L, 2000)
REF = moment(X)


@pytest.fixture
def package():
    """The rating package (scoring tests skip without it)."""
    return pytest.importorskip("objective_rating_metrics.rating")


def _fields(r: pr.Rating) -> list[float]:
    return [r.overall, r.corridor, r.phase, r.magnitude, r.slope]


def test_identical_curves_score_one(package):
    r = pr.rate(X, REF, X, REF)
    assert _fields(r) == [1.0] * 5
    assert r.grade == "excellent"


def test_magnitude_error_lowers_magnitude_and_corridor(package):
    r = pr.rate(X, REF, X, 1.1 * REF)
    # same shape: cross-correlation is maximal at zero shift
    assert r.phase == 1.0
    # the slope score is NOT magnitude-blind: it is 1 - e/2 with e the relative L1 error
    # of the derivatives, and the derivatives of 1.1 x ref are 1.1 x those of ref (e = 0.1)
    assert r.slope == pytest.approx(0.95, abs=1e-12)
    # corridor, as the standard defines it: |diff| = 0.1|ref| against inner 5 % / outer
    # 50 % of the reference's peak, quadratic in between, averaged over the grid
    g = np.linspace(0.0, L, pr.DEFAULT_N_POINTS)
    ref_g = moment(g)
    peak = np.max(np.abs(ref_g))
    d = 0.1 * np.abs(ref_g)
    c = np.clip((0.5 * peak - d) / (0.45 * peak), 0.0, None) ** 2
    c[d < 0.05 * peak] = 1.0
    assert r.corridor == pytest.approx(c.mean(), abs=1e-3)
    assert r.corridor < 0.95
    # magnitude: without warping it would be 1 - 0.1/0.5 = 0.8; the standard's DTW (window
    # 10 % of the samples) pairs each point with a nearby reference point of closer value,
    # leaving a relative L1 error of ~0.02 for this curve (pinned from the package, v1.3)
    assert 0.8 < r.magnitude < 1.0
    assert r.magnitude == pytest.approx(0.957, abs=0.005)
    expected = 0.4 * r.corridor + 0.2 * (r.phase + r.magnitude + r.slope)
    assert r.overall == pytest.approx(expected, abs=1e-12)


def test_overall_matches_package(package):
    comparison = 0.9 * moment(X * 1.08) + 5.0 * np.sin(X / L * 7.0)
    r = pr.rate(X, REF, X, comparison)
    g = np.linspace(0.0, L, pr.DEFAULT_N_POINTS)
    iso = package.ISO18571(
        np.column_stack([g, np.interp(g, X, REF)]),
        np.column_stack([g, np.interp(g, X, comparison)]),
    )
    assert r.overall == pytest.approx(iso.overall_rating(ndigits=-1), abs=1e-12)
    assert r.corridor == pytest.approx(iso.corridor_rating(ndigits=-1), abs=1e-12)
    assert r.grade == pr.grade(r.overall)


def test_fast_class_is_the_packages_to_the_bit(package):
    """pedopt's phase search (cross_correlation) and magnitude DTW (a cached window) against
    the package's own class: every score, the shift and the correlation equal to the last
    bit, on curves with shifts either way, noise, a flat stretch, a reversed curve, an
    uncorrelated one and two warped ones."""
    pr._sakoe_chiba_window.cache_clear()
    rng = np.random.default_rng(7)
    g = np.linspace(0.0, L, pr.DEFAULT_N_POINTS)
    ref = moment(g)
    cases = [ref, ref[::-1].copy(), np.r_[ref[:50], np.full(g.size - 50, ref[50])]]
    for shift in (-0.3, -0.05, 0.0, 0.02, 0.15, 0.3):
        cases.append(0.9 * moment(g * (1.0 + shift)) + rng.normal(0.0, 3.0, g.size))
    cases.append(rng.normal(0.0, 1.0, g.size))  # uncorrelated: the search's ties
    # warped, not shifted: the magnitude score's DTW has work to do
    cases += [moment(L * (g / L) ** p) for p in (0.5, 1.8)]
    fast = pr._iso_class()
    assert fast is not package.ISO18571 and issubclass(fast, package.ISO18571)
    for y in cases:
        a = np.column_stack([g, ref])
        b = np.column_stack([g, y])
        mine, theirs = fast(a, b), package.ISO18571(a, b)
        assert mine._n_eps == theirs._n_eps
        assert mine._rho_e == theirs._rho_e
        assert np.array_equal(mine._cae_ts, theirs._cae_ts)
        assert np.array_equal(mine._t_ts, theirs._t_ts)
        for score in ("corridor", "phase", "magnitude", "slope", "overall"):
            got = getattr(mine, f"{score}_rating")(ndigits=-1)
            want = getattr(theirs, f"{score}_rating")(ndigits=-1)
            assert got == want or (math.isnan(got) and math.isnan(want)), score
        assert mine.magnitude_rating() == theirs.magnitude_rating()  # rounded as the package
    # curves of one length after their shift share a window: it was built once
    info = pr._sakoe_chiba_window.cache_info()
    assert info.hits > 0 and info.misses < len(cases)


@pytest.mark.parametrize("n", [2, 3, 17, 500])
def test_cross_correlation_is_corrcoef_to_the_bit(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        a, b = rng.normal(size=n) * 1e3, rng.normal(size=n) + rng.normal()
        assert pr.cross_correlation(a, b) == np.corrcoef(a, b)[0][-1]
    assert pr.cross_correlation(a, a) == np.corrcoef(a, a)[0][-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        assert math.isnan(pr.cross_correlation(a, np.ones(n)))


def test_phase_shift_lowers_phase(package):
    # shifted by 5 % of the range: ISO's phase score reaches 0 at a 20 % shift (k_p = 1)
    r = pr.rate(X, REF, X, moment(X - 0.05 * L))
    assert r.phase == pytest.approx(0.75, abs=0.01)
    assert r.corridor < 0.9
    # magnitude and slope are taken on the curves after the shift is removed
    assert r.magnitude > 0.99
    assert r.slope > 0.99


@pytest.mark.parametrize(
    ("score", "expected"),
    [
        (1.0, "excellent"),
        (0.9400001, "excellent"),
        (0.94, "good"),
        (0.8000001, "good"),
        (0.80, "fair"),
        (0.5800001, "fair"),
        (0.58, "poor"),
        (0.0, "poor"),
        (math.nan, ""),
    ],
)
def test_grade_band_edges(score, expected):
    assert pr.grade(score) == expected


@pytest.mark.parametrize("score", [1.01, -0.01, math.inf])
def test_grade_rejects_out_of_range(score):
    with pytest.raises(ValueError, match=r"score = .*expected a number in \[0, 1\]"):
        pr.grade(score)


def test_non_uniform_grids_rate_as_common_grid(package):
    def comparison(x):
        return 1.12 * moment(x * 1.04 - 0.001)

    u = np.linspace(0.0, 1.0, 700)
    x_ref = L * u**1.5  # dense near 0, sparse near the end
    rng = np.random.default_rng(3)
    x_cmp = np.sort(np.concatenate([[0.0, L], rng.uniform(0.0, L, 1500)]))
    common = np.linspace(0.0, L, 3000)
    a = pr.rate(x_ref, moment(x_ref), x_cmp, comparison(x_cmp))
    b = pr.rate(common, moment(common), common, comparison(common))
    assert a.phase == pytest.approx(b.phase, abs=0.011)  # steps of 1 / (0.2 n_points)
    for name in ("overall", "corridor", "magnitude", "slope"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), abs=1e-3), name
    assert a.overall < 0.99  # the comparison differs: the check is not trivially 1 = 1


def test_default_n_points_stable_against_1000(package):
    comparison = 1.15 * moment(X * 1.05)
    r500 = pr.rate(X, REF, X, comparison)
    r1000 = pr.rate(X, REF, X, comparison, n_points=1000)
    assert r500.overall == pytest.approx(r1000.overall, abs=5e-3)
    assert r500.overall < 0.95


def test_curve_not_covering_range_is_not_rated(package):
    ends = X <= 0.8 * L
    r = pr.rate(X, REF, X[ends], REF[ends])
    assert all(math.isnan(v) for v in _fields(r)) and r.grade == ""
    # a later start is not covering either
    starts = X >= 0.1 * L
    assert math.isnan(pr.rate(X, REF, X[starts], REF[starts]).overall)
    # rated on purpose over the part it covers
    part = pr.rate(X, REF, X[ends], REF[ends], x_range=(0.0, X[ends][-1]))
    assert part.overall == 1.0
    # a curve ending a round-off short of the range's end still covers it
    x_short = X.copy()
    x_short[-1] = L * (1.0 - 1e-13)
    assert pr.rate(X, REF, x_short, REF).overall == 1.0


def test_rate_many_matches_rate(package):
    ended = np.where(X <= 0.7 * L, REF, np.nan)
    Y = np.vstack([REF, 1.1 * REF, ended, moment(X - 0.05 * L)])
    df = pr.rate_many(X, REF, X, Y)
    assert (
        list(df.columns)
        == list(pr.COLUMNS)
        == [
            "iso18571",
            "iso18571_corridor",
            "iso18571_phase",
            "iso18571_magnitude",
            "iso18571_slope",
            "iso18571_grade",
        ]
    )
    assert len(df) == 4
    for k in (0, 1, 3):
        assert df.iloc[k].to_dict() == pr.rate(X, REF, X, Y[k]).as_row()
    assert df.iloc[2].isna().iloc[:5].all() and df.iloc[2]["iso18571_grade"] == ""
    assert len(pr.rate_many(X, REF, X, np.empty((0, X.size)))) == 0


def test_flat_comparison_has_no_phase(package):
    # the package would report phase 1 (no correlation peak -> no shift); that is no score
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the package's 0/0 in corrcoef stays silent
        r = pr.rate(X, REF, X, np.zeros_like(X))
    assert math.isnan(r.phase) and math.isnan(r.overall) and r.grade == ""
    assert r.magnitude == 0.0 and 0.0 < r.corridor < 1.0


def test_missing_package_path(monkeypatch):
    monkeypatch.setattr(pr, "_iso_class", lambda: None)
    monkeypatch.setattr(pr, "_missing_reported", False)
    assert not pr.available()
    with pytest.warns(pr.RatingUnavailableWarning) as record:
        r = pr.rate(X, REF, X, REF)
        pr.rate(X, REF, X, 1.1 * REF)
        df = pr.rate_many(X, REF, X, np.vstack([REF, REF]))
    assert [str(w.message) for w in record] == [pr.MISSING_MESSAGE]  # said once
    assert all(math.isnan(v) for v in _fields(r)) and r.grade == ""
    assert df.iloc[:, :5].isna().all().all()
    assert (df["iso18571_grade"] == "").all() and list(df.columns) == list(pr.COLUMNS)
    # inputs are still validated
    with pytest.raises(ValueError, match="strictly increasing"):
        pr.rate(X[::-1], REF, X, REF)


def test_import_failure_means_unavailable(monkeypatch):
    # a None entry in sys.modules makes the import raise ImportError
    monkeypatch.setitem(sys.modules, "objective_rating_metrics", None)
    monkeypatch.setitem(sys.modules, "objective_rating_metrics.rating", None)
    assert pr._iso_class.__wrapped__() is None


BAD_REF = REF.copy()
BAD_REF[3] = np.nan
X_DUP = X.copy()
X_DUP[10] = X_DUP[9]


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((X, BAD_REF, X, REF), {}, r"reference_y\[3\] = nan; expected finite"),
        ((X, REF, X, np.where(X > 0.01, np.inf, REF)), {}, r"y\[\d+\] = inf; expected finite"),
        ((X, REF[:-1], X, REF), {}, r"reference_x has 2000 points but reference_y has 1999"),
        ((X, REF, X[:-1], REF), {}, r"x has 1999 points but y has 2000"),
        ((X, REF, X_DUP, REF), {}, r"x must be strictly increasing; x\[10\]"),
        ((X[:4], REF[:4], X, REF), {}, r"reference_x has 4 points; expected at least 5"),
        ((X, REF, X, REF[:, None]), {}, r"y must be a 1-D array; got shape \(2000, 1\)"),
        ((X, REF, X, REF), {"n_points": 50}, r"n_points = 50; expected 100 <= n_points"),
        ((X, REF, X, REF), {"n_points": 500.0}, r"n_points = 500.0; expected an integer"),
        ((X, REF, X, REF), {"x_range": (0.0, 0.07)}, r"x_range = .* outside the reference"),
        ((X, REF, X, REF), {"x_range": (0.03, 0.01)}, r"low < high"),
        ((X, np.zeros_like(X), X, REF), {}, r"reference_y is zero over the rating range"),
        ((X, np.full_like(X, 3.0), X, REF), {}, r"reference_y is constant"),
    ],
)
def test_bad_input_errors_name_the_problem(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        pr.rate(*args, **kwargs)


@pytest.mark.parametrize(
    ("Y", "match"),
    [
        (REF, r"Y must be a 2-D array .* got shape \(2000,\)"),
        (np.vstack([REF[:-1]]), r"x has 2000 points but Y has shape \(1, 1999\)"),
    ],
)
def test_rate_many_bad_shapes(Y, match):
    with pytest.raises(ValueError, match=match):
        pr.rate_many(X, REF, X, Y)


def test_dtw_kernels_use_numbas_disk_cache(package):
    # dtwalign compiles without cache=True: ~8 s in every process that rates, uncached
    from dtwalign import backtrack, cost, window
    from numba.core.caching import NullCache
    from numba.core.registry import CPUDispatcher

    pr._iso_class()
    kernels = [
        obj
        for module in (backtrack, cost, window)
        for obj in vars(module).values()
        if isinstance(obj, CPUDispatcher)
    ]
    assert len(kernels) >= 3
    assert not any(isinstance(k._cache, NullCache) for k in kernels)
