"""The three-point-bending test rig: lays a segment model out on its supports.

The simulation plane is the model's Y-Z plane (rotation about X). Rig
coordinates are ``u`` along the specimen (model +Z, proximal to distal) and
``w`` in the ram direction (model -Y: the ram loads the lateral side and moves
medially; gravity acts along +w). The specimen is turned about X so that its
two roller axles are level, as when it rests on the support plates.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from pedopt.model.segment import MM, SegmentModel

LOCATIONS = {"proximal_third": 1.0 / 3.0, "mid_span": 0.5, "distal_third": 2.0 / 3.0}
CONFIGURATIONS = {
    "leg_proximal_third": ("leg", "proximal_third"),
    "leg_mid_span": ("leg", "mid_span"),
    "leg_distal_third": ("leg", "distal_third"),
    "thigh_distal_third": ("thigh", "distal_third"),
    "thigh_mid_span": ("thigh", "mid_span"),
}
# Facets farther than this beyond the ram radius (axially) cannot reach the ram
# in a bending test, so they are left out of the contact search.
FACET_WINDOW_MARGIN_M = 0.015


@dataclass(frozen=True)
class Rig:
    """One bending configuration, resolved to plain arrays in SI rig coordinates.

    Body arrays are ordered proximal to distal. ``*_local`` vectors are
    measured from the body's parent point (see :data:`PARENT`) in the initial,
    undeformed, levelled geometry, which defines body angle 0.
    """

    configuration: str
    segment: str
    location: str
    ram_position: float
    body_names: tuple[str, ...]
    body_mass: np.ndarray  # (4,) kg, potting cups included in the end bodies
    body_inertia: np.ndarray  # (4,) kg m^2 about the composite CG, axis X
    body_cg: np.ndarray  # (4, 2) initial CG (u, w)
    joint: np.ndarray  # (3, 2) initial joint centres
    facet_body: np.ndarray  # (F,) body index
    facet_point: np.ndarray  # (F, 2) initial facet centre
    facet_area: float  # m^2 per facet
    roller_body: np.ndarray  # (2,) body index (proximal, distal)
    roller_centre: np.ndarray  # (2, 2) initial roller axle
    roller_radius: float
    plate_w: np.ndarray  # (2,) plate surface position
    ram_u: float
    ram_radius: float
    ram_speed: float
    plate_stiffness: float
    plate_damping: float
    friction: float
    friction_velocity: float
    gravity: float
    level_angle_rad: float

    @property
    def support_u(self) -> np.ndarray:
        return self.roller_centre[:, 0]

    @property
    def span(self) -> float:
        return float(self.roller_centre[1, 0] - self.roller_centre[0, 0])

    @property
    def total_mass(self) -> float:
        return float(self.body_mass.sum())

    def parent_point(self) -> np.ndarray:
        """(4, 2) initial parent point of each body (joint the body hangs from)."""
        return self.joint[PARENT_JOINT]

    def with_options(self, **changes: Any) -> Rig:
        """A copy with some fields replaced (e.g. ``ram_speed``, ``friction``)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (SI units, rig coordinates)."""
        return {
            "configuration": self.configuration,
            "segment": self.segment,
            "location": self.location,
            "frame": "rig: u along the specimen (model +Z), w in the ram direction (model -Y); "
            f"model turned {np.degrees(self.level_angle_rad):.3f} deg about X to level the rollers",
            "ram": {
                "u_m": self.ram_u,
                "position_fraction_of_span": self.ram_position,
                "radius_m": self.ram_radius,
                "speed_m_s": self.ram_speed,
                "shape": "rigid cylinder, axis along X, displacement controlled along +w",
            },
            "supports": [
                {
                    "name": name,
                    "body": self.body_names[self.roller_body[i]],
                    "roller_centre_m": self.roller_centre[i].tolist(),
                    "roller_radius_m": self.roller_radius,
                    "plate_w_m": float(self.plate_w[i]),
                    "contact": "unilateral penalty spring-damper, regularised Coulomb friction",
                    "plate_stiffness_N_m": self.plate_stiffness,
                    "plate_damping_Ns_m": self.plate_damping,
                    "friction_coefficient": self.friction,
                    "friction_velocity_m_s": self.friction_velocity,
                }
                for i, name in enumerate(("proximal", "distal"))
            ],
            "span_m": self.span,
            "bodies": [
                {
                    "name": n,
                    "mass_kg": float(self.body_mass[i]),
                    "inertia_x_kgm2": float(self.body_inertia[i]),
                    "cg_m": self.body_cg[i].tolist(),
                }
                for i, n in enumerate(self.body_names)
            ],
            "joints_m": self.joint.tolist(),
            "facets": {
                "n": int(len(self.facet_body)),
                "area_m2": self.facet_area,
                "body": [self.body_names[b] for b in self.facet_body],
                "centre_m": self.facet_point.tolist(),
                "normal": "facing the ram (-w)",
            },
            "gravity_m_s2": self.gravity,
        }


# Body i hangs from joint PARENT_JOINT[i]; bodies 0 and 1 share the first joint.
PARENT_JOINT = np.array([0, 0, 1, 2])


def _rotate(points: np.ndarray, angle: float, origin: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    return (points - origin) @ rot.T + origin


def build_rig(model: SegmentModel, location: str, **overrides: Any) -> Rig:
    """Lay ``model`` out for a bending test with the ram at ``location``.

    ``overrides`` replace ``[rig]`` values of the config (same keys and units).
    """
    if location not in LOCATIONS:
        raise ValueError(f"unknown location {location!r}; expected one of {', '.join(LOCATIONS)}")
    rig_cfg = dict(model.rig)
    unknown = sorted(set(overrides) - set(rig_cfg))
    if unknown:
        raise ValueError(f"unknown rig option(s) {', '.join(unknown)}; expected {sorted(rig_cfg)}")
    rig_cfg.update(overrides)

    def plane(p: np.ndarray) -> np.ndarray:  # model (X, Y, Z) -> rig (u, w) = (Z, -Y)
        p = np.atleast_2d(p)
        return np.column_stack([p[:, 2], -p[:, 1]])

    line = plane(model.bone_line_m())  # proximal centre, 3 joints, distal centre
    cg = plane(np.vstack([s.cg_m for s in model.sections]))

    inset = np.asarray(rig_cfg["roller_inset_mm"], dtype=float) * MM
    drop = float(rig_cfg["roller_drop_mm"]) * MM
    rollers = []
    for end, (a, b) in enumerate(((line[0], line[1]), (line[4], line[3]))):
        axis = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-axis[1], axis[0]])
        if normal[1] < 0:  # the plates are on the +w side, away from the ram
            normal = -normal
        rollers.append(a + inset[end] * axis + drop * normal)
    rollers = np.array(rollers)
    if not (line[0, 0] < rollers[0, 0] < line[1, 0] and line[3, 0] < rollers[1, 0] < line[4, 0]):
        raise ValueError("roller_inset_mm places a roller outside its end section")

    level = float(np.arctan2(rollers[1, 1] - rollers[0, 1], rollers[1, 0] - rollers[0, 0]))
    origin = rollers[0].copy()
    line = _rotate(line, -level, origin)
    cg = _rotate(cg, -level, origin)
    rollers = _rotate(rollers, -level, origin)

    # Potting cups (with their rollers) are rigidly fixed to the end sections.
    mass = np.array([s.mass_kg for s in model.sections])
    inertia = np.array([s.inertia_kgm2[0] for s in model.sections])
    cup_m, cup_i = float(rig_cfg["cup_mass_kg"]), float(rig_cfg["cup_inertia_kgm2"])
    for end, body in enumerate((0, 3)):
        total = mass[body] + cup_m
        new_cg = (mass[body] * cg[body] + cup_m * rollers[end]) / total
        inertia[body] += (
            mass[body] * np.sum((cg[body] - new_cg) ** 2)
            + cup_i
            + cup_m * np.sum((rollers[end] - new_cg) ** 2)
        )
        mass[body] = total
        cg[body] = new_cg

    span = rollers[1, 0] - rollers[0, 0]
    fraction = LOCATIONS[location]
    ram_u = float(rollers[0, 0] + fraction * span)
    ram_radius = float(rig_cfg["ram_radius_mm"]) * MM

    # Skin facets: a strip per section parallel to its bone line, on the ram side.
    pts, owners = [], []
    half_window = ram_radius + FACET_WINDOW_MARGIN_M
    for i in range(4):
        a, b = line[i], line[i + 1]
        axis = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-axis[1], axis[0]])
        if normal[1] > 0:
            normal = -normal  # toward the ram (-w)
        length = np.linalg.norm(b - a)
        n = max(int(round(length / model.facet_length_m)), 1)
        s = (np.arange(n) + 0.5) * (length / n)
        centres = a + s[:, None] * axis + model.skin_lateral_offset_m[i] * normal
        keep = np.abs(centres[:, 0] - ram_u) <= half_window
        pts.append(centres[keep])
        owners.append(np.full(int(keep.sum()), i))
    facet_point = np.vstack(pts)
    facet_body = np.concatenate(owners).astype(np.int64)
    if facet_point.shape[0] == 0:
        raise ValueError("no skin facets lie under the ram")

    roller_radius = float(rig_cfg["roller_radius_mm"]) * MM
    name = f"{model.segment}_{location}"
    return Rig(
        configuration=name,
        segment=model.segment,
        location=location,
        ram_position=fraction,
        body_names=tuple(s.name for s in model.sections),
        body_mass=mass,
        body_inertia=inertia,
        body_cg=cg,
        joint=line[1:4].copy(),
        facet_body=facet_body,
        facet_point=facet_point,
        facet_area=model.facet_length_m * model.facet_width_m,
        roller_body=np.array([0, 3]),
        roller_centre=rollers,
        roller_radius=roller_radius,
        plate_w=rollers[:, 1] + roller_radius,
        ram_u=ram_u,
        ram_radius=ram_radius,
        ram_speed=float(rig_cfg["ram_speed_m_s"]),
        plate_stiffness=float(rig_cfg["plate_stiffness_N_m"]),
        plate_damping=float(rig_cfg["plate_damping_Ns_m"]),
        friction=float(rig_cfg["friction_coefficient"]),
        friction_velocity=float(rig_cfg["friction_velocity_m_s"]),
        gravity=float(rig_cfg["gravity_m_s2"]),
        level_angle_rad=level,
    )
