"""Kriging cross-validation design of experiments: maximin LHS seed, CV-error infill, resumable."""

from __future__ import annotations

import copy
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize
from scipy.linalg import LinAlgError, cho_solve, cholesky, solve_triangular
from scipy.linalg.lapack import dpotri
from scipy.spatial.distance import cdist, pdist, squareform
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Kernel, Matern, WhiteKernel
from threadpoolctl import threadpool_limits

from pedopt.checks import check_bounds, check_int

__all__ = [
    "STOP_BUDGET",
    "STOP_NO_INFILL",
    "STOP_Q2_TARGET",
    "DOEState",
    "KrigingModel",
    "maximin_lhs",
    "propose_infill",
    "run_doe",
    "scale_to_bounds",
    "scale_to_unit",
]

# Hyperparameter bounds, for inputs in the unit cube and standardised outputs.
_CONSTANT_BOUNDS = (1e-2, 1e2)
_LENGTH_SCALE_BOUNDS = (1e-2, 1e2)
# The simulations are deterministic, so the nugget only regularises the kernel matrix (and
# absorbs the roughness of penalised failures); it may not explain more than 1 % of the variance.
_NUGGET_BOUNDS = (1e-8, 1e-2)
_NUGGET_START = 1e-6
# Caps the cost of one hyperparameter fit; fits of 29 variables converge in about 100.
_MAX_LBFGS_ITER = 200

STOP_BUDGET = "budget"
STOP_Q2_TARGET = "q2_target"
STOP_NO_INFILL = "no_admissible_infill"


# --------------------------------------------------------------------------- validation


def _check_real(name: str, value: Any, low: float, high: float, low_open: bool = False) -> float:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and np.isfinite(value)
    ok = ok and (low < value if low_open else low <= value) and value <= high
    if not ok:
        interval = f"{'(' if low_open else '['}{low}, {high}]"
        raise ValueError(f"{name} must be a finite real in {interval}, got {value!r}")
    return float(value)


def _check_matrix(name: str, A: Any, n_cols: int | None = None, min_rows: int = 1) -> np.ndarray:
    A = np.asarray(A, dtype=float)
    expected = f"(n, {n_cols})" if n_cols is not None else "(n, n_columns)"
    if A.ndim != 2 or A.shape[0] < min_rows or (n_cols is not None and A.shape[1] != n_cols):
        raise ValueError(
            f"{name} must be a 2-D array of shape {expected} with n >= {min_rows}, "
            f"got shape {A.shape}"
        )
    if not np.isfinite(A).all():
        raise ValueError(f"{name} must be finite; rows {np.flatnonzero(~np.isfinite(A).all(1))}")
    return A


# --------------------------------------------------------------------------- sampling


def maximin_lhs(
    n: int, n_dim: int, rng: np.random.Generator, n_candidates: int = 50, *, n_swaps: int = 1000
) -> np.ndarray:
    """Latin hypercube of ``n`` points in ``[0, 1]^n_dim`` maximising the minimum pairwise distance.

    The best of ``n_candidates`` random Latin hypercubes is improved by ``n_swaps`` trial swaps
    of one coordinate between a point of the closest pair and a random point (swaps keep every
    dimension stratified: exactly one point per bin ``[k/n, (k+1)/n)``); a swap is kept only if
    it increases the minimum distance.
    """
    n = check_int("n", n, 2)
    n_dim = check_int("n_dim", n_dim, 1)
    n_candidates = check_int("n_candidates", n_candidates, 1)
    n_swaps = check_int("n_swaps", n_swaps, 0)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")

    best, best_d = None, -np.inf
    for _ in range(n_candidates):
        U = (rng.permuted(np.tile(np.arange(n), (n_dim, 1)), axis=1).T + rng.random((n, n_dim))) / n
        d = pdist(U).min()
        if d > best_d:
            best, best_d = U, d

    U = best
    D = squareform(pdist(U, "sqeuclidean"))
    np.fill_diagonal(D, np.inf)
    d_min = D.min()
    for _ in range(n_swaps):
        i, j = np.unravel_index(np.argmin(D), D.shape)
        p = (i, j)[rng.integers(2)]
        q = (p + 1 + rng.integers(n - 1)) % n  # any point but p
        k = rng.integers(n_dim)
        U[[p, q], k] = U[[q, p], k]
        rows = ((U[[p, q], None, :] - U[None, :, :]) ** 2).sum(-1)
        rows[0, p] = rows[1, q] = np.inf
        old = D[[p, q]].copy()
        D[[p, q]], D[:, [p, q]] = rows, rows.T
        new_min = D.min()
        if new_min > d_min:
            d_min = new_min
        else:
            U[[p, q], k] = U[[q, p], k]
            D[[p, q]], D[:, [p, q]] = old, old.T
    return U


def scale_to_bounds(U: Any, lower: Any, upper: Any) -> np.ndarray:
    """Map points from the unit cube to the box ``[lower, upper]``."""
    lo, hi = check_bounds(lower, upper)
    U = _check_matrix("U", U, lo.size, min_rows=0)
    return lo + U * (hi - lo)


def scale_to_unit(X: Any, lower: Any, upper: Any) -> np.ndarray:
    """Map points from the box ``[lower, upper]`` to the unit cube."""
    lo, hi = check_bounds(lower, upper)
    X = _check_matrix("X", X, lo.size, min_rows=0)
    return (X - lo) / (hi - lo)


# --------------------------------------------------------------------------- Kriging


def _neg_log_marginal_likelihood(
    theta: np.ndarray, U: np.ndarray, y: np.ndarray
) -> tuple[float, np.ndarray]:
    """Negative log marginal likelihood of ``C * Matern52(ARD) + White`` and its gradient.

    ``theta`` is sklearn's log-parameter vector ``[log C, log l_1..l_d, log noise]``. Exact, like
    sklearn's, but the length-scale gradient is reduced by matrix products instead of an
    ``(n, n, n_theta)`` tensor: ~10x faster for 29 variables at n = 300.
    """
    c, ls, noise = np.exp(theta[0]), np.exp(theta[1:-1]), np.exp(theta[-1])
    Z = U / ls
    s = np.sqrt(5.0 * squareform(pdist(Z, "sqeuclidean")))
    e = np.exp(-s)
    K = c * (1.0 + s + s * s / 3.0) * e
    K[np.diag_indices_from(K)] += noise
    try:
        L = cholesky(K, lower=True, check_finite=False)
    except LinAlgError:
        # As sklearn does: an infinitely bad point the line search backs away from.
        return np.inf, np.zeros_like(theta)
    alpha = cho_solve((L, True), y, check_finite=False)
    lml = -0.5 * y @ alpha - np.log(np.diag(L)).sum() - 0.5 * y.size * np.log(2.0 * np.pi)
    K_inv, _ = dpotri(L, lower=1)
    K_inv = np.tril(K_inv) + np.tril(K_inv, -1).T  # dpotri fills only the lower triangle
    W = np.outer(alpha, alpha) - K_inv
    # dK/dlog(l_k) = M_ij (z_ik - z_jk)^2 elementwise with M below; its trace against W expands
    # into row sums and one matrix product.
    M = W * (c * 5.0 / 3.0) * (1.0 + s) * e
    grad = np.empty_like(theta)
    grad[0] = 0.5 * np.sum(W * (K - noise * np.eye(y.size)))
    grad[1:-1] = M.sum(1) @ Z**2 - np.sum(Z * (M @ Z), axis=0)
    grad[-1] = 0.5 * noise * np.trace(W)
    return -lml, -grad


def _kernel(n_dim: int) -> Kernel:
    # The start length scale puts typical pairwise distances of a space-filling design near
    # one correlation length, whatever the dimension.
    return ConstantKernel(1.0, _CONSTANT_BOUNDS) * Matern(
        np.full(n_dim, 0.5 * np.sqrt(n_dim)), _LENGTH_SCALE_BOUNDS, nu=2.5
    ) + WhiteKernel(_NUGGET_START, _NUGGET_BOUNDS)


def _fit_theta(
    U: np.ndarray, y: np.ndarray, n_restarts: int, rng: np.random.Generator
) -> np.ndarray:
    """Maximum-likelihood log-hyperparameters: L-BFGS-B from the default start and restarts."""
    kernel = _kernel(U.shape[1])
    bounds = kernel.bounds
    # Restarts perturb the default start (factor ~e) instead of sampling the whole box: in 29
    # dimensions a log-uniform draw almost surely has some tiny length scales, where the
    # likelihood is flat and L-BFGS-B stops at once.
    starts = [kernel.theta] + [
        np.clip(kernel.theta + rng.normal(size=kernel.theta.size), bounds[:, 0], bounds[:, 1])
        for _ in range(n_restarts)
    ]
    best = None
    for theta0 in starts:
        res = scipy.optimize.minimize(
            _neg_log_marginal_likelihood,
            theta0,
            args=(U, y),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": _MAX_LBFGS_ITER},
        )
        if best is None or res.fun < best.fun:
            best = res
    return best.x


class KrigingModel:
    """Kriging surrogate: one Gaussian process per objective column.

    Inputs are scaled to the unit cube of ``[lower, upper]`` and each objective is standardised.
    The kernel is ``C * Matern(nu=2.5)`` with one length scale per variable plus a bounded
    ``WhiteKernel`` nugget. Hyperparameters maximise the marginal likelihood from a fixed start
    and ``n_restarts_optimizer`` perturbed starts drawn from ``seed``, so fitting is
    deterministic. One restart keeps a 29-variable fit at n = 300 under a second per objective.
    """

    def __init__(self, lower: Any, upper: Any, *, seed: int = 0, n_restarts_optimizer: int = 1):
        self.lower, self.upper = check_bounds(lower, upper)
        self.seed = check_int("seed", seed, 0)
        self.n_restarts_optimizer = check_int("n_restarts_optimizer", n_restarts_optimizer, 0)

    def fit(self, X: Any, F: Any) -> KrigingModel:
        """Fit one GP per column of ``F`` (n, n_obj) on designs ``X`` (n, n_var) in real units."""
        X = _check_matrix("X", X, self.lower.size, min_rows=2)
        F = _check_matrix("F", F, min_rows=X.shape[0])
        if F.shape[0] != X.shape[0]:
            raise ValueError(f"F must have {X.shape[0]} rows like X, got shape {F.shape}")
        U = scale_to_unit(X, self.lower, self.upper)
        self.y_mean_ = F.mean(axis=0)
        scale = F.std(axis=0)
        # A constant objective stays exactly zero after centring; any scale will do.
        self.y_scale_ = np.where(scale > 0, scale, 1.0)
        Y = (F - self.y_mean_) / self.y_scale_
        self.gps_ = []
        # Single-threaded BLAS: on matrices this small threading slows the fit several-fold
        # (worse on a loaded machine), and a resumed run must not depend on the thread count.
        with threadpool_limits(1, user_api="blas"):
            for j in range(F.shape[1]):
                rng = np.random.default_rng([self.seed, j])
                theta = _fit_theta(U, Y[:, j], self.n_restarts_optimizer, rng)
                gp = GaussianProcessRegressor(
                    _kernel(U.shape[1]).clone_with_theta(theta), alpha=0.0, optimizer=None
                )
                self.gps_.append(gp.fit(U, Y[:, j]))
        # Diagonal of K^-1 (K with nugget) from the stored Cholesky factor, for closed-form LOO.
        eye = np.eye(U.shape[0])
        self.kinv_diag_ = np.column_stack(
            [(solve_triangular(gp.L_, eye, lower=True) ** 2).sum(axis=0) for gp in self.gps_]
        )
        self.loo_std_ = np.column_stack([gp.alpha_ for gp in self.gps_]) / self.kinv_diag_
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "gps_"):
            raise ValueError("this KrigingModel is not fitted yet; call fit(X, F) first")

    def predict(
        self, X: Any, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Predicted objectives (m, n_obj) at ``X`` (m, n_var), with the predictive std if asked."""
        self._check_fitted()
        U = scale_to_unit(X, self.lower, self.upper)
        if not return_std:
            return (
                np.column_stack([gp.predict(U) for gp in self.gps_]) * self.y_scale_ + self.y_mean_
            )
        out = [gp.predict(U, return_std=True) for gp in self.gps_]
        mean = np.column_stack([m for m, _ in out]) * self.y_scale_ + self.y_mean_
        return mean, np.column_stack([s for _, s in out]) * self.y_scale_

    def loo_residuals(self) -> np.ndarray:
        """Leave-one-out residuals ``y_i - yhat_{-i}(x_i)`` (n, n_obj) in objective units.

        Closed form (Dubrule 1983) ``e_i = [K^-1 y]_i / [K^-1]_ii`` with the hyperparameters,
        output mean and scale held at their fitted values.
        """
        self._check_fitted()
        return self.loo_std_ * self.y_scale_

    def q2(self) -> np.ndarray:
        """Cross-validated ``Q^2 = 1 - PRESS / sum((y - mean)^2)`` per objective (n_obj,).

        A constant objective is predicted exactly and gets ``Q^2 = 1``.
        """
        self._check_fitted()
        press = (self.loo_std_**2).sum(axis=0)
        ss = np.array([(gp.y_train_**2).sum() for gp in self.gps_])
        return np.where(ss > 0, 1.0 - press / np.where(ss > 0, ss, 1.0), 1.0)


# --------------------------------------------------------------------------- infill


def _cv_error(model: KrigingModel, X: np.ndarray) -> np.ndarray:
    """Predicted cross-validation error at ``X`` (m,), summed over standardised objectives.

    For each objective, the squared LOO residual of every design divided by its LOO predictive
    variance (``1 / [K^-1]_ii``; ~1 where the GP is calibrated) is smoothed to ``x`` with weights
    proportional to the fitted kernel ``k(x, x_i)``, then multiplied by the predictive variance
    ``s^2(x)``: unexplored regions score through ``s^2``, regions where the model proved
    over-confident through the ratio.
    """
    U = scale_to_unit(X, model.lower, model.upper)
    score = np.zeros(U.shape[0])
    for j, gp in enumerate(model.gps_):
        _, std = gp.predict(U, return_std=True)
        k = gp.kernel_(U, gp.X_train_)
        k_sum = k.sum(axis=1, keepdims=True)
        # Beyond every correlation length k underflows to 0: fall back to the mean ratio.
        w = np.divide(k, k_sum, out=np.full_like(k, 1.0 / k.shape[1]), where=k_sum > 0)
        ratio = model.loo_std_[:, j] ** 2 * model.kinv_diag_[:, j]
        score += std**2 * (w @ ratio)
    return score


def propose_infill(
    model: KrigingModel,
    X_existing: Any,
    lower: Any,
    upper: Any,
    batch_size: int,
    min_distance: float,
    rng: np.random.Generator,
    n_candidates: int = 2000,
) -> np.ndarray:
    """Up to ``batch_size`` new designs (real units) where the predicted CV error is largest.

    ``n_candidates`` uniform points in ``[lower, upper]`` are scored by the cross-validation
    error estimate of ``_cv_error`` and picked greedily, best first, skipping any closer than
    ``min_distance`` (Euclidean, in the unit cube of the bounds) to ``X_existing`` or to a point
    already picked. Returns fewer rows (possibly none) when too few candidates are admissible.
    """
    if not isinstance(model, KrigingModel):
        raise ValueError(f"model must be a KrigingModel, got {type(model).__name__}")
    model._check_fitted()
    lo, hi = check_bounds(lower, upper)
    if lo.size != model.lower.size:
        raise ValueError(f"bounds have {lo.size} variables but the model has {model.lower.size}")
    U_old = scale_to_unit(_check_matrix("X_existing", X_existing, lo.size), lo, hi)
    batch_size = check_int("batch_size", batch_size, 1)
    min_distance = _check_real("min_distance", min_distance, 0.0, np.inf)
    n_candidates = check_int("n_candidates", n_candidates, 1)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")

    U = rng.random((n_candidates, lo.size))
    # Single-threaded for the same reason as KrigingModel.fit: a resumed run on a machine with
    # another core count must rank the candidates identically.
    with threadpool_limits(1, user_api="blas"):
        score = _cv_error(model, scale_to_bounds(U, lo, hi))
    admissible = cdist(U, U_old).min(axis=1) >= min_distance
    picked: list[int] = []
    while len(picked) < batch_size and admissible.any():
        best = int(np.flatnonzero(admissible)[np.argmax(score[admissible])])
        picked.append(best)
        admissible &= np.linalg.norm(U - U[best], axis=1) >= min_distance
        admissible[best] = False
    return scale_to_bounds(U[picked], lo, hi)


# --------------------------------------------------------------------------- driver


@dataclass
class DOEState:
    """Progress of a DOE run: every evaluated design, its objectives and the Q^2 history.

    ``q2_history`` holds one entry per evaluated batch (batch 0 is the initial LHS):
    ``{"batch": int, "n_evaluated": int, "q2": [float, ...]}``. ``stop_reason`` is ``None``
    while the run should continue, else ``"q2_target"`` (checked first), ``"budget"`` or
    ``"no_admissible_infill"``.
    """

    X: np.ndarray
    F: np.ndarray
    q2_history: list[dict[str, Any]] = field(default_factory=list)
    stop_reason: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe form (nested lists); floats round-trip exactly through ``json``."""
        return {
            "X": self.X.tolist(),
            "F": self.F.tolist(),
            "q2_history": copy.deepcopy(self.q2_history),
            "stop_reason": self.stop_reason,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DOEState:
        """Inverse of :meth:`to_dict`."""
        missing = {"X", "F", "q2_history", "stop_reason"} - set(data)
        if missing:
            raise ValueError(f"DOEState dict lacks keys {sorted(missing)}")
        X = _check_matrix("X", data["X"])
        F = _check_matrix("F", data["F"])
        history = [
            {
                "batch": int(h["batch"]),
                "n_evaluated": int(h["n_evaluated"]),
                "q2": [float(v) for v in h["q2"]],
            }
            for h in data["q2_history"]
        ]
        return cls(X=X, F=F, q2_history=history, stop_reason=data["stop_reason"])


def _evaluate(
    evaluate: Callable[[np.ndarray], np.ndarray], X: np.ndarray, n_obj: int | None
) -> np.ndarray:
    # A copy, so that evaluate cannot alter the designs that get recorded.
    F = np.asarray(evaluate(X.copy()), dtype=float)
    n_obj = F.shape[-1] if n_obj is None and F.ndim == 2 else n_obj
    if F.ndim != 2 or F.shape[0] != X.shape[0] or F.shape[1] != n_obj or n_obj == 0:
        raise ValueError(
            f"evaluate must return an array of shape (m, n_obj) = ({X.shape[0]}, "
            f"{n_obj if n_obj else 'n_obj >= 1'}) for {X.shape[0]} designs, got shape {F.shape}"
        )
    bad = np.flatnonzero(~np.isfinite(F).all(axis=1))
    if bad.size:
        raise ValueError(
            f"evaluate returned non-finite objectives for designs {bad.tolist()} of the batch; "
            "penalise failed simulations with a finite value"
        )
    return F


def _stop_reason(state: DOEState, budget: int, q2_target: float) -> str | None:
    if min(state.q2_history[-1]["q2"]) >= q2_target:
        return STOP_Q2_TARGET
    if state.X.shape[0] >= budget:
        return STOP_BUDGET
    return None


def _check_state(state: Any, n_var: int) -> None:
    if not isinstance(state, DOEState):
        raise ValueError(f"state must be a DOEState, got {type(state).__name__}")
    X = _check_matrix("state.X", state.X, n_var, min_rows=2)
    F = _check_matrix("state.F", state.F, min_rows=X.shape[0])
    if F.shape[0] != X.shape[0]:
        raise ValueError(f"state.F must have {X.shape[0]} rows like state.X, got {F.shape}")
    if not state.q2_history or state.q2_history[-1]["n_evaluated"] != X.shape[0]:
        raise ValueError(
            f"state.q2_history must end with the entry for n_evaluated={X.shape[0]}, "
            f"got {state.q2_history[-1:]}"
        )


def run_doe(  # noqa: PLR0913 - DOESettings' fields one by one: this module knows no settings
    evaluate: Callable[[np.ndarray], np.ndarray],
    lower: Any,
    upper: Any,
    *,
    n_initial: int,
    batch_size: int,
    budget: int,
    q2_target: float,
    min_distance: float,
    seed: int,
    state: DOEState | None = None,
    on_batch: Callable[[DOEState], None] | None = None,
) -> DOEState:
    """Maximin LHS of ``n_initial`` designs, then Kriging CV-error infill batches.

    ``evaluate`` maps (m, n_var) designs in real units to finite (m, n_obj) objectives. The run
    stops when the smallest Q^2 over objectives reaches ``q2_target``, when ``budget``
    evaluations are done (the last batch is trimmed to fit), or when no candidate is at least
    ``min_distance`` (unit cube) from every design. After each evaluated batch, ``on_batch``
    receives a new state (never mutated later) to checkpoint. Passing a checkpointed ``state``
    resumes the run: batch ``b`` draws its randomness from ``(seed, b)`` and fitting is
    deterministic, so the result equals that of an uninterrupted run with the same arguments.
    """
    if not callable(evaluate):
        raise ValueError(f"evaluate must be callable, got {type(evaluate).__name__}")
    lo, hi = check_bounds(lower, upper)
    n_initial = check_int("n_initial", n_initial, 2)
    budget = check_int("budget", budget, 2)
    if n_initial > budget:
        raise ValueError(f"n_initial must be <= budget={budget}, got {n_initial}")
    batch_size = check_int("batch_size", batch_size, 1)
    q2_target = _check_real("q2_target", q2_target, 0.0, 1.0, low_open=True)
    min_distance = _check_real("min_distance", min_distance, 0.0, np.inf)
    seed = check_int("seed", seed, 0)

    def record(
        X: np.ndarray, F: np.ndarray, batch: int, history: list
    ) -> tuple[DOEState, KrigingModel]:
        model = KrigingModel(lo, hi, seed=seed).fit(X, F)
        entry = {"batch": batch, "n_evaluated": X.shape[0], "q2": model.q2().tolist()}
        new = DOEState(X=X, F=F, q2_history=[*history, entry])
        new.stop_reason = _stop_reason(new, budget, q2_target)
        if on_batch is not None:
            on_batch(new)
        return new, model

    if state is None:
        U0 = maximin_lhs(n_initial, lo.size, np.random.default_rng([seed, 0]))
        X0 = scale_to_bounds(U0, lo, hi)
        state, model = record(X0, _evaluate(evaluate, X0, None), 0, [])
    else:
        _check_state(state, lo.size)
        # Re-deciding lets a finished run continue under a larger budget or a stricter target.
        state = DOEState(state.X, state.F, list(state.q2_history))
        state.stop_reason = _stop_reason(state, budget, q2_target)
        model = None

    while state.stop_reason is None:
        if model is None:
            model = KrigingModel(lo, hi, seed=seed).fit(state.X, state.F)
        batch = state.q2_history[-1]["batch"] + 1
        X_new = propose_infill(
            model,
            state.X,
            lo,
            hi,
            min(batch_size, budget - state.X.shape[0]),
            min_distance,
            np.random.default_rng([seed, batch]),
        )
        if X_new.shape[0] == 0:
            return DOEState(state.X, state.F, state.q2_history, STOP_NO_INFILL)
        F_new = _evaluate(evaluate, X_new, state.F.shape[1])
        state, model = record(
            np.vstack([state.X, X_new]), np.vstack([state.F, F_new]), batch, state.q2_history
        )
    return state
