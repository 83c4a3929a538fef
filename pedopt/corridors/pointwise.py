"""Point-wise corridors: mean +- k SD of specimen curves on a common x grid.

The classic method (``corridor-methods.md`` section 2). Each curve is taken over its
loading part - from its first point to its largest x, keeping each point that lies beyond
all before it, so x strictly increases (a curve whose x runs back after failure is
truncated there; a y that falls after failure at growing x is kept). The grid has
``n_points`` equally spaced x from the latest curve start (at least 0) to the earliest
curve end (``extent='shared'``: every curve contributes everywhere) or to the latest end
(``extent='all'``: each curve contributes up to its own end, and the grid stops where
fewer than ``min_curves`` remain). At every grid point the curves are interpolated
linearly, and the mean, the sample SD (ddof = 1) and the number of contributing curves
are recorded; the corridor is mean -+ k SD.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pedopt.corridors.arclength import loading_part
from pedopt.errors import UserError

EXTENTS: tuple[str, ...] = ("shared", "all")
DEFAULT_N_POINTS = 200


@dataclass(frozen=True)
class PointwiseResult:
    """The corridor on its grid, the spread and the count of contributing curves."""

    x: np.ndarray
    mean: np.ndarray
    sd: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    count: np.ndarray  # curves contributing at each x
    curves: np.ndarray  # (n, G) each curve on the grid, NaN where it does not reach
    k: float
    extent: str
    truncated: list[int]  # indices of curves cut at their largest x


def loading_curve(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """The curve's loading part (strictly increasing x); True if anything was cut after it."""
    idx, end = loading_part(np.asarray(x, float))
    return np.asarray(x, float)[idx], np.asarray(y, float)[idx], end < len(x) - 1


def pointwise_corridor(
    curves: Sequence[tuple[np.ndarray, np.ndarray]],
    *,
    k: float = 1.0,
    n_points: int = DEFAULT_N_POINTS,
    extent: str = "shared",
    min_curves: int = 2,
) -> PointwiseResult:
    """Mean +- k SD of ``curves`` [(x, y), ...] on a common x grid (see the module docstring)."""
    if extent not in EXTENTS:
        raise UserError(f"extent '{extent}'; expected one of {', '.join(EXTENTS)}")
    if not (isinstance(min_curves, int) and min_curves >= 2):
        raise UserError(f"min_curves = {min_curves!r}; expected an integer >= 2 (for an SD)")
    if len(curves) < min_curves:
        raise UserError(f"{len(curves)} curve(s); expected at least {min_curves}")
    if not (isinstance(n_points, int) and n_points >= 3):
        raise UserError(f"n_points = {n_points!r}; expected an integer >= 3")
    if not k > 0:
        raise UserError(f"k = {k!r}; expected > 0 standard deviations")
    parts = [loading_curve(x, y) for x, y in curves]
    truncated = [i for i, (_, _, cut) in enumerate(parts) if cut]
    start = max(0.0, max(float(x[0]) for x, _, _ in parts))
    ends = sorted(float(x[-1]) for x, _, _ in parts)
    end = ends[0] if extent == "shared" else ends[-min_curves]
    if not end > start:
        raise UserError(
            f"the curves share no x range: the latest start is {start:g}, the "
            f"{'earliest' if extent == 'shared' else f'{min_curves}th latest'} end {end:g}"
        )
    grid = np.linspace(start, end, n_points)
    on_grid = np.array(
        [
            np.where((grid >= x[0]) & (grid <= x[-1]), np.interp(grid, x, y), np.nan)
            for x, y, _ in parts
        ]
    )
    count = np.sum(np.isfinite(on_grid), axis=0)
    mean = np.nanmean(on_grid, axis=0)
    sd = np.nanstd(on_grid, axis=0, ddof=1)
    return PointwiseResult(
        grid, mean, sd, mean - k * sd, mean + k * sd, count, on_grid, k, extent, truncated
    )
