"""Build the planar impact model: bodies, joints, skin facets and vehicle pairs.

Frame (SAE J211, the paper's, used everywhere in this package): +Y right, which is
lateral for the struck right limb, +Z down; the origin is on the ground under the hip
joint centre, so the ground is z = 0 and the standing limb has z < 0. Body angles phi
turn about +X (anterior): a positive phi turns +Z toward -Y. The vehicle comes from +Y
and moves along -Y. Every body is in maximal coordinates (y, z, phi) with a trailing
batch axis of N designs.

The leg's and thigh's restraints and skin come from a calibration's export (or the
paper's Table 4), exactly as exported; hip, knee, ankle and foot from the pedestrian file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pedopt.impact.files import Pedestrian, Vehicle
from pedopt.model.segment import Joint, Section, SegmentModel, Skin, Surface
from pedopt.sim.forces import pwl, pwl_slopes

HIP, KNEE, ANKLE = 0, 4, 8
THIGH_JOINTS, LEG_JOINTS = (1, 2, 3), (5, 6, 7)
BODY_NAMES = ("upper", "T1", "T2", "T3", "T4", "L1", "L2", "L3", "L4", "foot")
JOINT_NAMES = (
    "hip",
    "thigh_prox",
    "thigh_mid",
    "thigh_distal",
    "knee",
    "leg_prox",
    "leg_mid",
    "leg_distal",
    "ankle",
)
INF = math.inf
PAIR_MARGIN_M = 0.03
"""Facets within this height of a band's range are tested against it (others never reach
it: the limb moves far less than 30 mm vertically in 35 ms)."""
TABLE4_BOTTOMING_M = {"leg": 0.0240, "thigh": 0.0210}
"""The skin's second point when no calibration is given: Table 4 of the paper."""


@dataclass(frozen=True)
class LimbDesigns:
    """One segment's calibrated characteristics for N designs (batch axis last).

    Tables exclude the origin. ``injury_Nm`` is NaN where a restraint has no criterion.
    """

    segment: str
    angle: np.ndarray  # (J, K, N) rad
    moment: np.ndarray  # (J, K, N) Nm
    damping: np.ndarray  # (J, N) Nms
    rate_limit: np.ndarray  # (J, N) rad/s, inf: linear damping
    exponent: float
    skin_pen: np.ndarray  # (Ks, N) m
    skin_stress: np.ndarray  # (Ks, N) Pa
    injury_Nm: np.ndarray  # (J, N)
    labels: tuple[str, ...]  # one per design (eval id, or "table4")
    source: str
    model_file: str | None = None  # the model file the calibration used (None: shipped)
    model: SegmentModel | None = None  # the export's resolved model (None: read model_file)


def segment_from_export(d: dict[str, Any]) -> SegmentModel:
    """The :class:`SegmentModel` an export's ``model`` block (``SegmentModel.to_dict``) holds.

    Only what ``to_dict`` carries is rebuilt (no bounds, no Table 4): the impact model needs
    the sections, joints, landmarks and surface; the skin's table comes from the export.
    """
    (prox, prox_m), (dist, dist_m) = d["landmarks"].items()
    skin = d["skin"]
    rest = d["restraints"]
    return SegmentModel(
        segment=d["segment"],
        bending_plane=d["bending_plane"],
        sections=tuple(
            Section(
                b["name"],
                float(b["mass_kg"]),
                np.array([b["inertia_kgm2"][k] for k in ("Ixx", "Iyy", "Izz")], float),
                np.asarray(b["cg_m"], float),
            )
            for b in d["bodies"]
        ),
        joints=tuple(
            Joint(
                j["name"],
                tuple(j["between"]),
                np.asarray(j["position_m"], float),
                float(j["rotation_x_rad"]),
            )
            for j in d["joints"]
        ),
        proximal_name=prox,
        distal_name=dist,
        proximal_centre_m=np.asarray(prox_m, float),
        distal_centre_m=np.asarray(dist_m, float),
        surface=Surface(
            np.asarray(d["surface"]["offset_m"], float),
            float(d["surface"]["facet_width_m"]),
            float(d["surface"]["facet_length_m"]),
        ),
        skin=None
        if skin is None
        else Skin(
            float(skin["bottoming_stress_Pa"]),
            (float(skin["last_point"]["penetration_m"]), float(skin["last_point"]["stress_Pa"])),
            # a variable damping is the design's: the export's skin table carries its value
            float(c) if isinstance(c := skin["damping_Pa_s_m"], int | float) else 0.0,
        ),
        restraint_names=tuple(rest["names"]),
        n_restraint_points=int(rest["n_points"]),
        restraint_last_point=(
            float(rest["last_point"]["angle_rad"]),
            float(rest["last_point"]["moment_Nm"]),
        ),
        bounds={},
        table4={},
        source_path=Path(d["source"]),
        raw=d,
    )


def limb_from_exports(exports: list[dict[str, Any]]) -> LimbDesigns:
    """A :class:`LimbDesigns` from ``pedopt export --format json`` contents, one per design."""
    segment = exports[0]["segment"]
    names = list(exports[0]["restraints"])
    angle, moment, damp, limit, pen, stress, inj = [], [], [], [], [], [], []
    for e in exports:
        a, m, c, r, q = [], [], [], [], []
        for name in names:
            load = e["restraints"][name]["loading"]
            keep = np.asarray(load["angle_rad"]) > 0
            a.append(np.asarray(load["angle_rad"])[keep])
            m.append(np.asarray(load["moment_Nm"])[keep])
            d = e["restraints"][name]["damping"]
            c.append(d["coefficient_Nms"])
            r.append(d["rate_limit_rad_s"])
            t = e["injury_thresholds"]["restraints"][name]["moment_Nm"]
            q.append(np.nan if t is None else t)
        angle.append(np.stack(a))
        moment.append(np.stack(m))
        damp.append(c)
        limit.append(r)
        inj.append(q)
        skin = e["skin"]
        keep = np.asarray(skin["penetration_m"]) > 0
        pen.append(np.asarray(skin["penetration_m"])[keep])
        stress.append(np.asarray(skin["stress_Pa"])[keep])
    exponent = float(exports[0]["restraints"][names[0]]["damping"]["exponent"])
    return LimbDesigns(
        segment,
        np.stack(angle, axis=-1),
        np.stack(moment, axis=-1),
        np.asarray(damp).T,
        np.asarray(limit).T,
        exponent,
        np.stack(pen, axis=-1),
        np.stack(stress, axis=-1),
        np.asarray(inj, dtype=float).T,
        tuple(str(e["design"]["eval"]) for e in exports),
        f"{segment} calibration export ({exports[0]['provenance']['run_dir']})",
        exports[0]["provenance"].get("model_config") or None,
        # exports written before the model block was added: the model file is read instead
        segment_from_export(exports[0]["model"]) if "model" in exports[0] else None,
    )


def limb_from_chars(
    segment: str,
    chars: Any,
    rate_limit: np.ndarray,
    exponent: float,
    injury_Nm: np.ndarray,
    labels: tuple[str, ...],
    source: str,
) -> LimbDesigns:
    """A :class:`LimbDesigns` from decoded :class:`~pedopt.model.space.Characteristics`."""
    return LimbDesigns(
        segment,
        np.moveaxis(chars.restraint_angle, 0, -1),
        np.moveaxis(chars.restraint_moment, 0, -1),
        chars.damping.T.copy(),
        np.asarray(rate_limit, float),
        exponent,
        chars.skin_penetration.T.copy(),
        chars.skin_stress.T.copy(),
        np.asarray(injury_Nm, float),
        labels,
        source,
    )


@dataclass(frozen=True)
class ImpactModel:
    """Everything a strike needs, in SI units; design-dependent arrays end in N."""

    n: int
    mass: np.ndarray  # (B,)
    inertia: np.ndarray  # (B,)
    inv_mass: np.ndarray  # (B, 3, 1): 1 / (mass, mass, inertia)
    q0: np.ndarray  # (B, 3) start geometry (y, z, phi = 0)
    # joints: body indices and joint points in each body's frame (start geometry)
    ja: np.ndarray  # (J,)
    jb: np.ndarray  # (J,)
    ra: np.ndarray  # (J, 2)
    rb: np.ndarray  # (J, 2)
    axis: np.ndarray  # (J, 2) unit axis of body A at the joint (slider frame)
    pin_k: float
    pin_c: float
    res_k: float
    res_c: float
    res_bend_k: float
    res_bend_c: float
    # restraints (K, J, N) padded to one K; damping (J, N)
    r_x: np.ndarray
    r_y: np.ndarray
    r_slope: np.ndarray
    r_c: np.ndarray
    r_limit: np.ndarray
    exponent: float
    injury_Nm: np.ndarray  # (J, N), NaN: none
    # knee shear slider (K,) tables, shared by all designs; slider: its joint (-1: none)
    slider: int
    shear_x: np.ndarray
    shear_y: np.ndarray
    shear_s: np.ndarray  # its pwl_slopes
    shear_c: float
    theta_c: float
    delta_c: float
    line_theta: float
    line_delta: float
    knee_fracture_on: str
    # ground contact: sole points in the foot's frame
    sole: np.ndarray  # (S, 2)
    ground_k: float
    ground_c: float
    mu: float
    v_reg: float
    # skin facets
    f_body: np.ndarray  # (F,)
    f_r: np.ndarray  # (F, 2) facet centre in its body's frame
    # facet-band pairs with series (skin + band) tables (K, P, N)
    p_facet: np.ndarray  # (P,)
    p_band: np.ndarray  # (P,)
    band_lo: np.ndarray  # (Bd,) heights above ground
    band_hi: np.ndarray
    band_offset: np.ndarray
    band_names: tuple[str, ...]
    load_x: np.ndarray
    load_y: np.ndarray
    unl_x: np.ndarray
    unl_y: np.ndarray
    load_s: np.ndarray  # slopes of the tables (pwl_slopes), computed once
    unl_s: np.ndarray
    unl_inv_s: np.ndarray  # slopes of the unloading table read backwards (force -> pen)
    inc_a: np.ndarray  # (B, J) incidence: joint j acts on body ja[j]
    inc_b: np.ndarray  # (B, J)
    inc_pair: np.ndarray  # (B, P) the body of each facet-band pair
    speed: float
    y_front0: float
    gravity: float = 9.81
    sensors: tuple[int, int] = (4, 5)
    cfc: float = 180.0
    labels: tuple[str, ...] = ()
    notes: dict[str, Any] = field(default_factory=dict)
    ankle_risk: dict[str, Any] = field(default_factory=dict)  # files.AnkleRisk by direction

    @property
    def n_bodies(self) -> int:
        return self.mass.size

    def with_options(self, **changes: Any) -> ImpactModel:
        return replace(self, **changes)


DESIGN_FIELDS = ("r_x", "r_y", "r_slope", "r_c", "r_limit", "injury_Nm")
DESIGN_FIELDS += ("load_x", "load_y", "unl_x", "unl_y", "load_s", "unl_s", "unl_inv_s")


def repeat_designs(model: ImpactModel, k: int) -> ImpactModel:
    """Each design repeated k times along the batch axis (for finite differences)."""
    changes = {f: np.repeat(getattr(model, f), k, axis=-1) for f in DESIGN_FIELDS}
    return replace(model, n=model.n * k, **changes)


def _pad_to(x: np.ndarray, y: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Tables (K_i, M) padded to K >= K_i rows by collinear points (the same function)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.shape[0] >= k:
        return x, y
    x0 = x[-2] if x.shape[0] > 1 else np.zeros_like(x[-1])
    y0 = y[-2] if y.shape[0] > 1 else np.zeros_like(y[-1])
    slope = (y[-1] - y0) / (x[-1] - x0)
    extra = np.arange(1, k - x.shape[0] + 1).reshape((-1,) + (1,) * (x.ndim - 1))
    return np.concatenate([x, x[-1] + extra]), np.concatenate([y, y[-1] + extra * slope])


def _pad(tables: list[tuple[np.ndarray, np.ndarray]], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Tables (x (K_i,) or (K_i, N), y alike) broadcast to N and padded to one K: (T, K, N)."""
    k = max(np.shape(x)[0] for x, _ in tables)
    xs, ys = [], []
    for x, y in tables:
        x = np.broadcast_to(np.reshape(x, (np.shape(x)[0], -1)), (np.shape(x)[0], n))
        y = np.broadcast_to(np.reshape(y, (np.shape(y)[0], -1)), (np.shape(y)[0], n))
        px, py = _pad_to(x, y, k)
        xs.append(px)
        ys.append(py)
    return np.stack(xs), np.stack(ys)


def _incidence(body: np.ndarray, n_bodies: int) -> np.ndarray:
    """(B, M) 0/1 matrix: item m acts on body body[m] (a sum over items is one matmul)."""
    return (np.arange(n_bodies)[:, None] == np.asarray(body)[None, :]).astype(float)


def rotate(v: np.ndarray, phi: np.ndarray | float) -> np.ndarray:
    """Rotate (y, z) vectors (axis 0 = component) by phi about +X (+Z toward -Y)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _yz(point: np.ndarray) -> np.ndarray:
    return np.array([point[1], point[2]])


def _skin_facets(seg: SegmentModel, body0: int) -> tuple[list[int], list[np.ndarray], list, list]:
    """Facet centres (model Y, Z), areas and lengths of a segment's skin, toward +Y."""
    line = np.array([_yz(p) for p in seg.bone_line_m()])  # (B+1, 2)
    n = []
    for i in range(len(line) - 1):
        d = (line[i + 1] - line[i]) / np.linalg.norm(line[i + 1] - line[i])
        ni = np.array([-d[1], d[0]])
        n.append(ni if ni[0] > 0 else -ni)  # toward +Y: the lateral side, the impactor's
    verts = []
    for i in range(len(line)):
        if i == 0 or i == len(line) - 1:
            m, c = n[min(i, len(n) - 1)], 1.0
        else:
            m = (n[i - 1] + n[i]) / np.linalg.norm(n[i - 1] + n[i])
            c = float(m @ n[i - 1])
        verts.append(line[i] + seg.surface.offset_m[i] / c * m)
    bodies, centres, areas, lengths = [], [], [], []
    for i in range(len(line) - 1):
        a, b = verts[i], verts[i + 1]
        length = float(np.linalg.norm(b - a))
        k = max(int(round(length / seg.surface.facet_length_m)), 1)
        for j in range(k):
            bodies.append(body0 + i)
            centres.append(a + (j + 0.5) / k * (b - a))
            areas.append(length / k * seg.surface.facet_width_m)
            lengths.append(length / k)
    return bodies, centres, areas, lengths


def series_table(
    skin_x: np.ndarray,
    skin_y: np.ndarray,
    area: np.ndarray,
    band_x: np.ndarray,
    band_y: np.ndarray,
    length: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Skin (stress x area) in series with a band (force per length x length): (pen, force).

    Both laws are piecewise linear through the origin, so the series law is too, with its
    breakpoints at the forces of either's breakpoints: at each, the penetrations add.
    Shapes: skin (Ks, N), area/length (P,), band (Kb, P) -> tables (Ks + Kb, P, N).
    """
    ns, nb = skin_x.shape[0], band_x.shape[0]
    f_skin = skin_y[:, None, :] * area[None, :, None]  # (Ks, P, N)
    f_band = band_y[:, :, None] * length[None, :, None] * np.ones(skin_x.shape[1])
    force = np.sort(np.concatenate([f_skin, f_band], axis=0), axis=0)
    sx = np.broadcast_to(skin_x[:, None, :], f_skin.shape)
    bx = np.broadcast_to(band_x[:, :, None], f_band.shape)
    pen = pwl(force / area[None, :, None], f_skin / area[None, :, None], sx, ns) + pwl(
        force / length[None, :, None], f_band / length[None, :, None], bx, nb
    )
    return pen, force


def build_model(
    ped: Pedestrian,
    thigh: SegmentModel,
    leg: SegmentModel,
    thigh_d: LimbDesigns,
    leg_d: LimbDesigns,
    vehicle: Vehicle | None,
    *,
    speed: float | None = None,
    hysteresis: bool = True,
) -> ImpactModel:
    """The impact model in its start geometry (before the standing equilibrium is solved)."""
    n = thigh_d.angle.shape[-1]
    if leg_d.angle.shape[-1] != n:
        raise ValueError("thigh and leg designs must have the same batch size")
    hip_h = leg.distal_centre_m[2] + ped.ankle_height_m  # ground below the ankle
    to_world = np.array([0.0, -hip_h])

    def w(p_model: np.ndarray) -> np.ndarray:
        return _yz(p_model) + to_world

    cg = [np.zeros(2) + to_world]
    cg += [w(s.cg_m) for s in thigh.sections] + [w(s.cg_m) for s in leg.sections]
    ankle = w(leg.distal_centre_m)
    cg.append(ankle + np.array([0.0, ped.foot_cg_below_ankle_m]))
    cg = np.array(cg)
    mass = np.array(
        [ped.upper_mass_kg]
        + [s.mass_kg for s in thigh.sections]
        + [s.mass_kg for s in leg.sections]
        + [ped.foot_mass_kg]
    )
    # frontal plane: rotation about X, so Ixx (Table 1, as the rig's latero-medial plane)
    inertia = np.array(
        [ped.upper_inertia_kgm2]
        + [s.inertia_kgm2[0] for s in thigh.sections]
        + [s.inertia_kgm2[0] for s in leg.sections]
        + [ped.foot_inertia_kgm2]
    )
    jpos = [np.zeros(2) + to_world] + [w(j.position_m) for j in thigh.joints]
    jpos += [w(thigh.distal_centre_m)] + [w(j.position_m) for j in leg.joints] + [ankle]
    jpos = np.array(jpos)
    ja = np.arange(9)
    jb = ja + 1
    tilt = 0.0
    if ped.balance:  # the mass above the ankle over the ankle, by a rigid tilt about it
        above = mass[:-1] @ cg[:-1] / mass[:-1].sum() - ankle
        tilt = math.atan(above[0] / above[1])  # turns the offset (dy, dz < 0) to dy = 0
        cg[:-1] = ankle + rotate((cg[:-1] - ankle).T, tilt).T
        jpos[:-1] = ankle + rotate((jpos[:-1] - ankle).T, tilt).T
    ra = jpos - cg[ja]
    rb = jpos - cg[jb]
    # slider axis of body A at each joint: from A's proximal joint to the joint; the lump
    # (A of the hip) has its CG at the hip, so its axis is taken vertical
    axis = []
    for j in range(9):
        start = jpos[j - 1] if j > 0 else cg[0] - np.array([0.0, 0.1])
        d = jpos[j] - start
        axis.append(d / np.linalg.norm(d))
    axis = np.array(axis)

    deg_tables = [
        (ped.hip.x, ped.hip.y),
        *[(thigh_d.angle[k], thigh_d.moment[k]) for k in range(3)],
        (ped.knee_valgus.x, ped.knee_valgus.y),
        *[(leg_d.angle[k], leg_d.moment[k]) for k in range(3)],
        (ped.ankle.x, ped.ankle.y),
    ]
    r_x, r_y = _pad([(np.asarray(x), np.asarray(y)) for x, y in deg_tables], n)
    r_x, r_y = np.moveaxis(r_x, 1, 0), np.moveaxis(r_y, 1, 0)  # (K, J, N): tables on axis 0
    r_slope = pwl_slopes(r_x, r_y, r_x.shape[0])
    ones = np.ones(n)
    r_c = np.stack(
        [ped.hip_damping_Nms * ones, *thigh_d.damping, ped.knee_damping_Nms * ones]
        + [*leg_d.damping, ped.ankle_damping_Nms * ones]
    )
    r_limit = np.stack([INF * ones, *thigh_d.rate_limit, INF * ones, *leg_d.rate_limit, INF * ones])
    if thigh_d.exponent != leg_d.exponent:
        raise ValueError("the thigh and leg exports state different damping exponents")
    nan = np.full(n, np.nan)
    injury = np.stack([nan, *thigh_d.injury_Nm, nan, *leg_d.injury_Nm, nan])

    # skin facets of both segments (thigh bodies 1-4, leg bodies 5-8)
    fb, fc, fa, fl, fseg = [], [], [], [], []
    for seg, body0, tag in ((thigh, 1, 0), (leg, 5, 1)):
        b, c, a, ln = _skin_facets(seg, body0)
        fb += b
        fc += [w_ + to_world for w_ in c]
        fa += a
        fl += ln
        fseg += [tag] * len(b)
    fb, fc = np.array(fb), np.array(fc)
    fa, fl, fseg = np.array(fa), np.array(fl), np.array(fseg)
    if ped.balance:
        fc = ankle + rotate((fc - ankle).T, tilt).T
    f_r = fc - cg[fb]

    bands = vehicle.bands if vehicle is not None else ()
    lo = np.array([b.height_m[0] for b in bands])
    hi = np.array([b.height_m[1] for b in bands])
    off = np.array([b.offset_m for b in bands])
    height = -fc[:, 1]
    pf, pb = [], []
    for k in range(len(bands)):
        sel = np.flatnonzero((height > lo[k] - PAIR_MARGIN_M) & (height < hi[k] + PAIR_MARGIN_M))
        pf += sel.tolist()
        pb += [k] * sel.size
    pf, pb = np.array(pf, dtype=int), np.array(pb, dtype=int)
    kb = max((b.penetration_m.size for b in bands), default=1)
    tables = {}
    for name, unloading in (("load", False), ("unl", hysteresis)):
        parts = []
        for s, limb in ((0, thigh_d), (1, leg_d)):
            idx = np.flatnonzero(fseg[pf] == s)
            if not idx.size:
                continue
            band = [bands[k] for k in pb[idx]]
            curves = [b.unloading_N_m if unloading else b.loading_N_m for b in band]
            padded = [_pad_to(b.penetration_m, c, kb) for b, c in zip(band, curves, strict=True)]
            bx = np.stack([p[0] for p in padded], axis=1)
            by = np.stack([p[1] for p in padded], axis=1)
            px, py = series_table(limb.skin_pen, limb.skin_stress, fa[pf[idx]], bx, by, fl[pf[idx]])
            parts.append((idx, px, py))
        kmax = max((p[1].shape[0] for p in parts), default=1)
        X = np.ones((kmax, pf.size, n))
        Y = np.ones((kmax, pf.size, n))
        for idx, px, py in parts:
            X[:, idx, :], Y[:, idx, :] = _pad_to(px, py, kmax)
        tables[name] = (X, Y)
    sensors = (
        1 + [s.name for s in thigh.sections].index(ped.thigh_sensor),
        5 + [s.name for s in leg.sections].index(ped.leg_sensor),
    )
    sole_z = ped.ankle_height_m - ped.foot_cg_below_ankle_m  # from the foot's CG to the ground
    sole = np.array([[-ped.sole_half_width_m, sole_z], [ped.sole_half_width_m, sole_z]])
    return ImpactModel(
        n=n,
        mass=mass,
        inertia=inertia,
        inv_mass=1.0 / np.stack([mass, mass, inertia], axis=1)[:, :, None],
        q0=np.column_stack([cg, np.zeros(len(cg))]),
        ja=ja,
        jb=jb,
        ra=ra,
        rb=rb,
        axis=axis,
        pin_k=ped.pin_stiffness_N_m,
        pin_c=ped.pin_damping_Ns_m,
        res_k=ped.residual_stiffness_N_m,
        res_c=ped.residual_damping_Ns_m,
        res_bend_k=ped.residual_bending_Nm_rad,
        res_bend_c=ped.residual_bending_damping_Nms,
        r_x=r_x,
        r_y=r_y,
        r_slope=r_slope,
        r_c=r_c,
        r_limit=r_limit,
        exponent=thigh_d.exponent,
        injury_Nm=injury,
        slider=KNEE,
        shear_x=ped.knee_shear.x,
        shear_y=ped.knee_shear.y,
        shear_s=pwl_slopes(ped.knee_shear.x, ped.knee_shear.y, ped.knee_shear.x.size),
        shear_c=ped.knee_shear_damping_Ns_m,
        theta_c=ped.theta_c_rad,
        delta_c=ped.delta_c_m,
        line_theta=ped.line_theta_rad,
        line_delta=ped.line_delta_m,
        knee_fracture_on=ped.fracture_on,
        ankle_risk=dict(ped.ankle_risk),
        sole=sole,
        ground_k=ped.ground_stiffness_N_m,
        ground_c=ped.ground_damping_Ns_m,
        mu=ped.friction,
        v_reg=ped.friction_velocity_m_s,
        f_body=fb,
        f_r=f_r,
        p_facet=pf,
        p_band=pb,
        band_lo=lo,
        band_hi=hi,
        band_offset=off,
        band_names=tuple(b.name for b in bands),
        load_s=pwl_slopes(*tables["load"], tables["load"][0].shape[0]),
        unl_s=pwl_slopes(*tables["unl"], tables["unl"][0].shape[0]),
        unl_inv_s=pwl_slopes(tables["unl"][1], tables["unl"][0], tables["unl"][0].shape[0]),
        inc_a=_incidence(ja, mass.size),
        inc_b=_incidence(jb, mass.size),
        inc_pair=_incidence(fb[pf] if pf.size else pf, mass.size),
        load_x=tables["load"][0],
        load_y=tables["load"][1],
        unl_x=tables["unl"][0],
        unl_y=tables["unl"][1],
        speed=float(speed if speed is not None else (vehicle.speed_m_s if vehicle else 0.0)),
        y_front0=0.0,
        sensors=sensors,
        cfc=ped.cfc,
        labels=thigh_d.labels
        if thigh_d.labels == leg_d.labels
        else tuple(
            f"thigh {a} / leg {b}" for a, b in zip(thigh_d.labels, leg_d.labels, strict=True)
        ),
        notes={"tilt_rad": tilt, "hip_height_m": hip_h},
    )
