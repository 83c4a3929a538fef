"""Scale a rig file to a subject by the same similitude as its model (pedopt.model.scaling).

Supports, noses, pads and stops are lengths (x lambda), the cups masses (x lambda^3) and
inertias (x lambda^5), spring stiffnesses N/m x lambda and dampings N s/m x lambda^2, a
pad's force table x lambda^2 over an area x lambda^2; speeds, friction, the loading's span
fraction and stresses are kept; a motion table's times and displacements are x lambda
(the same speeds). Gravity is kept: it cannot be scaled, the one broken similarity.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import tomli_w

from pedopt.config import load_toml
from pedopt.errors import UserError
from pedopt.fields import MM
from pedopt.io import atomic_write_text
from pedopt.model.scaling import Rule, check_loads, header, rule_lines, scale_table, scaled_from
from pedopt.sim.rig import MOTION_COLUMNS, RigSpec, _read_motion_file, load_rig_spec
from pedopt.similitude import SubjectScale

RIG_RULES: dict[str, Rule] = {
    "name": None,
    "description": None,
    "sources": None,
    # kept as written: the one broken similarity (it would need 9.81 / lambda), which the
    # header states on its own line
    "gravity_m_s2": None,
    "supports.kind": None,
    "supports.source": None,
    "supports.inset_mm": "length",
    "supports.span_mm": "length",
    "supports.drop_mm": "length",
    "supports.cup_mass_kg": "mass",
    "supports.cup_inertia_kgm2": "inertia",
    "supports.roller_radius_mm": "length",
    "supports.roller": None,
    "supports.friction_coefficient": "dimensionless",
    "supports.rolling_resistance": "dimensionless",  # a coefficient of the normal load
    "supports.friction_velocity_m_s": "velocity",
    "supports.stiffness_N_m": "stiffness",
    "supports.damping_Ns_m": "linear_damping",
    "supports.axial_bearing": None,
    "supports.pivot_stiffness_N_m": "stiffness",
    "supports.pivot_damping_Ns_m": "linear_damping",
    "loading.kind": None,
    "loading.source": None,
    "loading.position": "dimensionless",  # a fraction of the span, or a location name
    "loading.nose_radius_mm": "length",
    "loading.nose_spacing_mm": "length",
    "pad.source": None,
    "pad.thickness_mm": "length",
    "pad.penetration_mm": "length",
    "pad.stress_Pa": "stress",
    "pad.force_N": "force",
    "pad.area_mm2": "area",
    "contact.source": None,
    "contact.friction_coefficient": "dimensionless",
    "contact.grip_stiffness_N_m": "stiffness",
    "contact.grip_damping_Ns_m": "linear_damping",
    "motion.source": None,
    "motion.speed_m_s": "velocity",
    "motion.table_ms_mm": ("time", "length"),  # rows [time ms, displacement mm]; or a CSV
    "motion.ramp_ms": "time",
    "measurement.quantity": None,
    "measurement.force": None,
    "measurement.moment_support": None,
    "measurement.source": None,
    "axial_stop.support": None,
    "axial_stop.stiffness_N_m": "stiffness",
    "axial_stop.damping_Ns_m": "linear_damping",
    "axial_stop.gap_mm": "length",
}
"""Every field of a rig file (docs/rigs-and-studies.md, "Rig files") -> its quantity."""


def _rig_rule(key: str) -> Rule:
    if key in RIG_RULES:
        return None if key == "motion.table_ms_mm" else RIG_RULES[key]
    if key.startswith("sources."):
        return None
    raise UserError(f"{key}: no scaling rule for this rig field, so it cannot be scaled")


def _dimensional_defaults(spec: RigSpec) -> dict[str, float]:
    """The support fields a rig file may leave to the reader's defaults that carry a unit.

    A default of the reader is the reference rig's value; the scaled file must state it
    scaled (2e7 N/m x lambda), not leave the subject's rig to the unscaled default.
    """
    out = {"stiffness_N_m": spec.normal_stiffness, "damping_Ns_m": spec.normal_damping}
    if spec.support_kind == "pivots":
        out |= {
            "pivot_stiffness_N_m": spec.pivot_stiffness,
            "pivot_damping_Ns_m": spec.pivot_damping,
        }
    else:
        out["roller_radius_mm"] = spec.roller_radius_m / MM
    return out


def _scaled_rows(rows: Any, scale: SubjectScale) -> list[list[float]]:
    """Motion table rows [time ms, displacement mm], both x lambda (the same speeds)."""
    t, d = scale.factor("time"), scale.factor("length")
    return [[float(r[0]) * t, float(r[1]) * d] for r in rows]


def scaled_rig_text(
    rig_path: str | Path, scale: SubjectScale, *, table_name: str | None = None
) -> tuple[str, dict[str, str]]:
    """The text of ``rig_path`` scaled by ``scale``, and its side files {name: text}.

    A motion table given as a CSV (``[motion] table_ms_mm = "file.csv"``) is scaled into a
    side file named ``table_name`` (default ``<csv stem>_scaled.csv``), to be written
    beside the scaled rig, which names it.
    """
    path = Path(rig_path)
    spec = load_rig_spec(path)  # the source must be a valid rig
    raw = load_toml(path)
    body = {k: v for k, v in raw.items() if k != "scaled_from"}
    body["supports"] = {**_dimensional_defaults(spec), **body["supports"]}
    scaled = scale_table(body, scale, _rig_rule)
    side: dict[str, str] = {}
    motion = raw.get("motion", {})
    value = motion.get("table_ms_mm")
    if isinstance(value, str):
        rows, _ = _read_motion_file(value, path)
        name = table_name or f"{Path(value).stem}_scaled.csv"
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(MOTION_COLUMNS)
        writer.writerows([repr(v) for v in row] for row in _scaled_rows(rows.tolist(), scale))
        side[name] = buffer.getvalue()
        scaled["motion"]["table_ms_mm"] = name
    elif value is not None:
        scaled["motion"]["table_ms_mm"] = _scaled_rows(value, scale)
    scaled["scaled_from"] = scaled_from(path, raw, scale, None)
    rules = rule_lines(RIG_RULES, scale)
    return header("rig", path, scale, rules) + tomli_w.dumps(scaled), side


def scale_rig(rig_path: str | Path, out_path: str | Path, scale: SubjectScale) -> Path:
    """Write ``rig_path`` scaled by ``scale`` to ``out_path`` (and its motion CSV beside it).

    The scaled rig is loaded back (every check of the rig reader) before it is written.
    """
    source, out = Path(rig_path), Path(out_path)
    if not source.is_file():
        raise UserError(f"{source}: no such rig file")
    if out.exists() and out.resolve() == source.resolve():
        raise UserError(f"--rig-out {out} is the source rig file; expected a new file")
    table_name = f"{out.stem}_motion_table.csv"
    text, side = scaled_rig_text(source, scale, table_name=table_name)
    check_loads(text, out, load_rig_spec, scale, side)
    for name, content in side.items():
        atomic_write_text(out.parent / name, content)
    atomic_write_text(out, text)
    return out
