"""Load a segment's model data (Table 1 sections, joints, skin, rig) from ``configs/``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pedopt.config import check_keys, check_segment, config_dir, load_toml

MM = 1e-3


@dataclass(frozen=True)
class Section:
    """One rigid section: Table 1 mass, principal inertias about its CG, CG from the hip."""

    name: str
    mass_kg: float
    inertia_kgm2: np.ndarray  # (Ixx, Iyy, Izz)
    cg_m: np.ndarray  # (X, Y, Z) in the SAE J211 model frame


@dataclass(frozen=True)
class Joint:
    """A pre-injury spherical joint with its Cardan restraint (bending about X is modelled)."""

    name: str
    between: tuple[str, str]
    position_m: np.ndarray
    rotation_x_rad: float


@dataclass(frozen=True)
class SegmentModel:
    """Everything about one segment (leg or thigh) that does not change with the design."""

    segment: str
    sections: tuple[Section, ...]
    joints: tuple[Joint, ...]
    proximal_name: str
    distal_name: str
    proximal_centre_m: np.ndarray
    distal_centre_m: np.ndarray
    skin_lateral_offset_m: np.ndarray
    facet_width_m: float
    facet_length_m: float
    skin_bottoming_stress_Pa: float
    skin_last_point: tuple[float, float]
    restraint_names: tuple[str, ...]
    n_restraint_points: int
    restraint_last_point: tuple[float, float]
    bounds: dict[str, Any]
    table4: dict[str, Any]
    rig: dict[str, float]
    source_path: Path
    raw: dict[str, Any] = field(repr=False, default_factory=dict)

    @property
    def total_mass_kg(self) -> float:
        return float(sum(s.mass_kg for s in self.sections))

    def bone_line_m(self) -> np.ndarray:
        """Proximal centre, the three joints and the distal centre, (5, 3) in metres."""
        return np.vstack(
            [self.proximal_centre_m, *[j.position_m for j in self.joints], self.distal_centre_m]
        )

    def length_m(self) -> float:
        """Straight-line distance between the segment's end joint centres."""
        return float(np.linalg.norm(self.distal_centre_m - self.proximal_centre_m))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description in SI units."""
        return {
            "segment": self.segment,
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
                    "source": "Table 1",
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
                    "type": "spherical (pre-injury), Cardan restraint about local X",
                    "between": list(j.between),
                    "position_m": j.position_m.tolist(),
                    "rotation_x_rad": j.rotation_x_rad,
                }
                for j in self.joints
            ],
            "skin": {
                "lateral_offset_m": self.skin_lateral_offset_m.tolist(),
                "facet_width_m": self.facet_width_m,
                "facet_length_m": self.facet_length_m,
                "bottoming_stress_Pa": self.skin_bottoming_stress_Pa,
                "last_point": {
                    "penetration_m": self.skin_last_point[0],
                    "stress_Pa": self.skin_last_point[1],
                },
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


_TOP_KEYS = [
    "segment",
    "sections",
    "landmarks",
    "joints",
    "skin",
    "restraints",
    "bounds",
    "table4",
    "rig",
]
_RIG_KEYS = [
    "ram_speed_m_s",
    "ram_radius_mm",
    "roller_inset_mm",
    "roller_drop_mm",
    "roller_radius_mm",
    "cup_mass_kg",
    "cup_inertia_kgm2",
    "plate_stiffness_N_m",
    "plate_damping_Ns_m",
    "friction_coefficient",
    "friction_velocity_m_s",
    "gravity_m_s2",
]
_BOUND_KEYS = [
    "angle_increment_rad",
    "moment_increment_Nm",
    "damping_Nms",
    "skin_penetration_1_m",
    "skin_stress_1_Pa",
]


def _vec(value: Any, n: int, where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: expected {n} finite numbers, got {value!r}")
    return arr


def load_segment(segment: str, path: str | Path | None = None) -> SegmentModel:
    """Read ``configs/<segment>.toml`` (or ``path``) into a validated :class:`SegmentModel`."""
    check_segment(segment)
    path = Path(path) if path is not None else config_dir() / f"{segment}.toml"
    raw = load_toml(path)
    check_keys(raw, str(path), _TOP_KEYS)
    if raw["segment"] != segment:
        raise ValueError(f"{path}: segment is {raw['segment']!r}, expected {segment!r}")

    sections = []
    for i, s in enumerate(raw["sections"]):
        where = f"{path}: sections[{i}]"
        check_keys(s, where, ["name", "mass_kg", "inertia_kgm2", "cg_mm"], ["source"])
        if not float(s["mass_kg"]) > 0:
            raise ValueError(f"{where}: mass_kg must be > 0, got {s['mass_kg']!r}")
        sections.append(
            Section(
                s["name"],
                float(s["mass_kg"]),
                _vec(s["inertia_kgm2"], 3, where),
                _vec(s["cg_mm"], 3, where) * MM,
            )
        )
    if len(sections) != 4:
        raise ValueError(f"{path}: expected 4 sections, got {len(sections)}")
    names = [s.name for s in sections]

    joints = []
    for i, j in enumerate(raw["joints"]):
        where = f"{path}: joints[{i}]"
        check_keys(j, where, ["name", "between", "position_mm", "rotation_x_deg"])
        expected = (names[i], names[i + 1]) if i < 3 else None
        if tuple(j["between"]) != expected:
            raise ValueError(f"{where}: between must be {list(expected or [])}, got {j['between']}")
        joints.append(
            Joint(
                j["name"],
                tuple(j["between"]),
                _vec(j["position_mm"], 3, where) * MM,
                float(np.radians(j["rotation_x_deg"])),
            )
        )
    if len(joints) != 3:
        raise ValueError(f"{path}: expected 3 joints, got {len(joints)}")

    lm = raw["landmarks"]
    check_keys(
        lm, f"{path}: landmarks", ["proximal", "distal", "proximal_centre_mm", "distal_centre_mm"]
    )
    skin = raw["skin"]
    check_keys(
        skin,
        f"{path}: skin",
        [
            "lateral_offset_mm",
            "facet_width_mm",
            "facet_length_mm",
            "bottoming_stress_Pa",
            "last_point",
        ],
    )
    restraints = raw["restraints"]
    check_keys(restraints, f"{path}: restraints", ["names", "n_points", "last_point"])
    check_keys(raw["bounds"], f"{path}: bounds", _BOUND_KEYS)
    check_keys(raw["rig"], f"{path}: rig", _RIG_KEYS)
    rig = {k: v if isinstance(v, list) else float(v) for k, v in raw["rig"].items()}

    model = SegmentModel(
        segment=segment,
        sections=tuple(sections),
        joints=tuple(joints),
        proximal_name=lm["proximal"],
        distal_name=lm["distal"],
        proximal_centre_m=_vec(lm["proximal_centre_mm"], 3, f"{path}: landmarks") * MM,
        distal_centre_m=_vec(lm["distal_centre_mm"], 3, f"{path}: landmarks") * MM,
        skin_lateral_offset_m=_vec(skin["lateral_offset_mm"], 4, f"{path}: skin") * MM,
        facet_width_m=float(skin["facet_width_mm"]) * MM,
        facet_length_m=float(skin["facet_length_mm"]) * MM,
        skin_bottoming_stress_Pa=float(skin["bottoming_stress_Pa"]),
        skin_last_point=tuple(_vec(skin["last_point"], 2, f"{path}: skin.last_point")),
        restraint_names=tuple(restraints["names"]),
        n_restraint_points=int(restraints["n_points"]),
        restraint_last_point=tuple(_vec(restraints["last_point"], 2, f"{path}: restraints")),
        bounds=raw["bounds"],
        table4=raw["table4"],
        rig=rig,
        source_path=path,
        raw=raw,
    )
    if len(model.restraint_names) != 3:
        raise ValueError(f"{path}: restraints.names must list 3 restraints")
    return model
