"""Calibrate, then strike: the designs of runs (or Table 4) through one strike to its files."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from pedopt.errors import UserError
from pedopt.impact import engine, outputs, strike
from pedopt.impact.files import load_pedestrian, load_vehicle
from pedopt.impact.model import LimbDesigns, limb_from_exports

DEFAULT_DURATION_S = 0.035  # P: the paper simulates 35 ms


def design_ids(run: Any, design: str) -> list[int]:
    """Eval ids of 'selected', 'all' (the Pareto front) or a comma-separated list of ids."""
    text = str(design).strip()
    if "," in text:
        try:
            return [int(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise UserError(f"--design {design!r}; expected 'selected', 'all' or ids") from None
    rows, _ = run.designs(text)
    return [int(e) for e in rows["eval"]]


def limb_from_run(run_dir: str | os.PathLike, segment: str, design: str) -> LimbDesigns:
    """A run's design(s) as the impact model reads them: through ``pedopt export``'s content."""
    from pedopt.export import build_export
    from pedopt.rundir import open_run

    run = open_run(run_dir, segment=segment)
    return limb_from_exports([build_export(run, i) for i in design_ids(run, design)])


def _broadcast(limb: LimbDesigns, n: int) -> LimbDesigns:
    if limb.angle.shape[-1] == n:
        return limb
    if limb.angle.shape[-1] != 1:
        raise UserError(
            f"the {limb.segment} has {limb.angle.shape[-1]} designs and the other segment "
            f"{n}: strike a batch of one segment against one design of the other"
        )
    fields = {}
    for name in (
        "angle",
        "moment",
        "damping",
        "rate_limit",
        "skin_pen",
        "skin_stress",
        "injury_Nm",
    ):
        fields[name] = np.repeat(getattr(limb, name), n, axis=-1)
    return replace(limb, labels=limb.labels * n, **fields)


def strike_designs(
    *,
    leg_run: str | None = None,
    thigh_run: str | None = None,
    design: str = "selected",
    thigh_design: str = "selected",
    vehicle: str | None = None,
    sharp_lower_ridge: bool | None = None,
    pedestrian: str | None = None,
    speed: float | None = None,
    duration: float = DEFAULT_DURATION_S,
    dt: float = engine.DT_S,
) -> strike.Strike:
    """Strike the designs; a missing run stands in with the paper's Table 4 design."""
    if speed is not None and not 0 < speed <= 30:
        raise UserError(f"--speed {speed!r} m/s; expected 0 < speed <= 30")
    if not 0 < duration <= 0.2:
        raise UserError(f"--duration {duration * 1e3:g} ms; expected 0 < duration <= 200 ms")
    ped = load_pedestrian(pedestrian)
    veh = load_vehicle(vehicle, sharp_lower_ridge=sharp_lower_ridge)
    leg = limb_from_run(leg_run, "leg", design) if leg_run else strike.table4_limb("leg")
    thigh = (
        limb_from_run(thigh_run, "thigh", thigh_design)
        if thigh_run
        else strike.table4_limb("thigh")
    )
    n = max(leg.angle.shape[-1], thigh.angle.shape[-1])
    leg, thigh = _broadcast(leg, n), _broadcast(thigh, n)
    # the sections, joints and skin surface come from each export's model (older exports:
    # from the model file named in their provenance)
    m, s = strike.prepare(
        ped, thigh, leg, veh, speed=speed, thigh_file=thigh.model_file, leg_file=leg.model_file
    )
    provenance = {
        "leg": leg.source,
        "thigh": thigh.source,
        "pedestrian": str(ped.source_path),
        "vehicle": f"{veh.source_path} ({veh.name}; bands: "
        + ", ".join(b.name for b in veh.bands)
        + ")",
    }
    return replace(strike.run(m, s, duration, dt=dt), provenance=provenance)


def write(
    st: strike.Strike, out: str | os.PathLike, *, plots: bool = True, animate: bool = False
) -> dict[str, Path]:
    """Every output file of a strike in the folder ``out``."""
    return outputs.write_outputs(st, Path(out), plots=plots, animate=animate)
