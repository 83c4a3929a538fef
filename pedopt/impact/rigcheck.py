"""The impact engine's chain on the bending rig, to compare with ``pedopt simulate``.

The leg or thigh is built as the impact model builds it (maximal coordinates, penalty pins
through :func:`pedopt.impact.engine.joint_forces`) but placed on the rig that
``pedopt simulate`` uses (:class:`pedopt.sim.rig.Rig`: levelled geometry, cups in the end
bodies, supports, grip, a cylindrical ram). Every law comes from :mod:`pedopt.sim.forces`.
Plane frame: y = the rig's u (along the specimen), z = its w (the loading direction,
gravity along +w), so the engine's angle convention is the rig's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from pedopt.impact import engine
from pedopt.impact.model import INF, LimbDesigns, _incidence
from pedopt.impact.strike import solve_rest
from pedopt.sim.forces import (
    contact_elastic_force,
    contact_normal_force,
    friction_force,
    pwl_slopes,
    support_normal_force,
)
from pedopt.sim.rig import Rig

PIN_STIFFNESS_N_M = 2.0e7  # as the pedestrian file's joints
PIN_DAMPING_NS_M = 200.0


@dataclass(frozen=True)
class RigChain:
    """The joint fields :func:`engine.joint_forces` reads, plus the rig's parts."""

    n: int
    mass: np.ndarray
    inertia: np.ndarray
    inv_mass: np.ndarray
    ja: np.ndarray
    jb: np.ndarray
    ra: np.ndarray
    rb: np.ndarray
    axis: np.ndarray
    inc_a: np.ndarray
    inc_b: np.ndarray
    r_x: np.ndarray
    r_y: np.ndarray
    r_slope: np.ndarray
    r_c: np.ndarray
    r_limit: np.ndarray
    exponent: float
    skin_x: np.ndarray  # (Ks, N)
    skin_s: np.ndarray
    skin_c: float
    sup_r: np.ndarray  # (2, 2) axle from its body's CG
    grip_r: np.ndarray  # (K, 2) grip anchor from its body's CG
    f_r: np.ndarray  # (F, 2) facet from its body's CG
    rig: Rig
    ram_w0: float = 0.0
    grip_u0: np.ndarray | None = None
    ram_u0: float = 0.0
    pin_k: float = PIN_STIFFNESS_N_M
    pin_c: float = PIN_DAMPING_NS_M
    res_k: float = PIN_STIFFNESS_N_M
    res_c: float = PIN_DAMPING_NS_M
    res_bend_k: float = 0.0
    res_bend_c: float = 0.0
    slider: int = -1


def build_chain(rig: Rig, limb: LimbDesigns) -> RigChain:
    """The limb on the rig, at the rig's undeformed levelled geometry, linear damping."""
    n = limb.angle.shape[-1]
    cg = rig.body_cg
    nb = cg.shape[0]
    ja, jb = np.arange(nb - 1), np.arange(1, nb)
    axis = []
    for j in range(nb - 1):
        start = cg[0] if j == 0 else rig.joint[j - 1]
        d = rig.joint[j] - start
        axis.append(d / np.linalg.norm(d))
    r_x = np.moveaxis(limb.angle, 1, 0)
    r_y = np.moveaxis(limb.moment, 1, 0)
    return RigChain(
        n=n,
        mass=rig.body_mass,
        inertia=rig.body_inertia,
        inv_mass=1.0 / np.stack([rig.body_mass, rig.body_mass, rig.body_inertia], 1)[..., None],
        ja=ja,
        jb=jb,
        ra=rig.joint - cg[ja],
        rb=rig.joint - cg[jb],
        axis=np.array(axis),
        inc_a=_incidence(ja, nb),
        inc_b=_incidence(jb, nb),
        r_x=r_x,
        r_y=r_y,
        r_slope=pwl_slopes(r_x, r_y, r_x.shape[0]),
        r_c=limb.damping,
        r_limit=np.full_like(limb.damping, INF),  # the bending law: linear damping
        exponent=limb.exponent,
        skin_x=limb.skin_pen,
        skin_s=pwl_slopes(limb.skin_pen, limb.skin_stress, limb.skin_pen.shape[0]),
        skin_c=0.0,
        sup_r=rig.support_point - cg[rig.support_body],
        grip_r=rig.grip_point - cg[rig.grip_body],
        f_r=rig.facet_point - cg[rig.facet_body],
        rig=rig,
    )


@dataclass(frozen=True)
class RigForces:
    gen: np.ndarray
    phi: np.ndarray
    m_el: np.ndarray
    m_d: np.ndarray
    ram_force: np.ndarray  # (N,) along +w on the specimen
    engaged: np.ndarray  # (K, N)


def forces(
    c: RigChain, q: np.ndarray, v: np.ndarray, t: float, *, ram: bool, tie: bool = False
) -> RigForces:
    """Gravity, joints, supports, grip and ram contact at (q, v, t)."""
    rig = c.rig
    n = q.shape[-1]
    gen = np.zeros_like(q)
    gen[:, 1] += (c.mass * rig.gravity)[:, None]
    cs = (np.cos(q[:, 2]), np.sin(q[:, 2]))
    o = engine.Options()
    broken = np.zeros((c.ja.size, n), bool)
    phi, m_el, m_d, _, _ = engine.joint_forces(c, q, v, cs, broken, o, gen)

    # supports: the axle on its plate (rollers push only), rolling resistance along u
    ps, vs, ls = engine._points(q, v, cs, rig.support_body, c.sup_r)
    depth = ps[1] + rig.roller_radius - rig.plate_w[:, None]
    normal = support_normal_force(
        depth, vs[1], rig.normal_stiffness, rig.normal_damping, rig.bilateral
    )
    if tie:  # the static solve holds the free axial mode (rolling resistance holds nothing)
        along = -rig.normal_stiffness * (ps[0] - (rig.support_point[:, 0])[:, None])
        along[1] = 0.0  # at the proximal axle only: the span may shorten as the chain sags
    else:
        along = friction_force(vs[0], np.abs(normal), rig.friction[:, None], rig.friction_velocity)
    inc_s = _incidence(rig.support_body, c.mass.size)
    engine._apply(gen, inc_s, (along, -normal), ls)

    engaged = np.zeros((rig.nose_u.size, n), bool)
    ram_force = np.zeros(n)
    if ram:
        w_ram = c.ram_w0 + rig.spec.speed_m_s * t
        pf, vf, lf = engine._points(q, v, cs, rig.facet_body, c.f_r)
        inc_f = _incidence(rig.facet_body, c.mass.size)
        area = rig.facet_area[:, None]
        for k, u_n in enumerate(rig.nose_u):
            du, dw = pf[0] - u_n, pf[1] - w_ram
            dist = np.hypot(du, dw)
            delta = rig.nose_radius - dist
            nu, nw = du / dist, dw / dist
            rate = -(vf[0] * nu + (vf[1] - rig.spec.speed_m_s) * nw)
            el = contact_elastic_force(delta, c.skin_x, c.skin_s, c.skin_x.shape[0], area)
            fn = contact_normal_force(el, delta, rate, c.skin_c, area)
            engine._apply(gen, inc_f, (fn * nu, fn * nw), lf)
            ram_force += (fn * nw).sum(0)
            engaged[k] = (fn > 0).any(0)
        # the grip: while a nose engages, its anchor is held along u at its rest position
        pg, vg, lg = engine._points(q, v, cs, rig.grip_body, c.grip_r)
        x = pg[0] - c.grip_u0[:, None]
        fg = -(rig.grip_stiffness * x + (np.abs(x) > 0) * rig.grip_damping * vg[0]) * engaged
        engine._apply(gen, _incidence(rig.grip_body, c.mass.size), (fg, 0.0 * fg), lg)
    return RigForces(gen, phi, m_el, m_d, ram_force, engaged)


def rest(c: RigChain) -> tuple[RigChain, np.ndarray]:
    """The specimen at rest on its supports, and the ram touching the nearest facet."""
    q0 = np.repeat(np.column_stack([c.rig.body_cg, np.zeros(c.mass.size)])[..., None], c.n, 2)
    wide = replace(c, n=c.n * 6 * c.mass.size)
    rep = 6 * c.mass.size
    wide = replace(
        wide,
        r_x=np.repeat(c.r_x, rep, -1),
        r_y=np.repeat(c.r_y, rep, -1),
        r_slope=np.repeat(c.r_slope, rep, -1),
        r_c=np.repeat(c.r_c, rep, -1),
        r_limit=np.repeat(c.r_limit, rep, -1),
    )

    def residual(q: np.ndarray, is_wide: bool) -> np.ndarray:
        chain = wide if is_wide else c
        return forces(chain, q, np.zeros_like(q), 0.0, ram=False, tie=True).gen

    q = solve_rest(residual, q0, "rest on the rig")
    cs = (np.cos(q[:, 2]), np.sin(q[:, 2]))
    pf, _, _ = engine._points(q, np.zeros_like(q), cs, c.rig.facet_body, c.f_r)
    r = c.rig.nose_radius
    touch = []
    for u_n in c.rig.nose_u:
        near = np.abs(pf[0] - u_n) < r
        touch.append(
            np.where(near, pf[1] - np.sqrt(np.maximum(r**2 - (pf[0] - u_n) ** 2, 0)), np.inf).min(0)
        )
    ram_w0 = np.min(touch, axis=0)
    if np.ptp(ram_w0) > 0:
        raise ValueError("the rig check strikes designs of one rest pose only (one design)")
    pg, _, _ = engine._points(q, np.zeros_like(q), cs, c.rig.grip_body, c.grip_r)
    return replace(c, ram_w0=float(ram_w0[0]), grip_u0=pg[0][:, 0].copy()), q


def run(c: RigChain, q: np.ndarray, travel: float, dt: float, every: float) -> dict[str, Any]:
    """Strike at the rig's speed until the ram has travelled ``travel``; sampled histories."""
    v = np.zeros_like(q)
    speed = c.rig.spec.speed_m_s
    n_steps = int(np.ceil(travel / speed / dt))
    stride = max(int(round(every / dt)), 1)
    out: dict[str, list] = {"time": [], "ram_force": [], "phi": []}
    for i in range(n_steps + 1):
        t = i * dt
        f = forces(c, q, v, t, ram=True)
        if i % stride == 0:
            out["time"].append(t)
            out["ram_force"].append(f.ram_force)
            out["phi"].append(f.phi)
        v = v + dt * f.gen * c.inv_mass
        q = q + dt * v
    return {k: np.asarray(val) for k, val in out.items()}
