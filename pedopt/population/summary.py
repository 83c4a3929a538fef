"""``population.csv`` and ``population_summary.csv``: every specimen's fit, and the spread.

Each specimen's selected parameters are given in its own units and scaled back to the
reference subject (``V_ref = V / lambda ** k``, k the exponent of the variable's unit in
:mod:`pedopt.similitude`: 0 for angles, 3 for moments, 4 for rotational damping), so that
specimens of different sizes compare. The summary's statistics are of the back-scaled values:
mean, SD (ddof 1), coefficient of variation, range; beside them the corridor fit's value, and
whether it lies inside the specimens' range.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pedopt.injury import INJURY_CSV
from pedopt.io import atomic_write_csv
from pedopt.population.layout import (
    POPULATION,
    POPULATION_COLUMNS,
    SUMMARY,
    SUMMARY_COLUMNS,
    Population,
)
from pedopt.rundir import SELECTED
from pedopt.similitude import unit_exponent


def _selected(run_dir: Path) -> dict[str, Any] | None:
    path = run_dir / SELECTED
    return json.loads(path.read_text()) if path.is_file() else None


def _injury(run_dir: Path) -> dict[str, float]:
    path = run_dir / INJURY_CSV
    if not path.is_file():
        return {}
    frame = pd.read_csv(path)
    frame = frame[frame["selected"].astype(bool)]
    return {str(r.configuration): float(r.injury_moment_Nm) for r in frame.itertuples()}


def population_table(
    population: Population, units: dict[str, str], configurations: list[str]
) -> pd.DataFrame:
    """One row per specimen (:data:`POPULATION_COLUMNS`, then per configuration and variable)."""
    entries = {s["id"]: s for s in population.manifest["specimens"]}
    rows = []
    for member in population.specimens:
        entry = entries[member.id]
        lam = float(entry["length_factor"])
        row: dict[str, Any] = {
            "specimen": member.id,
            "status": member.status,
            "run": entry["run"],
            "basis": population.manifest["basis"],
            "subject": entry["subject"],
            "reference": population.manifest["reference"],
            "length_factor": lam,
            "mass_factor": lam**3,
        }
        sel = _selected(member.run) if member.status == "done" else None
        injury = _injury(member.run) if sel else {}
        row["f1"] = sel["f1"] if sel else math.nan
        row["f2"] = sel["f2"] if sel else math.nan
        row["iso18571_mean"] = sel.get("iso18571_mean", math.nan) if sel else math.nan
        row["iso18571_grade"] = sel.get("iso18571_grade", "") if sel else ""
        for c in configurations:
            m = sel["per_configuration"].get(c, {}) if sel else {}
            row[f"{c}_nrms"] = m.get("nrms", math.nan)
            row[f"{c}_inside"] = m.get("inside", math.nan)
            row[f"{c}_iso18571"] = m.get("iso18571", math.nan)
            moment = injury.get(c, math.nan)
            row[f"{c}_injury_Nm"] = moment
            row[f"{c}_injury_Nm_ref"] = moment / lam**3
        for name, unit in units.items():
            value = float(sel["variables"][name]) if sel else math.nan
            row[name] = value
            row[f"{name}_ref"] = value / lam ** unit_exponent(unit)
        rows.append(row)
    frame = pd.DataFrame(rows)
    first = [c for c in POPULATION_COLUMNS if c in frame.columns]
    return frame[first + [c for c in frame.columns if c not in first]]


def _stats(values: np.ndarray, corridor: float) -> dict[str, Any]:
    v = values[np.isfinite(values)]
    n = int(v.size)
    mean = float(v.mean()) if n else math.nan
    sd = float(v.std(ddof=1)) if n > 1 else math.nan
    inside = bool(n and v.min() <= corridor <= v.max()) if math.isfinite(corridor) else None
    return {
        "n": n,
        "mean_ref": mean,
        "sd_ref": sd,
        "cv": sd / abs(mean) if n > 1 and mean != 0 else math.nan,
        "min_ref": float(v.min()) if n else math.nan,
        "max_ref": float(v.max()) if n else math.nan,
        "corridor_ref": corridor,
        "corridor_inside": "" if inside is None else ("yes" if inside else "no"),
        "corridor_z": (corridor - mean) / sd if n > 1 and sd > 0 else math.nan,
    }


def summary_table(
    table: pd.DataFrame,
    units: dict[str, str],
    configurations: list[str],
    corridor_run: Path | None,
) -> pd.DataFrame:
    """The spread of every back-scaled variable and injury moment (:data:`SUMMARY_COLUMNS`)."""
    sel = _selected(corridor_run) if corridor_run is not None else None
    injury = _injury(corridor_run) if sel and corridor_run is not None else {}
    rows = []
    for name, unit in units.items():
        corridor = float(sel["variables"][name]) if sel else math.nan
        values = table[f"{name}_ref"].to_numpy(float) if len(table) else np.array([])
        rows.append(
            {"variable": name, "unit": unit, "exponent": unit_exponent(unit)}
            | _stats(values, corridor)
        )
    for c in configurations:
        values = table[f"{c}_injury_Nm_ref"].to_numpy(float) if len(table) else np.array([])
        rows.append(
            {"variable": f"injury:{c}", "unit": "Nm", "exponent": 3}
            | _stats(values, injury.get(c, math.nan))
        )
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def write_tables(
    population: Population, units: dict[str, str], configurations: list[str]
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Write ``population.csv`` and ``population_summary.csv`` atomically; return both."""
    table = population_table(population, units, configurations)
    corridor = population.corridor
    run = corridor.run if corridor is not None and corridor.status == "done" else None
    summary = summary_table(table, units, configurations, run)
    atomic_write_csv(population.dir / POPULATION, table)
    atomic_write_csv(population.dir / SUMMARY, summary)
    return table, summary


__all__ = ["population_table", "summary_table", "write_tables"]
