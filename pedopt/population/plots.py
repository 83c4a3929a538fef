"""Reading a population run for display, and its figure ``population.png``.

The population's tables (``population.csv``, ``population_summary.csv``) come from the
run directory; each member's curves come from its own run directory, re-simulated from
its ``selected.json`` the way its ``fits.png`` was drawn. :func:`pedopt.plotting.plot_population`
draws them; the HTML report (:func:`pedopt.report.write_population_report`) reads the same
tables through :func:`read_tables` and :func:`open_members`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from pedopt import plotting
from pedopt.errors import UserError
from pedopt.population.layout import (
    CORRIDOR_RUN,
    FIGURE,
    POPULATION,
    POPULATION_COLUMNS,
    SUMMARY,
    SUMMARY_COLUMNS,
    Member,
    Population,
    read_population,
)
from pedopt.rundir import SELECTED, RunData, open_run

INJURY_PREFIX = "injury:"
"""Rows of ``population_summary.csv`` that hold a configuration's injury moment."""


@dataclass(frozen=True)
class Tables:
    """``population.csv`` and ``population_summary.csv`` of a population run."""

    population: pd.DataFrame
    summary: pd.DataFrame

    @property
    def variables(self) -> list[str]:
        """The decision variables, in the summary's order."""
        rows = self.summary["variable"].astype(str)
        return [v for v in rows if not v.startswith(INJURY_PREFIX)]

    @property
    def configurations(self) -> list[str]:
        """The configurations, from ``population.csv``'s ``<C>_nrms`` columns."""
        return [c.removesuffix("_nrms") for c in self.population.columns if c.endswith("_nrms")]

    def variable_rows(self) -> pd.DataFrame:
        """The summary's rows of decision variables, indexed by variable."""
        rows = self.summary[~self.summary["variable"].astype(str).str.startswith(INJURY_PREFIX)]
        return rows.set_index("variable")

    def injury_rows(self) -> pd.DataFrame:
        """The summary's ``injury:C`` rows, indexed by configuration."""
        name = self.summary["variable"].astype(str)
        rows = self.summary[name.str.startswith(INJURY_PREFIX)].copy()
        rows["configuration"] = rows["variable"].str.removeprefix(INJURY_PREFIX)
        return rows.set_index("configuration")

    def specimen_rows(self) -> pd.DataFrame:
        """``population.csv`` without a corridor-fit row (should it hold one)."""
        return self.population[self.population["specimen"].astype(str) != CORRIDOR_RUN]


def read_tables(pop: Population) -> Tables:
    """The population's two tables (UserError when the run has not written them)."""
    frames = []
    for name in (POPULATION, SUMMARY):
        path = pop.dir / name
        if not path.is_file():
            raise UserError(
                f"{path}: missing; expected a finished `pedopt optimise --per-specimen` run "
                "(resume it to write the population summary)"
            )
        frames.append(pd.read_csv(path, dtype={"specimen": str, "variable": str}))
    population, summary = frames
    for frame, name, columns in (
        (population, POPULATION, POPULATION_COLUMNS),
        (summary, SUMMARY, SUMMARY_COLUMNS),
    ):
        missing = [c for c in columns if c not in frame.columns]
        if missing:
            raise UserError(
                f"{pop.dir / name}: no column {missing[0]!r}; expected {', '.join(columns)}"
            )
    return Tables(population, summary)


def open_members(pop: Population) -> dict[str, RunData | str]:
    """Each member's run (corridor fit first), or why it cannot be shown."""
    entries = {str(s["id"]): s for s in pop.manifest.get("specimens", [])}
    entries[CORRIDOR_RUN] = pop.manifest.get("corridor_run") or {}
    return {m.id: _open_member(m, str(entries[m.id].get("reason") or "")) for m in pop.members}


def _open_member(member: Member, reason: str) -> RunData | str:
    if not (member.run / SELECTED).is_file():
        return f"{member.status}: {reason or f'no selected design in {member.run.name}/'}"
    try:
        return open_run(member.run)
    except (UserError, FileNotFoundError) as exc:
        return f"{member.status}: its run cannot be read ({exc})"


def reference_bounds(
    tables: Tables, runs: dict[str, RunData | str]
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Lower and upper bounds of the variables, and their units, for the reference subject.

    The corridor fit calibrated the reference model, so its bounds are the reference's.
    Without it, the first readable specimen's bounds (its scaled model's) are scaled back
    by its length factor like its values (V / length_factor ** k)."""
    names = tables.variables
    exponents = tables.variable_rows()["exponent"].astype(float)
    factors = tables.population.set_index(tables.population["specimen"].astype(str))
    for member, run in runs.items():
        known = member == CORRIDOR_RUN or member in factors.index
        if isinstance(run, str) or not known:
            continue
        space = run.study.space
        missing = [n for n in names if n not in space.names]
        if missing:
            raise UserError(
                f"{run.dir}: the run has no variable {missing[0]}; expected the variables of "
                "population_summary.csv"
            )
        idx = [space.names.index(n) for n in names]
        scale = np.ones(len(names))
        if member != CORRIDOR_RUN:
            lf = float(factors.loc[member, "length_factor"])
            if not lf > 0:
                continue  # no usable factor: the next member's bounds
            scale = lf ** exponents.reindex(names).to_numpy(float)
        units = [space.units(n) for n in names]
        return space.lower[idx] / scale, space.upper[idx] / scale, units
    raise UserError(
        "no member of the population has a readable run; expected the corridor fit or at "
        "least one specimen calibrated"
    )


def fit_panels(pop: Population, runs: dict[str, RunData | str]) -> list[plotting.FitPanel]:
    """One panel per member and configuration: its corridor and its selected design's curve."""
    from pedopt.sim.simulate import simulate

    panels = []
    for member in pop.members:
        run = runs[member.id]
        who = "corridor fit" if member.id == CORRIDOR_RUN else member.id
        if isinstance(run, str):
            panels.append(plotting.FitPanel(f"{who}: {member.status}", None, note=run))
            continue
        sel = run.require_selected()
        _, x = run.designs("selected")
        chars = run.study.space.decode(x, check_bounds=False)
        cfc = run.settings.objectives.moment_filter_cfc
        many = len(run.study.configurations) > 1
        for name in run.study.configurations:
            nrms = sel["per_configuration"].get(name, {}).get("nrms", float("nan"))
            title = f"{who}{f' - {name}' if many else ''}\nNRMS {100 * float(nrms):.1f} %"
            result = simulate(run.study.rigs[name], chars, run.sim_options(name))
            panels.append(plotting.FitPanel(title, run.study.corridors[name], result, cfc))
    return panels


def banner(runs: dict[str, RunData | str]) -> str:
    """The provenance banner of every readable member's corridors."""
    corridors = [
        c for r in runs.values() if not isinstance(r, str) for c in r.study.corridors.values()
    ]
    return plotting.provenance_banner(corridors)


def population_figure(population_dir: str | os.PathLike) -> Figure:
    """The figure of a population run: parameter spread, then the fits."""
    pop = read_population(population_dir)
    tables = read_tables(pop)
    runs = open_members(pop)
    names = tables.variables
    lower, upper, units = reference_bounds(tables, runs)
    stats = tables.variable_rows().reindex(names)
    ref = [f"{n}_ref" for n in names]
    missing = [c for c in ref if c not in tables.population.columns]
    if missing:
        raise UserError(f"{pop.dir / POPULATION}: no column {missing[0]}; expected V_ref columns")
    rows = tables.specimen_rows()
    specimens = {
        str(r["specimen"]): r[ref].to_numpy(float)
        for _, r in rows.iterrows()
        if np.isfinite(r[ref].to_numpy(float)).any()
    }
    corridor = stats["corridor_ref"].to_numpy(float)
    return plotting.plot_population(
        names,
        lower,
        upper,
        specimens,
        mean=stats["mean_ref"].to_numpy(float),
        sd=stats["sd_ref"].to_numpy(float),
        corridor=corridor if np.isfinite(corridor).any() else None,
        units=units,
        panels=fit_panels(pop, runs),
        banner=banner(runs),
    )


def write_population_figure(population_dir: str | os.PathLike) -> Path:
    """Draw ``RUN/population.png`` (atomically) and return its path."""
    fig = population_figure(population_dir)
    return plotting.save(fig, Path(population_dir) / FIGURE)


__all__ = [
    "Tables",
    "banner",
    "fit_panels",
    "open_members",
    "population_figure",
    "read_tables",
    "reference_bounds",
    "write_population_figure",
]
