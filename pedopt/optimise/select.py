"""Pareto fronts, hypervolume and the rule that picks one design from the front."""

from __future__ import annotations

import numpy as np
from pymoo.indicators.hv import HV
from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

from pedopt.errors import UserError


def pareto_indices(F: np.ndarray, penalty: float) -> np.ndarray:
    """Indices of the non-dominated rows of F, ignoring penalised (failed) designs.

    Exact duplicates keep their first occurrence, so the front lists each design once.
    """
    F = np.asarray(F, dtype=float)
    ok = np.flatnonzero(np.all(F < penalty, axis=1))
    if ok.size == 0:
        return ok
    _, first = np.unique(F[ok], axis=0, return_index=True)
    ok = ok[np.sort(first)]
    front = NonDominatedSorting().do(F[ok], only_non_dominated_front=True)
    return np.sort(ok[front])


def extend_front(front: np.ndarray, F: np.ndarray, start: int, penalty: float) -> np.ndarray:
    """``pareto_indices(F, penalty)``, from the front of ``F[:start]`` and the rows after it.

    A row dominated by an earlier row stays dominated, and a duplicate keeps its first
    occurrence (the older row), so the front of every row is the front of the old front
    and the new rows: the same indices, found from a few hundred rows instead of every
    evaluation at every generation.
    """
    candidates = np.concatenate([np.asarray(front, dtype=np.intp), np.arange(start, len(F))])
    return candidates[pareto_indices(F[candidates], penalty)]


def hypervolume(F: np.ndarray, reference: tuple[float, float]) -> float:
    """Hypervolume dominated by F (minimisation) up to ``reference``."""
    F = np.asarray(F, dtype=float)
    inside = F[np.all(F < np.asarray(reference), axis=1)]
    if inside.size == 0:
        return 0.0
    return float(HV(ref_point=np.asarray(reference, dtype=float))(inside))


def select(F_front: np.ndarray, rule: str, weights: tuple[float, float]) -> int:
    """Pick one row of a front.

    The front is normalised to [0, 1] per objective (ideal 0, nadir 1).
    ``asf``: minimise ``max_i(w_i * f_i)``, so a larger weight makes an objective
    more important. ``knee``: the point farthest from the line joining the two
    extreme designs. Ties go to the smaller f1.
    """
    F = np.asarray(F_front, dtype=float)
    if len(F) == 1:
        return 0
    ideal, nadir = F.min(axis=0), F.max(axis=0)
    Fn = (F - ideal) / np.where(nadir > ideal, nadir - ideal, 1.0)
    if rule == "asf":
        score = np.max(Fn * np.asarray(weights), axis=1)
    elif rule == "knee":
        a, b = Fn[np.argmin(Fn[:, 0])], Fn[np.argmin(Fn[:, 1])]
        d = b - a
        norm = np.hypot(*d)
        dist = np.abs(d[0] * (Fn[:, 1] - a[1]) - d[1] * (Fn[:, 0] - a[0])) / max(norm, 1e-300)
        score = -dist
    else:
        raise UserError(f"unknown selection rule {rule!r}; expected 'asf' or 'knee'")
    order = np.lexsort((F[:, 0], score))
    return int(order[0])
