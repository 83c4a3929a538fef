"""ISO/TS 18571 objective rating of simulated curves against a reference curve.

One job: resample a reference curve and simulated curves onto one uniform abscissa grid
and rate them with the ISO/TS 18571 (2014) metric as implemented by the optional PyPI
package ``objective-rating-metrics`` (TU Graz, MIT): overall score in [0, 1] = 0.4 corridor
+ 0.2 phase + 0.2 magnitude + 0.2 slope, graded by ``GRADE_BANDS``. The ISO "corridor" is
a band of +-5 % (inner) / +-50 % (outer) of the reference's peak |value| around the
reference curve, not the experimental corridor.

Deviation from the standard: ISO/TS 18571 is written for time histories sampled at 10 kHz.
pedopt rates moment-deflection curves with deflection as the abscissa. The package works
on sample indices only (it never reads the abscissa column; ``dt`` only scales both
derivatives and cancels in the slope score), so the phase score here measures a shift
along deflection (20 % of the rating range scores 0), the magnitude score allows warping
by 10 % of the range, and the slope score compares dM/dx smoothed over 9 samples of a grid
of ``n_points`` samples, not over 0.9 ms. For smooth curves the scores are stable in
``n_points`` (500 vs 1000: overall within ~0.002 in checks); for curves with sample-level noise the
slope score falls as ``n_points`` grows, so rate filtered signals and keep ``n_points``
fixed within a study.

Rating range: the reference's own range [reference_x[0], reference_x[-1]], or
``x_range`` inside it (the reference is never extrapolated). A simulated curve is rated
only if it is finite over the whole rating range; a curve that ends early or starts late
is "not rated" (NaN scores, grade ''), never scored on the part it reached, which would
reward it for ending early. Pass ``x_range`` to rate a sub-range on purpose. A flat
(constant) simulated curve has no cross-correlation, so its phase and overall scores are
NaN (the package would report phase 1); its other sub-scores are kept. A zero or constant
reference is an error.

Missing package: ``available()`` is False, ``rate``/``rate_many`` still validate their
inputs, then return NaN scores with grade '' and emit ``MISSING_MESSAGE`` once per process
as a ``RatingUnavailableWarning``; callers need only write the (empty) columns.
"""

from __future__ import annotations

import functools
import importlib
import math
import warnings
from collections.abc import Sequence
from dataclasses import astuple, dataclass
from typing import Any

import numpy as np
import pandas as pd

MISSING_MESSAGE = (
    "ISO/TS 18571 rating unavailable: the optional package 'objective-rating-metrics' is "
    "not installed (pip install 'objective-rating-metrics>=1.3,<2'); the iso18571 columns "
    "are left empty."
)

# (grade, exclusive lower bound), best first; a score at or below every bound is 'poor'
GRADE_BANDS: tuple[tuple[str, float], ...] = (("excellent", 0.94), ("good", 0.80), ("fair", 0.58))
POOR = "poor"

# ISO/TS 18571 weights of the corridor, phase, magnitude and slope scores
WEIGHTS: dict[str, float] = {"corridor": 0.4, "phase": 0.2, "magnitude": 0.2, "slope": 0.2}

DEFAULT_N_POINTS = 500
# below ~100 samples the phase score moves in steps of 5 % and the slope score's 9-sample
# smoothing spans a tenth of the curve; the package's DTW allocates several n x n float64
# matrices (~0.4 GB at 4000) and its shift search is O(n^2), so cap the grid
MIN_N_POINTS = 100
MAX_N_POINTS = 4000
# fewest samples accepted for an input curve
MIN_POINTS = 5
# a curve whose samples reach the range's end to within this fraction of the range covers it
# (float round-off at a simulation's stop point must not make it "not rated")
COVERAGE_RTOL = 1e-9

COLUMNS: tuple[str, ...] = (
    "iso18571",
    "iso18571_corridor",
    "iso18571_phase",
    "iso18571_magnitude",
    "iso18571_slope",
    "iso18571_grade",
)


class RatingUnavailableWarning(UserWarning):
    """The optional rating package is missing; scores are NaN."""


@dataclass(frozen=True)
class Rating:
    """ISO/TS 18571 scores of one curve (NaN and grade '' when not rated)."""

    overall: float
    corridor: float
    phase: float
    magnitude: float
    slope: float
    grade: str

    def as_row(self) -> dict[str, float | str]:
        """The rating keyed by ``COLUMNS``."""
        return dict(zip(COLUMNS, astuple(self), strict=True))


NAN = float("nan")
NOT_RATED = Rating(NAN, NAN, NAN, NAN, NAN, "")

_missing_reported = False


def _cache_dtw_kernels() -> None:
    """Give dtwalign's compiled functions numba's on-disk cache, as pedopt's kernel has.

    dtwalign jit-compiles without ``cache=True``, so every process that rated a curve
    first spent about 8 s compiling them (most of a default run's final outputs). A cache
    only skips that compile: a changed dtwalign or numba recompiles, as numba's own index
    checks. Where the cache cannot be written, numba falls back to compiling.
    """
    from numba.core.caching import NullCache
    from numba.core.registry import CPUDispatcher

    for name in ("backtrack", "cost", "window"):
        try:
            module = importlib.import_module(f"dtwalign.{name}")
        except ImportError:
            continue
        for obj in vars(module).values():
            if isinstance(obj, CPUDispatcher) and isinstance(
                getattr(obj, "_cache", None), NullCache
            ):
                obj.enable_caching()


def cross_correlation(a: np.ndarray, b: np.ndarray) -> float:
    """``np.corrcoef(a, b)[0][-1]`` to the last bit, without its wrappers' overhead.

    The same numpy calls on the same (2, n) array (row means, the product with its own
    transpose, the scale by 1 / (n - 1)), then the same two square roots and two divisions
    on scalars, which IEEE arithmetic rounds alike. The ISO phase search calls it about
    200 times per rating; np.corrcoef spends most of its 66 us there in argument handling.
    """
    X = np.concatenate((a[None, :], b[None, :]), axis=0)
    X -= X.mean(axis=1)[:, None]
    c = np.dot(X, X.T.conj())
    c *= np.true_divide(1, X.shape[1] - 1)
    s0 = math.sqrt(c[0, 0])
    s1 = math.sqrt(c[1, 1])
    r = c[0, 1] / s0 / s1
    # np.clip(nan) is nan; min/max would turn it into a bound
    return float(r) if -1.0 <= r <= 1.0 else float(np.clip(r, -1.0, 1.0))


# the magnitude score's DTW band, as the package sets it: 10 % of the curve's length
_DTW_WINDOW_SHARE = 0.1
# distinct (length, band) pairs kept: a default front's 537 ratings need 18 (lengths 500 minus
# each rating's phase shift); one window of 500 samples is about 1 MB
_DTW_WINDOWS_KEPT = 32


@functools.lru_cache(maxsize=_DTW_WINDOWS_KEPT)
def _sakoe_chiba_window(n_x: int, n_y: int, size: int) -> Any:
    """dtwalign's Sakoe-Chiba window, built once per shape: it depends on nothing else, and
    building its (n, n) mask and cell list cost ~1 ms of each ~8 ms rating. dtwalign only
    reads it (its cost matrix writes to the cell list only for open-begin alignment, which
    the package does not use)."""
    from dtwalign.window import SakoechibaWindow

    return SakoechibaWindow(n_x, n_y, size=size)


@functools.cache
def _magnitude_step_pattern() -> Any:
    """The package's step pattern of the magnitude DTW (one step in x, in y, or in both)."""
    from dtwalign.step_pattern import UserStepPattern

    pattern_info = [
        dict(indices=[(-1, 0), (0, 0)], weights=[1]),
        dict(indices=[(0, -1), (0, 0)], weights=[1]),
        dict(indices=[(-1, -1), (0, 0)], weights=[1]),
    ]
    return UserStepPattern(pattern_info, normalize_guide="none")


def _warped(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The package's ``ISO18571._compute_magnitude(x, y, 0.1)`` (the DTW alignment of the
    magnitude score), on a window and a step pattern built once."""
    from dtwalign import dtw_low
    from scipy.spatial.distance import cdist

    size = int(np.ceil(_DTW_WINDOW_SHARE * x.shape[0]))
    X = cdist(x[:, np.newaxis], y[:, np.newaxis], metric="sqeuclidean")
    # size - 1: the package's own offset (the window keeps |i - j| <= size)
    window = _sakoe_chiba_window(X.shape[0], X.shape[1], size - 1)
    res = dtw_low(X, window=window, pattern=_magnitude_step_pattern())
    return x[res.path[:, 0]], y[res.path[:, 1]]


def _fast_iso_class(iso18571: type) -> type:
    """The package's class with its phase search on :func:`cross_correlation` and its
    magnitude DTW on a cached window (:func:`_warped`).

    The search itself is the package's (ISO 18571's order: shift left first, update on a
    strictly greater correlation, least shift on ties), and so is the magnitude score's
    arithmetic. A test holds every score of this class equal to the package's own on
    synthetic curves; the default front's 537 ratings were checked equal as well.
    """

    class FastISO18571(iso18571):
        def magnitude_rating(self, ndigits: int = 3) -> float:
            cae_ts_w, t_ts_w = _warped(self._cae_ts[:, 1], self._t_ts[:, 1])
            e_mag = np.linalg.norm(cae_ts_w - t_ts_w, ord=1) / np.linalg.norm(t_ts_w, ord=1)
            if e_mag == 0:
                score_mag = 1
            elif e_mag > self._eps_m:
                score_mag = 0
            else:
                score_mag = ((self._eps_m - e_mag) / self._eps_m) ** self._k_m
            if ndigits < 0:
                return score_mag
            return round(score_mag, ndigits=ndigits)

        def _get_shifted_curve_and_pr(self) -> tuple[np.ndarray, np.ndarray, int, float]:
            ref = self.reference_curve
            comp = self.comparison_curve
            r, c = ref[:, 1], comp[:, 1]
            window_size = int(np.floor(len(c) * self._max_shift) + 1)
            ccr_max = cross_correlation(r, c)
            idx_max = 0
            t_ts, cae_ts = ref, comp
            for idx in range(1, window_size):
                left = cross_correlation(r[:-idx], c[idx:])
                if left > ccr_max:
                    ccr_max, idx_max = left, idx
                    t_ts, cae_ts = ref[:-idx, :], comp[idx:, :]
                right = cross_correlation(r[idx:], c[:-idx])
                if right > ccr_max:
                    ccr_max, idx_max = right, idx
                    t_ts, cae_ts = ref[idx:, :], comp[:-idx, :]
            return cae_ts.copy(), t_ts.copy(), idx_max, ccr_max

    return FastISO18571


@functools.cache
def _iso_class() -> Any:
    """The package's ISO18571 class, or None if it cannot be imported (imported lazily:
    it pulls in numba and dtwalign, ~1.5 s)."""
    try:
        from objective_rating_metrics.rating import ISO18571
    except ImportError:
        return None
    _cache_dtw_kernels()
    return _fast_iso_class(ISO18571)


def available() -> bool:
    """True if ``objective-rating-metrics`` can be imported."""
    return _iso_class() is not None


def _report_missing() -> None:
    global _missing_reported
    if not _missing_reported:
        _missing_reported = True
        warnings.warn(MISSING_MESSAGE, RatingUnavailableWarning, stacklevel=3)


def grade(score: float) -> str:
    """'excellent' | 'good' | 'fair' | 'poor' for a score in [0, 1]; '' for NaN."""
    s = float(score)
    if math.isnan(s):
        return ""
    if not 0.0 <= s <= 1.0:
        raise ValueError(f"score = {s!r}; expected a number in [0, 1] or NaN")
    for name, lower in GRADE_BANDS:
        if s > lower:
            return name
    return POOR


def _vector(name: str, values: Any, *, finite: bool = True) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"{name} must be a 1-D array of numbers; got {type(values).__name__}"
        ) from exc
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array; got shape {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        i = int(np.flatnonzero(~np.isfinite(a))[0])
        raise ValueError(f"{name}[{i}] = {float(a[i])!r}; expected finite values")
    return a


def _abscissa(name: str, values: Any) -> np.ndarray:
    x = _vector(name, values)
    if x.size < MIN_POINTS:
        raise ValueError(f"{name} has {x.size} points; expected at least {MIN_POINTS}")
    bad = np.flatnonzero(np.diff(x) <= 0)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{name} must be strictly increasing; {name}[{i + 1}] = {float(x[i + 1])!r} "
            f"<= {name}[{i}] = {float(x[i])!r}"
        )
    return x


def _same_length(name_x: str, x: np.ndarray, name_y: str, n_y: int) -> None:
    if x.size != n_y:
        raise ValueError(
            f"{name_x} has {x.size} points but {name_y} has {n_y}; expected equal lengths"
        )


def _grid(reference_x: np.ndarray, n_points: int, x_range: Sequence[float] | None) -> np.ndarray:
    if isinstance(n_points, bool) or not isinstance(n_points, int | np.integer):
        raise ValueError(f"n_points = {n_points!r}; expected an integer")
    if not MIN_N_POINTS <= n_points <= MAX_N_POINTS:
        raise ValueError(
            f"n_points = {n_points}; expected {MIN_N_POINTS} <= n_points <= {MAX_N_POINTS}"
        )
    x0, x1 = float(reference_x[0]), float(reference_x[-1])
    if x_range is None:
        return np.linspace(x0, x1, n_points)
    try:
        lo, hi = (float(v) for v in x_range)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"x_range = {x_range!r}; expected (low, high)") from exc
    tol = COVERAGE_RTOL * (x1 - x0)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"x_range = {x_range!r}; expected finite (low, high) with low < high")
    if lo < x0 - tol or hi > x1 + tol:
        raise ValueError(
            f"x_range = {x_range!r} is outside the reference's range [{x0!r}, {x1!r}]; "
            "the reference is not extrapolated"
        )
    return np.linspace(max(lo, x0), min(hi, x1), n_points)


def _resample(x: np.ndarray, Y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Rows of ``Y`` (N, S) on samples ``x`` linearly interpolated onto ``grid`` (P,).

    NaN wherever the grid is outside ``x`` or a needed sample is not finite.
    """
    tol = COVERAGE_RTOL * (grid[-1] - grid[0])
    # snap grid points that are within round-off of a sample onto it, so they need only
    # that sample (a curve ending at 0.0599999999999 still covers a range ending at 0.06)
    j = np.clip(np.searchsorted(x, grid), 1, x.size - 1)
    near = np.where(grid - x[j - 1] < x[j] - grid, j - 1, j)
    g = np.where(np.abs(grid - x[near]) <= tol, x[near], grid)
    outside = (g < x[0]) | (g > x[-1])
    i = np.clip(np.searchsorted(x, g, side="right") - 1, 0, x.size - 2)
    w = (g - x[i]) / (x[i + 1] - x[i])
    lo, hi = Y[:, i], Y[:, i + 1]
    with np.errstate(invalid="ignore"):
        out = np.where(w == 0, lo, np.where(w == 1, hi, lo + w * (hi - lo)))
    out[:, outside] = np.nan
    out[~np.isfinite(out)] = np.nan
    return out


def _reference_on(grid: np.ndarray, reference_x: np.ndarray, reference_y: np.ndarray) -> np.ndarray:
    ref = np.interp(grid, reference_x, reference_y)
    # the ISO corridors scale with the reference's peak, and its cross-correlation and
    # slope error divide by the reference's variation: both must be non-zero
    if np.max(np.abs(ref)) == 0:
        raise ValueError(
            "reference_y is zero over the rating range; ISO/TS 18571 scales its corridors "
            "by the reference's peak |value|"
        )
    if np.ptp(ref) == 0:
        raise ValueError(
            "reference_y is constant over the rating range; its cross-correlation and "
            "slope score are undefined"
        )
    return ref


def _score(iso_class: Any, grid: np.ndarray, ref: np.ndarray, y: np.ndarray) -> Rating:
    if not np.all(np.isfinite(y)):
        return NOT_RATED
    # a flat comparison has no cross-correlation: the package then keeps the zero shift
    # and reports phase 1, which would be a made-up score; phase (and so overall) is NaN
    flat = bool(np.ptp(y) == 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        iso = iso_class(
            np.column_stack([grid, ref]),
            np.column_stack([grid, y]),
            w_z=WEIGHTS["corridor"],
            w_p=WEIGHTS["phase"],
            w_m=WEIGHTS["magnitude"],
            w_s=WEIGHTS["slope"],
            dt=float(grid[1] - grid[0]),
        )
        # ndigits=-1: unrounded (the package rounds to 3 digits by default)
        corridor = float(iso.corridor_rating(ndigits=-1))
        phase = NAN if flat else float(iso.phase_rating(ndigits=-1))
        magnitude = float(iso.magnitude_rating(ndigits=-1))
        slope = float(iso.slope_rating(ndigits=-1))
    # weighted here rather than by overall_rating(), which recomputes all four scores
    # (the DTW of the magnitude score twice)
    overall = (
        WEIGHTS["corridor"] * corridor
        + WEIGHTS["phase"] * phase
        + WEIGHTS["magnitude"] * magnitude
        + WEIGHTS["slope"] * slope
    )
    if overall > 1.0:  # float round-off only; NaN (flat comparison) passes through
        overall = 1.0
    return Rating(overall, corridor, phase, magnitude, slope, grade(overall))


def rate(
    reference_x: Any,
    reference_y: Any,
    x: Any,
    y: Any,
    *,
    n_points: int = DEFAULT_N_POINTS,
    x_range: Sequence[float] | None = None,
) -> Rating:
    """ISO/TS 18571 rating of the curve (x, y) against (reference_x, reference_y).

    Both curves are interpolated linearly onto ``n_points`` uniform points over the
    reference's range (or ``x_range`` inside it). All inputs must be finite, x strictly
    increasing. A curve that does not cover the rating range is not rated (``NOT_RATED``);
    a flat curve gets NaN phase and overall (see the module docstring).
    """
    rx = _abscissa("reference_x", reference_x)
    ry = _vector("reference_y", reference_y)
    _same_length("reference_x", rx, "reference_y", ry.size)
    cx = _abscissa("x", x)
    cy = _vector("y", y)
    _same_length("x", cx, "y", cy.size)
    grid = _grid(rx, n_points, x_range)
    ref = _reference_on(grid, rx, ry)
    iso_class = _iso_class()
    if iso_class is None:
        _report_missing()
        return NOT_RATED
    return _score(iso_class, grid, ref, _resample(cx, cy[None, :], grid)[0])


def rate_many(
    reference_x: Any,
    reference_y: Any,
    x: Any,
    Y: Any,
    *,
    n_points: int = DEFAULT_N_POINTS,
    x_range: Sequence[float] | None = None,
) -> pd.DataFrame:
    """Ratings of N curves sharing the abscissa ``x`` (S,): ``Y`` (N, S), NaN after a curve ends.

    One row per curve with ``COLUMNS``; as ``rate`` for each row, except that non-finite
    values in ``Y`` mark missing samples (a row is not rated if any fall in the range).
    Resampling is done once for all rows; the package then rates each row (~20 ms at
    500 points).
    """
    rx = _abscissa("reference_x", reference_x)
    ry = _vector("reference_y", reference_y)
    _same_length("reference_x", rx, "reference_y", ry.size)
    cx = _abscissa("x", x)
    try:
        Ya = np.asarray(Y, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Y must be a 2-D array of numbers; got {type(Y).__name__}") from exc
    if Ya.ndim != 2:
        raise ValueError(
            f"Y must be a 2-D array (N curves, S samples); got shape {Ya.shape} "
            "(use rate() for one curve, or Y[None, :])"
        )
    if Ya.shape[1] != cx.size:
        raise ValueError(
            f"x has {cx.size} points but Y has shape {Ya.shape}; expected Y.shape[1] == len(x)"
        )
    grid = _grid(rx, n_points, x_range)
    ref = _reference_on(grid, rx, ry)
    iso_class = _iso_class()
    if iso_class is None:
        _report_missing()
        rows = [NOT_RATED] * Ya.shape[0]
    else:
        on_grid = _resample(cx, Ya, grid)
        rows = [_score(iso_class, grid, ref, yi) for yi in on_grid]
    return pd.DataFrame([r.as_row() for r in rows], columns=list(COLUMNS))
