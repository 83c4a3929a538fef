"""One study per specimen: the model scaled to it, its rig, and its own curve as the corridor.

The specimen folder is the one ``pedopt corridors build`` reads (curves plus
``metadata.csv``); a study of several configurations reads ``DIR/<configuration>/`` for
each. Every included specimen gets, in ``RUN/inputs/<id>/``:

* ``model.toml``: the study's model scaled to the specimen by equal-stress equal-velocity
  scaling (:mod:`pedopt.model.scaling`) from its metadata mass or length;
* its rigs: the study's as they are, scaled like the model (``scale_rig``), or the rig file
  its metadata names in a ``rig`` column (relative to the specimen folder);
* ``corridors/<configuration>.csv``: the specimen's own curve as the average, with a band of
  +- the stated measurement uncertainty (a fraction of the curve's peak), prepared the way
  the population corridor's build recorded (contact alignment, sign flips, failure cut);
* ``study.toml``: the study with those files in place of its own.

The specimen's curve is not scaled: the model is scaled to the specimen instead. The
population corridor's sidecar values in the reference subject's units (bottoming-out
deflection, failure moment) are scaled to the specimen by the same laws; a specimen with
its own failure point (``--cut-at-failure`` in the build) takes its own failure moment.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from pedopt.config import load_toml
from pedopt.corridors import Corridor, write_corridor
from pedopt.corridors.build import Preparation, prepare_curves
from pedopt.corridors.specimens import Specimen, read_specimens
from pedopt.errors import UserError
from pedopt.io import atomic_write_text
from pedopt.model.scaling import reference_value, scale_model, subject_scale
from pedopt.model.segment import load_segment
from pedopt.similitude import SubjectScale
from pedopt.study import Study

BASES = ("mass", "length")
N_POINTS = 200
"""The specimen curve is resampled on this many points over its deflection range (the
corridor builder's default grid size)."""


@dataclass(frozen=True)
class SpecimenInputs:
    """What one specimen's calibration is given."""

    id: str
    scale: SubjectScale
    study: Path
    corridors: Path
    metadata: dict[str, Any]
    failure_source: dict[str, str] = field(default_factory=dict)  # configuration -> text


@dataclass(frozen=True)
class Plan:
    """Every specimen's inputs, and what was stated about them."""

    specimens: tuple[SpecimenInputs, ...]
    excluded: tuple[str, ...]
    basis: str
    reference: float
    reference_source: str
    notes: tuple[str, ...]


def _folders(study: Study, specimen_dir: Path) -> dict[str, Path]:
    names = study.configurations
    if not specimen_dir.is_dir():
        what = "a file, not a folder" if specimen_dir.exists() else "no such folder"
        raise UserError(
            f"--per-specimen {specimen_dir}: {what}; expected the folder `corridors build` "
            "reads (curves and metadata.csv)"
        )
    if len(names) == 1:
        return {names[0]: specimen_dir}
    out = {n: specimen_dir / n for n in names}
    missing = [n for n, p in out.items() if not p.is_dir()]
    if missing:
        raise UserError(
            f"--per-specimen {specimen_dir}: the study has {len(names)} configurations, so "
            f"the folder needs one subfolder per configuration; missing: "
            f"{', '.join(str(specimen_dir / n) for n in missing)}"
        )
    return out


def _preparation(corridor: Corridor) -> Preparation:
    """The preparation the population corridor's build recorded (none for other corridors)."""
    build = corridor.build if isinstance(corridor.build, dict) else {}
    contact = build.get("contact")
    failure = build.get("failure")
    return Preparation(
        contact_threshold=float(contact["threshold"]) if contact else None,
        contact_baseline=str(contact["baseline"]) if contact else "pre",
        flip_y=tuple(build.get("flipped", ())),
        cut_at_failure=str(failure["option"]) if failure and "option" in failure else None,
    )


def _read(study: Study, folders: dict[str, Path]) -> dict[str, dict[str, Specimen]]:
    """configuration -> specimen id -> specimen (all of them, excluded ones too)."""
    out = {}
    for name, folder in folders.items():
        c = study.corridors[name]
        specimens, _, _ = read_specimens(
            folder, quantity=c.quantity, abscissa=c.abscissa, ram_speed_m_s=c.ram_speed_m_s
        )
        out[name] = {s.id: s for s in specimens}
    ids = [set(v) for v in out.values()]
    if len(ids) > 1 and any(i != ids[0] for i in ids):
        every = set.union(*ids)
        lacking = {n: sorted(every - set(v)) for n, v in out.items() if every - set(v)}
        shown = "; ".join(f"{n} lacks {', '.join(ids_)}" for n, ids_ in lacking.items())
        raise UserError(
            f"every specimen needs a curve in every configuration's folder: {shown}; "
            "expected the same specimens in each (exclude one in metadata.csv)"
        )
    return out


def _subject(specimen: Specimen, basis: str, where: Path) -> float:
    value = specimen.mass_kg if basis == "mass" else specimen.length_mm
    column = "mass_kg" if basis == "mass" else "length_mm"
    if value is None or not (math.isfinite(value) and value > 0):
        raise UserError(
            f"specimen {specimen.id} ({where / specimen.path.name}): no {column} in "
            f"metadata.csv; expected one for every included specimen when scaling by {basis}"
        )
    return float(value)


def _reference(
    study: Study, basis: str, given: float | None, model_path: Path
) -> tuple[float, str]:
    if given is not None:
        return float(given), f"--reference-{'mass-kg' if basis == 'mass' else 'length-mm'}"
    refs = set()
    for c in study.corridors.values():
        ref = c.build.get("reference") if isinstance(c.build, dict) else None
        if ref and ref.get("basis") == basis:
            refs.add(float(ref["mass_kg" if basis == "mass" else "length_mm"]))
    if len(refs) > 1:
        raise UserError(
            f"the study's corridors were scaled to different reference subjects "
            f"({', '.join(f'{r:g}' for r in sorted(refs))}); give --reference-"
            f"{'mass-kg' if basis == 'mass' else 'length-mm'}"
        )
    if refs:
        return refs.pop(), "the population corridor's reference subject ([build.reference])"
    model = load_segment(model_path.stem, model_path)
    what = "total section mass" if basis == "mass" else "proximal-distal length"
    return reference_value(model, basis), f"the model's own {what} (the reference subject)"


def _resampled(x: np.ndarray, y: np.ndarray, specimen: str, name: str) -> tuple[Any, Any]:
    order = np.argsort(x, kind="stable")
    x, y = np.asarray(x, float)[order], np.asarray(y, float)[order]
    keep = np.concatenate([[True], np.diff(x) > 0])
    x, y = x[keep], y[keep]
    if x.size < 5 or not x[-1] > x[0]:
        raise UserError(
            f"specimen {specimen}: its {name} curve has {x.size} distinct abscissa values; "
            "expected a curve of at least 5 points"
        )
    grid = np.linspace(x[0], x[-1], N_POINTS)
    return grid, np.interp(grid, x, y)


def specimen_corridor(
    template: Corridor,
    x: np.ndarray,
    y: np.ndarray,
    *,
    specimen: str,
    length_factor: float,
    uncertainty: float,
    failure_moment_Nm: float | None,
) -> Corridor:
    """The specimen's curve as a corridor: its average, +- ``uncertainty`` x peak as the band.

    ``template`` is the population corridor (reference-subject units): its bottoming-out
    deflection scales by lambda, its failure and 50%-risk moments by lambda^3 unless the
    specimen's own failure moment is given.
    """
    gx, gy = _resampled(x, y, specimen, template.name)
    half = uncertainty * float(np.max(np.abs(gy)))
    lam3 = length_factor**3
    failure = failure_moment_Nm
    return Corridor(
        name=template.name,
        segment=template.segment,
        location=template.location,
        x=gx,
        mean=gy,
        lower=gy - half,
        upper=gy + half,
        quantity=template.quantity,
        abscissa=template.abscissa,
        ram_speed_m_s=template.ram_speed_m_s,
        ram_position=template.ram_position,
        failure_moment_Nm=failure if failure is not None else template.failure_moment_Nm * lam3,
        risk50_moment_Nm=failure if failure is not None else template.risk50_moment_Nm * lam3,
        bottoming_out_mm=template.bottoming_out_mm * length_factor,
        citation=f"specimen {specimen} of {template.citation}",
        provenance=template.provenance,
        notes=(
            f"One specimen's curve ({specimen}), not a corridor of several: average = the "
            f"curve resampled on {N_POINTS} points; band = +- {uncertainty:g} x its peak "
            f"(the stated measurement uncertainty). Sidecar values scaled from the population "
            f"corridor {template.name} by lambda = {length_factor:.6g} (bottoming-out x "
            f"lambda{'' if failure is not None else ', failure and 50%-risk moments x lambda^3'})."
        ),
    )


def _study_text(study: Study, raw: dict[str, Any], folder: Path, rigs: dict[str, Path]) -> str:
    """The study file with the specimen's model and rigs.

    Files of the specimen's own folder are named relative to it, the others absolutely, so
    the same inputs written to another folder are the same bytes (a resume compares them).
    """

    def shown(path: Path) -> str:
        return path.name if path.parent == folder else str(path)

    base = study.source_path.parent
    out = {k: v for k, v in raw.items() if k not in ("model", "rig", "configurations")}
    out["model"] = "model.toml"
    if "optimiser" in raw:
        out["optimiser"] = str((base / raw["optimiser"]).resolve())
    out["configurations"] = []
    for item in raw["configurations"]:
        entry = {k: v for k, v in item.items() if k not in ("rig", "corridor")}
        entry["rig"] = shown(rigs[item["name"]])
        out["configurations"].append(entry)
    return (
        "# A specimen's study, written by pedopt optimise --per-specimen from\n"
        f"# {study.source_path}: its model and rigs replaced by the specimen's.\n"
        + tomli_w.dumps(out)
    )


def _scaled_study_tables(raw: dict[str, Any], scale: SubjectScale) -> dict[str, Any]:
    """The study's own numbers that carry reference-subject units, scaled to the specimen."""
    out = dict(raw)
    lam = scale.length
    bounds = dict(raw.get("bounds", {}))
    if "restraint_stiffness_Nm_per_rad" in bounds:
        bounds["restraint_stiffness_Nm_per_rad"] = (
            np.asarray(bounds["restraint_stiffness_Nm_per_rad"], float) * lam**3
        ).tolist()
        out["bounds"] = bounds
    skin = dict(raw.get("skin", {}))
    if "bottoming_out_mm" in skin:
        skin["bottoming_out_mm"] = float(skin["bottoming_out_mm"]) * lam
        out["skin"] = skin
    return out


def _failure_scatter(study: Study, scale: SubjectScale) -> dict[str, Any]:
    """``[failure_scatter]`` as numbers scaled to the specimen (moments x lambda^3)."""
    lam3 = scale.length**3
    return {
        name: {
            "sd_Nm": s.sd_Nm * lam3,
            "mean_Nm": s.mean_Nm * lam3,
            "n": s.n,
            "source": f"{s.source} (scaled to the specimen by lambda^3 = {lam3:.6g})",
        }
        for name, s in study.failure_scatter.items()
    }


def _failure_moments(
    study: Study, curves: dict[str, dict[str, Specimen]], sid: str, folders: dict[str, Path]
) -> dict[str, tuple[np.ndarray, np.ndarray, float | None]]:
    """configuration -> (x, y, own failure moment or None) of one specimen, prepared."""
    out = {}
    for name, by_id in curves.items():
        template = study.corridors[name]
        prep = _preparation(template)
        _, used, records = prepare_curves([by_id[sid]], prep, str(folders[name]))
        failure = records[sid].failure
        own = None
        if failure is not None and template.quantity == "moment":
            own = float(failure.y)
        out[name] = (used[sid].x, used[sid].y, own)
    return out


def plan_inputs(  # noqa: PLR0913 - one keyword per option of --per-specimen
    study: Study,
    specimen_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    basis: str = "mass",
    reference: float | None = None,
    uncertainty: float,
    scale_rig: bool = False,
) -> Plan:
    """Write every included specimen's inputs under ``out_dir/<id>/``; return the plan.

    Nothing is written before every specimen's metadata has been checked.
    """
    from pedopt.sim.rig_scaling import scale_rig as write_scaled_rig

    if basis not in BASES:
        raise UserError(f"--scale-by {basis!r}; expected one of {', '.join(BASES)}")
    if not (math.isfinite(uncertainty) and 0 < uncertainty < 1):
        raise UserError(
            f"--measurement-uncertainty {uncertainty!r}; expected a fraction of each curve's "
            "peak in (0, 1), e.g. 0.05"
        )
    specimen_dir = Path(specimen_dir)
    folders = _folders(study, specimen_dir)
    curves = _read(study, folders)
    first = next(iter(curves.values()))
    included = [sid for sid, s in first.items() if not s.excluded]
    excluded = tuple(sid for sid, s in first.items() if s.excluded)
    if not included:
        raise UserError(f"--per-specimen {specimen_dir}: every specimen is excluded")
    model_path = Path(study.model.source_path).resolve()
    ref, ref_source = _reference(study, basis, reference, model_path)
    where = folders[study.configurations[0]]
    subjects = {sid: _subject(first[sid], basis, where) for sid in included}
    column = "mass_kg" if basis == "mass" else "length_mm"  # also scale_model's keyword
    sizes = {sid: {column: subjects[sid], f"reference_{column}": ref} for sid in included}
    for sid in included:  # every specimen's size checked before anything is written
        try:
            subject_scale(study.model, **sizes[sid])
        except UserError as exc:
            raise UserError(
                f"specimen {sid} ({where / 'metadata.csv'}, {column} {subjects[sid]:g}): "
                f"{str(exc).split(': ', 1)[-1]}"
            ) from None
    rig_files = {}
    for sid in included:
        given = first[sid].metadata.get("rig", "").strip()
        if given:
            path = (specimen_dir / given).resolve()
            if not path.is_file():
                raise UserError(
                    f"specimen {sid}: metadata.csv names rig {given!r}, but {path} does not "
                    "exist; expected a rig file relative to the specimen folder"
                )
            rig_files[sid] = path
    prepared = {sid: _failure_moments(study, curves, sid, folders) for sid in included}
    raw = load_toml(study.source_path)
    out = Path(out_dir)
    plans = []
    for sid in included:
        folder = out / sid
        specimen = first[sid]
        subject = {"id": sid, **{k: v for k, v in specimen.metadata.items() if v != ""}}
        scale = scale_model(model_path, folder / "model.toml", subject=subject, **sizes[sid])
        rigs = {}
        for name in study.configurations:
            source = Path(study.rigs[name].spec.source_path).resolve()
            if sid in rig_files:
                rigs[name] = rig_files[sid]
            elif scale_rig:
                rigs[name] = write_scaled_rig(source, folder / f"rig_{name}.toml", scale)
            else:
                rigs[name] = source
        corridors = folder / "corridors"
        failure_source = {}
        for name in study.configurations:
            x, y, own = prepared[sid][name]
            write_corridor(
                specimen_corridor(
                    study.corridors[name],
                    x,
                    y,
                    specimen=sid,
                    length_factor=scale.length,
                    uncertainty=uncertainty,
                    failure_moment_Nm=own,
                ),
                corridors,
            )
            failure_source[name] = (
                "the specimen's own failure point"
                if own is not None
                else "the population corridor's, scaled by lambda^3"
            )
        specimen_raw = _scaled_study_tables(raw, scale)
        if study.failure_scatter:
            specimen_raw["failure_scatter"] = _failure_scatter(study, scale)
        text = _study_text(study, specimen_raw, folder, rigs)
        atomic_write_text(folder / "study.toml", text)
        plans.append(
            SpecimenInputs(sid, scale, folder / "study.toml", corridors, subject, failure_source)
        )
    notes = (
        f"scaled by {basis} to each specimen from the reference {ref:g} "
        f"{'kg' if basis == 'mass' else 'mm'} ({ref_source})",
        "rigs: "
        + ("scaled like the model" if scale_rig else "the study's, unscaled")
        + (f"; own rig file for {', '.join(rig_files)}" if rig_files else ""),
        f"each specimen's band: +- {uncertainty:g} x its curve's peak (stated measurement "
        "uncertainty)",
    )
    return Plan(tuple(plans), excluded, basis, ref, ref_source, notes)


__all__ = ["Plan", "SpecimenInputs", "plan_inputs", "specimen_corridor"]
