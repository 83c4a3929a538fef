"""Arc-length corridors: characteristic average and spread of specimen curves (2-D).

Implements the method of Hartlen D.C. and Cronin D.S., "Arc-length re-parametrization and
signal registration to determine a characteristic average and statistical response
corridors of biomechanical data", Front. Bioeng. Biotechnol. 10:843148 (2022), from its
published description (``corridor-methods.md`` section 3); no code of the authors' GPL
implementation is used or was read.

1. Normalise for arc length only: x and y are divided by the mean x range and mean y
   range of the specimens' bounding boxes (results stay in the original units).
2. Re-parametrise each curve by its normalised cumulative chord length s in [0, 1];
   points with a repeated s are dropped.
3. Resample each curve at ``n_points`` equally spaced s, x and y linear in s. Curves may
   be non-monotonic in x, of different lengths and end at different points.
4. Register (optional): each curve gets a monotone warp of s, a shape-preserving cubic
   (PCHIP) through (0, 0), ``n_controls`` interior control points and (1, 1); the warps
   are chosen together to maximise the mean pairwise correlation of the curves' x
   components and of their y components, less ``penalty`` x the mean squared departure
   of the control points from identity (L-BFGS-B from the identity warps).
5. At each s: the mean (x, y) over the specimens and the sample SDs (ddof = 1) of x and y.
6. Around every average point an axis-aligned ellipse with semi-axes k SD_x and k SD_y,
   each at least ``min_width / 2`` x the mean range of its axis (the stated minimum width;
   0 keeps the corridor's own zero width where the SDs vanish, e.g. at a common origin).
   The corridor is the envelope of the ellipses: the boundary of their union, traced as the
   level-1 contour of min_i (normalised elliptical distance to ellipse i) on a fine grid,
   split at the points nearest the average's start and end into the two boundaries (named
   by side: ``left`` and ``right`` of the average's direction of travel; for a rising
   loading curve left is above it).

Conversion to pedopt's one-x-grid format (:func:`to_grid`): the grid is the average's x
over its loading part (from its start to its largest x, keeping each point that lies
beyond all before it, so x strictly increases); ``mean`` is the average's y there, and
``lower``/``upper`` are the exact lowest and highest y of the union of that part's
ellipses on the vertical line at each grid x. Any part of the average after its largest
x (unloading back to smaller x) cannot be represented on one x grid and is kept only in
the 2-D result.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pedopt.errors import UserError

DEFAULT_N_POINTS = 200
DEFAULT_N_CONTROLS = 3
DEFAULT_PENALTY = 0.1
ENVELOPE_GRID = 400
"""Grid points per axis on which the ellipse envelope is traced (the 2-D boundaries are
accurate to about 1/400 of the corridor's extent; the one-x-grid bounds are exact)."""


@dataclass(frozen=True)
class ArcLengthResult:
    """The 2-D average, spread and envelope of a set of curves (original units)."""

    s: np.ndarray  # (N,) arc-length parameter
    curves_x: np.ndarray  # (n, N) resampled (and registered) specimen x
    curves_y: np.ndarray  # (n, N)
    mean_x: np.ndarray
    mean_y: np.ndarray
    sd_x: np.ndarray
    sd_y: np.ndarray
    semi_x: np.ndarray  # ellipse semi-axes after the minimum width
    semi_y: np.ndarray
    left: np.ndarray  # (P, 2) boundary left of the average's direction of travel
    right: np.ndarray  # (Q, 2)
    k: float
    min_width: float
    ranges: tuple[float, float]  # the normalisation (mean x range, mean y range)
    registration: dict[str, Any] = field(default_factory=dict)


def normalisation(curves: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[float, float]:
    """Mean x range and mean y range of the curves' bounding boxes (step 1)."""
    x_lo = np.mean([np.min(x) for x, _ in curves])
    x_hi = np.mean([np.max(x) for x, _ in curves])
    y_lo = np.mean([np.min(y) for _, y in curves])
    y_hi = np.mean([np.max(y) for _, y in curves])
    rx, ry = float(x_hi - x_lo), float(y_hi - y_lo)
    if not (rx > 0 and ry > 0):
        raise UserError(
            f"the curves' mean x range ({rx:g}) and mean y range ({ry:g}) must be positive"
        )
    return rx, ry


def arc_parameter(
    x: np.ndarray, y: np.ndarray, ranges: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, x, y): normalised cumulative chord length in [0, 1], repeated s dropped (step 2)."""
    rx, ry = ranges
    seg = np.hypot(np.diff(x) / rx, np.diff(y) / ry)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    total = s[-1]
    if not total > 0:
        raise UserError("a curve has zero length; expected at least two distinct points")
    keep = np.concatenate(([True], seg > 0))
    return s[keep] / total, x[keep], y[keep]


def resample(
    x: np.ndarray, y: np.ndarray, ranges: tuple[float, float], n_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """The curve at ``n_points`` equally spaced arc-length values (step 3)."""
    s, xs, ys = arc_parameter(np.asarray(x, float), np.asarray(y, float), ranges)
    grid = np.linspace(0.0, 1.0, n_points)
    return np.interp(grid, s, xs), np.interp(grid, s, ys)


def _warps(theta: np.ndarray, n_curves: int, n_controls: int) -> np.ndarray:
    """Control values (n, n_controls + 2) of monotone warps: 0, cumulative softmax, 1."""
    t = theta.reshape(n_curves, n_controls + 1)
    e = np.exp(t - t.max(axis=1, keepdims=True))
    inc = e / e.sum(axis=1, keepdims=True)
    return np.concatenate([np.zeros((n_curves, 1)), np.cumsum(inc, axis=1)], axis=1)


def _apply(values: np.ndarray, s: np.ndarray, knots: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Each row of ``values`` (on ``s``) read at its warp of s."""
    from scipy.interpolate import PchipInterpolator  # imported on use: ~0.5 s

    h = np.clip(PchipInterpolator(knots, w.T, axis=0)(s).T, 0.0, 1.0)
    return np.array([np.interp(h[i], s, values[i]) for i in range(values.shape[0])])


def _mean_correlation(values: np.ndarray) -> float:
    z = values - values.mean(axis=1, keepdims=True)
    norm = np.sqrt(np.sum(z * z, axis=1, keepdims=True))
    z = z / np.where(norm > 0, norm, 1.0)
    c = z @ z.T
    n = values.shape[0]
    return float((c.sum() - np.trace(c)) / (n * (n - 1)))


def register(
    X: np.ndarray,
    Y: np.ndarray,
    s: np.ndarray,
    *,
    n_controls: int = DEFAULT_N_CONTROLS,
    penalty: float = DEFAULT_PENALTY,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Registered copies of the resampled curves and a record of the warps (step 4)."""
    from scipy.optimize import minimize

    n = X.shape[0]
    knots = np.linspace(0.0, 1.0, n_controls + 2)
    identity = knots[1:-1]

    def objective(theta: np.ndarray) -> float:
        w = _warps(theta, n, n_controls)
        corr = 0.5 * (
            _mean_correlation(_apply(X, s, knots, w)) + _mean_correlation(_apply(Y, s, knots, w))
        )
        return -corr + penalty * float(np.mean((w[:, 1:-1] - identity) ** 2))

    theta0 = np.zeros(n * (n_controls + 1))
    before = -objective(theta0)
    opt = minimize(objective, theta0, method="L-BFGS-B", options={"maxiter": 200})
    w = _warps(opt.x, n, n_controls)
    Xw, Yw = _apply(X, s, knots, w), _apply(Y, s, knots, w)
    info = {
        "n_controls": n_controls,
        "penalty": penalty,
        "mean_correlation_before": before,
        "mean_correlation_after": 0.5 * (_mean_correlation(Xw) + _mean_correlation(Yw)),
        "iterations": int(opt.nit),
        "control_s": knots.tolist(),
        "warps": w.tolist(),
    }
    return Xw, Yw, info


def _distance_field(
    U: np.ndarray, V: np.ndarray, cu: np.ndarray, cv: np.ndarray, au: np.ndarray, av: np.ndarray
) -> np.ndarray:
    """min over ellipses of the squared normalised elliptical distance (1 on a boundary)."""
    field_ = np.full(U.shape, np.inf)
    tiny = 1e-12
    for i in range(cu.size):
        d = ((U - cu[i]) / max(au[i], tiny)) ** 2 + ((V - cv[i]) / max(av[i], tiny)) ** 2
        np.minimum(field_, d, out=field_)
    return field_


def _split_loop(loop: np.ndarray, mx: np.ndarray, my: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) chains of a closed boundary, each from the average's start to its end."""
    if np.allclose(loop[0], loop[-1]):
        loop = loop[:-1]
    i0 = int(np.argmin(np.hypot(loop[:, 0] - mx[0], loop[:, 1] - my[0])))
    i1 = int(np.argmin(np.hypot(loop[:, 0] - mx[-1], loop[:, 1] - my[-1])))
    rolled = np.roll(loop, -i0, axis=0)
    j = (i1 - i0) % len(loop)
    a = rolled[: j + 1]
    b = np.concatenate([rolled[j:], rolled[:1]])[::-1]
    tangent_x, tangent_y = np.gradient(mx), np.gradient(my)

    def side(chain: np.ndarray) -> float:
        # signed area between the chain and the nearest average points: > 0 on the left
        k = np.argmin(
            (chain[:, None, 0] - mx[None, :]) ** 2 + (chain[:, None, 1] - my[None, :]) ** 2, axis=1
        )
        cross = tangent_x[k] * (chain[:, 1] - my[k]) - tangent_y[k] * (chain[:, 0] - mx[k])
        return float(np.sum(cross))

    return (a, b) if side(a) >= side(b) else (b, a)


def envelope(
    mx: np.ndarray,
    my: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    ranges: tuple[float, float],
    grid: int = ENVELOPE_GRID,
) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) boundaries of the union of ellipses (step 6), in original units."""
    from contourpy import contour_generator  # matplotlib's own contouring dependency

    rx, ry = ranges
    cu, cv, au, av = mx / rx, my / ry, ax / rx, ay / ry
    pad_u = 0.05 * (np.ptp(cu) + 2 * au.max()) + 1e-6
    pad_v = 0.05 * (np.ptp(cv) + 2 * av.max()) + 1e-6
    u = np.linspace((cu - au).min() - pad_u, (cu + au).max() + pad_u, grid)
    v = np.linspace((cv - av).min() - pad_v, (cv + av).max() + pad_v, grid)
    U, V = np.meshgrid(u, v)
    lines = contour_generator(U, V, _distance_field(U, V, cu, cv, au, av)).lines(1.0)
    if not lines:
        empty = np.empty((0, 2))
        return empty, empty
    loop = max(lines, key=len)
    left, right = _split_loop(np.asarray(loop), cu, cv)
    scale = np.array([rx, ry])
    return left * scale, right * scale


def arclength_corridor(
    curves: Sequence[tuple[np.ndarray, np.ndarray]],
    *,
    n_points: int = DEFAULT_N_POINTS,
    k: float = 1.0,
    registration: bool = False,
    n_controls: int = DEFAULT_N_CONTROLS,
    penalty: float = DEFAULT_PENALTY,
    min_width: float = 0.0,
) -> ArcLengthResult:
    """Characteristic average, SDs and ellipse envelope of ``curves`` [(x, y), ...]."""
    if len(curves) < 2:
        raise UserError(f"{len(curves)} curve(s); expected at least 2 for a spread")
    if not (isinstance(n_points, int) and n_points >= 10):
        raise UserError(f"n_points = {n_points!r}; expected an integer >= 10")
    if not k > 0:
        raise UserError(f"k = {k!r}; expected > 0 standard deviations")
    if not min_width >= 0:
        raise UserError(f"min_width = {min_width!r}; expected >= 0 (fraction of the range)")
    ranges = normalisation(curves)
    s = np.linspace(0.0, 1.0, n_points)
    pairs = [resample(x, y, ranges, n_points) for x, y in curves]
    X = np.array([p[0] for p in pairs])
    Y = np.array([p[1] for p in pairs])
    info: dict[str, Any] = {}
    if registration:
        X, Y, info = register(X, Y, s, n_controls=n_controls, penalty=penalty)
    mean_x, mean_y = X.mean(axis=0), Y.mean(axis=0)
    sd_x, sd_y = X.std(axis=0, ddof=1), Y.std(axis=0, ddof=1)
    semi_x = np.maximum(k * sd_x, 0.5 * min_width * ranges[0])
    semi_y = np.maximum(k * sd_y, 0.5 * min_width * ranges[1])
    left, right = envelope(mean_x, mean_y, semi_x, semi_y, ranges)
    return ArcLengthResult(
        s,
        X,
        Y,
        mean_x,
        mean_y,
        sd_x,
        sd_y,
        semi_x,
        semi_y,
        left,
        right,
        k,
        min_width,
        ranges,
        info,
    )


def loading_part(x: np.ndarray) -> tuple[np.ndarray, int]:
    """Indices where ``x`` strictly exceeds all earlier x, up to its largest x; and that end."""
    end = int(np.argmax(x))
    keep = [0]
    for i in range(1, end + 1):
        if x[i] > x[keep[-1]]:
            keep.append(i)
    return np.array(keep), end


def vertical_extent(
    grid: np.ndarray, cx: np.ndarray, cy: np.ndarray, ax: np.ndarray, ay: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest y of the union of ellipses on the vertical line at each grid x.

    NaN where no ellipse reaches the line.
    """
    dx = grid[:, None] - cx[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(ax[None, :] > 0, dx / ax[None, :], np.where(dx == 0, 0.0, np.inf))
    inside = np.abs(r) <= 1.0
    half = ay[None, :] * np.sqrt(np.clip(1.0 - r * r, 0.0, None))
    low = np.where(inside, cy[None, :] - half, np.inf).min(axis=1)
    high = np.where(inside, cy[None, :] + half, -np.inf).max(axis=1)
    return np.where(np.isfinite(low), low, np.nan), np.where(np.isfinite(high), high, np.nan)


def to_grid(result: ArcLengthResult) -> dict[str, np.ndarray]:
    """The corridor on one x grid (see the module docstring): x, mean, lower, upper."""
    idx, end = loading_part(result.mean_x)
    part = slice(0, end + 1)
    x = result.mean_x[idx]
    mean = result.mean_y[idx]
    lower, upper = vertical_extent(
        x, result.mean_x[part], result.mean_y[part], result.semi_x[part], result.semi_y[part]
    )
    # the average point is the centre of its own ellipse, so it lies inside its slice;
    # only round-off can put it outside
    lower = np.fmin(lower, mean)
    upper = np.fmax(upper, mean)
    return {"x": x, "mean": mean, "lower": lower, "upper": upper}
