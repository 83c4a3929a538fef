"""Test rigs: read a rig file, and lay a segment model out on it as plain arrays.

A rig file describes one bending set-up (docs/rigs-and-studies.md, "Rig files"; its
physics in docs/model.md): the supports (rollers on plates, or pivots with or without a
free axial bearing), the loading (a three-point ram or a four-point two-nosed impactor),
an optional pad, the prescribed motion and what is measured. :func:`build_rig` resolves a
model on a rig into a :class:`Rig`: SI arrays in rig coordinates, ``u`` along
the specimen (model +Z, proximal to distal) and ``w`` in the loading direction
(gravity along +w). The specimen is turned in the plane so that its two support
axles are level, as when it rests on the supports.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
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
    numbers,
    units_hint,
)
from pedopt.model.segment import BENDING_PLANES, SegmentModel, check_scaled_from
from pedopt.vocab import LOCATIONS

FACET_WINDOW_MARGIN_M = 0.015
"""Facets farther than this beyond a nose's radius (axially) cannot reach it in a bending
test, so they are left out of the contact search."""
SUPPORT_KINDS = ("rollers", "pivots")
ROLLER_MODES = ("rolling", "sliding")
BEARINGS = ("none", "proximal", "distal", "both")
LOADINGS = ("three_point", "four_point")
QUANTITIES = ("moment", "force")
FORCE_CHANNELS = ("impactor", "supports")
MOMENT_SUPPORTS = ("mean", "proximal", "distal")

# Plausible ranges of a bench rig's lengths (mm) and loads: a value outside is far more
# likely in the wrong unit (metres, mm/s) than a real rig. Each is wide: long-bone bending
# rigs span 100-500 mm (docs/literature-facts.md); rams and rollers are 5-100 mm in radius.
INSET_MM = (1.0, 300.0)  # support axle from the specimen's end (0 allowed)
SPAN_MM = (50.0, 1500.0)
DROP_MM = (0.5, 200.0)  # axle below (+) or above (-) the bone line (0 allowed)
ROLLER_RADIUS_MM = (1.0, 100.0)
NOSE_RADIUS_MM = (1.0, 300.0)
NOSE_SPACING_MM = (5.0, 1000.0)
PAD_THICKNESS_MM = (0.5, 100.0)
PAD_AREA_MM2 = (1.0, 1.0e6)
STOP_GAP_MM = (0.01, 50.0)  # free axial travel before the stop (0 allowed)
TRAVEL_MM = (0.5, 500.0)  # the impactor's total travel in a motion table
SPEED_M_S = (1.0e-4, 30.0)  # quasi-static to the fastest drop-tower tests
MAX_CUP_MASS_KG = 20.0
MAX_CUP_INERTIA_KGM2 = 1.0
MAX_GRAVITY_M_S2 = 20.0


@dataclass(frozen=True)
class RigSpec:
    """A parsed rig file (SI units); :func:`build_rig` applies it to a model."""

    name: str
    source_path: Path | None
    support_kind: str
    inset_m: tuple[float, float] | None
    span_m: float | None
    drop_m: float
    cup_mass_kg: float
    cup_inertia_kgm2: float
    roller_radius_m: float
    roller_mode: str
    friction: float
    rolling_resistance: float
    friction_velocity: float
    normal_stiffness: float
    normal_damping: float
    bearing: str
    pivot_stiffness: float
    pivot_damping: float
    axial_stop: dict[str, Any] | None
    loading: str
    position: float | str
    nose_spacing_m: float
    nose_radius_m: float
    pad: dict[str, Any] | None
    contact_friction: float
    grip_stiffness: float
    grip_damping: float
    speed_m_s: float | None
    motion_table: tuple[tuple[float, ...], tuple[float, ...]] | None
    ramp_s: float
    quantity: str
    force_channel: str
    moment_support: str
    gravity: float
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    def with_position(self, position: float | str | None) -> RigSpec:
        """The same rig with the loading at another position (a study may set it)."""
        return self if position is None else replace(self, position=position)


@dataclass(frozen=True)
class Rig:
    """One bending configuration, resolved to plain arrays in SI rig coordinates.

    Body arrays are ordered proximal to distal. ``*_local`` vectors are measured
    from the body's parent point in the initial, undeformed, levelled geometry,
    which defines body angle 0 (see :mod:`pedopt.sim.chain`).
    """

    configuration: str
    segment: str
    location: str
    ram_position: float
    spec: RigSpec
    body_names: tuple[str, ...]
    restraint_names: tuple[str, ...]
    body_mass: np.ndarray  # (B,) kg, cups included in the end bodies
    body_inertia: np.ndarray  # (B,) kg m^2 about the composite CG, in-plane axis
    body_cg: np.ndarray  # (B, 2) initial CG (u, w)
    joint: np.ndarray  # (B - 1, 2) initial joint centres
    facet_body: np.ndarray  # (F,) body index, sorted
    facet_point: np.ndarray  # (F, 2) initial facet centre
    facet_area: np.ndarray  # (F,) m^2
    nose_u: np.ndarray  # (K,) impactor nose axes
    nose_radius: float  # contact radius (nose plus pad thickness)
    pad_xs: np.ndarray  # (P,) pad penetration table, m (empty without pad)
    pad_ys: np.ndarray  # (P,) pad stress table, Pa
    support_body: np.ndarray  # (2,) body index (proximal, distal)
    support_point: np.ndarray  # (2, 2) initial axle (roller centre or pivot pin)
    roller_radius: float  # 0 for pivots
    bilateral: bool  # pivots hold both ways; rollers only push
    plate_w: np.ndarray  # (2,) plate surface (rollers) or pin position (pivots) in w
    normal_stiffness: float
    normal_damping: float
    friction: np.ndarray  # (2,) coefficient along u (rolling resistance, sliding or bearing)
    friction_at_contact: np.ndarray  # (2,) bool: sliding roller loaded at its contact point
    friction_velocity: float
    axial_stiffness: np.ndarray  # (2,) N/m: pinned pivot or axial stop (0: free)
    axial_damping: np.ndarray  # (2,) Ns/m
    axial_gap: np.ndarray  # (2,) m of free travel before the axial spring acts
    contact_friction: float
    grip_body: np.ndarray  # (K,) body holding each nose's grip anchor
    grip_point: np.ndarray  # (K, 2) initial anchor: the bone-line point under each nose
    grip_stiffness: float  # N/m, 0: no grip
    grip_damping: float  # Ns/m
    gravity: float
    level_angle_rad: float  # the axle line's slope before levelling; the turn is its negative

    @property
    def n_bodies(self) -> int:
        return len(self.body_names)

    @property
    def ram_u(self) -> float:
        """Centre of the loading (the ram axis; the midpoint of four-point noses)."""
        return float(self.nose_u.mean())

    @property
    def ram_radius(self) -> float:
        return self.nose_radius

    @property
    def support_u(self) -> np.ndarray:
        return self.support_point[:, 0]

    @property
    def span(self) -> float:
        return float(self.support_point[1, 0] - self.support_point[0, 0])

    @property
    def total_mass(self) -> float:
        return float(self.body_mass.sum())

    @property
    def has_pad(self) -> bool:
        return self.pad_xs.size > 0

    def parent_point(self) -> np.ndarray:
        """(B, 2) initial parent point of each body (the joint it hangs from)."""
        return self.joint[parent_joint(self.n_bodies)]

    def with_options(self, **changes: Any) -> Rig:
        """A copy with some fields replaced (e.g. ``friction``)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (SI units, rig coordinates)."""
        s = self.spec
        return {
            "configuration": self.configuration,
            "segment": self.segment,
            "rig": s.name,
            "rig_file": str(s.source_path) if s.source_path else None,
            "frame": "rig: u along the specimen (model +Z), w in the loading direction; "
            f"model turned {-np.degrees(self.level_angle_rad):.3f} deg in the plane (about the "
            "proximal axle, positive from u toward w) to level the supports, whose axle line "
            f"sloped {np.degrees(self.level_angle_rad):.3f} deg",
            "loading": {
                "kind": s.loading,
                "nose_u_m": self.nose_u.tolist(),
                "position_fraction_of_span": self.ram_position,
                "nose_radius_m": s.nose_radius_m,
                "contact_radius_m": self.nose_radius,
                "shape": "rigid cylinder(s), axis out of the plane, displacement controlled "
                "along +w",
                "pad": s.pad,
                "contact_friction_coefficient": self.contact_friction,
                "grip": {
                    "stiffness_N_m": self.grip_stiffness,
                    "damping_Ns_m": self.grip_damping,
                    "anchor_m": self.grip_point.tolist(),
                    "law": "axial spring-damper holding the bone-line point under each nose at its "
                    "place while that nose is in contact (the skin does not slide on the ram)",
                },
            },
            "motion": {
                "speed_m_s": s.speed_m_s,
                "table_s_m": s.motion_table,
                "ramp_s": s.ramp_s,
            },
            "measurement": {
                "quantity": s.quantity,
                "force": s.force_channel,
                "moment_support": s.moment_support,
                "moment": "support reaction x dynamic arm to the nearest nose",
            },
            "supports": [
                {
                    "name": name,
                    "kind": s.support_kind,
                    "body": self.body_names[self.support_body[i]],
                    "axle_m": self.support_point[i].tolist(),
                    "roller_radius_m": self.roller_radius,
                    "roller_mode": s.roller_mode if s.support_kind == "rollers" else None,
                    "normal": "bilateral spring-damper (pin)"
                    if self.bilateral
                    else "unilateral penalty spring-damper on the plate",
                    "normal_stiffness_N_m": self.normal_stiffness,
                    "normal_damping_Ns_m": self.normal_damping,
                    "axial_friction_coefficient": float(self.friction[i]),
                    "friction_at": "contact point" if self.friction_at_contact[i] else "axle",
                    "friction_velocity_m_s": self.friction_velocity,
                    "axial_stiffness_N_m": float(self.axial_stiffness[i]),
                    "axial_damping_Ns_m": float(self.axial_damping[i]),
                    "axial_gap_m": float(self.axial_gap[i]),
                }
                for i, name in enumerate(("proximal", "distal"))
            ],
            "span_m": self.span,
            "bodies": [
                {
                    "name": n,
                    "mass_kg": float(self.body_mass[i]),
                    "inertia_kgm2": float(self.body_inertia[i]),
                    "cg_m": self.body_cg[i].tolist(),
                }
                for i, n in enumerate(self.body_names)
            ],
            "joints_m": self.joint.tolist(),
            "facets": {
                "n": int(len(self.facet_body)),
                "area_m2": self.facet_area.tolist(),
                "body": [self.body_names[b] for b in self.facet_body],
                "centre_m": self.facet_point.tolist(),
                "surface": "continuous polyline through the model's surface offsets",
            },
            "gravity_m_s2": self.gravity,
        }


def parent_joint(n_bodies: int) -> np.ndarray:
    """Body b hangs from joint max(b - 1, 0): the first two bodies share joint 0."""
    return np.maximum(np.arange(n_bodies) - 1, 0)


# --------------------------------------------------------------------------- rig files

_SUPPORT_FIELDS = ["kind", "drop_mm", "cup_mass_kg", "cup_inertia_kgm2"]
_SUPPORT_OPTIONAL = [
    "inset_mm",
    "span_mm",
    "roller_radius_mm",
    "roller",
    "friction_coefficient",
    "rolling_resistance",
    "friction_velocity_m_s",
    "stiffness_N_m",
    "damping_Ns_m",
    "axial_bearing",
    "pivot_stiffness_N_m",
    "pivot_damping_Ns_m",
    "source",
]
_TOP = ["supports", "loading", "motion"]
_TOP_OPTIONAL = [
    "name",
    "description",
    "pad",
    "contact",
    "measurement",
    "axial_stop",
    "gravity_m_s2",
    "sources",
    "scaled_from",
]


def rig_path(name_or_path: str | Path) -> Path:
    """``configs/rigs/<name>.toml`` for a bare name, else the path itself."""
    text = str(name_or_path)
    if "/" not in text and not text.endswith(".toml"):
        return config_dir() / "rigs" / f"{text}.toml"
    return Path(name_or_path)


def _position(value: Any, path: Path) -> float | str:
    if isinstance(value, str):
        if value not in LOCATIONS and value != "corridor":
            raise ModelFileError(
                path,
                "loading.position",
                f"{value!r}; expected a fraction of the span in (0, 1), one of "
                f"{', '.join(LOCATIONS)}, or 'corridor'",
            )
        return value
    v = number(value, path, "loading.position")
    if not 0 < v < 1:
        raise ModelFileError(path, "loading.position", f"{v:g}; expected a fraction in (0, 1)")
    return v


def _pad(table: Any, path: Path) -> dict[str, Any] | None:
    if table is None:
        return None
    check_fields(
        table,
        path,
        "pad",
        ["thickness_mm", "penetration_mm"],
        ["stress_Pa", "force_N", "area_mm2", "source"],
    )
    pen = numbers(table["penetration_mm"], path, "pad.penetration_mm") * MM
    if "stress_Pa" in table:
        stress = numbers(table["stress_Pa"], path, "pad.stress_Pa")
    elif "force_N" in table and "area_mm2" in table:
        area = number(table["area_mm2"], path, "pad.area_mm2", positive=True)
        if not PAD_AREA_MM2[0] <= area <= PAD_AREA_MM2[1]:
            raise ModelFileError(
                path,
                "pad.area_mm2",
                f"{area:g} mm^2 is implausible; expected {PAD_AREA_MM2[0]:g} to "
                f"{PAD_AREA_MM2[1]:g} mm^2",
            )
        area *= MM * MM
        stress = numbers(table["force_N"], path, "pad.force_N") / area
    else:
        raise ModelFileError(
            path, "pad", "give stress_Pa, or force_N with the nominal area_mm2 it acts on"
        )
    if pen.ndim != 1 or pen.shape != stress.shape or pen.size < 1:
        raise ModelFileError(path, "pad", "penetration and stress/force need the same length")
    if np.any(np.diff(pen) <= 0) or pen[0] <= 0 or np.any(np.diff(stress) < 0) or stress[0] < 0:
        raise ModelFileError(
            path, "pad", "expected increasing penetrations > 0 with non-decreasing loads >= 0"
        )
    thickness = length_mm(table["thickness_mm"], path, "pad.thickness_mm", *PAD_THICKNESS_MM)
    if pen[-1] > thickness:
        raise ModelFileError(
            path, "pad.penetration_mm", "the table runs deeper than the pad is thick"
        )
    return {
        "thickness_m": thickness,
        "penetration_m": pen.tolist(),
        "stress_Pa": stress.tolist(),
        "source": str(table.get("source", "")),
    }


MOTION_COLUMNS = ("time_ms", "displacement_mm")
"""The header of a motion table file (``corridors build`` writes ``motion_table.csv`` so)."""


def _motion(table: Any, path: Path) -> tuple[float | None, tuple | None]:
    """A constant speed, or a (times s, displacements m) table, from ``[motion]``.

    ``table_ms_mm`` is either inline rows ``[[time_ms, displacement_mm], ...]`` or the path
    (relative to the rig file) of a CSV with exactly the columns ``time_ms,displacement_mm``;
    both are checked by the same rules (:func:`_motion_table`).
    """
    motion = check_fields(
        table, path, "motion", [], ["speed_m_s", "table_ms_mm", "ramp_ms", "source"]
    )
    if ("speed_m_s" in motion) == ("table_ms_mm" in motion):
        raise ModelFileError(path, "motion", "give exactly one of speed_m_s or table_ms_mm")
    if "speed_m_s" in motion:
        speed = number(motion["speed_m_s"], path, "motion.speed_m_s", positive=True)
        if not SPEED_M_S[0] <= speed <= SPEED_M_S[1]:
            hint = " (it looks like mm/s: the speed is in m/s)" if speed > 100 else ""
            raise ModelFileError(
                path,
                "motion.speed_m_s",
                f"{speed:g} m/s is implausible; expected {SPEED_M_S[0]:g} to "
                f"{SPEED_M_S[1]:g} m/s{hint}",
            )
        return speed, None
    value = motion["table_ms_mm"]
    if isinstance(value, str):
        arr, source = _read_motion_file(value, path)
        where, context = "", f" (the motion table of {path})"
    else:
        arr = numbers(value, path, "motion.table_ms_mm")
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ModelFileError(
                path, "motion.table_ms_mm", "expected [[time_ms, displacement_mm], ...] rows"
            )
        source, where, context = path, "motion.table_ms_mm", ""
    return None, _motion_table(arr, source, where, context)


def _read_motion_file(value: str, rig: Path) -> tuple[np.ndarray, Path]:
    """The rows of a ``time_ms,displacement_mm`` CSV named by the rig file."""
    import csv

    if not value.strip():
        raise ModelFileError(rig, "motion.table_ms_mm", "'' is not a file path")
    csv_path = Path(value) if Path(value).is_absolute() else rig.parent / value
    where = f"the motion table of {rig}"
    # the rows are numbered from the first under the header, as in the checks that follow
    if not csv_path.is_file():
        raise ModelFileError(
            rig, "motion.table_ms_mm", f"{csv_path} does not exist (a path relative to the rig)"
        )
    try:
        with open(csv_path, newline="", encoding="utf-8-sig") as handle:
            rows = [r for r in csv.reader(handle) if any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ModelFileError(csv_path, "", f"cannot read it ({exc}); {where}") from None
    header = tuple(c.strip() for c in rows[0]) if rows else ()
    if header != MOTION_COLUMNS:
        raise ModelFileError(
            csv_path,
            "header",
            f"{','.join(header) or 'empty file'}; expected exactly the columns "
            f"{','.join(MOTION_COLUMNS)} ({where})",
        )
    values = np.empty((len(rows) - 1, 2))
    for k, row in enumerate(rows[1:], start=1):
        if len(row) != 2:
            raise ModelFileError(
                csv_path,
                f"row {k}",
                f"{len(row)} values; expected 2, {','.join(MOTION_COLUMNS)} ({where})",
            )
        for j, cell in enumerate(row):
            try:
                values[k - 1, j] = float(cell)
            except ValueError:
                values[k - 1, j] = np.nan
            if not np.isfinite(values[k - 1, j]):
                raise ModelFileError(
                    csv_path,
                    f"row {k}",
                    f"{MOTION_COLUMNS[j]} {cell.strip()!r} is not a number ({where})",
                )
    return values, csv_path


def _motion_table(
    arr: np.ndarray, source: Path, where: str, context: str = ""
) -> tuple[tuple, tuple]:
    """Check a (time ms, displacement mm) table, rows numbered from 1; return it in s, m.

    The impactor starts at (0 ms, 0 mm) at first contact, its time increases and it never
    moves back; its total travel and its speed between rows must be plausible for a bench
    test (a value in metres or seconds is named as such).
    """

    def fail(row: int | None, rule: str) -> ModelFileError:
        at = f"row {row}" if row is not None else ""
        return ModelFileError(source, ": ".join(w for w in (where, at) if w), rule + context)

    if arr.shape[0] < 2:
        raise fail(None, "expected at least two rows, from (0 ms, 0 mm) on")
    if arr[0, 0] != 0 or arr[0, 1] != 0:
        raise fail(1, f"({arr[0, 0]:g} ms, {arr[0, 1]:g} mm); expected (0 ms, 0 mm), first contact")
    for k in range(1, arr.shape[0]):
        if arr[k, 0] <= arr[k - 1, 0]:
            raise fail(
                k + 1, f"time {arr[k, 0]:g} ms is not after {arr[k - 1, 0]:g} ms (times increase)"
            )
        if arr[k, 1] < arr[k - 1, 1]:
            raise fail(
                k + 1,
                f"displacement {arr[k, 1]:g} mm is below {arr[k - 1, 1]:g} mm: the impactor "
                "must not move back (monotone travel)",
            )
    last = arr[-1, 1]
    if not TRAVEL_MM[0] <= last <= TRAVEL_MM[1]:
        raise fail(
            arr.shape[0],
            f"the last travel {last:g} mm is implausible; expected {TRAVEL_MM[0]:g} to "
            f"{TRAVEL_MM[1]:g} mm{units_hint(last, *TRAVEL_MM)}",
        )
    speed = np.diff(arr[:, 1]) / np.diff(arr[:, 0])  # mm/ms = m/s
    fastest = int(np.argmax(speed))
    if speed[fastest] > SPEED_M_S[1]:
        hint = (
            " (the times look like seconds: they are in ms)"
            if speed[fastest] / 1000.0 <= SPEED_M_S[1]
            else ""
        )
        raise fail(
            fastest + 2,
            f"{speed[fastest]:g} m/s since the row before is implausible; expected at most "
            f"{SPEED_M_S[1]:g} m/s{hint}",
        )
    mean = last / arr[-1, 0]
    if mean < SPEED_M_S[0]:
        raise fail(
            arr.shape[0],
            f"a mean speed of {mean:g} m/s is implausible; expected at least {SPEED_M_S[0]:g} "
            "m/s (times in ms, displacements in mm)",
        )
    return (tuple((arr[:, 0] * 1e-3).tolist()), tuple((arr[:, 1] * MM).tolist()))


def load_rig_spec(name_or_path: str | Path) -> RigSpec:
    """Read and check a rig file (``configs/rigs/<name>.toml`` or a path)."""
    path = rig_path(name_or_path)
    raw = load_toml(path)
    return rig_spec_from_dict(raw, path)


def rig_spec_from_dict(raw: dict[str, Any], path: Path) -> RigSpec:
    """Check a rig file's content; every rule broken names the file and the field."""
    check_fields(raw, path, "", _TOP, _TOP_OPTIONAL)
    if "scaled_from" in raw:
        check_scaled_from(raw["scaled_from"], path)
    sup = check_fields(raw["supports"], path, "supports", _SUPPORT_FIELDS, _SUPPORT_OPTIONAL)
    kind = choice(sup["kind"], SUPPORT_KINDS, path, "supports.kind")
    if ("inset_mm" in sup) == ("span_mm" in sup):
        raise ModelFileError(path, "supports", "give exactly one of inset_mm or span_mm")
    inset = None
    span = None
    if "inset_mm" in sup:
        v = lengths_mm(sup["inset_mm"], 2, path, "supports.inset_mm", *INSET_MM, zero_ok=True)
        inset = (float(v[0]), float(v[1]))
    else:
        span = length_mm(sup["span_mm"], path, "supports.span_mm", *SPAN_MM)

    def opt(
        table: dict[str, Any], key: str, default: float, where: str, most: float = np.inf
    ) -> float:
        name = f"{where}.{key}" if where else key
        v = number(table.get(key, default), path, name)
        if v < 0:
            raise ModelFileError(path, name, f"{v:g}; expected >= 0")
        if v > most:
            raise ModelFileError(path, name, f"{v:g} is implausible; expected at most {most:g}")
        return v

    if kind == "pivots" and "roller_radius_mm" in sup:
        raise ModelFileError(path, "supports.roller_radius_mm", "pivots have no rollers")
    roller_radius_m = (
        length_mm(
            sup.get("roller_radius_mm", 10.0), path, "supports.roller_radius_mm", *ROLLER_RADIUS_MM
        )
        if kind == "rollers"
        else 0.0
    )
    loading = check_fields(
        raw["loading"],
        path,
        "loading",
        ["kind", "position", "nose_radius_mm"],
        ["nose_spacing_mm", "source"],
    )
    load_kind = choice(loading["kind"], LOADINGS, path, "loading.kind")
    spacing = (
        length_mm(loading["nose_spacing_mm"], path, "loading.nose_spacing_mm", *NOSE_SPACING_MM)
        if "nose_spacing_mm" in loading
        else 0.0
    )
    if load_kind == "four_point" and "nose_spacing_mm" not in loading:
        raise ModelFileError(path, "loading.nose_spacing_mm", "a four-point impactor needs it")
    if load_kind == "three_point" and "nose_spacing_mm" in loading:
        raise ModelFileError(path, "loading.nose_spacing_mm", "only four-point loading has it")
    radius_m = length_mm(loading["nose_radius_mm"], path, "loading.nose_radius_mm", *NOSE_RADIUS_MM)
    if load_kind == "four_point" and spacing <= 2 * radius_m:
        raise ModelFileError(
            path,
            "loading.nose_spacing_mm",
            f"{spacing / MM:g} mm; the noses ({radius_m / MM:g} mm radius) would overlap",
        )
    speed, table = _motion(raw["motion"], path)
    motion = raw["motion"]
    meas = check_fields(
        raw.get("measurement", {}),
        path,
        "measurement",
        [],
        ["quantity", "force", "moment_support", "source"],
    )
    contact = check_fields(
        raw.get("contact", {}),
        path,
        "contact",
        [],
        ["friction_coefficient", "grip_stiffness_N_m", "grip_damping_Ns_m", "source"],
    )
    stop = raw.get("axial_stop")
    if stop is not None:
        check_fields(
            stop, path, "axial_stop", ["support", "stiffness_N_m"], ["damping_Ns_m", "gap_mm"]
        )
        stop = {
            "support": choice(stop["support"], ("proximal", "distal"), path, "axial_stop"),
            "stiffness_N_m": number(stop["stiffness_N_m"], path, "axial_stop", positive=True),
            "damping_Ns_m": opt(stop, "damping_Ns_m", 0.0, "axial_stop"),
            "gap_m": length_mm(
                stop.get("gap_mm", 0.0), path, "axial_stop.gap_mm", *STOP_GAP_MM, zero_ok=True
            ),
        }
    return RigSpec(
        name=str(raw.get("name", path.stem)),
        source_path=path,
        support_kind=kind,
        inset_m=inset,
        span_m=span,
        drop_m=length_mm(
            sup["drop_mm"], path, "supports.drop_mm", *DROP_MM, zero_ok=True, signed=True
        ),
        cup_mass_kg=opt(sup, "cup_mass_kg", 0.0, "supports", MAX_CUP_MASS_KG),
        cup_inertia_kgm2=opt(sup, "cup_inertia_kgm2", 0.0, "supports", MAX_CUP_INERTIA_KGM2),
        roller_radius_m=roller_radius_m,
        roller_mode=choice(sup.get("roller", "rolling"), ROLLER_MODES, path, "supports.roller"),
        friction=opt(sup, "friction_coefficient", 0.05, "supports"),
        rolling_resistance=opt(sup, "rolling_resistance", 0.002, "supports"),
        friction_velocity=opt(sup, "friction_velocity_m_s", 1e-3, "supports") or 1e-3,
        normal_stiffness=opt(sup, "stiffness_N_m", 2.0e7, "supports"),
        normal_damping=opt(sup, "damping_Ns_m", 2000.0, "supports"),
        bearing=choice(sup.get("axial_bearing", "distal"), BEARINGS, path, "supports"),
        pivot_stiffness=opt(sup, "pivot_stiffness_N_m", 2.0e7, "supports"),
        pivot_damping=opt(sup, "pivot_damping_Ns_m", 2000.0, "supports"),
        axial_stop=stop,
        loading=load_kind,
        position=_position(loading["position"], path),
        nose_spacing_m=spacing,
        nose_radius_m=radius_m,
        pad=_pad(raw.get("pad"), path),
        contact_friction=opt(contact, "friction_coefficient", 0.0, "contact"),
        grip_stiffness=opt(contact, "grip_stiffness_N_m", 0.0, "contact"),
        grip_damping=opt(contact, "grip_damping_Ns_m", 0.0, "contact"),
        speed_m_s=speed,
        motion_table=table,
        ramp_s=opt(motion, "ramp_ms", 0.0, "motion") * 1e-3,
        quantity=choice(meas.get("quantity", "moment"), QUANTITIES, path, "measurement"),
        force_channel=choice(
            meas.get("force", "impactor"), FORCE_CHANNELS, path, "measurement.force"
        ),
        moment_support=choice(
            meas.get("moment_support", "mean"), MOMENT_SUPPORTS, path, "measurement"
        ),
        gravity=opt(raw, "gravity_m_s2", 9.81, "", MAX_GRAVITY_M_S2),
        raw=raw,
    )


# --------------------------------------------------------------------------- geometry


def _rotate(points: np.ndarray, angle: float, origin: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    return (points - origin) @ rot.T + origin


def _unit_normals(line: np.ndarray) -> np.ndarray:
    """Per segment of a polyline, the unit normal pointing to -w (toward the impactor)."""
    d = np.diff(line, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n = np.column_stack([-d[:, 1], d[:, 0]])
    return np.where(n[:, 1:2] > 0, -n, n)


def skin_polyline(line: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The surface vertices: each bone-line vertex moved by its offset along the mean normal.

    Interior vertices use the bisector of the adjacent segments' normals, so the strips
    of neighbouring sections meet (no steps, no gaps) at every joint.
    """
    seg = _unit_normals(line)
    normals = np.vstack([seg[:1], seg[:-1] + seg[1:], seg[-1:]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    # keep the offset perpendicular to each strip: scale by 1/cos of the half kink angle
    cos_half = np.ones(len(line))
    cos_half[1:-1] = np.sum(normals[1:-1] * seg[:-1], axis=1)
    return line + (offset / cos_half)[:, None] * normals


def _support_points(line: np.ndarray, spec: RigSpec, path: str) -> np.ndarray:
    if spec.inset_m is not None:
        inset = np.asarray(spec.inset_m)
    else:
        chord = float(np.linalg.norm(line[-1] - line[0]))
        half = 0.5 * (chord - spec.span_m)
        inset = np.array([half, half])
    points = []
    for end, (a, b) in enumerate(((line[0], line[1]), (line[-1], line[-2]))):
        axis = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-axis[1], axis[0]])
        if normal[1] < 0:  # supports are on the +w side, away from the impactor
            normal = -normal
        length = float(np.linalg.norm(b - a))
        if not 0 <= inset[end] < length:
            which = ("proximal", "distal")[end]
            raise ModelFileError(
                path,
                "supports",
                f"the {which} support lies outside the specimen's end section "
                f"({inset[end] / MM:.1f} mm in, the section is {length / MM:.1f} mm long)",
            )
        points.append(a + inset[end] * axis + spec.drop_m * normal)
    return np.array(points)


def _nose_positions(spec: RigSpec, support_u: np.ndarray, location: str, path: str) -> np.ndarray:
    position = spec.position
    if isinstance(position, str):
        if position == "corridor":
            position = location
        if position not in LOCATIONS:
            raise ModelFileError(
                path,
                "loading.position",
                f"{position!r} is not a ram location; expected one of "
                f"{', '.join(LOCATIONS)} or a fraction",
            )
        position = LOCATIONS[position]
    span = support_u[1] - support_u[0]
    centre = support_u[0] + float(position) * span
    half = 0.5 * spec.nose_spacing_m if spec.loading == "four_point" else 0.0
    noses = np.array([centre - half, centre + half]) if half else np.array([centre])
    r = spec.nose_radius_m
    if noses[0] - r <= support_u[0] or noses[-1] + r >= support_u[1]:
        raise ModelFileError(
            path,
            "loading",
            f"the impactor ({2 * r / MM:g} mm nose{'s' if half else ''} at "
            f"{', '.join(f'{(u - support_u[0]) / MM:.1f}' for u in noses)} mm from the "
            f"proximal support) is wider than the span ({span / MM:.1f} mm) allows",
        )
    return noses


def build_rig(
    model: SegmentModel,
    spec: RigSpec,
    *,
    configuration: str | None = None,
    location: str = "",
) -> Rig:
    """Lay ``model`` out on the rig ``spec`` (loading at ``location`` if the rig says so)."""
    path = str(spec.source_path or spec.name)
    plane = BENDING_PLANES[model.bending_plane]
    if spec.pad is not None and model.skin is not None:
        raise ModelFileError(
            path,
            "pad",
            f"the model {model.source_path} has skin; a pad in series with skin is "
            "not modelled (remove one)",
        )
    if spec.pad is None and model.skin is None:
        raise ModelFileError(
            path, "pad", f"the model {model.source_path} has no skin, so the impactor needs a pad"
        )

    def to_plane(p: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(p)
        return np.column_stack([p[:, 2], plane["w_sign"] * p[:, plane["w_axis"]]])

    line = to_plane(model.bone_line_m())  # proximal centre, joints, distal centre
    cg = to_plane(np.vstack([s.cg_m for s in model.sections]))
    surface = skin_polyline(line, model.surface.offset_m)
    supports = _support_points(line, spec, path)

    level = float(np.arctan2(supports[1, 1] - supports[0, 1], supports[1, 0] - supports[0, 0]))
    origin = supports[0].copy()
    line = _rotate(line, -level, origin)
    cg = _rotate(cg, -level, origin)
    supports = _rotate(supports, -level, origin)
    surface = _rotate(surface, -level, origin)

    n = model.n_bodies
    mass = np.array([s.mass_kg for s in model.sections])
    inertia = np.array([s.inertia_kgm2[plane["inertia"]] for s in model.sections])
    cup_m, cup_i = spec.cup_mass_kg, spec.cup_inertia_kgm2
    support_body = np.array([0, n - 1])
    for end, body in enumerate(support_body):
        total = mass[body] + cup_m
        new_cg = (mass[body] * cg[body] + cup_m * supports[end]) / total
        inertia[body] += (
            mass[body] * np.sum((cg[body] - new_cg) ** 2)
            + cup_i
            + cup_m * np.sum((supports[end] - new_cg) ** 2)
        )
        mass[body] = total
        cg[body] = new_cg

    noses = _nose_positions(spec, supports[:, 0], location, path)
    pad = spec.pad
    radius = spec.nose_radius_m + (pad["thickness_m"] if pad else 0.0)
    span = supports[1, 0] - supports[0, 0]

    pts, owners, areas = [], [], []
    for i in range(n):
        a, b = surface[i], surface[i + 1]
        length = float(np.linalg.norm(b - a))
        k = max(int(round(length / model.surface.facet_length_m)), 1)
        s = (np.arange(k) + 0.5) / k
        centres = a + s[:, None] * (b - a)
        near = np.min(np.abs(centres[:, :1] - noses[None, :]), axis=1)
        keep = near <= radius + FACET_WINDOW_MARGIN_M
        pts.append(centres[keep])
        owners.append(np.full(int(keep.sum()), i))
        areas.append(np.full(int(keep.sum()), length / k * model.surface.facet_width_m))
    facet_point = np.vstack(pts)
    if facet_point.shape[0] == 0:
        raise ModelFileError(path, "loading", "no surface facets lie under the impactor")
    facet_body = np.concatenate(owners).astype(np.int64)
    # each nose grips the bone straight under it: the flesh column between bone and ram
    # carries the axial load, so the bone point under the ram keeps its place
    grip_body = np.clip(np.searchsorted(line[:, 0], noses) - 1, 0, n - 1)
    frac = (noses - line[grip_body, 0]) / (line[grip_body + 1, 0] - line[grip_body, 0])
    grip_point = line[grip_body] + frac[:, None] * (line[grip_body + 1] - line[grip_body])

    rollers = spec.support_kind == "rollers"
    friction = np.zeros(2)
    at_contact = np.zeros(2, dtype=bool)
    k_ax = np.zeros(2)
    c_ax = np.zeros(2)
    gap = np.zeros(2)
    if rollers:
        sliding = spec.roller_mode == "sliding"
        friction[:] = spec.friction if sliding else spec.rolling_resistance
        at_contact[:] = sliding
    else:
        for i, end in enumerate(("proximal", "distal")):
            if spec.bearing not in (end, "both"):
                k_ax[i], c_ax[i] = spec.pivot_stiffness, spec.pivot_damping
            else:
                friction[i] = spec.friction
    if spec.axial_stop is not None:
        i = 0 if spec.axial_stop["support"] == "proximal" else 1
        k_ax[i] = spec.axial_stop["stiffness_N_m"]
        c_ax[i] = spec.axial_stop["damping_Ns_m"]
        gap[i] = spec.axial_stop["gap_m"]
    roller_radius = spec.roller_radius_m if rollers else 0.0
    fraction = float((noses.mean() - supports[0, 0]) / span)
    return Rig(
        configuration=configuration or f"{model.segment}_{location or spec.name}",
        segment=model.segment,
        location=location,
        ram_position=fraction,
        spec=spec,
        body_names=tuple(s.name for s in model.sections),
        restraint_names=model.restraint_names,
        body_mass=mass,
        body_inertia=inertia,
        body_cg=cg,
        joint=line[1:-1].copy(),
        facet_body=facet_body,
        facet_point=facet_point,
        facet_area=np.concatenate(areas),
        nose_u=noses,
        nose_radius=float(radius),
        pad_xs=np.asarray(pad["penetration_m"] if pad else [], dtype=float),
        pad_ys=np.asarray(pad["stress_Pa"] if pad else [], dtype=float),
        support_body=support_body,
        support_point=supports,
        roller_radius=float(roller_radius),
        bilateral=not rollers,
        plate_w=supports[:, 1] + roller_radius,
        normal_stiffness=spec.normal_stiffness,
        normal_damping=spec.normal_damping,
        friction=friction,
        friction_at_contact=at_contact,
        friction_velocity=spec.friction_velocity,
        axial_stiffness=k_ax,
        axial_damping=c_ax,
        axial_gap=gap,
        contact_friction=spec.contact_friction,
        grip_body=grip_body.astype(np.int64),
        grip_point=grip_point,
        grip_stiffness=spec.grip_stiffness,
        grip_damping=spec.grip_damping,
        gravity=spec.gravity,
        level_angle_rad=level,
    )
