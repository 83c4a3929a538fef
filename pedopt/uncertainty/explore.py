"""Explore the set of equally good fits: random walks inside ``f1 <= best f1 + delta_f1``.

A run's own evaluations are where NSGA-II went, and its population collapses onto one basin,
so the designs it evaluated near the best f1 can agree on a variable that the corridors do
not fix. These walks look for the rest of the set: ``n_chains`` chains start from evaluated
near-optimal designs and take Gaussian steps on the unit cube (reflected at the bounds); a
step is kept when the proposal is still inside the set (f1 at most the threshold, no configuration
failed). Each chain's step size adapts towards a 25 % acceptance rate. This explores the
set; it is not an exact sampler of a distribution on it, so its quantiles describe the
explored set, not probabilities.

All chains step together, so each step is one batched evaluation; the generator of step
``t`` is seeded by ``(seed, t)`` and the chains are checkpointed every ``checkpoint_every``
steps, so a resumed walk continues exactly as an uninterrupted one.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pedopt.io import atomic_write_bytes

TARGET_ACCEPTANCE = 0.25
ADAPT_RATE = 0.3
MIN_STEP, MAX_STEP = 1e-4, 0.5


def reflect(U: np.ndarray) -> np.ndarray:
    """Fold coordinates back into [0, 1] (mirror at each bound)."""
    U = np.mod(U, 2.0)
    return np.where(U > 1.0, 2.0 - U, U)


def walk(
    starts: np.ndarray,
    inside: Callable[[np.ndarray], np.ndarray],
    *,
    n_steps: int,
    step0: float,
    seed: int,
    checkpoint: Path,
    progress: Callable[[str], None],
    checkpoint_every: int = 10,
) -> np.ndarray:
    """Accepted designs (unit cube) of random walks from ``starts`` (n_chains, d).

    ``inside(U)`` says which rows of U (unit cube) lie in the set (boolean (n,)).
    """
    U = np.array(starts, dtype=float)
    n, d = U.shape
    sigma = np.full(n, float(step0))
    accepted: list[np.ndarray] = []
    t0_step = 0
    if checkpoint.is_file():
        with np.load(checkpoint) as data:
            if data["starts"].shape == U.shape and np.array_equal(data["starts"], starts):
                U = data["U"].copy()
                sigma = data["sigma"].copy()
                t0_step = int(data["step"])
                accepted = [data["accepted"]] if len(data["accepted"]) else []
    t0 = time.perf_counter()
    for t in range(t0_step, n_steps):
        rng = np.random.default_rng([seed, t])
        proposal = reflect(U + sigma[:, None] * rng.standard_normal((n, d)))
        ok = np.asarray(inside(proposal), dtype=bool)
        U = np.where(ok[:, None], proposal, U)
        if ok.any():
            accepted.append(proposal[ok])
        sigma = np.clip(
            sigma * np.exp(ADAPT_RATE * (ok.astype(float) - TARGET_ACCEPTANCE)), MIN_STEP, MAX_STEP
        )
        step = t + 1
        if step % checkpoint_every == 0 or step == n_steps:
            kept = np.concatenate(accepted) if accepted else np.empty((0, d))
            accepted = [kept] if len(kept) else []
            buf = io.BytesIO()
            np.savez(buf, starts=starts, U=U, sigma=sigma, step=step, accepted=kept)
            atomic_write_bytes(checkpoint, buf.getvalue())
            elapsed = time.perf_counter() - t0
            rate = (step - t0_step) / max(elapsed, 1e-9)
            progress(
                f"near-optimal walk: step {step}/{n_steps}, {len(kept)} designs kept, "
                f"median step {float(np.median(sigma)):.3g}, "
                f"<= {(n_steps - step) / max(rate, 1e-9):4.0f} s left"
            )
    return np.concatenate(accepted) if accepted else np.empty((0, d))


__all__ = ["reflect", "walk"]
