"""Sobol' indices of a calibration's fit errors and injury moments over one region of the space.

Outputs (:func:`output_names`): f1, each configuration's normalised RMS error and each
configuration's injury moment. A design that fails a configuration (diverged, or not run to
the corridor's end: the objectives' penalty) or never reaches the 50%-risk moment gives NaN
there; :func:`pedopt.sensitivity.sobol_indices` drops such base rows for that output and
the table counts them.

``simulator``: Saltelli's design of ``n_base`` base rows, every point simulated.
``surrogate``: ``n_train`` maximin-LHS designs simulated, one :class:`pedopt.doe.
KrigingModel` per output fitted on the finite ones (its cross-validated Q^2 reported), and
the indices computed on the surrogate's predictions over a ``surrogate_n_base`` design.
The simulations run in blocks, each written to a checkpoint, so a killed analysis resumes
inside a region.
"""

from __future__ import annotations

import io
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pedopt.doe import KrigingModel, maximin_lhs, scale_to_bounds
from pedopt.io import atomic_write_bytes
from pedopt.sensitivity import SobolDesign, saltelli_sample, sobol_indices

MIN_FINITE_ROWS = 8
"""Fewer finite base rows (or training designs) than this leave an output's indices NaN."""

COLUMNS = (
    "region",
    "output",
    "parameter",
    "S1",
    "S1_low",
    "S1_high",
    "ST",
    "ST_low",
    "ST_high",
    "method",
    "n_base",
    "n_designs_simulated",
    "n_simulations",
    "n_used",
    "n_dropped",
    "q2",
    "wall_s",
    "confidence",
    "lower",
    "upper",
    "note",
)


def output_names(configurations: list[str]) -> list[str]:
    """The outputs whose indices are computed, in column order of the evaluated matrix."""
    return (
        ["f1"] + [f"{c}_nrms" for c in configurations] + [f"{c}_injury_Nm" for c in configurations]
    )


@dataclass(frozen=True)
class Region:
    """A box of the decision space and the seed of its samples."""

    name: str
    lower: np.ndarray
    upper: np.ndarray
    seed: int


def evaluate_blocks(
    X: np.ndarray,
    fn: Callable[[np.ndarray], np.ndarray],
    n_out: int,
    *,
    block_rows: int,
    checkpoint: Path,
    progress: Callable[[str], None],
    label: str,
) -> np.ndarray:
    """``fn`` over the rows of ``X`` in blocks; every finished block is checkpointed.

    The checkpoint holds the outputs so far and ``X`` itself: a checkpoint made for other
    designs (changed settings) is not reused.
    """
    Y = np.full((len(X), n_out), math.nan)
    done = 0
    if checkpoint.is_file():
        with np.load(checkpoint) as data:
            if data["X"].shape == X.shape and np.array_equal(data["X"], X):
                done = int(data["done"])
                Y[:done] = data["Y"][:done]
    t0 = time.perf_counter()
    start_done = done
    while done < len(X):
        end = min(done + block_rows, len(X))
        Y[done:end] = fn(X[done:end])
        done = end
        buf = io.BytesIO()
        np.savez(buf, X=X, Y=Y, done=done)
        atomic_write_bytes(checkpoint, buf.getvalue())
        elapsed = time.perf_counter() - t0
        rate = (done - start_done) / max(elapsed, 1e-9)
        progress(
            f"{label}: {done}/{len(X)} designs, {elapsed:5.0f} s, "
            f"<= {(len(X) - done) / max(rate, 1e-9):5.0f} s left"
        )
    return Y


def _indices_rows(
    design: SobolDesign,
    y: np.ndarray,
    names: list[str],
    *,
    n_bootstrap: int,
    confidence: float,
    seed: int,
) -> tuple[dict[str, np.ndarray], int, int, str]:
    fA, fB, fAB = design.split(y)
    n_used = int((np.isfinite(fA) & np.isfinite(fB) & np.isfinite(fAB).all(axis=0)).sum())
    nan = np.full(len(names), math.nan)
    empty = {k: nan for k in ("S1", "S1_low", "S1_high", "ST", "ST_low", "ST_high")}
    if n_used < MIN_FINITE_ROWS:
        note = (
            f"only {n_used} of {design.n_base} base rows finite at all {len(names) + 2} points "
            f"(failed or never reaching the 50%-risk moment); indices not estimated"
        )
        return empty, n_used, design.n_base - n_used, note
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        idx = sobol_indices(
            design, y, n_bootstrap=n_bootstrap, confidence=confidence, seed=seed, names=names
        )
    notes = sorted({str(w.message) for w in caught})
    if bool(np.asarray(idx.constant)):
        return empty, idx.n_used, idx.n_dropped, "output constant over the region"
    rows = {
        "S1": idx.S1,
        "S1_low": idx.S1_ci[0],
        "S1_high": idx.S1_ci[1],
        "ST": idx.ST,
        "ST_low": idx.ST_ci[0],
        "ST_high": idx.ST_ci[1],
    }
    return rows, idx.n_used, idx.n_dropped, "; ".join(notes)


@dataclass(frozen=True)
class SobolBudget:
    """How one region's indices are estimated: the method and its sample counts."""

    method: str
    n_base: int
    n_train: int
    surrogate_n_base: int
    n_bootstrap: int
    confidence: float
    block_rows: int


def sobol_region(
    region: Region,
    evaluate: Callable[[np.ndarray], np.ndarray],
    outputs: list[str],
    names: list[str],
    budget: SobolBudget,
    *,
    simulations_per_design: int,
    checkpoint: Path,
    progress: Callable[[str], None],
) -> pd.DataFrame:
    """The indices of every output over ``region`` (rows of :data:`COLUMNS`).

    ``evaluate(X)`` returns the outputs (n, len(outputs)) of designs X;
    ``simulations_per_design`` is how many simulations one such design costs (stated).
    """
    method, n_base, n_train = budget.method, budget.n_base, budget.n_train
    surrogate_n_base, block_rows = budget.surrogate_n_base, budget.block_rows
    n_bootstrap, confidence = budget.n_bootstrap, budget.confidence
    t0 = time.perf_counter()
    d = len(names)
    label = f"Sobol {region.name} ({method})"
    q2 = np.full(len(outputs), math.nan)
    # the designs simulated: Saltelli's points themselves, or a Kriging surrogate's training set
    if method == "simulator":
        design = saltelli_sample(region.lower, region.upper, n_base, region.seed)
        X = design.stacked()
    elif method == "surrogate":
        rng = np.random.default_rng(region.seed)
        U = maximin_lhs(n_train, d, rng, n_candidates=10, n_swaps=200)
        X = scale_to_bounds(U, region.lower, region.upper)
    else:
        raise ValueError(f"method = {method!r}; expected 'simulator' or 'surrogate'")
    Y = evaluate_blocks(
        X,
        evaluate,
        len(outputs),
        block_rows=block_rows,
        checkpoint=checkpoint,
        progress=progress,
        label=label,
    )
    n_simulated = len(X)
    if method == "simulator":
        designs = {j: (design, Y[:, j]) for j in range(len(outputs))}
        base = n_base
    else:
        design = saltelli_sample(region.lower, region.upper, surrogate_n_base, region.seed)
        points = design.stacked()
        designs = {}
        for j in range(len(outputs)):
            ok = np.isfinite(Y[:, j])
            if ok.sum() < MIN_FINITE_ROWS:
                designs[j] = (design, np.full(len(points), math.nan))
                continue
            model = KrigingModel(region.lower, region.upper, seed=region.seed).fit(
                X[ok], Y[ok, j][:, None]
            )
            q2[j] = float(model.q2()[0])
            designs[j] = (design, model.predict(points)[:, 0])
            progress(f"{label}: Kriging of {outputs[j]} on {int(ok.sum())} designs, Q2 {q2[j]:.3f}")
        base = surrogate_n_base

    frames = []
    for j, output in enumerate(outputs):
        dj, y = designs[j]
        rows, n_used, n_dropped, note = _indices_rows(
            dj, y, names, n_bootstrap=n_bootstrap, confidence=confidence, seed=region.seed
        )
        if method == "surrogate":
            trained = int(np.isfinite(Y[:, j]).sum())
            note = "; ".join(
                s for s in (f"Kriging surrogate trained on {trained} simulated designs", note) if s
            )
        frame = pd.DataFrame({"parameter": names, **rows})
        frame.insert(0, "output", output)
        frame["n_used"] = n_used
        frame["n_dropped"] = n_dropped
        frame["q2"] = q2[j]
        frame["note"] = note
        frames.append(frame)
    out = pd.concat(frames, ignore_index=True)
    out.insert(0, "region", region.name)
    out["method"] = method
    out["n_base"] = base
    out["n_designs_simulated"] = n_simulated
    out["n_simulations"] = n_simulated * simulations_per_design
    out["wall_s"] = round(time.perf_counter() - t0, 3)
    out["confidence"] = confidence
    bounds = dict(zip(names, zip(region.lower, region.upper, strict=True), strict=True))
    out["lower"] = out["parameter"].map(lambda p: bounds[p][0])
    out["upper"] = out["parameter"].map(lambda p: bounds[p][1])
    return out[list(COLUMNS)]


def choose_method(method: str, n_base: int, n_var: int, per_design: int, budget: int) -> str:
    """'simulator' when the Saltelli design's simulations fit ``budget`` (or asked), else
    'surrogate'."""
    if method != "auto":
        return method
    return "simulator" if n_base * (n_var + 2) * per_design <= budget else "surrogate"


def summary(frame: pd.DataFrame) -> dict[str, Any]:
    """Per region: method, sample counts, wall time and the lowest Q^2 (for the manifest)."""
    out = {}
    for region, rows in frame.groupby("region", sort=False):
        first = rows.iloc[0]
        out[str(region)] = {
            "method": str(first["method"]),
            "n_base": int(first["n_base"]),
            "n_designs_simulated": int(first["n_designs_simulated"]),
            "n_simulations": int(first["n_simulations"]),
            "wall_s": float(first["wall_s"]),
            "min_q2": float(rows["q2"].min()) if rows["q2"].notna().any() else None,
        }
    return out


__all__ = [
    "COLUMNS",
    "MIN_FINITE_ROWS",
    "Region",
    "choose_method",
    "evaluate_blocks",
    "output_names",
    "SobolBudget",
    "sobol_region",
    "summary",
]
