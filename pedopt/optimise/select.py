"""Pareto fronts, hypervolume, the rule that picks one design from the front, and the
flags on its characteristics."""

from __future__ import annotations

import math
from typing import Any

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


STIFFNESS_RATIO_LIMIT = 10.0
"""Neighbouring segments of a characteristic whose stiffnesses differ by more than this
factor are flagged. An assumption: one order of magnitude. Measured on the 88 designs of a
quick leg run (DOE and NSGA-II, all inside the bounds), the ratios between neighbouring
free segments have a median of 3.1 and an upper quartile of 10.0, so the flag marks the
stiffest quarter of what the bounds allow, such as a plateau followed by a jump."""

_CHARACTERISTIC_AXES = (
    ("angle_rad", "moment_Nm", "rad", "Nm"),
    ("penetration_m", "stress_Pa", "m", "Pa"),
)


def stiffness_flags(
    characteristics: dict[str, Any], limit: float = STIFFNESS_RATIO_LIMIT
) -> list[dict[str, Any]]:
    """Neighbouring segments of each piecewise-linear characteristic whose stiffness
    (slope) ratio exceeds ``limit``.

    ``characteristics`` is the ``characteristics`` block of ``selected.json`` (tables that
    start at the origin and end at the fixed last point). The segment into the fixed last
    point is left out: that point is a stop the model imposes, not a calibrated value, so
    its steepness says nothing about the design. A segment of zero (or negative) stiffness
    beside a stiffer one has an infinite ratio (``ratio`` null) and is always flagged.
    Segments are numbered from 1 at the origin; ``segment`` is the softer of the pair and
    ``neighbour`` the stiffer. Each flag is a JSON-ready record with the numbers behind it.
    """
    flags: list[dict[str, Any]] = []
    for name, table in characteristics.items():
        axes = next((a for a in _CHARACTERISTIC_AXES if a[0] in table), None)
        if axes is None:
            continue
        xk, yk, xu, yu = axes
        x = np.asarray(table[xk], dtype=float)[:-1]  # without the fixed last point
        y = np.asarray(table[yk], dtype=float)[:-1]
        dx, dy = np.diff(x), np.diff(y)
        k = dy / dx
        unit = f"{yu}/{xu}"
        describe = [
            f"segment {j + 1} ({k[j]:.4g} {unit}: {dy[j]:.4g} {yu} over {dx[j]:.4g} {xu})"
            for j in range(len(k))
        ]
        for j in range(len(k) - 1):
            soft, stiff = (j, j + 1) if k[j] <= k[j + 1] else (j + 1, j)
            ratio = float(k[stiff] / k[soft]) if k[soft] > 0 else math.inf
            if not ratio > limit:
                continue
            ratio_text = f"{ratio:.3g}" if math.isfinite(ratio) else "infinite"
            flags.append(
                {
                    "characteristic": name,
                    "segment": soft + 1,
                    "neighbour": stiff + 1,
                    "stiffness": float(k[soft]),
                    "neighbour_stiffness": float(k[stiff]),
                    "unit": unit,
                    "ratio": ratio if math.isfinite(ratio) else None,
                    "limit": limit,
                    "message": (
                        f"{name}: {describe[soft]} beside {describe[stiff]}: stiffness "
                        f"ratio {ratio_text}, above {limit:g}"
                    ),
                }
            )
    return flags
