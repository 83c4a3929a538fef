"""Intervals of the injury moments per source, and which variables the corridors identify.

``injury_spread``: per configuration and source, the number of designs (and how many never
reached the 50%-risk moment), the range and the 5/50/95 % quantiles
(:func:`pedopt.uncertainty.moments.weighted_quantiles`) of the injury moments.

``identifiability``: a variable is *identified* ("yes") when the fit error near the optimum depends
on it (its largest total Sobol' index over the configurations' NRMS in the neighbourhood of
the selected design is at least ``st_threshold``) and the equally good fits agree on it
(the 5-95 % spread of the near-optimal set is at most ``spread_threshold`` of its range).
With fewer than :data:`MIN_NEAR_DESIGNS` near-optimal designs it is "undetermined". With a
known truth (a synthetic case) the table adds how far the selected design is from it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from pedopt.uncertainty.moments import weighted_quantiles

QUANTILES = (0.05, 0.5, 0.95)
MIN_NEAR_DESIGNS = 10
"""A near-optimal set smaller than this cannot show a spread: identifiability undetermined."""
SPREAD_COLUMNS = (
    "configuration",
    "restraint",
    "source",
    "n",
    "n_not_reached",
    "selected_Nm",
    "min_Nm",
    "q05_Nm",
    "q50_Nm",
    "q95_Nm",
    "max_Nm",
    "paper_Nm",
    "description",
)
IDENTIFIABILITY_COLUMNS = (
    "variable",
    "unit",
    "lower",
    "upper",
    "selected",
    "selected_unit",
    "st_local_max",
    "st_local_max_low",
    "st_local_configuration",
    "st_local_f1",
    "st_global_max",
    "near_q05_unit",
    "near_q95_unit",
    "near_spread",
    "seeds_spread",
    "identified",
    "reason",
    "truth",
    "truth_unit",
    "selected_error",
    "truth_in_near_range",
)


def spread_rows(
    source: str,
    moments: np.ndarray,
    configurations: Sequence[str],
    *,
    weights: np.ndarray | None = None,
    description: str,
) -> list[dict[str, Any]]:
    """One row per configuration of ``moments`` (n, C): counts, range and quantiles."""
    rows = []
    for j, name in enumerate(configurations):
        v = moments[:, j]
        finite = np.isfinite(v)
        q = weighted_quantiles(v, QUANTILES, weights)
        rows.append(
            {
                "configuration": name,
                "source": source,
                "n": int(v.size),
                "n_not_reached": int((~finite).sum()),
                "min_Nm": float(v[finite].min()) if finite.any() else math.nan,
                "q05_Nm": float(q[0]),
                "q50_Nm": float(q[1]),
                "q95_Nm": float(q[2]),
                "max_Nm": float(v[finite].max()) if finite.any() else math.nan,
                "description": description,
            }
        )
    return rows


def spread_table(
    rows: list[dict[str, Any]],
    *,
    selected: Mapping[str, float],
    restraint: Mapping[str, str],
    paper: Mapping[str, float],
) -> pd.DataFrame:
    """The ``injury_spread.csv`` table from :func:`spread_rows` of every source."""
    frame = pd.DataFrame(rows)
    frame["selected_Nm"] = frame["configuration"].map(selected)
    frame["restraint"] = frame["configuration"].map(restraint)
    frame["paper_Nm"] = frame["configuration"].map(lambda c: paper.get(c, math.nan))
    return frame[list(SPREAD_COLUMNS)]


def interval_text(value: float, low: float, high: float) -> str:
    """The docs' form: '265 Nm (5-95 %: 240-290)'."""
    if not math.isfinite(value):
        return "not reached"
    if not (math.isfinite(low) and math.isfinite(high)):
        return f"{value:.0f} Nm (5-95 %: -)"
    return f"{value:.0f} Nm (5-95 %: {low:.0f}-{high:.0f})"


def _unit(X: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    return (np.asarray(X, dtype=float) - lower) / (upper - lower)


@dataclass(frozen=True)
class Variables:
    """The decision variables a table reports: names, units and bounds."""

    names: Sequence[str]
    units: Sequence[str]
    lower: np.ndarray
    upper: np.ndarray


def identifiability(
    variables: Variables,
    selected: np.ndarray,
    sobol: pd.DataFrame,
    near: np.ndarray,
    seeds: np.ndarray,
    configurations: Sequence[str],
    *,
    st_threshold: float,
    spread_threshold: float,
    truth: np.ndarray | None = None,
) -> pd.DataFrame:
    """The identifiability table (rows of :data:`IDENTIFIABILITY_COLUMNS`)."""
    names, units = variables.names, variables.units
    lower = np.asarray(variables.lower, dtype=float)
    upper = np.asarray(variables.upper, dtype=float)
    nrms = [f"{c}_nrms" for c in configurations]

    def pivot(region: str, outputs: list[str], column: str) -> pd.DataFrame:
        rows = sobol[(sobol["region"] == region) & sobol["output"].isin(outputs)]
        table = rows.pivot(index="parameter", columns="output", values=column)
        return table.reindex(index=list(names), columns=outputs)

    local = pivot("neighbourhood", nrms, "ST")
    local_low = pivot("neighbourhood", nrms, "ST_low")
    glob = pivot("bounds", nrms, "ST")
    local_f1 = pivot("neighbourhood", ["f1"], "ST")["f1"]
    near_u = _unit(near, lower, upper) if len(near) else np.empty((0, len(names)))
    seeds_u = _unit(seeds, lower, upper) if len(seeds) else np.empty((0, len(names)))
    sel_u = _unit(selected, lower, upper)
    truth_u = None if truth is None else _unit(truth, lower, upper)
    rows = []
    for i, name in enumerate(names):
        st = local.loc[name].to_numpy(dtype=float)
        has = np.isfinite(st).any()
        k = int(np.nanargmax(st)) if has else 0
        st_max = float(st[k]) if has else math.nan
        q05, q95 = (
            weighted_quantiles(near_u[:, i], (0.05, 0.95)) if len(near_u) else (math.nan,) * 2
        )
        near_spread = float(q95 - q05)
        seeds_spread = float(np.ptp(seeds_u[:, i])) if len(seeds_u) > 1 else math.nan
        sensitive = math.isfinite(st_max) and st_max >= st_threshold
        narrow = math.isfinite(near_spread) and near_spread <= spread_threshold
        if len(near_u) < MIN_NEAR_DESIGNS:
            verdict = "undetermined"
            reason = (
                f"only {len(near_u)} near-optimal designs (< {MIN_NEAR_DESIGNS}): no spread to "
                "judge"
            )
        elif sensitive and narrow:
            verdict = "yes"
            reason = (
                f"total index {st_max:.3f} >= {st_threshold:g} near the optimum and the "
                f"near-optimal set spans {near_spread:.3f} <= {spread_threshold:g} of the range"
            )
        else:
            verdict = "no"
            parts = []
            if not sensitive:
                parts.append(
                    f"total index {st_max:.3f} < {st_threshold:g} near the optimum"
                    if math.isfinite(st_max)
                    else "no total index near the optimum"
                )
            if not narrow:
                parts.append(
                    f"near-optimal set spans {near_spread:.3f} > {spread_threshold:g} of the range"
                    if math.isfinite(near_spread)
                    else "no near-optimal set"
                )
            reason = "; ".join(parts)
        row: dict[str, Any] = {
            "variable": name,
            "unit": units[i],
            "lower": lower[i],
            "upper": upper[i],
            "selected": float(selected[i]),
            "selected_unit": float(sel_u[i]),
            "st_local_max": st_max,
            "st_local_max_low": float(local_low.loc[name].to_numpy(dtype=float)[k])
            if has
            else math.nan,
            "st_local_configuration": nrms[k].removesuffix("_nrms") if has else "",
            "st_local_f1": float(local_f1.loc[name]),
            "st_global_max": float(np.nanmax(glob.loc[name].to_numpy(dtype=float)))
            if np.isfinite(glob.loc[name].to_numpy(dtype=float)).any()
            else math.nan,
            "near_q05_unit": float(q05),
            "near_q95_unit": float(q95),
            "near_spread": near_spread,
            "seeds_spread": seeds_spread,
            "identified": verdict,
            "reason": reason,
            "truth": math.nan,
            "truth_unit": math.nan,
            "selected_error": math.nan,
            "truth_in_near_range": "",
        }
        if truth_u is not None:
            row["truth"] = float(truth[i])
            row["truth_unit"] = float(truth_u[i])
            row["selected_error"] = float(abs(sel_u[i] - truth_u[i]))
            if len(near_u):
                lo, hi = near_u[:, i].min(), near_u[:, i].max()
                row["truth_in_near_range"] = bool(lo <= truth_u[i] <= hi)
        rows.append(row)
    return pd.DataFrame(rows, columns=list(IDENTIFIABILITY_COLUMNS))


__all__ = [
    "IDENTIFIABILITY_COLUMNS",
    "QUANTILES",
    "SPREAD_COLUMNS",
    "identifiability",
    "interval_text",
    "spread_rows",
    "spread_table",
]
