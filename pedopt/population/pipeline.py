"""``pedopt optimise --per-specimen``: inputs, the calibrations, then the population tables.

1. Every included specimen's inputs are written (:func:`pedopt.population.inputs.
   plan_inputs`) to ``RUN/inputs/`` through a staging folder; a resumed run writes them
   again beside the old ones and goes on only if they are the same bytes (a changed
   specimen folder, study or option is refused, naming the files that differ).
2. ``population.json`` lists the members; the corridor fit (the study against the
   population corridor, ``RUN/corridor/``) and one run per specimen (``RUN/specimens/<id>/``)
   go to the parallel layer, one calibration per task (:mod:`pedopt.population.runs`).
3. ``population.csv`` and ``population_summary.csv`` (:mod:`pedopt.population.summary`).

The figure and the report are the caller's (``pedopt optimise``), which owns the top floor.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pandas as pd

from pedopt import __version__
from pedopt.errors import UserError
from pedopt.io import atomic_write_json
from pedopt.numerics import NUMERICS_VERSION
from pedopt.optimise.settings import OptimiseSettings
from pedopt.population import runs
from pedopt.population.inputs import Plan, plan_inputs
from pedopt.population.layout import (
    CORRIDOR_RUN,
    INPUTS,
    KIND,
    MANIFEST,
    SPECIMENS,
    is_population_dir,
    read_population,
)
from pedopt.population.summary import write_tables
from pedopt.study import load_study


@dataclass(frozen=True)
class PopulationOptions:
    """What ``--per-specimen`` adds to a calibration's options."""

    specimen_dir: Path
    uncertainty: float
    basis: str = "mass"
    reference: float | None = None
    scale_rig: bool = False
    corridor_fit: bool = True


@dataclass(frozen=True)
class PopulationResult:
    """The finished population: its folder, the two tables, each member's outcome."""

    dir: Path
    table: pd.DataFrame
    summary: pd.DataFrame
    outcomes: list[dict[str, Any]]


def _differing(a: Path, b: Path) -> list[str]:
    """Files (relative names) that differ between two input folders, or are in one only."""

    def files(root: Path) -> dict[str, Path]:
        return {str(p.relative_to(root)): p for p in root.rglob("*") if p.is_file()}

    left, right = files(a), files(b)
    return sorted(
        name
        for name in left.keys() | right.keys()
        if name not in left
        or name not in right
        or left[name].read_bytes() != right[name].read_bytes()
    )


def _write_inputs(study: Any, options: PopulationOptions, run_dir: Path, resume: bool) -> Plan:
    final = run_dir / INPUTS
    staging = run_dir / f"{INPUTS}.new"
    if staging.exists():
        shutil.rmtree(staging)
    try:
        plan = plan_inputs(
            study,
            options.specimen_dir,
            staging,
            basis=options.basis,
            reference=options.reference,
            uncertainty=options.uncertainty,
            scale_rig=options.scale_rig,
        )
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if resume and final.is_dir():
        changed = _differing(final, staging)
        shutil.rmtree(staging)
        if changed:
            raise UserError(
                f"cannot resume {run_dir}: the specimens' inputs are not the ones it was "
                f"started with ({', '.join(changed[:6])}{' ...' if len(changed) > 6 else ''} "
                "differ); expected the same study, specimen folder and --per-specimen "
                "options, or a new --out"
            )
    else:
        if final.exists():
            shutil.rmtree(final)
        os.replace(staging, final)
    # the plan names the staging folder; the files now live in the final one
    return replace(
        plan,
        specimens=tuple(
            replace(s, study=final / s.id / s.study.name, corridors=final / s.id / "corridors")
            for s in plan.specimens
        ),
    )


def _manifest(
    study: Any, options: PopulationOptions, plan: Plan, settings: OptimiseSettings, corridor_dir
) -> dict[str, Any]:
    return {
        "kind": KIND,
        "pedopt": __version__,
        "numerics": NUMERICS_VERSION,
        "study": str(study.source_path),
        "segment": study.segment,
        "configurations": study.configurations,
        "specimen_dir": str(options.specimen_dir.resolve()),
        "corridor_dir": str(Path(corridor_dir).resolve()),
        "profile": settings.profile,
        "seed": settings.seed,
        "basis": plan.basis,
        "reference": plan.reference,
        "reference_unit": "kg" if plan.basis == "mass" else "mm",
        "reference_source": plan.reference_source,
        "measurement_uncertainty": options.uncertainty,
        "scale_rig": options.scale_rig,
        "notes": list(plan.notes),
        "excluded": list(plan.excluded),
        "specimens": [
            {
                "id": s.id,
                "run": f"{SPECIMENS}/{s.id}",
                "inputs": f"{INPUTS}/{s.id}",
                "status": runs.PENDING,
                "subject": s.scale.subject,
                "length_factor": s.scale.length,
                "mass_factor": s.scale.mass,
                "failure_source": s.failure_source,
                "metadata": {k: str(v) for k, v in s.metadata.items()},
            }
            for s in plan.specimens
        ],
        "corridor_run": {"run": CORRIDOR_RUN, "status": runs.PENDING}
        if options.corridor_fit
        else None,
    }


def run_population(  # noqa: PLR0913 - one keyword per option of `optimise --per-specimen`
    study_target: str | os.PathLike,
    settings: OptimiseSettings,
    options: PopulationOptions,
    *,
    out_dir: str | os.PathLike,
    resume: bool = False,
    corridor_dir: str | os.PathLike | None = None,
    jobs: int = 1,
    scheduler: str | None = None,
    progress_interval_s: float = 30.0,
) -> PopulationResult:
    """Calibrate the study to each specimen (and to the population corridor); write the tables."""
    run_dir = Path(out_dir)
    if resume and not is_population_dir(run_dir):
        raise UserError(
            f"--resume {run_dir}: not a population run (no {MANIFEST}); expected the folder "
            "of an earlier `pedopt optimise --per-specimen`"
        )
    if not resume and run_dir.exists() and any(run_dir.iterdir()):
        hint = " (a population run: resume it with --resume)" if is_population_dir(run_dir) else ""
        raise UserError(f"--out {run_dir} exists and is not empty{hint}; expected a new folder")
    study = load_study(
        study_target, corridor_dir=corridor_dir, travel_margin_m=settings.travel_margin_mm * 1e-3
    )
    missing = [n for n in study.configurations if n not in study.corridors]
    if missing or study.skipped:
        raise UserError(
            f"--per-specimen needs the population corridor of every configuration (for the "
            f"sidecar values and the corridor fit); missing: {', '.join(missing or study.skipped)}"
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    plan = _write_inputs(study, options, run_dir, resume)
    manifest = _manifest(study, options, plan, settings, study.corridor_dir)
    if resume:
        before = {m.id: m.status for m in read_population(run_dir).specimens}
        for entry in manifest["specimens"]:
            entry["status"] = before.get(entry["id"], runs.PENDING)
    atomic_write_json(run_dir / MANIFEST, manifest)
    members = [(s.id, s.study, s.corridors, run_dir / SPECIMENS / s.id) for s in plan.specimens]
    if options.corridor_fit:
        members.insert(
            0, (CORRIDOR_RUN, Path(study.source_path), study.corridor_dir, run_dir / CORRIDOR_RUN)
        )
    tasks = runs.make_tasks(
        members,
        settings,
        single_thread=scheduler is not None or jobs > 1,
        progress_interval_s=progress_interval_s,
    )
    runs.say(
        f"{len(plan.specimens)} specimen calibrations"
        + (" and the corridor fit" if options.corridor_fit else "")
        + f", {settings.profile} profile, "
        + (f"on {scheduler}" if scheduler else f"{jobs} at a time")
    )
    for note in plan.notes:
        runs.say(note)
    t0 = time.perf_counter()
    outcomes = runs.calibrate_all(tasks, jobs=jobs, scheduler=scheduler)
    status = {o["id"]: o for o in outcomes}
    for entry in manifest["specimens"]:
        o = status[entry["id"]]
        entry["status"], entry["reason"] = o["status"], o["reason"]
    if manifest["corridor_run"]:
        o = status[CORRIDOR_RUN]
        manifest["corridor_run"].update(status=o["status"], reason=o["reason"])
    manifest["timings_s"] = {
        "this_session_s": time.perf_counter() - t0,
        "members_s": {o["id"]: o["seconds"] for o in outcomes},
    }
    atomic_write_json(run_dir / MANIFEST, manifest)
    population = read_population(run_dir)
    units = {n: study.space.units(n) for n in study.space.names}
    table, summary = write_tables(population, units, study.configurations)
    return PopulationResult(run_dir, table, summary, outcomes)


__all__ = ["PopulationOptions", "PopulationResult", "run_population"]
