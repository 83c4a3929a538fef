"""Input checks shared by the numerical modules: ground floor, imports nothing of pedopt.

Each raises a ``ValueError`` that names the bad value and the expected form.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np


def check_int(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int >= ``minimum`` (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_bounds(lower: Any, upper: Any) -> tuple[np.ndarray, np.ndarray]:
    """Finite 1-D bounds of equal length with lower < upper everywhere."""
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    if lo.ndim != 1 or lo.size == 0 or lo.shape != hi.shape:
        raise ValueError(
            "lower and upper must be non-empty 1-D arrays of equal length, "
            f"got shapes {lo.shape} and {hi.shape}"
        )
    for name, arr in (("lower", lo), ("upper", hi)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = bad[0]
            raise ValueError(f"{name} must be finite; {name}[{i}] = {arr[i]}")
    bad = np.flatnonzero(~(lo < hi))
    if bad.size:
        i = bad[0]
        raise ValueError(
            f"lower must be < upper elementwise; lower[{i}] = {lo[i]}, upper[{i}] = {hi[i]}"
        )
    return lo, hi
