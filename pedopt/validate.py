"""Dynamic against quasi-static bending of calibrated designs: f2's target ratio, checked.

f2 pushes each restraint's dynamic (elastic + damping) torque towards the target times its
static (elastic) one: for the shipped leg and thigh 1.69, after Schreiber et al.'s ratio of
dynamic to quasi-static whole-leg bending strength (literature-facts.md; that it holds for
stiffness too is an assumption); a study may state its own target, or turn f2 off (the
ratio is then reported against the target, not optimised). Nothing in the calibration
simulates the quasi-static test, so this module does: each design is bent at the rig's
test speed and at a quasi-static one (default 0.01 m/s), and the peak segment moment and
the bending stiffness are compared. The quasi-static curve is not filtered: at 0.01 m/s
the specimen does not ring.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from pedopt.errors import UserError
from pedopt.io import atomic_write_csv
from pedopt.objectives import SCHREIBER_RATIO as SCHREIBER_RATIO  # re-exported
from pedopt.objectives import SCHREIBER_SOURCE as SCHREIBER_SOURCE
from pedopt.objectives import measured_moment
from pedopt.rundir import RunData
from pedopt.sim.rig import Rig
from pedopt.sim.simulate import simulate
from pedopt.sim.types import OK, SimulationResult

VALIDATION_CSV = "validation.csv"
VALIDATION_PNG = "validation.png"
QUASI_STATIC_SPEED_M_S = 0.01
STIFFNESS_WINDOW = 0.5
"""The bending stiffness is the least-squares slope of moment against deflection over the
first half of the bone phase: from the corridor's bottoming-out deflection (0 for a bone
with no skin) to halfway to the corridor's end. The same window at both speeds."""
COLUMNS = (
    "eval",
    "selected",
    "configuration",
    "dynamic_speed_m_s",
    "quasi_static_speed_m_s",
    "peak_dynamic_Nm",
    "peak_quasi_static_Nm",
    "peak_ratio",
    "stiffness_dynamic_Nm_per_mm",
    "stiffness_quasi_static_Nm_per_mm",
    "stiffness_ratio",
    "target_ratio",
    "status",
)


@dataclass(frozen=True)
class Validation:
    """The table, and the selected design's curves for the plot."""

    frame: pd.DataFrame
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]


def peak_and_stiffness(
    deflection_m: np.ndarray, moment: np.ndarray, start_m: float, end_m: float
) -> tuple[float, float]:
    """Peak moment (Nm) up to ``end_m`` and bone-phase bending stiffness (Nm/mm)."""
    keep = np.isfinite(moment) & np.isfinite(deflection_m) & (deflection_m <= end_m)
    d, m = deflection_m[keep], moment[keep]
    if m.size < 3 or not np.nanmax(m) > 0:
        return math.nan, math.nan
    stop = start_m + STIFFNESS_WINDOW * (end_m - start_m)
    window = (d >= start_m) & (d <= stop)
    if window.sum() < 3:
        return float(m.max()), math.nan
    slope = np.polyfit(d[window] * 1e3, m[window], 1)[0]
    return float(m.max()), float(slope)


def _metrics(
    res: SimulationResult, cfc: float, start: float, end: float
) -> list[tuple[float, float]]:
    moment = measured_moment(res, cfc)
    return [
        peak_and_stiffness(res.deflection[i], moment[i], start, end)
        if res.status[i] == OK
        else (math.nan, math.nan)
        for i in range(res.n_designs)
    ]


def _check_speed(rig: Rig, name: str, speed_m_s: float) -> None:
    dynamic = rig.spec.speed_m_s
    if dynamic is None:
        raise UserError(
            f"{name}: its rig {rig.spec.name} follows a displacement table; validate "
            "compares constant speeds"
        )
    if speed_m_s >= dynamic:
        raise UserError(
            f"--speed {speed_m_s:g} m/s: expected a quasi-static speed below the test's "
            f"{dynamic:g} m/s"
        )


def validate(
    run: RunData,
    design: str | int = "selected",
    *,
    speed_m_s: float = QUASI_STATIC_SPEED_M_S,
    progress: Callable[[str], None] | None = None,
) -> Validation:
    """Peak moment and bending stiffness of the design(s) at test speed and quasi-statically.

    ``progress`` is told, before each configuration's simulations, which one and how many
    designs (a whole front at 0.01 m/s takes most of a minute).
    """
    if not (math.isfinite(speed_m_s) and speed_m_s > 0):
        raise UserError(f"--speed {speed_m_s:g}: expected a positive quasi-static speed in m/s")
    for name in run.study.corridors:  # every configuration checked before any simulation
        _check_speed(run.study.rigs[name], name, speed_m_s)
    rows, X = run.designs(design)
    chars = run.study.space.decode(X, check_bounds=False)
    cfc = run.settings.objectives.moment_filter_cfc
    chosen = run.selected_eval
    records: list[dict[str, Any]] = []
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for k, (name, corridor) in enumerate(run.study.corridors.items(), start=1):
        rig = run.study.rigs[name]
        dynamic = float(rig.spec.speed_m_s)
        if progress is not None:
            progress(
                f"{name} ({k} of {len(run.study.corridors)}): {len(X)} design(s) at "
                f"{dynamic:g} and {speed_m_s:g} m/s"
            )
        options = run.sim_options(name)
        # the same deflection resolution at the slow speed; no filtering needed there
        slow = run.sim_options(
            name, ram_speed=speed_m_s, output_interval=options.output_interval * dynamic / speed_m_s
        )
        fast_res = simulate(rig, chars, options)
        slow_res = simulate(rig, chars, slow)
        start = corridor.bottoming_out_m if run.study.model.skin is not None else 0.0
        fast = _metrics(fast_res, cfc, start, corridor.max_deflection_m)
        static = _metrics(slow_res, 0.0, start, corridor.max_deflection_m)
        for i, ev in enumerate(int(e) for e in rows["eval"]):
            (pd_, kd), (ps, ks) = fast[i], static[i]
            ok = all(math.isfinite(v) for v in (pd_, kd, ps, ks))
            records.append(
                {
                    "eval": ev,
                    "selected": chosen is not None and ev == chosen,
                    "configuration": name,
                    "dynamic_speed_m_s": dynamic,
                    "quasi_static_speed_m_s": speed_m_s,
                    "peak_dynamic_Nm": pd_,
                    "peak_quasi_static_Nm": ps,
                    "peak_ratio": pd_ / ps if ok else math.nan,
                    "stiffness_dynamic_Nm_per_mm": kd,
                    "stiffness_quasi_static_Nm_per_mm": ks,
                    "stiffness_ratio": kd / ks if ok else math.nan,
                    "target_ratio": run.settings.objectives.target_ratio,
                    "status": "ok" if ok else "failed",
                }
            )
            if ev == chosen or (chosen is None and i == 0):
                curves[name] = {
                    "dynamic": (fast_res.deflection[i], measured_moment(fast_res, cfc)[i]),
                    "quasi-static": (slow_res.deflection[i], slow_res.moment[i]),
                }
    return Validation(pd.DataFrame.from_records(records, columns=list(COLUMNS)), curves)


def write_validation(run: RunData, result: Validation) -> None:
    """``validation.csv`` and ``validation.png`` in the run directory."""
    from pedopt import plotting

    atomic_write_csv(run.dir / VALIDATION_CSV, result.frame)
    fig = plotting.plot_validation(
        result.frame,
        result.curves,
        list(run.study.corridors.values()),
        banner=plotting.provenance_banner(run.study.corridors.values()),
        target_label=run.study.ratio_label(run.settings.objectives),
    )
    plotting.save(fig, run.dir / VALIDATION_PNG)


def summary_lines(frame: pd.DataFrame, label: str = "target") -> list[str]:
    """One line per configuration of the selected design (or of the first design);
    ``label`` names the target ratio (:meth:`pedopt.study.Study.ratio_label`)."""
    chosen = frame[frame["selected"]] if frame["selected"].any() else frame
    first = chosen.groupby("configuration", sort=False).head(1)
    return [
        f"{r.configuration}: peak {r.peak_dynamic_Nm:.0f} Nm at {r.dynamic_speed_m_s:g} m/s, "
        f"{r.peak_quasi_static_Nm:.0f} Nm at {r.quasi_static_speed_m_s:g} m/s (ratio "
        f"{r.peak_ratio:.2f}); stiffness ratio {r.stiffness_ratio:.2f}; "
        f"{label} {r.target_ratio:g}"
        for r in first.itertuples()
    ]
