"""Scale a model file to a subject by equal-stress equal-velocity similitude.

:func:`scale_model` writes a complete model file (its ``extends`` resolved) whose every
number is the reference file's times lambda_L to the power its quantity has in
:data:`pedopt.similitude.EXPONENT`: lengths x lambda, masses x lambda^3, inertias
x lambda^5, restraint moments x lambda^3, rotational damping x lambda^4; angles, stresses
and the skin's damping stress rate (Pa s/m) are kept. Every field of a model file has a
rule in :data:`MODEL_RULES`; a numeric field without one is refused rather than copied
unscaled. The written file states every rule in its header and carries ``[scaled_from]``.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import tomli_w

from pedopt.errors import UserError
from pedopt.io import atomic_write_text
from pedopt.model.segment import SegmentModel, load_segment, read_with_base
from pedopt.similitude import EXPONENT, SubjectScale

Rule = str | tuple[str, ...] | None
"""A quantity of :data:`EXPONENT`, one per element of a mixed vector, or None for text."""

MODEL_RULES: dict[str, Rule] = {
    "segment": None,
    "bending_plane": None,
    "description": None,
    "sections.name": None,
    "sections.source": None,
    "sections.mass_kg": "mass",
    "sections.inertia_kgm2": "inertia",
    "sections.cg_mm": "length",
    "landmarks.proximal": None,
    "landmarks.distal": None,
    "landmarks.proximal_centre_mm": "length",
    "landmarks.distal_centre_mm": "length",
    "joints.name": None,
    "joints.between": None,
    "joints.position_mm": "length",
    "joints.rotation_x_deg": "angle",
    "surface.offset_mm": "length",
    # facets scale with the limb, so a scaled model keeps its facet count (its discretisation)
    "surface.facet_width_mm": "length",
    "surface.facet_length_mm": "length",
    "skin.bottoming_stress_Pa": "stress",
    "skin.last_point": ("length", "stress"),  # [penetration m, stress Pa]
    "skin.damping_Pa_s_m": "stress_damping",
    "restraints.names": None,
    "restraints.n_points": "dimensionless",
    "restraints.last_point": ("angle", "moment"),  # [angle rad, moment Nm]
    "bounds.angle_increment_rad": "angle",
    "bounds.moment_increment_Nm": "moment",
    "bounds.damping_Nms": "rotational_damping",
    "bounds.skin_penetration_1_m": "length",
    "bounds.skin_stress_1_Pa": "stress",
    "bounds.skin_damping_Pa_s_m": "stress_damping",
    "table4.source": None,
    "table4.skin_point_1": ("length", "stress"),
    "table4.skin_damping_Pa_s_m": "stress_damping",
}
"""Every field of a model file (docs/rigs-and-studies.md, "Model files") -> its quantity."""

_TABLE4_SUFFIX: dict[str, str] = {
    "_angles_rad": "angle",
    "_moments_Nm": "moment",
    "_damping_Nms": "rotational_damping",
}
"""``[table4]`` holds ``<restraint>_angles_rad`` etc. for each restraint."""

MAX_MASS_RATIO = 8.0
"""A subject's mass may be 1/8 to 8 times the reference's (lambda_L 0.5 to 2): an adult
limb segment differs from the 50th-percentile male's by far less (the 5th-percentile female
to the 95th-percentile male span about 0.5 to 1.4 in body mass, Schneider et al. 1983,
UMTRI-83-53), so a ratio beyond is a unit mistake (grams, or a body mass given for a
segment). An assumption, the same in length (lambda_L 0.5 to 2)."""


def model_rule(key: str) -> Rule:
    """The rule of a model field (``sections.mass_kg``); UserError for a field without one."""
    if key in MODEL_RULES:
        return MODEL_RULES[key]
    table, _, name = key.partition(".")
    if table == "table4":
        for suffix, quantity in _TABLE4_SUFFIX.items():
            if name.endswith(suffix):
                return quantity
    raise UserError(f"{key}: no scaling rule for this field, so it cannot be scaled")


def _scaled_number(value: Any, quantity: str, scale: SubjectScale, where: str) -> Any:
    if isinstance(value, list):
        return [_scaled_number(v, quantity, scale, where) for v in value]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UserError(f"{where}: {value!r} is not a number, so it cannot be scaled")
    if EXPONENT[quantity] == 0:
        return value  # kept as written (an integer stays an integer)
    return float(value) * scale.factor(quantity)


def scale_table(
    table: Mapping[str, Any],
    scale: SubjectScale,
    rule: Callable[[str], Rule],
    prefix: str = "",
) -> dict[str, Any]:
    """A copy of a parsed TOML table with every number scaled by the rule of its field."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        where = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            out[key] = scale_table(value, scale, rule, where)
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            out[key] = [scale_table(v, scale, rule, where) for v in value]
        else:
            quantity = rule(where)
            if quantity is None or isinstance(value, str):
                out[key] = value
            elif isinstance(quantity, tuple):
                if not isinstance(value, list) or len(value) != len(quantity):
                    raise UserError(f"{where}: expected {len(quantity)} values, got {value!r}")
                out[key] = [
                    _scaled_number(v, q, scale, where) for v, q in zip(value, quantity, strict=True)
                ]
            else:
                out[key] = _scaled_number(value, quantity, scale, where)
    return out


def content_sha256(raw: Mapping[str, Any]) -> str:
    """sha256 of a parsed file's content (keys sorted; comments and layout do not count)."""
    return hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()


def rule_lines(rules: Mapping[str, Rule], scale: SubjectScale) -> list[str]:
    """One header line per scaled field: its quantity, power of lambda and factor."""
    lines = []
    for key, rule in rules.items():
        if rule is None:
            continue
        quantities = rule if isinstance(rule, tuple) else (rule,)
        parts = [
            f"{q} x lambda^{EXPONENT[q]} = x {scale.factor(q):.6g}" if EXPONENT[q] else f"{q}, kept"
            for q in quantities
        ]
        lines.append(f"#   {key}: {'; '.join(parts)}")
    return lines


def header(kind: str, source: Path, scale: SubjectScale, rules: list[str]) -> str:
    """The comment block opening a scaled file: the factors, their origin and every rule."""
    s = scale
    return "\n".join(
        [
            f"# pedopt {kind} file scaled to a subject by `pedopt model scale` from {source}.",
            "# Equal-stress equal-velocity similitude (Eppinger, Marcus and Morgan 1984, SAE",
            "# 840885; docs/rigs-and-studies.md, 'Scaling a model to a subject'): the same",
            "# material and test speed, every length x lambda_L.",
            f"# lambda_L = {s.length:.10g} from the subject's {s.basis} {s.subject:g} {s.unit} "
            f"against the reference's {s.reference:g} {s.unit}",
            f"# ({s.reference_source}); "
            + (
                "lambda_L = (subject / reference)^(1/3)."
                if s.basis == "mass"
                else "lambda_L = subject / reference."
            ),
            f"# lambda_m = lambda_L^3 = {s.mass:.10g}. Rules: time x lambda, velocity and "
            "stress kept,",
            "# angles kept (angular velocity x 1/lambda), force x lambda^2, moment x lambda^3,",
            "# mass x lambda^3, inertia x lambda^5 (= lambda_m lambda_L^2), N/m x lambda,",
            "# Nm/rad x lambda^3, Nm s/rad x lambda^4, N s/m x lambda^2, Pa s/m kept. Gravity",
            "# cannot be scaled (it would need 9.81 / lambda m/s^2): the one broken similarity.",
            "# Field by field:",
            *rules,
            "",
        ]
    )


def reference_value(model: SegmentModel, basis: str) -> float:
    """The model's own size: its total section mass (kg) or landmark-to-landmark length (mm)."""
    if basis == "mass":
        return model.total_mass_kg
    if basis == "length":
        return model.length_m() * 1e3
    raise UserError(f"scaling basis {basis!r}; expected 'mass' or 'length'")


def _toml_subject(subject: Mapping[str, Any] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in (subject or {}).items():
        if hasattr(value, "item") and not isinstance(value, str):
            value = value.item()  # a numpy scalar (a metadata table's cell)
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            continue  # a missing metadata cell: nothing to record
        if isinstance(value, bool) or not isinstance(value, str | int | float):
            value = str(value)
        out[str(key)] = value
    return out


def scaled_from(source: Path, raw: Mapping[str, Any], scale: SubjectScale, subject: Any) -> dict:
    """The ``[scaled_from]`` table of a scaled file."""
    table: dict[str, Any] = {
        "source": str(source),
        "source_sha256": content_sha256(raw),
        **scale.as_dict(),
    }
    data = _toml_subject(subject)
    if data:
        table["subject_data"] = data
    return table


def scaled_model_text(
    model_path: str | Path,
    scale: SubjectScale,
    *,
    subject: Mapping[str, Any] | None = None,
) -> str:
    """The complete text of ``model_path`` scaled by ``scale`` (``extends`` resolved).

    ``subject`` (text or number values, e.g. id, mass_kg, sex, age) is recorded in
    ``[scaled_from.subject_data]``.
    """
    path = Path(model_path)
    raw = read_with_base(path)
    body = {k: v for k, v in raw.items() if k != "scaled_from"}
    scaled = scale_table(body, scale, model_rule)
    scaled["scaled_from"] = scaled_from(path, raw, scale, subject)
    rules = rule_lines(MODEL_RULES, scale) + [
        f"#   table4.<restraint>{suffix}: {q} x lambda^{EXPONENT[q]}"
        for suffix, q in _TABLE4_SUFFIX.items()
    ]
    return header("model", path, scale, rules) + tomli_w.dumps(scaled)


def subject_scale(
    model: SegmentModel,
    *,
    mass_kg: float | None = None,
    length_mm: float | None = None,
    reference_mass_kg: float | None = None,
    reference_length_mm: float | None = None,
) -> SubjectScale:
    """The scale of a subject given by mass or by length, checked for plausible units."""
    if (mass_kg is None) == (length_mm is None):
        raise UserError("give exactly one of --mass-kg or --length-mm (the subject's size)")
    basis = "mass" if mass_kg is not None else "length"
    value = mass_kg if basis == "mass" else length_mm
    ref_given = reference_mass_kg if basis == "mass" else reference_length_mm
    other = reference_length_mm if basis == "mass" else reference_mass_kg
    if other is not None:
        raise UserError(
            f"--reference-{'length-mm' if basis == 'mass' else 'mass-kg'} {other:g} does not "
            f"fit a subject given by {basis}; give --reference-"
            f"{'mass-kg' if basis == 'mass' else 'length-mm'}"
        )
    if ref_given is None:
        reference = reference_value(model, basis)
        source = (
            f"the model's total section mass, {model.source_path}"
            if basis == "mass"
            else f"the model's {model.proximal_name}-{model.distal_name} length, "
            f"{model.source_path}"
        )
    else:
        reference = float(ref_given)
        source = f"--reference-{'mass-kg' if basis == 'mass' else 'length-mm'}"
    scale = SubjectScale(basis, float(value), reference, source)  # checks > 0
    ratio = scale.subject / scale.reference
    low, high = (1 / MAX_MASS_RATIO, MAX_MASS_RATIO)
    if basis == "length":
        low, high = low ** (1 / 3), high ** (1 / 3)
    if not low <= ratio <= high:
        unit, option = ("kg", "--mass-kg") if basis == "mass" else ("mm", "--length-mm")
        guess = {
            ("mass", True): " (is it in grams, or a whole-body mass? then give the reference "
            "subject's with --reference-mass-kg)",
            ("mass", False): " (is it in tonnes?)",
            ("length", True): " (is it in micrometres?)",
            ("length", False): " (is it in metres? lengths are in mm)",
        }[(basis, ratio > 1)]
        raise UserError(
            f"{option} {scale.subject:g}: {ratio:.4g} times the reference {scale.reference:.6g} "
            f"{unit} ({source}); expected a subject {basis} in {unit} within {low:.3g} to "
            f"{high:.3g} times the reference{guess}"
        )
    return scale


def scale_model(
    model_path: str | Path,
    out_path: str | Path,
    *,
    mass_kg: float | None = None,
    length_mm: float | None = None,
    reference_mass_kg: float | None = None,
    reference_length_mm: float | None = None,
    subject: Mapping[str, Any] | None = None,
) -> SubjectScale:
    """Write ``model_path`` scaled to a subject (by mass or length) to ``out_path``.

    The reference defaults to the model's own mass or length. The written file is loaded
    back (every check of :func:`load_segment`) before it replaces ``out_path``.
    """
    source = Path(model_path)
    if not source.is_file():
        raise UserError(f"{source}: no such model file")
    out = Path(out_path)
    if out.exists() and out.resolve() == source.resolve():
        raise UserError(f"--out {out} is the source model file; expected a new file")
    model = load_segment(source)
    scale = subject_scale(
        model,
        mass_kg=mass_kg,
        length_mm=length_mm,
        reference_mass_kg=reference_mass_kg,
        reference_length_mm=reference_length_mm,
    )
    text = scaled_model_text(source, scale, subject=subject)
    check_loads(text, out, load_segment, scale)
    atomic_write_text(out, text)
    return scale


def check_loads(
    text: str,
    out: Path,
    load: Callable[[Path], Any],
    scale: SubjectScale,
    side_files: Mapping[str, str] | None = None,
) -> None:
    """Load ``text`` (and its side files) as if at ``out`` before anything is written there.

    A scaled value may leave a plausible range (a facet wider than 200 mm): that is named
    as the scaled file's problem, at ``out``.
    """
    import tempfile

    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=".pedopt-scale.") as tmp:
        probe = Path(tmp) / out.name
        probe.write_text(text, encoding="utf-8")
        for name, side in (side_files or {}).items():
            (Path(tmp) / name).write_text(side, encoding="utf-8")
        try:
            load(probe)
        except UserError as exc:
            message = str(exc).replace(str(probe), str(out)).replace(tmp, str(out.parent))
            raise UserError(
                f"scaled by lambda_L {scale.length:.6g}, the file breaks a rule: {message}"
            ) from None
