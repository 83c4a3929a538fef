"""Export one calibrated design's characteristics for use in a full-scale model.

Two formats of the same content (``pedopt export RUN_DIR --format json|madymo``):

``json``
    unit-labelled tables, validated by ``pedopt/data/export.schema.json``: each Cardan
    restraint's loading function mirrored through the origin, its damping coefficient and
    the full-scale rate-limited damping law as a table, the skin stress-penetration table,
    the injury thresholds, the resolved segment model (``SegmentModel.to_dict``: sections,
    joints, contact surface, in SI units) and the provenance of the run.
``madymo``
    an XML file of ``FUNCTION.XY`` elements (one ``TABLE TYPE="XY_PAIR"`` each) with the
    same tables, named ``<segment>_<restraint>_restraint_load``,
    ``<segment>_<restraint>_restraint_damping`` and ``<segment>_skin_contact``.

The full-scale damping law follows the paper's Discussion: linear up to the peak joint
angular rate recorded in the bending simulations of the design, then rising with rate to
the power 0.06 (Carter and Hayes), so that rate sensitivity stays realistic at impact rates.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from pedopt import __version__
from pedopt.errors import UserError
from pedopt.injury import (
    CRITERION,
    PAPER_INJURY_MOMENTS_NM,
    compute_injury,
    injury_block,
    read_injury,
)
from pedopt.io import atomic_write_json, atomic_write_text
from pedopt.rundir import RunData, open_run, parse_design
from pedopt.sim.forces import damping_torque
from pedopt.sim.simulate import simulate

FORMAT_NAME = "pedopt.characteristics"
FORMAT_VERSION = 1
FORMATS = ("json", "madymo")
RATE_EXPONENT = 0.06
RATE_EXPONENT_SOURCE = (
    "Carter and Hayes 1976, Science 194:1174-1176 (cited by the paper as 1977): bone "
    "strength proportional to strain rate ** 0.06"
)
DEFAULT_MAX_RATE_FACTOR = 20.0
"""The damping table runs to this multiple of the bending peak rate; beyond its last row
MADYMO continues the last slope, which the 0.06 law keeps small."""
DEFAULT_RATE_POINTS = 12
XML_ROOT = "PEDOPT_MADYMO_FUNCTIONS"
"""Neutral wrapper element: the FUNCTION.XY elements are the payload to include."""
UNITS = {
    "angle": "rad",
    "moment": "Nm",
    "angular_rate": "rad/s",
    "damping_coefficient": "Nms",
    "penetration": "m",
    "stress": "Pa (N/m^2)",
    "time": "ms",
    "deflection": "mm",
}


def schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of the ``json`` export."""
    text = resources.files("pedopt").joinpath("data/export.schema.json").read_text("utf-8")
    return json.loads(text)


def function_name(segment: str, part: str) -> str:
    """Systematic function names, e.g. ``leg_mid_restraint_load``, ``leg_skin_contact``."""
    return f"{segment}_{part}"


def _mirror(x: list[float], y: list[float]) -> tuple[list[float], list[float]]:
    """An odd table through the origin: (-x, -y) reversed, the origin once, then (x, y)."""
    xs = [float(v) for v in x if v != 0.0]
    ys = [float(v) for v, u in zip(y, x, strict=True) if u != 0.0]
    return [-v for v in reversed(xs)] + [0.0] + xs, [-v for v in reversed(ys)] + [0.0] + ys


def peak_joint_rates(run: RunData, x: np.ndarray) -> dict[str, dict[str, float]]:
    """Max |joint angular rate| (rad/s) per configuration and restraint in bending.

    The design is simulated as in the calibration (linear damping, to each corridor's end
    plus margin). With linear damping the recorded damping torque is exactly ``c * phi_dot``
    at every output sample, so the rate comes from it rather than from a finite difference
    of the sampled angle, which would smooth the peak; for c = 0 the difference is used.
    """
    chars = run.study.space.decode(x[None, :], check_bounds=False)
    out: dict[str, dict[str, float]] = {}
    for name in run.study.configurations:
        res = simulate(run.study.rigs[name], chars, run.sim_options(name))
        ok = np.isfinite(res.deflection[0])
        per: dict[str, float] = {}
        for k, r in enumerate(run.study.space.restraints):
            c = float(chars.damping[0, k])
            if c > 0:
                rate = res.damping[0, ok, k] / c
            else:
                rate = np.gradient(res.angle[0, ok, k], res.time[ok])
            per[r] = float(np.max(np.abs(rate))) if rate.size else 0.0
        out[name] = per
    return out


def damping_table(
    c: float, rate_limit: float, *, max_factor: float, n_points: int
) -> tuple[list[float], list[float]]:
    """The full-scale damping law as an odd (rate rad/s, torque Nm) table.

    Linear ``c * rate`` up to ``rate_limit`` (one segment), then ``n_points`` log-spaced
    rates up to ``max_factor * rate_limit`` on ``c * rate_limit * (rate/rate_limit)^0.06``.
    """
    if not (math.isfinite(rate_limit) and rate_limit > 0):
        raise UserError(
            f"peak joint rate = {rate_limit!r} rad/s; expected a positive rate (the design's "
            "joints did not move in the bending simulations)"
        )
    if not (max_factor > 1 and n_points >= 1):
        raise UserError(
            f"max_factor = {max_factor!r}, n_points = {n_points!r}; expected max_factor > 1 "
            "and n_points >= 1"
        )
    above = rate_limit * np.geomspace(1.0, max_factor, n_points + 1)[1:]
    rates = np.concatenate([[0.0, rate_limit], above])
    torque = damping_torque(rates, c, rate_limit, RATE_EXPONENT)
    return _mirror(rates.tolist(), np.asarray(torque, dtype=float).tolist())


def _num(value: Any) -> float | None:
    """A finite float, or None (JSON null) for NaN/None: JSON has no NaN."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def injury_thresholds(run: RunData, eval_id: int) -> dict[str, Any]:
    """Injury thresholds per restraint: cached in selected.json / injury.csv, else computed.

    Computing here does not write into the run (an export should leave the run as it is);
    ``pedopt injury`` does.
    """
    block = None
    sel = run.selected
    if sel is not None and int(sel["eval"]) == eval_id and "injury" in sel:
        block, source = sel["injury"], "selected.json"
        if set(block.get("per_configuration", {})) != set(run.study.corridors):
            block = None
    if block is None:
        rows = read_injury(run, eval_id)
        if rows is not None:
            source = "injury.csv"
            block = {"per_configuration": {}}
            for _, r in rows.iterrows():
                block["per_configuration"][r["configuration"]] = {
                    k: (r[k] if isinstance(r[k], str) else _num(r[k]))
                    for k in (
                        "restraint",
                        "status",
                        "risk50_segment_moment_Nm",
                        "injury_moment_Nm",
                        "elastic_moment_Nm",
                        "paper_injury_moment_Nm",
                    )
                }
        else:
            source = "computed"
            block = injury_block(compute_injury(run, eval_id), eval_id)
    restraints: dict[str, Any] = {}
    for r in run.study.space.restraints:
        restraints[r] = {
            "configuration": None,
            "status": "no_configuration",
            "moment_Nm": None,
            "elastic_moment_Nm": None,
            "risk50_segment_moment_Nm": None,
            "paper_injury_moment_Nm": None,
        }
    for name in run.study.corridors:
        entry = block["per_configuration"][name]
        r = entry["restraint"]
        restraints[r] = {
            "configuration": name,
            "status": entry["status"],
            "moment_Nm": _num(entry["injury_moment_Nm"]),
            "elastic_moment_Nm": _num(entry["elastic_moment_Nm"]),
            "risk50_segment_moment_Nm": _num(entry["risk50_segment_moment_Nm"]),
            "paper_injury_moment_Nm": _num(PAPER_INJURY_MOMENTS_NM.get(name, math.nan)),
        }
    return {"source": source, "criterion": CRITERION, "restraints": restraints}


def build_export(
    run: RunData,
    design: str | int = "selected",
    *,
    max_rate_factor: float = DEFAULT_MAX_RATE_FACTOR,
    rate_points: int = DEFAULT_RATE_POINTS,
) -> dict[str, Any]:
    """The complete export of one design ('selected' or an eval id) as a JSON-ready dict."""
    design = parse_design(design)
    if design == "all":
        raise UserError("design = 'all'; an export holds one design: expected 'selected' or ID")
    rows, X = run.designs(design)
    row = rows.iloc[0]
    eval_id = int(row["eval"])
    x = X[0]
    space = run.study.space
    segment = run.segment
    chars = space.decode(x[None, :], check_bounds=False)
    tables = chars.tables(0, space.restraints)
    rates = peak_joint_rates(run, x)
    restraints: dict[str, Any] = {}
    for k, r in enumerate(space.restraints):
        t = tables[f"{r}_restraint"]
        angle, moment = _mirror(t["angle_rad"], t["moment_Nm"])
        per_config = {name: per[r] for name, per in rates.items()}
        peak_config = max(per_config, key=per_config.get)
        limit = per_config[peak_config]
        c = float(chars.damping[0, k])
        rate, torque = damping_table(c, limit, max_factor=max_rate_factor, n_points=rate_points)
        restraints[r] = {
            "loading": {
                "function": function_name(segment, f"{r}_restraint_load"),
                "angle_rad": angle,
                "moment_Nm": moment,
                "symmetry": "odd: M(-phi) = -M(phi)",
                "extrapolation": "linear beyond the last point (last slope continued)",
            },
            "damping": {
                "function": function_name(segment, f"{r}_restraint_damping"),
                "coefficient_Nms": c,
                "bending_law": "linear: T = c * phi_dot (as calibrated)",
                "full_scale_law": (
                    "T = c * phi_dot for |phi_dot| <= rate_limit; above it "
                    "T = sign(phi_dot) * c * rate_limit * (|phi_dot| / rate_limit) ** exponent"
                ),
                "rate_limit_rad_s": limit,
                "rate_limit_source": (
                    f"peak |phi_dot| of this restraint in the bending simulations of the "
                    f"design (largest in {peak_config})"
                ),
                "peak_rate_per_configuration_rad_s": per_config,
                "exponent": RATE_EXPONENT,
                "exponent_source": RATE_EXPONENT_SOURCE,
                "rate_rad_s": rate,
                "torque_Nm": torque,
            },
        }
    skin = tables.get("skin")
    facet_area = float(np.mean(next(iter(run.study.rigs.values())).facet_area))
    is_selected = run.selected_eval == eval_id
    sel = run.selected if is_selected else None
    warnings = [
        f"corridor {c.name} is {c.provenance}: {c.provenance_label}"
        for c in run.study.corridors.values()
        if c.provenance != "digitized"
    ]
    config_path = run.dir / "config.toml"
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "segment": segment,
        "design": {
            "eval": eval_id,
            "selected": bool(is_selected),
            "selection_rule": sel["rule"] if sel else None,
            "f1": _num(row["f1"]) if "f1" in row else _num(sel["f1"]) if sel else None,
            "f2": _num(row["f2"]) if "f2" in row else _num(sel["f2"]) if sel else None,
            "variables": {n: float(v) for n, v in zip(space.names, x, strict=True)},
        },
        "units": dict(UNITS),
        "restraints": restraints,
        "skin": None
        if skin is None
        else {
            "function": function_name(segment, "skin_contact"),
            "penetration_m": [float(v) for v in skin["penetration_m"]],
            "stress_Pa": [float(v) for v in skin["stress_Pa"]],
            "damping_Pa_s_m": float(skin["damping_Pa_s_m"]),
            "law": "facet contact: normal force = stress(penetration) * facet area "
            "+ damping * facet area * penetration rate (never pulling)",
            "facet_area_m2": facet_area,
            "extrapolation": "linear beyond the last point (last slope continued)",
        },
        "injury_thresholds": injury_thresholds(run, eval_id),
        # the resolved model (sections, joints, surface): a full-scale model needs no file
        "model": run.study.model.to_dict(),
        "provenance": {
            "run_dir": str(run.dir.resolve()),
            "config_sha256": hashlib.sha256(config_path.read_bytes()).hexdigest(),
            "corridor_dir": str(run.config["corridor_dir"]),
            "corridor_digest": str(run.config["corridor_digest"]),
            "model_config": str(run.config.get("model_config", "")),
            "model_digest": str(run.config["model_digest"]),
            "corridor_provenance": {n: c.provenance for n, c in run.study.corridors.items()},
            "profile": run.settings.profile,
            "seed": run.settings.seed,
            "pedopt_version": str(run.manifest.get("pedopt", "unknown")),
            "git_revision": str(run.manifest.get("git_revision", "unknown")),
            "exported_by": f"pedopt {__version__}",
        },
        "warnings": warnings,
    }


def function_tables(export: dict[str, Any]) -> list[tuple[str, str, list[float], list[float]]]:
    """(name, x label, x, y) of every function of an export, in file order."""
    out = []
    for entry in export["restraints"].values():
        load, damp = entry["loading"], entry["damping"]
        out.append(
            (load["function"], "angle rad -> moment Nm", load["angle_rad"], load["moment_Nm"])
        )
        out.append(
            (damp["function"], "rate rad/s -> torque Nm", damp["rate_rad_s"], damp["torque_Nm"])
        )
    skin = export["skin"]
    if skin is not None:
        out.append(
            (
                skin["function"],
                "penetration m -> stress Pa",
                skin["penetration_m"],
                skin["stress_Pa"],
            )
        )
    return out


def _comment_safe(text: str) -> str:
    """XML comments may not contain '--' nor end in '-'."""
    while "--" in text:
        text = text.replace("--", "- -")
    return text + " " if text.endswith("-") else text


def _header(export: dict[str, Any]) -> str:
    p = export["provenance"]
    d = export["design"]
    lines = [
        f"pedopt characteristics of the {export['segment']} (MADYMO FUNCTION.XY tables)",
        "Units: SI. Restraint load: angle rad -> moment Nm (odd, mirrored through the origin).",
        "Restraint damping: angular rate rad/s -> torque Nm, the full-scale rate-limited law",
        f"  (linear up to the bending peak rate, then exponent {RATE_EXPONENT} after Carter and "
        "Hayes).",
        "Skin contact: penetration m -> stress Pa (N/m^2); force = stress x facet area "
        f"({export['skin']['facet_area_m2']:.6g} m^2).",
        "Beyond the last row of a table the last slope continues.",
        f"Source run: {p['run_dir']} (design eval {d['eval']}"
        + (", the selected design)" if d["selected"] else ")"),
        f"  config sha256 {p['config_sha256'][:16]}, corridor digest {p['corridor_digest']}, "
        f"model digest {p['model_digest']}, git {p['git_revision'][:12]}, "
        f"{p['exported_by']}",
        f"Injury thresholds ({export['injury_thresholds']['criterion']}):",
    ]
    for r, t in export["injury_thresholds"]["restraints"].items():
        value = f"{t['moment_Nm']:.1f} Nm" if t["moment_Nm"] is not None else "none"
        where = f" from {t['configuration']}" if t["configuration"] else ""
        lines.append(f"  {export['segment']} {r} restraint: {value} ({t['status']}{where})")
    for w in export["warnings"]:
        lines.append(f"WARNING: {w}")
    return "\n".join("  " + _comment_safe(row) for row in lines)


def _number_text(value: float) -> str:
    # repr is the shortest text that parses back to the same double: the XML round-trips.
    return repr(float(value))


def to_madymo_xml(export: dict[str, Any], *, id_start: int = 1) -> str:
    """The export's functions as well-formed XML (``FUNCTION.XY`` with XY_PAIR tables)."""
    if not (isinstance(id_start, int) and id_start >= 1):
        raise UserError(f"id_start = {id_start!r}; expected an integer >= 1")
    root = ET.Element(
        XML_ROOT, {"SEGMENT": export["segment"], "EVAL": str(export["design"]["eval"])}
    )
    for i, (name, label, xs, ys) in enumerate(function_tables(export)):
        func = ET.SubElement(root, "FUNCTION.XY", {"ID": str(id_start + i), "NAME": name})
        func.append(ET.Comment(_comment_safe(f" {label} ")))
        table = ET.SubElement(func, "TABLE", {"TYPE": "XY_PAIR"})
        rows = [f"{_number_text(x)} {_number_text(y)}" for x, y in zip(xs, ys, strict=True)]
        table.text = "\n" + "".join(f"        {row}\n" for row in rows) + "      "
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    return f'<?xml version="1.0" encoding="UTF-8"?>\n<!--\n{_header(export)}\n-->\n{body}\n'


def export_design(
    run_dir: str | os.PathLike,
    *,
    design: str | int = "selected",
    fmt: str = "json",
    out: str | os.PathLike | None = None,
    segment: str | None = None,
    corridor_dir: str | os.PathLike | None = None,
    study_file: str | os.PathLike | None = None,
    id_start: int = 1,
) -> Path:
    """Write the export of one design; return the file written.

    Default output: ``RUN_DIR/<segment>_eval<ID>_characteristics.json`` (or ``.xml``).
    """
    if fmt not in FORMATS:
        raise UserError(f"format = {fmt!r}; expected one of {', '.join(FORMATS)}")
    run = open_run(run_dir, corridor_dir=corridor_dir, segment=segment, study_file=study_file)
    data = build_export(run, design)
    suffix = ".json" if fmt == "json" else ".xml"
    path = (
        Path(out)
        if out is not None
        else run.dir / f"{run.segment}_eval{data['design']['eval']}_characteristics{suffix}"
    )
    if fmt == "json":
        return atomic_write_json(path, data)
    return atomic_write_text(path, to_madymo_xml(data, id_start=id_start))


__all__ = [
    "FORMATS",
    "build_export",
    "damping_table",
    "export_design",
    "function_tables",
    "injury_thresholds",
    "peak_joint_rates",
    "schema",
    "to_madymo_xml",
]
