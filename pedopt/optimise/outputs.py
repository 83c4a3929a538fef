"""Write a run's tables, selected design and plots (all atomically)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd

from pedopt import plotting, rating
from pedopt.io import atomic_write_csv, atomic_write_json
from pedopt.objectives import rate_designs
from pedopt.optimise.select import (
    STIFFNESS_RATIO_LIMIT,
    pareto_indices,
    select,
    stiffness_flags,
)
from pedopt.optimise.settings import OptimiseSettings
from pedopt.rundir import COLUMNS_FILE, DOE, DOE_Q2, EVALUATIONS, HISTORY, PARETO, SELECTED
from pedopt.sim.simulate import simulate
from pedopt.study import Study


class Run(Protocol):
    """What the writers need of a run (the driver's ``Run`` provides it)."""

    dir: Path
    study: Study
    settings: OptimiseSettings
    evaluator: Any
    doe_state: Any
    history: list[dict[str, Any]]
    stop_reason: str


@dataclass
class RunResult:
    """What a finished run produced."""

    run_dir: Path
    study: Study
    settings: OptimiseSettings
    evaluations: pd.DataFrame
    pareto: pd.DataFrame
    selected: dict[str, Any]
    history: pd.DataFrame


def simulate_design(run: Run, x: np.ndarray) -> dict[str, Any]:
    """Full histories of one design in every configuration (for plots and reports)."""
    chars = run.study.space.decode(x[None, :])
    return {
        name: simulate(run.study.rigs[name], chars, run.evaluator.options[name])
        for name in run.study.configurations
    }


RATING_MEAN = "iso18571_mean"
"""Column of the mean ISO/TS 18571 overall rating over a design's configurations."""


def rate_front(run: Run, front: pd.DataFrame) -> pd.DataFrame:
    """``front`` with the ISO/TS 18571 columns of every member in every configuration.

    The members are simulated again (the evaluations keep no histories; the simulator is
    deterministic and a design's result does not depend on its batch) and their compared
    channel is rated against each corridor average: ``<configuration>_iso18571`` (overall)
    and ``_corridor``, ``_phase``, ``_magnitude``, ``_slope``, ``_grade``, plus
    :data:`RATING_MEAN`. Without the rating package the columns are empty (said once).
    """
    space = run.study.space
    chars = space.decode(front[space.names].to_numpy(dtype=float), check_bounds=False)
    out = front.copy()
    overall = []
    for name in run.study.configurations:
        result = simulate(run.study.rigs[name], chars, run.evaluator.options[name])
        table = rate_designs(result, run.study.corridors[name], run.settings.objectives)
        for col in rating.COLUMNS:
            out[f"{name}_{col}"] = table[col].to_numpy()
        overall.append(table["iso18571"].to_numpy(dtype=float))
    out[RATING_MEAN] = np.mean(overall, axis=0)
    return out


def _json_float(value: Any) -> float | None:
    v = float(value)
    return v if np.isfinite(v) else None


def _grade_text(value: Any) -> str:
    return value if isinstance(value, str) else ""


def rating_record(run: Run) -> dict[str, Any]:
    """How the ratings in pareto.csv and selected.json were made (for selected.json)."""
    abscissae = {n: c.abscissa for n, c in run.study.corridors.items()}
    note = (
        "ISO/TS 18571:2014 via objective-rating-metrics, against each corridor average over "
        "its whole range on a uniform grid of its abscissa; for deflection corridors the "
        "abscissa is deflection, not time (a deviation from the standard's time-history use)"
    )
    return {
        "available": rating.available(),
        "note": note if rating.available() else rating.MISSING_MESSAGE,
        "n_points": run.settings.objectives.rating_points,
        "abscissa": abscissae,
        "f1": run.settings.objectives.f1,
    }


def write_figures(
    run: Run,
    evals: pd.DataFrame,
    front: pd.DataFrame,
    chosen: int,
    sims: dict[str, Any],
    history: pd.DataFrame,
    selected: dict[str, Any] | None = None,
) -> None:
    """``pareto.png``, ``fits.png`` and ``convergence.png`` of a run; ``selected`` (the
    ``selected.json`` record) gives the fits their design id and per-panel metrics."""
    corridors = list(run.study.corridors.values())
    banner = plotting.provenance_banner(corridors)
    segment = run.study.segment
    fig = plotting.plot_pareto(
        evals,
        front,
        chosen,
        n_doe=len(run.doe_state.X) if run.doe_state is not None else 0,
        penalty=run.settings.objectives.penalty,
        rule=run.settings.selection.rule,
        title=segment,
        banner=banner,
        f2_off=run.settings.objectives.f2 == "none",
        **(
            {"f1_label": "f1: mean (1 - ISO/TS 18571 rating) (dimensionless)"}
            if run.settings.objectives.f1 == "iso18571"
            else {}
        ),
    )
    plotting.save(fig, run.dir / "pareto.png")
    fig = plotting.plot_fits(
        corridors,
        sims,
        cfc=run.settings.objectives.moment_filter_cfc,
        metrics=selected["per_configuration"] if selected else None,
        design=selected["eval"] if selected else None,
    )
    plotting.save(fig, run.dir / "fits.png")
    if len(history):
        title = f"{segment}: convergence ({run.stop_reason or 'running'})"
        fig = plotting.plot_convergence(history, title=title, banner=banner)
        plotting.save(fig, run.dir / "convergence.png")


METRIC_DOCS: dict[str, tuple[str, str]] = {
    "nrms": ("dimensionless", "RMS error against the corridor average / its peak"),
    "rms_Nm": ("Nm (N for a force corridor)", "RMS error against the corridor average"),
    "inside": ("fraction 0-1", "share of the corridor's points inside its band"),
    "ratio_error": ("dimensionless", "mean |dynamic/static torque ratio - target| (f2's term)"),
    "status": ("code", "simulation status: 0 ok, 1 diverged (penalised), 2 stopped"),
    "iso18571": ("score 0-1", "ISO/TS 18571 overall rating against the corridor average"),
    "iso18571_corridor": ("score 0-1", "ISO/TS 18571 corridor sub-score"),
    "iso18571_phase": ("score 0-1", "ISO/TS 18571 phase sub-score"),
    "iso18571_magnitude": ("score 0-1", "ISO/TS 18571 magnitude sub-score"),
    "iso18571_slope": ("score 0-1", "ISO/TS 18571 slope sub-score"),
    "iso18571_grade": ("text", "excellent (> 0.94), good (> 0.80), fair (> 0.58) or poor"),
}
"""Per-configuration columns ``<configuration>_<metric>``: unit and meaning."""


def column_dictionary(
    columns: list[str], space: Any, configurations: list[str], *, f2_off: bool = False
) -> pd.DataFrame:
    """Unit and meaning of every column of ``evaluations.csv`` / ``pareto.csv``."""
    fixed = {
        "eval": ("-", "evaluation number, in the order designs were evaluated (DOE first)"),
        "f1": ("dimensionless", "objective 1: mean over configurations of the corridor error"),
        "f2": ("dimensionless", "objective 2: mean |dynamic/static ratio - target|"),
        RATING_MEAN: ("score 0-1", "mean ISO/TS 18571 rating over configurations"),
    }
    if f2_off:
        fixed["f2"] = ("dimensionless", 'objective 2 off (f2 = "none"): 0 for every design')
    rows = []
    for col in columns:
        if col in fixed:
            unit, meaning = fixed[col]
        elif col in space.names:
            unit = space.units(col)
            meaning = "decision variable (docs/optimisation.md, Decision variables)"
        else:
            name = next((n for n in configurations if col.startswith(f"{n}_")), None)
            metric = col[len(name) + 1 :] if name else ""
            unit, meaning = METRIC_DOCS.get(metric, ("", ""))
            meaning = f"{name}: {meaning}" if name and meaning else meaning
        rows.append({"column": col, "unit": unit, "meaning": meaning})
    return pd.DataFrame(rows)


def write_outputs(run: Run) -> RunResult:
    """Tables, ``selected.json`` and plots of a finished run."""
    space = run.study.space
    evals = run.evaluator.table()
    atomic_write_csv(run.dir / EVALUATIONS, evals)
    n_doe = len(run.doe_state.X) if run.doe_state is not None else 0
    atomic_write_csv(run.dir / DOE, evals.iloc[:n_doe])
    q2 = pd.DataFrame(
        [
            {
                "batch": h["batch"],
                "n_evaluated": h["n_evaluated"],
                "q2_f1": h["q2"][0],
                "q2_f2": h["q2"][1],
            }
            for h in (run.doe_state.q2_history if run.doe_state is not None else [])
        ]
    )
    atomic_write_csv(run.dir / DOE_Q2, q2)
    history = pd.DataFrame(run.history)
    atomic_write_csv(run.dir / HISTORY, history)

    F = evals[["f1", "f2"]].to_numpy()
    idx = pareto_indices(F, run.settings.objectives.penalty)
    if idx.size == 0:
        raise RuntimeError(f"{run.dir}: every design failed; no Pareto front to write")
    front = rate_front(run, evals.iloc[idx].reset_index(drop=True))
    atomic_write_csv(run.dir / PARETO, front)
    atomic_write_csv(
        run.dir / COLUMNS_FILE,
        column_dictionary(
            list(front.columns),
            space,
            run.study.configurations,
            f2_off=run.settings.objectives.f2 == "none",
        ),
    )
    chosen = select(
        front[["f1", "f2"]].to_numpy(), run.settings.selection.rule, run.settings.selection.weights
    )
    row = front.iloc[chosen]
    x = row[space.names].to_numpy(dtype=float)
    chars = space.decode(x[None, :])
    sims = simulate_design(run, x)
    per_config = {
        name: {
            k: (float(row[f"{name}_{k}"]) if k != "status" else int(row[f"{name}_{k}"]))
            for k in ("nrms", "rms_Nm", "inside", "ratio_error", "status")
        }
        | {k: _json_float(row[f"{name}_{k}"]) for k in rating.COLUMNS[:-1]}
        | {"iso18571_grade": _grade_text(row[f"{name}_iso18571_grade"])}
        for name in run.study.configurations
    }
    selected = {
        "segment": run.study.segment,
        "rule": run.settings.selection.rule,
        "weights": list(run.settings.selection.weights),
        "eval": int(row["eval"]),
        "f1": float(row["f1"]),
        "f2": float(row["f2"]),
        "f2_target": {
            "mode": run.settings.objectives.f2,
            "target_ratio": run.settings.objectives.target_ratio,
            "source": run.study.ratio_source(run.settings.objectives),
        },
        "per_configuration": per_config,
        RATING_MEAN: _json_float(row[RATING_MEAN]),
        "iso18571_grade": rating.grade(float(row[RATING_MEAN])),
        "rating": rating_record(run),
        "variables": dict(zip(space.names, x.tolist(), strict=True)),
        "characteristics": chars.tables(0, space.restraints),
        "stiffness_ratio_limit": STIFFNESS_RATIO_LIMIT,
        "flags": stiffness_flags(chars.tables(0, space.restraints)),
        "corridor_provenance": {n: c.provenance for n, c in run.study.corridors.items()},
    }
    atomic_write_json(run.dir / SELECTED, selected)
    write_figures(run, evals, front, chosen, sims, history, selected)
    return RunResult(run.dir, run.study, run.settings, evals, front, selected, history)
