"""Read the impact model's two files: the pedestrian (``configs/impact``) and a vehicle.

Every value goes through :mod:`pedopt.fields`, so each rule a file breaks is one line
``<file>: <field>: <rule>``. Lengths are in mm in the files (checked for plausibility,
with a hint when they look like metres) and in metres in the result; angles in deg in
the files, rad in the result.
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
    number,
    numbers,
)

FRACTURE_ON = ("separate", "coupled")
BASES = ("free",)
MAX_SPEED_M_S = 30.0  # above ~100 km/h a lower-limb model of this kind is not meant to go
HEIGHT_MM = (1.0, 2500.0)  # a band's edge above the ground
OFFSET_MM = (0.1, 1500.0)  # a band's set-back from the foremost face (0 allowed)


@dataclass(frozen=True)
class Table:
    """A loading table beyond the origin (x strictly increasing > 0, y increasing > 0)."""

    x: np.ndarray
    y: np.ndarray


RISK_MODELS = ("logistic", "weibull")
ANKLE_DIRECTIONS = ("inversion", "eversion")


@dataclass(frozen=True)
class AnkleRisk:
    """An ankle injury risk function of the peak angle (deg), as Funk et al. (2000) fit them.

    ``logistic``: risk = 1 / (1 + exp(-(b0 + b1 angle))); ``weibull``: risk =
    1 - exp(-(angle / scale)^shape). The parameters come from the pedestrian file: none
    are known here, so the shipped file gives none and no ankle injury is judged.
    """

    model: str
    a: float  # b0 (logistic) or shape (weibull)
    b: float  # b1 per deg (logistic) or scale in deg (weibull)
    source: str

    def risk(self, angle_deg: Any) -> np.ndarray:
        x = np.maximum(np.asarray(angle_deg, dtype=float), 0.0)
        if self.model == "logistic":
            return 1.0 / (1.0 + np.exp(-(self.a + self.b * x)))
        return 1.0 - np.exp(-((x / self.b) ** self.a))

    def angle_at(self, risk: float) -> float:
        """The angle (deg) at which the risk is ``risk``."""
        if self.model == "logistic":
            return float((np.log(risk / (1.0 - risk)) - self.a) / self.b)
        return float(self.b * (-np.log(1.0 - risk)) ** (1.0 / self.a))


def _ankle_risk(table: Any, path: Path) -> dict[str, AnkleRisk]:
    """``[ankle.risk.inversion]`` / ``[ankle.risk.eversion]``: each a stated risk function."""
    check_fields(table, path, "ankle.risk", [], list(ANKLE_DIRECTIONS))
    out = {}
    for direction, spec in table.items():
        where = f"ankle.risk.{direction}"
        model = choice(
            check_fields(
                spec, path, where, ["model", "source"], ["b0", "b1_per_deg", "shape", "scale_deg"]
            )["model"],
            RISK_MODELS,
            path,
            f"{where}.model",
        )
        keys = ("b0", "b1_per_deg") if model == "logistic" else ("shape", "scale_deg")
        missing = [k for k in keys if k not in spec]
        other = [k for k in spec if k not in (*keys, "model", "source")]
        if missing or other:
            raise ModelFileError(path, where, f"a {model} risk function takes {' and '.join(keys)}")
        a = number(spec[keys[0]], path, f"{where}.{keys[0]}")
        b = number(spec[keys[1]], path, f"{where}.{keys[1]}", positive=True)
        if model == "weibull" and not a > 0:
            raise ModelFileError(path, f"{where}.shape", f"{a:g}; expected a shape > 0")
        if not isinstance(spec["source"], str) or not spec["source"].strip():
            raise ModelFileError(path, f"{where}.source", "expected the parameters' source")
        out[direction] = AnkleRisk(model, a, b, spec["source"])
    return out


@dataclass(frozen=True)
class Pedestrian:
    """The struck limb's parts beyond the calibrated leg and thigh (SI units)."""

    upper_mass_kg: float
    upper_inertia_kgm2: float
    ankle_height_m: float
    balance: bool
    hip: Table
    hip_damping_Nms: float
    knee_valgus: Table
    knee_damping_Nms: float
    knee_shear: Table
    knee_shear_damping_Ns_m: float
    theta_c_rad: float
    delta_c_m: float
    line_theta_rad: float
    line_delta_m: float
    fracture_on: str
    ankle: Table
    ankle_damping_Nms: float
    foot_mass_kg: float
    foot_inertia_kgm2: float
    sole_half_width_m: float
    foot_cg_below_ankle_m: float
    friction: float
    ground_stiffness_N_m: float
    ground_damping_Ns_m: float
    friction_velocity_m_s: float
    pin_stiffness_N_m: float
    pin_damping_Ns_m: float
    residual_stiffness_N_m: float
    residual_damping_Ns_m: float
    residual_bending_Nm_rad: float
    residual_bending_damping_Nms: float
    thigh_sensor: str
    leg_sensor: str
    cfc: float
    source_path: Path
    ankle_risk: dict[str, AnkleRisk] = field(default_factory=dict)  # none: no ankle injury


@dataclass(frozen=True)
class Band:
    """One rigid face of the vehicle front (SI: m, N/m)."""

    name: str
    height_m: tuple[float, float]
    offset_m: float
    penetration_m: np.ndarray
    loading_N_m: np.ndarray
    unloading_N_m: np.ndarray


@dataclass(frozen=True)
class Vehicle:
    """A vehicle front: its bands (in the file's order) and its speed."""

    name: str
    speed_m_s: float
    bands: tuple[Band, ...]
    source_path: Path


def default_pedestrian_path() -> Path:
    return config_dir() / "impact" / "pedestrian.toml"


def default_vehicle_path() -> Path:
    return config_dir() / "vehicles" / "sedan.toml"


def _positive(table: dict[str, Any], key: str, path: Path, where: str) -> float:
    return number(table[key], path, f"{where}.{key}", positive=True)


def _nonneg(table: dict[str, Any], key: str, path: Path, where: str) -> float:
    v = number(table[key], path, f"{where}.{key}")
    if v < 0:
        raise ModelFileError(path, f"{where}.{key}", f"{v:g}; expected >= 0")
    return v


def _table(
    table: dict[str, Any], xkey: str, ykey: str, path: Path, where: str, xscale: float = 1.0
) -> Table:
    """Two equal-length lists: x strictly increasing from > 0, y increasing from > 0."""
    x = numbers(table[xkey], path, f"{where}.{xkey}")
    y = numbers(table[ykey], path, f"{where}.{ykey}")
    if x.ndim != 1 or y.shape != x.shape:
        raise ModelFileError(
            path, f"{where}.{ykey}", f"expected as many values as {xkey} ({x.size}), got {y.size}"
        )
    if x[0] <= 0 or np.any(np.diff(x) <= 0):
        raise ModelFileError(
            path, f"{where}.{xkey}", f"{x.tolist()}; expected values > 0, strictly increasing"
        )
    if y[0] <= 0 or np.any(np.diff(y) <= 0):
        raise ModelFileError(
            path, f"{where}.{ykey}", f"{y.tolist()}; expected values > 0, strictly increasing"
        )
    return Table(x * xscale, y)


_PED = {
    "upper_body": (["mass_kg", "inertia_kgm2", "base"], []),
    "stance": (["ankle_height_mm", "balance"], []),
    "hip": (["angles_deg", "moments_Nm", "damping_Nms"], ["neutral_offset_deg"]),
    "knee": (
        [
            "valgus_angles_deg",
            "valgus_moments_Nm",
            "valgus_damping_Nms",
            "shear_mm",
            "shear_force_N",
            "shear_damping_Ns_m",
            "theta_c_deg",
            "delta_c_mm",
            "line_theta_deg",
            "line_delta_mm",
            "fracture_on",
        ],
        [],
    ),
    "ankle": (["angles_deg", "moments_Nm", "damping_Nms"], ["risk"]),
    "foot": (["mass_kg", "inertia_kgm2", "sole_half_width_mm", "cg_below_ankle_mm"], []),
    "ground": (["friction", "stiffness_N_m", "damping_Ns_m", "friction_velocity_m_s"], []),
    "joints": (["pin_stiffness_N_m", "pin_damping_Ns_m"], []),
    "residual": (
        ["pin_stiffness_N_m", "pin_damping_Ns_m", "bending_Nm_per_deg", "bending_damping_Nms"],
        [],
    ),
    "sensors": (["thigh_section", "leg_section", "cfc"], []),
}


def load_pedestrian(path: str | Path | None = None) -> Pedestrian:
    """Read a pedestrian file (default ``configs/impact/pedestrian.toml``)."""
    path = Path(path) if path is not None else default_pedestrian_path()
    raw = load_toml(path)
    check_fields(raw, path, "", list(_PED), ["description"])
    t = {k: check_fields(raw[k], path, k, *spec) for k, spec in _PED.items()}
    deg = np.pi / 180.0
    choice(t["upper_body"]["base"], BASES, path, "upper_body.base")
    if not isinstance(t["stance"]["balance"], bool):
        raise ModelFileError(path, "stance.balance", "expected true or false")
    ankle_risk = _ankle_risk(t["ankle"]["risk"], path) if "risk" in t["ankle"] else {}
    ankle_h = length_mm(t["stance"]["ankle_height_mm"], path, "stance.ankle_height_mm", 20, 300)
    foot_cg = length_mm(t["foot"]["cg_below_ankle_mm"], path, "foot.cg_below_ankle_mm", 1, 300)
    if foot_cg >= ankle_h:
        raise ModelFileError(
            path,
            "foot.cg_below_ankle_mm",
            f"{foot_cg / MM:g} mm puts the foot's CG under the ground (the ankle is "
            f"{ankle_h / MM:g} mm above it, stance.ankle_height_mm)",
        )
    knee = t["knee"]
    valgus = _table(knee, "valgus_angles_deg", "valgus_moments_Nm", path, "knee", deg)
    shear = _table(knee, "shear_mm", "shear_force_N", path, "knee", MM)
    theta_c = _positive(knee, "theta_c_deg", path, "knee") * deg
    delta_c = length_mm(knee["delta_c_mm"], path, "knee.delta_c_mm", 0.5, 100)
    line_theta = _positive(knee, "line_theta_deg", path, "knee") * deg
    line_delta = length_mm(knee["line_delta_mm"], path, "knee.line_delta_mm", 0.5, 100)
    if theta_c > np.pi / 2:
        raise ModelFileError(path, "knee.theta_c_deg", f"{theta_c / deg:g} deg; expected < 90")
    friction = _nonneg(t["ground"], "friction", path, "ground")
    if friction > 2.0:
        raise ModelFileError(path, "ground.friction", f"{friction:g}; expected at most 2")
    sensors = t["sensors"]
    for key in ("thigh_section", "leg_section"):
        if not isinstance(sensors[key], str):
            raise ModelFileError(path, f"sensors.{key}", "expected a section name in quotes")
    from pedopt.filters import check_cfc

    try:
        cfc = check_cfc(sensors["cfc"], "sensors.cfc")
    except ValueError as exc:
        raise ModelFileError(path, "sensors.cfc", str(exc).split("= ", 1)[-1]) from None
    upper_mass = _positive(t["upper_body"], "mass_kg", path, "upper_body")
    if upper_mass > 100:
        raise ModelFileError(path, "upper_body.mass_kg", f"{upper_mass:g} kg; expected <= 100")
    res = t["residual"]
    joints = t["joints"]
    pin_k = _positive(joints, "pin_stiffness_N_m", path, "joints")
    res_k = _positive(res, "pin_stiffness_N_m", path, "residual")
    if res_k >= pin_k:
        raise ModelFileError(
            path,
            "residual.pin_stiffness_N_m",
            f"{res_k:g} N/m; expected below joints.pin_stiffness_N_m ({pin_k:g}): "
            "a fractured joint is softer than an intact one",
        )
    return Pedestrian(
        upper_mass_kg=upper_mass,
        upper_inertia_kgm2=_positive(t["upper_body"], "inertia_kgm2", path, "upper_body"),
        ankle_height_m=ankle_h,
        balance=t["stance"]["balance"],
        hip=_table(t["hip"], "angles_deg", "moments_Nm", path, "hip", deg),
        hip_damping_Nms=_nonneg(t["hip"], "damping_Nms", path, "hip"),
        knee_valgus=valgus,
        knee_damping_Nms=_nonneg(knee, "valgus_damping_Nms", path, "knee"),
        knee_shear=shear,
        knee_shear_damping_Ns_m=_nonneg(knee, "shear_damping_Ns_m", path, "knee"),
        theta_c_rad=theta_c,
        delta_c_m=delta_c,
        line_theta_rad=line_theta,
        line_delta_m=line_delta,
        fracture_on=choice(knee["fracture_on"], FRACTURE_ON, path, "knee.fracture_on"),
        ankle=_table(t["ankle"], "angles_deg", "moments_Nm", path, "ankle", deg),
        ankle_damping_Nms=_nonneg(t["ankle"], "damping_Nms", path, "ankle"),
        ankle_risk=ankle_risk,
        foot_mass_kg=_positive(t["foot"], "mass_kg", path, "foot"),
        foot_inertia_kgm2=_positive(t["foot"], "inertia_kgm2", path, "foot"),
        sole_half_width_m=length_mm(
            t["foot"]["sole_half_width_mm"], path, "foot.sole_half_width_mm", 10, 150
        ),
        foot_cg_below_ankle_m=foot_cg,
        friction=friction,
        ground_stiffness_N_m=_positive(t["ground"], "stiffness_N_m", path, "ground"),
        ground_damping_Ns_m=_nonneg(t["ground"], "damping_Ns_m", path, "ground"),
        friction_velocity_m_s=_positive(t["ground"], "friction_velocity_m_s", path, "ground"),
        pin_stiffness_N_m=pin_k,
        pin_damping_Ns_m=_nonneg(joints, "pin_damping_Ns_m", path, "joints"),
        residual_stiffness_N_m=res_k,
        residual_damping_Ns_m=_nonneg(res, "pin_damping_Ns_m", path, "residual"),
        residual_bending_Nm_rad=_nonneg(res, "bending_Nm_per_deg", path, "residual") / deg,
        residual_bending_damping_Nms=_nonneg(res, "bending_damping_Nms", path, "residual"),
        thigh_sensor=sensors["thigh_section"],
        leg_sensor=sensors["leg_section"],
        cfc=cfc,
        source_path=path,
    )


_BAND = ["name", "height_mm", "offset_mm", "penetration_mm", "loading_N_mm", "unloading_N_mm"]


def _band(b: Any, path: Path, where: str) -> Band:
    check_fields(b, path, where, _BAND, ["replaces"])
    if not isinstance(b["name"], str) or not b["name"].strip():
        raise ModelFileError(path, f"{where}.name", f"{b['name']!r} is not a name")
    h = numbers(b["height_mm"], path, f"{where}.height_mm")
    if h.shape != (2,):
        raise ModelFileError(path, f"{where}.height_mm", "expected [low, high] in mm")
    lo = length_mm(h[0], path, f"{where}.height_mm[0]", *HEIGHT_MM, zero_ok=True)
    hi = length_mm(h[1], path, f"{where}.height_mm[1]", *HEIGHT_MM)
    if not hi > lo:
        raise ModelFileError(
            path, f"{where}.height_mm", f"{h.tolist()}; expected low < high (mm above ground)"
        )
    offset = length_mm(b["offset_mm"], path, f"{where}.offset_mm", *OFFSET_MM, zero_ok=True)
    load = _table(b, "penetration_mm", "loading_N_mm", path, where, MM)
    unload = _table(b, "penetration_mm", "unloading_N_mm", path, where, MM)
    for k in range(load.x.size):
        if unload.y[k] > load.y[k]:
            raise ModelFileError(
                path,
                f"{where}.unloading_N_mm[{k}]",
                f"{unload.y[k]:g} N/mm lies above the loading curve ({load.y[k]:g} N/mm "
                f"at {load.x[k] / MM:g} mm); unloading never exceeds loading",
            )
    # N/mm (force per mm of contact height) -> N/m
    return Band(b["name"], (lo, hi), offset, load.x, load.y / MM, unload.y / MM)


def load_vehicle(
    path: str | Path | None = None, *, sharp_lower_ridge: bool | None = None
) -> Vehicle:
    """Read a vehicle file (default ``configs/vehicles/sedan.toml``).

    ``sharp_lower_ridge`` overrides the file's switch of the same name (None: the file's).
    """
    path = Path(path) if path is not None else default_vehicle_path()
    raw = load_toml(path)
    check_fields(raw, path, "", ["name", "speed_m_s", "bands"], ["sharp_lower_ridge", "ridge"])
    speed = number(raw["speed_m_s"], path, "speed_m_s", positive=True)
    if speed > MAX_SPEED_M_S:
        raise ModelFileError(
            path, "speed_m_s", f"{speed:g} m/s; expected at most {MAX_SPEED_M_S:g} (km/h?)"
        )
    items = raw["bands"]
    if not isinstance(items, list) or not items:
        raise ModelFileError(path, "bands", "expected at least one [[bands]] table")
    bands = [_band(b, path, f"bands[{i}]") for i, b in enumerate(items)]
    ridge = raw.get("sharp_lower_ridge", False)
    if not isinstance(ridge, bool):
        raise ModelFileError(path, "sharp_lower_ridge", "expected true or false")
    if sharp_lower_ridge is not None:
        ridge = sharp_lower_ridge
    if ridge:
        ridges = raw.get("ridge")
        if not isinstance(ridges, list) or len(ridges) != 1:
            raise ModelFileError(
                path, "ridge", "sharp_lower_ridge = true needs exactly one [[ridge]] table"
            )
        r = ridges[0]
        band = _band(r, path, "ridge[0]")
        names = [b.name for b in bands]
        if r.get("replaces") not in names:
            raise ModelFileError(
                path, "ridge[0].replaces", f"{r.get('replaces')!r}; expected one of {names}"
            )
        bands[names.index(r["replaces"])] = band
    for i, a in enumerate(bands):
        for j in range(i + 1, len(bands)):
            b = bands[j]
            if a.height_m[0] < b.height_m[1] and b.height_m[0] < a.height_m[1]:
                raise ModelFileError(
                    path,
                    "bands",
                    f"bands {a.name!r} ({a.height_m[0] / MM:g}-{a.height_m[1] / MM:g} mm) and "
                    f"{b.name!r} ({b.height_m[0] / MM:g}-{b.height_m[1] / MM:g} mm) overlap "
                    "in height",
                )
    if not isinstance(raw["name"], str):
        raise ModelFileError(path, "name", "expected a name in quotes")
    return Vehicle(raw["name"], speed, tuple(bands), path)
