"""Read a segment model file: sections, joints, contact surface, skin, restraints, bounds.

A model file describes one specimen as a planar chain of 2 to 8 rigid sections
joined by pin joints with Cardan restraints (see docs/rigs-and-studies.md, "Model files", for
every field). Lengths in the file are in millimetres unless a key says
otherwise; the resolved model is in SI units. Every rule a file breaks raises a
:class:`ModelFileError` naming the file, the field and the rule.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pedopt.config import config_dir, load_toml
from pedopt.fields import (
    MM,
    ModelFileError,
    check_fields,
    choice,
    length_mm,
    lengths_mm,
    number,
    vector,
)
from pedopt.vocab import SEGMENTS

MIN_SECTIONS, MAX_SECTIONS = 2, 8
# Plausibility limits: a file outside them is far more likely in the wrong unit than a real
# limb. The widest human long-bone sections (a whole femur, 0.5 m, about 4 kg with soft
# tissue) sit well inside each; a two-metre specimen or a 30 kg section would be no limb.
MAX_SECTION_MASS_KG = 30.0
MAX_INERTIA_KGM2 = 1.0
MAX_COORDINATE_MM = 2000.0  # any model-frame coordinate, from the hip joint centre
MAX_CG_OFFSET_MM = 100.0  # a section's CG from its bone line (Table 1: at most ~15 mm)
SURFACE_OFFSET_MM = (2.0, 150.0)  # skin surface from the bone line (shipped: 27-78 mm; 0 allowed)
FACET_SIZE_MM = (0.5, 200.0)  # a contact facet's width or length
BENDING_PLANES: dict[str, dict[str, Any]] = {
    # rig coordinates (u, w): u along the specimen (model +Z), w in the loading direction
    "latero-medial": {"w_axis": 1, "w_sign": -1.0, "inertia": 0, "about": "X"},
    "antero-posterior": {"w_axis": 0, "w_sign": -1.0, "inertia": 1, "about": "Y"},
}
"""Bending plane -> which model axis the load runs along (LM: -Y, the ram on the lateral
side moving medially; AP: -X, anterior to posterior) and which principal inertia turns."""


@dataclass(frozen=True)
class Section:
    """One rigid section: mass, principal inertias about its CG, CG position."""

    name: str
    mass_kg: float
    inertia_kgm2: np.ndarray  # (Ixx, Iyy, Izz)
    cg_m: np.ndarray  # (X, Y, Z) in the SAE J211 model frame


@dataclass(frozen=True)
class Joint:
    """A pre-injury joint with its Cardan restraint (bending in the model's plane)."""

    name: str
    between: tuple[str, str]
    position_m: np.ndarray
    rotation_x_rad: float


@dataclass(frozen=True)
class Surface:
    """The contact surface facing the impactor: a continuous polyline of facet strips.

    ``offset_m`` holds the surface's distance from the bone line at the proximal end,
    at every joint and at the distal end, so neighbouring sections' strips meet at
    the joints (no steps) and the surface follows the limb's taper.
    """

    offset_m: np.ndarray  # (n_sections + 1,)
    facet_width_m: float
    facet_length_m: float


@dataclass(frozen=True)
class Skin:
    """The soft tissue's stress-penetration characteristic (its free points are variables).

    Point 2 sits at the corridors' bottoming-out deflection with ``bottoming_stress_Pa``;
    the last point is fixed. ``damping_Pa_s_m`` is the optional contact damping stress
    per unit penetration rate (0: the paper's undamped contact).
    """

    bottoming_stress_Pa: float
    last_point: tuple[float, float]
    damping_Pa_s_m: float = 0.0


@dataclass(frozen=True)
class SegmentModel:
    """Everything about one specimen that does not change with the design."""

    segment: str
    bending_plane: str
    sections: tuple[Section, ...]
    joints: tuple[Joint, ...]
    proximal_name: str
    distal_name: str
    proximal_centre_m: np.ndarray
    distal_centre_m: np.ndarray
    surface: Surface
    skin: Skin | None
    restraint_names: tuple[str, ...]
    n_restraint_points: int
    restraint_last_point: tuple[float, float]
    bounds: dict[str, Any]
    table4: dict[str, Any]
    source_path: Path
    raw: dict[str, Any] = field(repr=False, default_factory=dict)

    @property
    def n_bodies(self) -> int:
        return len(self.sections)

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def total_mass_kg(self) -> float:
        return float(sum(s.mass_kg for s in self.sections))

    @property
    def skin_damping_is_variable(self) -> bool:
        return self.skin is not None and "skin_damping_Pa_s_m" in self.bounds

    def bone_line_m(self) -> np.ndarray:
        """Proximal centre, the joints and the distal centre, (n + 1, 3) in metres."""
        return np.vstack(
            [self.proximal_centre_m, *[j.position_m for j in self.joints], self.distal_centre_m]
        )

    def length_m(self) -> float:
        """Straight-line distance between the segment's end joint centres."""
        return float(np.linalg.norm(self.distal_centre_m - self.proximal_centre_m))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description in SI units."""
        plane = BENDING_PLANES[self.bending_plane]
        return {
            "segment": self.segment,
            "bending_plane": self.bending_plane,
            "frame": "SAE J211 model frame: origin hip joint centre, +X anterior, +Y right, "
            "+Z down",
            "units": {"length": "m", "mass": "kg", "inertia": "kg m^2", "angle": "rad"},
            "total_mass_kg": self.total_mass_kg,
            "bodies": [
                {
                    "name": s.name,
                    "mass_kg": s.mass_kg,
                    "inertia_kgm2": {
                        "Ixx": s.inertia_kgm2[0],
                        "Iyy": s.inertia_kgm2[1],
                        "Izz": s.inertia_kgm2[2],
                    },
                    "cg_m": s.cg_m.tolist(),
                }
                for s in self.sections
            ],
            "landmarks": {
                self.proximal_name: self.proximal_centre_m.tolist(),
                self.distal_name: self.distal_centre_m.tolist(),
            },
            "joints": [
                {
                    "name": j.name,
                    "type": f"pin in the bending plane (rotation about {plane['about']}), "
                    "Cardan restraint",
                    "between": list(j.between),
                    "position_m": j.position_m.tolist(),
                    "rotation_x_rad": j.rotation_x_rad,
                }
                for j in self.joints
            ],
            "surface": {
                "offset_m": self.surface.offset_m.tolist(),
                "offset_at": ["proximal end", *[j.name for j in self.joints], "distal end"],
                "facet_width_m": self.surface.facet_width_m,
                "facet_length_m": self.surface.facet_length_m,
            },
            "skin": None
            if self.skin is None
            else {
                "bottoming_stress_Pa": self.skin.bottoming_stress_Pa,
                "last_point": {
                    "penetration_m": self.skin.last_point[0],
                    "stress_Pa": self.skin.last_point[1],
                },
                "damping_Pa_s_m": "decision variable"
                if self.skin_damping_is_variable
                else self.skin.damping_Pa_s_m,
            },
            "restraints": {
                "names": list(self.restraint_names),
                "n_points": self.n_restraint_points,
                "last_point": {
                    "angle_rad": self.restraint_last_point[0],
                    "moment_Nm": self.restraint_last_point[1],
                },
            },
            "source": str(self.source_path),
        }


_TOP = [
    "segment",
    "bending_plane",
    "sections",
    "landmarks",
    "joints",
    "surface",
    "restraints",
    "bounds",
]
_TOP_OPTIONAL = ["skin", "table4", "description", "extends", "scaled_from"]
_BOUNDS = ["angle_increment_rad", "moment_increment_Nm", "damping_Nms"]
_SKIN_BOUNDS = ["skin_penetration_1_m", "skin_stress_1_Pa"]


SCALED_FROM_FIELDS = [
    "source",
    "source_sha256",
    "basis",
    "subject",
    "reference",
    "reference_source",
    "length_factor",
    "mass_factor",
]
"""The fields of the ``[scaled_from]`` table that ``pedopt model scale`` writes (a model or
rig file scaled to a subject); ``unit`` and the ``subject_data`` table are optional."""


def check_scaled_from(table: Any, path: Path | str) -> dict[str, Any]:
    """Check a ``[scaled_from]`` table's fields and types (the factors must agree)."""
    where = "scaled_from"
    check_fields(table, path, where, SCALED_FROM_FIELDS, ["unit", "subject_data"])
    for key in ("source", "source_sha256", "reference_source"):
        _name(table[key], path, f"{where}.{key}")
    basis = choice(table["basis"], ("mass", "length"), path, f"{where}.basis")
    unit = {"mass": "kg", "length": "mm"}[basis]
    if table.get("unit", unit) != unit:
        raise ModelFileError(
            path, f"{where}.unit", f"{table['unit']!r}; a {basis} basis is in {unit!r}"
        )
    for key in ("subject", "reference", "length_factor", "mass_factor"):
        number(table[key], path, f"{where}.{key}", positive=True)
    lam, mass = float(table["length_factor"]), float(table["mass_factor"])
    if abs(mass - lam**3) > 1e-9 * mass:
        raise ModelFileError(
            path,
            f"{where}.mass_factor",
            f"{mass:g} is not length_factor^3 ({lam:g}^3 = {lam**3:g})",
        )
    data = table.get("subject_data", {})
    if not isinstance(data, dict):
        raise ModelFileError(path, f"{where}.subject_data", f"{data!r} is not a table")
    for key, value in data.items():
        if isinstance(value, bool) or not isinstance(value, str | int | float):
            raise ModelFileError(
                path, f"{where}.subject_data.{key}", f"{value!r}; expected text or a number"
            )
    return table


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def read_with_base(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A model file, on top of the file its ``extends`` names (tables merge, values replace).

    A variant (e.g. skin damping as a decision variable) then states only what differs.
    """
    raw = load_toml(path)
    if "extends" not in raw:
        return raw
    base_value = raw.pop("extends")
    if not isinstance(base_value, str):
        raise ModelFileError(path, "extends", f"{base_value!r} is not a file path")
    base = Path(base_value) if Path(base_value).is_absolute() else path.parent / base_value
    if base.resolve() in seen or base.resolve() == path.resolve():
        raise ModelFileError(path, "extends", f"{base} extends itself (a loop)")
    return _merged(read_with_base(base, (*seen, path.resolve())), raw)


def model_path(segment_or_path: str | Path) -> Path:
    """``configs/<segment>.toml`` for a shipped segment name, else the path itself."""
    text = str(segment_or_path)
    if text in SEGMENTS:
        return config_dir() / f"{text}.toml"
    return Path(segment_or_path)


def _sections(raw: dict[str, Any], path: Path) -> tuple[Section, ...]:
    items = raw["sections"]
    if not isinstance(items, list) or not MIN_SECTIONS <= len(items) <= MAX_SECTIONS:
        n = len(items) if isinstance(items, list) else 0
        raise ModelFileError(
            path, "sections", f"{n} section(s); expected {MIN_SECTIONS} to {MAX_SECTIONS}"
        )
    out = []
    for i, s in enumerate(items):
        where = f"sections[{i}]"
        check_fields(s, path, where, ["name", "mass_kg", "inertia_kgm2", "cg_mm"], ["source"])
        inertia = vector(s["inertia_kgm2"], 3, path, f"{where}.inertia_kgm2")
        if np.any(inertia <= 0):
            raise ModelFileError(path, f"{where}.inertia_kgm2", "expected three values > 0")
        if np.any(inertia > MAX_INERTIA_KGM2):
            raise ModelFileError(
                path,
                f"{where}.inertia_kgm2",
                f"{inertia.tolist()} is implausible for a limb section; expected kg m^2, "
                f"each at most {MAX_INERTIA_KGM2:g} (not g cm^2 or kg mm^2)",
            )
        mass = number(s["mass_kg"], path, f"{where}.mass_kg", positive=True)
        if mass > MAX_SECTION_MASS_KG:
            raise ModelFileError(
                path,
                f"{where}.mass_kg",
                f"{mass:g} kg is implausible for a limb section; expected at most "
                f"{MAX_SECTION_MASS_KG:g} kg{' (it looks like grams)' if mass > 100 else ''}",
            )
        out.append(
            Section(str(s["name"]), mass, inertia, _point_mm(s["cg_mm"], path, f"{where}.cg_mm"))
        )
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        raise ModelFileError(path, "sections", f"section names must be unique, got {names}")
    return tuple(out)


def _joints(raw: dict[str, Any], path: Path, sections: tuple[Section, ...]) -> tuple[Joint, ...]:
    items = raw["joints"]
    n = len(sections) - 1
    if not isinstance(items, list) or len(items) != n:
        got = len(items) if isinstance(items, list) else 0
        raise ModelFileError(
            path, "joints", f"{got} joint(s); expected {n} (one between each pair of sections)"
        )
    out = []
    for i, j in enumerate(items):
        where = f"joints[{i}]"
        check_fields(j, path, where, ["name", "between", "position_mm"], ["rotation_x_deg"])
        expected = [sections[i].name, sections[i + 1].name]
        if list(j["between"]) != expected:
            raise ModelFileError(
                path,
                f"{where}.between",
                f"expected {expected} (sections in order), got {j['between']}",
            )
        out.append(
            Joint(
                str(j["name"]),
                (expected[0], expected[1]),
                _point_mm(j["position_mm"], path, f"{where}.position_mm"),
                float(np.radians(number(j.get("rotation_x_deg", 0.0), path, where))),
            )
        )
    return tuple(out)


def _name(value: Any, path: Path, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ModelFileError(path, where, f"{value!r} is not a name (expected text in quotes)")
    return value


def _point_mm(value: Any, path: Path, where: str) -> np.ndarray:
    """A position in the model frame, mm in the file (metres in the result)."""
    point = vector(value, 3, path, where)
    for i, v in enumerate(point):
        length_mm(v, path, f"{where}[{i}]", 0.0, MAX_COORDINATE_MM, signed=True)
    return point * MM


def _check_cgs(path: Path, sections: tuple[Section, ...], line: np.ndarray) -> None:
    """Each CG inside its own section: between its bounding points, near the bone line."""
    for i, s in enumerate(sections):
        a, b = line[i], line[i + 1]
        axis = (b - a) / np.linalg.norm(b - a)
        along = float(np.dot(s.cg_m - a, axis))
        off = float(np.linalg.norm(s.cg_m - a - along * axis))
        length = float(np.linalg.norm(b - a))
        where = f"sections[{i}].cg_mm"
        shown = ", ".join(f"{v / MM:g}" for v in s.cg_m)
        bound = ["proximal centre", *[f"joint {k}" for k in range(len(sections) - 1)], "distal"]
        if not 0.0 <= along <= length:
            raise ModelFileError(
                path,
                where,
                f"({shown}) mm lies outside section {s.name}, which runs from the "
                f"{bound[i]} at Z {a[2] / MM:.1f} mm to the {bound[i + 1]} at Z "
                f"{b[2] / MM:.1f} mm{_metres_hint(s.cg_m)}",
            )
        if off > MAX_CG_OFFSET_MM * MM:
            raise ModelFileError(
                path,
                where,
                f"({shown}) mm lies {off / MM:.0f} mm from the bone line of section {s.name}; "
                f"expected at most {MAX_CG_OFFSET_MM:g} mm{_metres_hint(s.cg_m)}",
            )


def _metres_hint(point_m: np.ndarray) -> str:
    return (
        " (the values look like metres: positions in model files are in mm)"
        if np.all(np.abs(point_m / MM) < 2.0)
        else ""
    )


def _check_geometry(
    path: Path,
    sections: tuple[Section, ...],
    joints: tuple[Joint, ...],
    prox: np.ndarray,
    dist: np.ndarray,
) -> None:
    """Sections in order along the specimen, each joint between its two sections' CGs."""
    specimen_mm = float(np.linalg.norm(dist - prox)) / MM
    if specimen_mm < 20.0:
        hint = " (values look like metres: lengths in model files are in mm)" if specimen_mm else ""
        raise ModelFileError(
            path, "landmarks", f"specimen length {specimen_mm:.4g} mm is implausible{hint}"
        )
    if specimen_mm > 2000.0:
        raise ModelFileError(
            path, "landmarks", f"specimen length {specimen_mm:.4g} mm is implausible (> 2 m)"
        )
    z = [float(prox[2])] + [float(j.position_m[2]) for j in joints] + [float(dist[2])]
    if any(b <= a for a, b in zip(z, z[1:], strict=False)):
        raise ModelFileError(
            path,
            "joints",
            "overlapping sections: the proximal centre, joints and distal centre must "
            "follow each other along +Z",
        )
    for i, j in enumerate(joints):
        lo, hi = sections[i].cg_m[2], sections[i + 1].cg_m[2]
        if not lo < j.position_m[2] < hi:
            raise ModelFileError(
                path,
                f"joints[{i}].position_mm",
                f"joint {j.name} at Z {j.position_m[2] / MM:.1f} mm lies outside its sections "
                f"(between the CGs of {sections[i].name} at {lo / MM:.1f} and "
                f"{sections[i + 1].name} at {hi / MM:.1f} mm)",
            )
    _check_cgs(path, sections, np.vstack([prox, *[j.position_m for j in joints], dist]))


def load_segment(segment: str | Path, path: str | Path | None = None) -> SegmentModel:
    """Read a model file (``configs/<segment>.toml`` or ``path``) into a :class:`SegmentModel`.

    ``segment`` is the expected segment name (checked against the file) or a path.
    """
    named = isinstance(segment, str) and segment in SEGMENTS
    path = Path(path) if path is not None else model_path(segment)
    expected = str(segment) if named else None
    raw = read_with_base(path)
    check_fields(raw, path, "", _TOP, _TOP_OPTIONAL)
    if "scaled_from" in raw:
        check_scaled_from(raw["scaled_from"], path)
    name = raw["segment"]
    if not isinstance(name, str) or not name.strip():
        raise ModelFileError(path, "segment", f"{name!r} is not a name")
    if expected is not None and name != expected:
        raise ModelFileError(path, "segment", f"is {name!r}, expected {expected!r}")
    plane = choice(raw["bending_plane"], tuple(BENDING_PLANES), path, "bending_plane")
    sections = _sections(raw, path)
    joints = _joints(raw, path, sections)
    lm = check_fields(
        raw["landmarks"],
        path,
        "landmarks",
        ["proximal", "distal", "proximal_centre_mm", "distal_centre_mm"],
    )
    prox = _point_mm(lm["proximal_centre_mm"], path, "landmarks.proximal_centre_mm")
    dist = _point_mm(lm["distal_centre_mm"], path, "landmarks.distal_centre_mm")
    _check_geometry(path, sections, joints, prox, dist)

    surf = check_fields(
        raw["surface"], path, "surface", ["offset_mm", "facet_width_mm", "facet_length_mm"]
    )
    surface = Surface(
        lengths_mm(
            surf["offset_mm"],
            len(sections) + 1,
            path,
            "surface.offset_mm",
            *SURFACE_OFFSET_MM,
            zero_ok=True,
        ),
        length_mm(surf["facet_width_mm"], path, "surface.facet_width_mm", *FACET_SIZE_MM),
        length_mm(surf["facet_length_mm"], path, "surface.facet_length_mm", *FACET_SIZE_MM),
    )

    skin = None
    if "skin" in raw:
        sk = check_fields(
            raw["skin"], path, "skin", ["bottoming_stress_Pa", "last_point"], ["damping_Pa_s_m"]
        )
        last = vector(sk["last_point"], 2, path, "skin.last_point")
        skin = Skin(
            number(sk["bottoming_stress_Pa"], path, "skin.bottoming_stress_Pa", positive=True),
            (float(last[0]), float(last[1])),
            number(sk.get("damping_Pa_s_m", 0.0), path, "skin.damping_Pa_s_m"),
        )
        if skin.damping_Pa_s_m < 0:
            raise ModelFileError(path, "skin.damping_Pa_s_m", "expected >= 0")

    restraints = check_fields(
        raw["restraints"], path, "restraints", ["names", "n_points", "last_point"]
    )
    names = tuple(str(n) for n in restraints["names"])
    if names != tuple(j.name for j in joints):
        raise ModelFileError(
            path,
            "restraints.names",
            f"expected one restraint per joint, named as the joints {[j.name for j in joints]}",
        )
    n_points = restraints["n_points"]
    if isinstance(n_points, bool) or not isinstance(n_points, int) or n_points < 2:
        raise ModelFileError(path, "restraints.n_points", f"{n_points!r}; expected an integer >= 2")
    last = vector(restraints["last_point"], 2, path, "restraints.last_point")

    skin_bounds = _SKIN_BOUNDS if skin is not None else []
    check_fields(
        raw["bounds"],
        path,
        "bounds",
        _BOUNDS + skin_bounds,
        ["skin_damping_Pa_s_m"] if skin is not None else [],
    )
    return SegmentModel(
        segment=name,
        bending_plane=plane,
        sections=sections,
        joints=joints,
        proximal_name=_name(lm["proximal"], path, "landmarks.proximal"),
        distal_name=_name(lm["distal"], path, "landmarks.distal"),
        proximal_centre_m=prox,
        distal_centre_m=dist,
        surface=surface,
        skin=skin,
        restraint_names=names,
        n_restraint_points=int(n_points),
        restraint_last_point=(float(last[0]), float(last[1])),
        bounds=raw["bounds"],
        table4=raw.get("table4", {}),
        source_path=path,
        raw=raw,
    )
