"""Variance-based (Sobol') global sensitivity indices of a vectorised model, from one batch of runs.

Usage: ``design = saltelli_sample(lower, upper, n_base, seed)``, evaluate
``y = model(design.stacked())`` in one batched call (``y`` of shape ``(N,)`` or ``(N, m)``),
then ``sobol_indices(design, y)``. For a local analysis pass
``neighbourhood_bounds(x, lower, upper, fraction)`` as the bounds.

Estimators (Saltelli et al. 2010, Comput. Phys. Commun. 181, 259-270, table 2), with the
variance of the concatenated f(A), f(B):

- first order, Saltelli 2010: ``S1_i = mean(f(B) * (f(AB_i) - f(A))) / Var``;
- total order, Jansen 1999: ``ST_i = mean((f(A) - f(AB_i))**2) / 2 / Var``.

SALib's ``SALib.analyze.sobol.analyze`` (checked against SALib 1.6) uses the same two
estimators, the same population variance and also centres the outputs on the mean of all runs
first, so on the same runs the point estimates agree to rounding (the test suite checks this).
The intervals differ: SALib reports ``z * std`` of its bootstrap replicates (a normal
interval), this module the percentile interval of the replicates.
"""

from __future__ import annotations

import inspect
import numbers
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy.stats import qmc

from pedopt.checks import check_bounds, check_int

__all__ = [
    "SobolDesign",
    "SobolIndices",
    "ishigami",
    "ishigami_indices",
    "neighbourhood_bounds",
    "saltelli_sample",
    "sobol_indices",
]

# Bootstrap replicates are processed in chunks so that memory stays near this many floats
# whatever n_base, d and the number of outputs.
_CHUNK_FLOATS = 4_000_000

# scipy >= 1.15 takes ``rng``; older versions only ``seed``. Both give the same points for a
# Generator, whereas an int passed as ``seed`` goes through the legacy RandomState path.
_SOBOL_RNG_KW = "rng" if "rng" in inspect.signature(qmc.Sobol).parameters else "seed"


# --------------------------------------------------------------------------- validation


def _check_open_unit(name: str, value: Any) -> float:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and 0 < value < 1
    if not ok:
        raise ValueError(f"{name} must be a real in (0, 1), got {value!r}")
    return float(value)


# --------------------------------------------------------------------------- design


@dataclass(frozen=True, eq=False)
class SobolDesign:
    """Saltelli's radial design: base matrices ``A``, ``B`` and ``AB[i]`` = A with column i of B.

    Rows of :meth:`stacked` are ordered ``[A; B; AB[0]; ...; AB[d-1]]``, each block
    ``n_base`` rows; :meth:`split` undoes that on the model outputs.
    """

    lower: np.ndarray
    upper: np.ndarray
    A: np.ndarray  # (n_base, d)
    B: np.ndarray  # (n_base, d)
    AB: np.ndarray  # (d, n_base, d)
    seed: int
    scramble: bool

    @property
    def n_base(self) -> int:
        return self.A.shape[0]

    @property
    def n_params(self) -> int:
        return self.A.shape[1]

    @property
    def n_runs(self) -> int:
        """Rows of :meth:`stacked`: ``n_base * (d + 2)``."""
        return self.n_base * (self.n_params + 2)

    def stacked(self) -> np.ndarray:
        """All ``n_base * (d + 2)`` points to evaluate, shape ``(n_runs, d)``."""
        return np.concatenate([self.A, self.B, self.AB.reshape(-1, self.n_params)])

    def split(self, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(f(A), f(B), f(AB))`` from the outputs of :meth:`stacked`.

        ``y`` of shape ``(n_runs,)`` or ``(n_runs, m)`` gives ``f(A)``, ``f(B)`` of shape
        ``(n_base,)`` or ``(n_base, m)`` and ``f(AB)`` of shape ``(d, n_base[, m])``.
        """
        y = np.asarray(y, dtype=float)
        if y.ndim not in (1, 2) or y.shape[0] != self.n_runs or (y.ndim == 2 and y.shape[1] < 1):
            raise ValueError(
                f"y must have shape ({self.n_runs},) or ({self.n_runs}, m) with m >= 1 "
                f"(n_base * (d + 2) rows for n_base={self.n_base}, d={self.n_params}), "
                f"got {y.shape}"
            )
        blocks = y.reshape(self.n_params + 2, self.n_base, *y.shape[1:])
        return blocks[0], blocks[1], blocks[2:]


def saltelli_sample(
    lower: Sequence[float] | np.ndarray,
    upper: Sequence[float] | np.ndarray,
    n_base: int,
    seed: int,
    *,
    scramble: bool = True,
) -> SobolDesign:
    """Saltelli design over the box ``[lower, upper]`` from a 2d-dimensional Sobol' sequence.

    ``A`` is the first ``d`` columns of the sequence and ``B`` the last ``d`` (as in SALib), so
    the two are independent. ``n_base`` should be a power of 2 (warned otherwise), because
    only then do the Sobol' points keep their balance properties.
    """
    lo, hi = check_bounds(lower, upper)
    n_base = check_int("n_base", n_base, 2)
    seed = check_int("seed", seed, 0)
    d = lo.size
    if n_base & (n_base - 1):
        warnings.warn(
            f"n_base = {n_base} is not a power of 2; Sobol' points lose their balance "
            f"properties (use e.g. {1 << (n_base.bit_length() - 1)} or {1 << n_base.bit_length()})",
            UserWarning,
            stacklevel=2,
        )
    engine = qmc.Sobol(
        2 * d, scramble=bool(scramble), **{_SOBOL_RNG_KW: np.random.default_rng(seed)}
    )
    with warnings.catch_warnings():
        # Already warned above in this module's words.
        warnings.filterwarnings("ignore", message=".*balance properties", category=UserWarning)
        U = engine.random(n_base)
    A = lo + U[:, :d] * (hi - lo)
    B = lo + U[:, d:] * (hi - lo)
    AB = np.repeat(A[None], d, axis=0)
    idx = np.arange(d)
    AB[idx, :, idx] = B.T
    # Read-only so a design cannot drift from the runs made on it; bounds copied first since
    # asarray may have returned the caller's own arrays.
    lo, hi = lo.copy(), hi.copy()
    for arr in (lo, hi, A, B, AB):
        arr.setflags(write=False)
    return SobolDesign(lo, hi, A, B, AB, seed, bool(scramble))


def neighbourhood_bounds(
    x: Sequence[float] | np.ndarray,
    lower: Sequence[float] | np.ndarray,
    upper: Sequence[float] | np.ndarray,
    fraction: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Box ``x +- fraction * (upper - lower)`` clipped to ``[lower, upper]`` (local analysis)."""
    lo, hi = check_bounds(lower, upper)
    xv = np.asarray(x, dtype=float)
    if xv.shape != lo.shape:
        raise ValueError(f"x must have shape {lo.shape} like the bounds, got {xv.shape}")
    bad = np.flatnonzero(~((lo <= xv) & (xv <= hi)))
    if bad.size:
        i = bad[0]
        raise ValueError(
            f"x must lie within [lower, upper]; x[{i}] = {xv[i]} is outside [{lo[i]}, {hi[i]}]"
        )
    ok = isinstance(fraction, numbers.Real) and not isinstance(fraction, bool)
    if not (ok and np.isfinite(fraction) and fraction > 0):
        raise ValueError(f"fraction must be a finite real > 0, got {fraction!r}")
    half = float(fraction) * (hi - lo)
    return np.maximum(lo, xv - half), np.minimum(hi, xv + half)


# --------------------------------------------------------------------------- estimation


@dataclass(frozen=True, eq=False)
class SobolIndices:
    """First- and total-order indices with bootstrap percentile intervals.

    ``S1``, ``ST`` have shape ``(d,)`` for a 1-D output, ``(d, m)`` for ``m`` outputs;
    ``S1_ci``, ``ST_ci`` have a leading axis of 2 (low, high). ``constant`` (shape ``()`` or
    ``(m,)``) flags outputs with zero variance, whose indices are NaN.
    """

    names: tuple[str, ...]
    S1: np.ndarray
    ST: np.ndarray
    S1_ci: np.ndarray
    ST_ci: np.ndarray
    constant: np.ndarray
    n_base: int
    n_used: int
    n_dropped: int
    n_bootstrap: int
    confidence: float

    def to_frame(self) -> pd.DataFrame:
        """One row per (output, parameter)."""
        S1, ST = np.atleast_1d(self.S1), np.atleast_1d(self.ST)
        if S1.ndim == 1:
            S1, ST = S1[:, None], ST[:, None]
            S1_ci, ST_ci = self.S1_ci[..., None], self.ST_ci[..., None]
        else:
            S1_ci, ST_ci = self.S1_ci, self.ST_ci
        d, m = S1.shape
        constant = np.broadcast_to(self.constant, (m,))
        return pd.DataFrame(
            {
                "output": np.repeat(np.arange(m), d),
                "parameter": np.tile(np.asarray(self.names, dtype=object), m),
                "S1": S1.T.ravel(),
                "S1_low": S1_ci[0].T.ravel(),
                "S1_high": S1_ci[1].T.ravel(),
                "ST": ST.T.ravel(),
                "ST_low": ST_ci[0].T.ravel(),
                "ST_high": ST_ci[1].T.ravel(),
                "constant": np.repeat(constant, d),
            }
        )


def _estimate(
    fA: np.ndarray, fB: np.ndarray, fAB: np.ndarray, constant: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """S1, ST ``(d, ..., m)`` from fA, fB of shape ``(..., n, m)`` and fAB ``(d, ..., n, m)``."""
    var = np.var(np.concatenate([fA, fB], axis=-2), axis=-2)
    # A bootstrap replicate may hit zero variance where the full sample did not: NaN, not inf.
    var = np.where((var > 0) & ~constant, var, np.nan)
    S1 = np.mean(fB * (fAB - fA), axis=-2) / var
    ST = 0.5 * np.mean((fA - fAB) ** 2, axis=-2) / var
    return S1, ST


def sobol_indices(
    design: SobolDesign,
    y: Any,
    *,
    n_bootstrap: int = 200,
    confidence: float = 0.95,
    seed: int = 0,
    names: Sequence[str] | None = None,
) -> SobolIndices:
    """Sobol' indices from the outputs ``y`` of ``design.stacked()``.

    Base rows whose ``d + 2`` runs are not all finite (failed simulations) are dropped from
    A, B and every AB_i alike and counted in ``n_dropped``. ``n_bootstrap = 0`` skips the
    intervals (NaN). The bootstrap resamples base rows with replacement, drawn from ``seed``.
    """
    if not isinstance(design, SobolDesign):
        raise ValueError(f"design must be a SobolDesign, got {type(design).__name__}")
    n_bootstrap = check_int("n_bootstrap", n_bootstrap, 0)
    confidence = _check_open_unit("confidence", confidence)
    seed = check_int("seed", seed, 0)
    d = design.n_params
    if names is None:
        names = tuple(f"x{i}" for i in range(d))
    else:
        names = tuple(str(s) for s in names)
        if len(names) != d:
            raise ValueError(f"names must have {d} entries (one per parameter), got {len(names)}")

    fA, fB, fAB = design.split(y)
    multi = fA.ndim == 2
    if not multi:
        fA, fB, fAB = fA[:, None], fB[:, None], fAB[..., None]

    finite = (
        np.isfinite(fA).all(axis=1)
        & np.isfinite(fB).all(axis=1)
        & np.isfinite(fAB).all(axis=(0, 2))
    )
    n_used = int(finite.sum())
    n_dropped = design.n_base - n_used
    if n_used < 2:
        raise ValueError(
            f"only {n_used} of {design.n_base} base rows have finite outputs at all d + 2 = "
            f"{d + 2} runs; need at least 2"
        )
    if n_dropped:
        # Failures that depend on the inputs bias the indices towards the surviving region.
        warnings.warn(
            f"dropped {n_dropped} of {design.n_base} base rows with non-finite outputs",
            RuntimeWarning,
            stacklevel=2,
        )
        fA, fB, fAB = fA[finite], fB[finite], fAB[:, finite]

    fAandB = np.concatenate([fA, fB])
    scale = np.max(np.abs(fAandB), axis=0)
    constant = np.ptp(fAandB, axis=0) <= 16 * np.finfo(float).eps * scale
    if constant.any():
        warnings.warn(
            f"output(s) {np.flatnonzero(constant).tolist()} are constant over the design; "
            "their indices are NaN",
            RuntimeWarning,
            stacklevel=2,
        )
    # The S1 estimator is not shift-invariant in finite samples: its error grows with the
    # output's mean, so centre on the mean of all runs (as SALib does).
    centre = np.mean(np.concatenate([fAandB, fAB.reshape(-1, fA.shape[1])]), axis=0)
    fA, fB, fAB = fA - centre, fB - centre, fAB - centre

    with np.errstate(invalid="ignore", divide="ignore"):
        S1, ST = _estimate(fA, fB, fAB, constant)

    m = fA.shape[1]
    S1_ci = np.full((2, d, m), np.nan)
    ST_ci = np.full((2, d, m), np.nan)
    if n_bootstrap:
        # Drawn in one go so that the replicates do not depend on the chunking below.
        rows = np.random.default_rng(seed).integers(0, n_used, size=(n_bootstrap, n_used))
        chunk = max(1, _CHUNK_FLOATS // (n_used * (d + 2) * m))
        boot1 = np.empty((d, n_bootstrap, m))
        bootT = np.empty((d, n_bootstrap, m))
        for start in range(0, n_bootstrap, chunk):
            r = rows[start : start + chunk]
            with np.errstate(invalid="ignore", divide="ignore"):
                b1, bT = _estimate(fA[r], fB[r], fAB[:, r], constant)
            boot1[:, start : start + chunk] = b1
            bootT[:, start : start + chunk] = bT
        q = 100 * np.array([(1 - confidence) / 2, (1 + confidence) / 2])
        with warnings.catch_warnings():
            # All-NaN slices (constant outputs) are expected to give NaN.
            warnings.simplefilter("ignore", RuntimeWarning)
            S1_ci = np.nanpercentile(boot1, q, axis=1)
            ST_ci = np.nanpercentile(bootT, q, axis=1)

    if not multi:
        S1, ST, S1_ci, ST_ci, constant = (
            S1[:, 0],
            ST[:, 0],
            S1_ci[..., 0],
            ST_ci[..., 0],
            constant[0],
        )
    return SobolIndices(
        names=names,
        S1=S1,
        ST=ST,
        S1_ci=S1_ci,
        ST_ci=ST_ci,
        constant=np.asarray(constant),
        n_base=design.n_base,
        n_used=n_used,
        n_dropped=n_dropped,
        n_bootstrap=n_bootstrap,
        confidence=confidence,
    )


# --------------------------------------------------------------------------- verification


def ishigami(X: Any, a: float = 7.0, b: float = 0.1) -> np.ndarray:
    """Ishigami function ``sin x1 + a sin^2 x2 + b x3^4 sin x1`` of rows ``X`` (shape (N, 3))."""
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"X must have shape (N, 3), got {X.shape}")
    x1, x2, x3 = X.T
    return np.sin(x1) + a * np.sin(x2) ** 2 + b * x3**4 * np.sin(x1)


def ishigami_indices(a: float = 7.0, b: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``(S1, ST)`` of :func:`ishigami` with inputs uniform on ``[-pi, pi]^3``."""
    pi4 = np.pi**4
    v1 = 0.5 * (1 + b * pi4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * pi4**2 * (1 / 18 - 1 / 50)
    var = v1 + v2 + v13
    return np.array([v1, v2, 0.0]) / var, np.array([v1 + v13, v2, v13]) / var
