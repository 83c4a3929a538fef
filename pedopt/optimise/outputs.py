"""Write a run's tables, selected design and plots (all atomically)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from pedopt.corridors import draw_corridor  # noqa: E402
from pedopt.io import atomic_savefig, atomic_write_csv, atomic_write_json  # noqa: E402
from pedopt.objectives import measured_moment  # noqa: E402
from pedopt.optimise.select import pareto_indices, select  # noqa: E402
from pedopt.sim.simulate import simulate  # noqa: E402

if TYPE_CHECKING:
    from pedopt.optimise.driver import Run, RunResult


def simulate_design(run: Run, x: np.ndarray) -> dict[str, Any]:
    """Full histories of one design in every configuration (for plots and reports)."""
    chars = run.study.space.decode(x[None, :])
    return {
        name: simulate(run.study.rigs[name], chars, run.evaluator.options[name])
        for name in run.study.configurations
    }


def _plot_pareto(run: Run, evals: pd.DataFrame, front: pd.DataFrame, chosen: int) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ok = evals[(evals.f1 < run.settings.objectives.penalty)]
    is_doe = ok["eval"] < (len(run.doe_state.X) if run.doe_state is not None else 0)
    ax.scatter(ok.f1[is_doe], ok.f2[is_doe], s=8, c="0.75", label="DOE designs")
    ax.scatter(ok.f1[~is_doe], ok.f2[~is_doe], s=8, c="tab:blue", alpha=0.35, label="NSGA-II")
    fs = front.sort_values("f1")
    ax.plot(fs.f1, fs.f2, "o-", c="tab:red", ms=4, label="Pareto front")
    ax.plot(
        front.f1.iloc[chosen],
        front.f2.iloc[chosen],
        "*",
        c="k",
        ms=14,
        label=f"selected ({run.settings.selection.rule})",
    )
    ax.set_xlabel("f1: mean normalised RMS moment error")
    ax.set_ylabel("f2: mean |dynamic/static ratio - target|")
    ax.set_xscale("log")
    # f2 spans from ~0 on the front to large values off it: linear near 0, log beyond
    ax.set_yscale("symlog", linthresh=0.01)
    ax.set_title(f"{run.study.segment}: Pareto front ({len(front)} designs)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_savefig(run.dir / "pareto.png", fig)
    plt.close(fig)


def _plot_fits(run: Run, sims: dict[str, Any]) -> None:
    names = run.study.configurations
    fig, axes = plt.subplots(1, len(names), figsize=(5.0 * len(names), 4.2), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        corridor = run.study.corridors[name]
        draw_corridor(ax, corridor)
        res = sims[name]
        d = res.deflection[0] * 1e3
        keep = np.isfinite(d) & (d <= corridor.max_deflection_mm + 1e-9)
        cfc = run.settings.objectives.moment_filter_cfc
        if cfc:
            ax.plot(
                d[keep],
                res.moment[0][keep],
                c="tab:red",
                lw=0.8,
                alpha=0.45,
                label="selected design, raw",
            )
        measured = measured_moment(res, cfc)[0]
        ax.plot(
            d[keep],
            measured[keep],
            c="tab:red",
            lw=2,
            label=f"selected design{f' (CFC {cfc:g})' if cfc else ''}",
        )
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    atomic_savefig(run.dir / "fits.png", fig)
    plt.close(fig)


def _plot_convergence(run: Run, history: pd.DataFrame) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, col, label in zip(
        axes,
        ["best_f1", "best_f2", "hypervolume"],
        ["best f1", "best f2", "hypervolume"],
        strict=True,
    ):
        ax.plot(history.evaluations, history[col], "o-", ms=3)
        ax.set_xlabel("evaluations (DOE included)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    fig.suptitle(f"{run.study.segment}: convergence ({run.stop_reason or 'running'})")
    fig.tight_layout()
    atomic_savefig(run.dir / "convergence.png", fig)
    plt.close(fig)


def write_outputs(run: Run) -> RunResult:
    """Tables, ``selected.json`` and plots of a finished run."""
    from pedopt.optimise.driver import RunResult

    space = run.study.space
    evals = run.evaluator.table()
    atomic_write_csv(run.dir / "evaluations.csv", evals)
    n_doe = len(run.doe_state.X) if run.doe_state is not None else 0
    atomic_write_csv(run.dir / "doe.csv", evals.iloc[:n_doe])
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
    atomic_write_csv(run.dir / "doe_q2.csv", q2)
    history = pd.DataFrame(run.history)
    atomic_write_csv(run.dir / "history.csv", history)

    F = evals[["f1", "f2"]].to_numpy()
    idx = pareto_indices(F, run.settings.objectives.penalty)
    if idx.size == 0:
        raise RuntimeError(f"{run.dir}: every design failed; no Pareto front to write")
    front = evals.iloc[idx].reset_index(drop=True)
    atomic_write_csv(run.dir / "pareto.csv", front)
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
        for name in run.study.configurations
    }
    selected = {
        "segment": run.study.segment,
        "rule": run.settings.selection.rule,
        "weights": list(run.settings.selection.weights),
        "eval": int(row["eval"]),
        "f1": float(row["f1"]),
        "f2": float(row["f2"]),
        "per_configuration": per_config,
        "variables": dict(zip(space.names, x.tolist(), strict=True)),
        "characteristics": chars.tables(0, space.restraints),
        "corridor_provenance": {n: c.provenance for n, c in run.study.corridors.items()},
    }
    atomic_write_json(run.dir / "selected.json", selected)
    _plot_pareto(run, evals, front, chosen)
    _plot_fits(run, sims)
    if len(history):
        _plot_convergence(run, history)
    return RunResult(run.dir, run.study, run.settings, evals, front, selected, history)
