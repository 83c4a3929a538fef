"""The numpy reference engine: the equations of motion vectorised over the batch.

The specimen is a planar chain of B rigid bodies; generalised coordinates per
design are ``q = (u, w of joint 0, theta_0..theta_{B-1})`` with absolute body
angles, so restraint angle ``phi_k = theta_{k+1} - theta_k``. Body 0 and body 1
hang from joint 0, body b >= 2 from joint b - 1. :func:`evaluate` gives the
accelerations and every measured quantity at a state; :func:`step` is the pure
semi-implicit (symplectic) Euler step, the "Euler" fixed step of the paper; :func:`run`
takes a prepared problem through its time loop (the stops, the divergence checks, the
recorded samples), as :func:`pedopt.sim.kernel.run` does for the compiled engine.
Force laws come from :mod:`pedopt.sim.forces`, the one place that defines them.

Work over a step is each force at the step's start times the velocity the step
produced (the displacement the integrator took), so the energy balance closes
to the integrator's accuracy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pedopt.sim import forces
from pedopt.sim.types import (
    DIVERGED,
    E_DAMPING_DISSIPATED,
    E_FRICTION_DISSIPATED,
    E_GRAVITY_WORK,
    E_KINETIC,
    E_RAM_WORK,
    E_RESTRAINT_ELASTIC,
    E_SKIN_DISSIPATED,
    E_SKIN_ELASTIC,
    E_SUPPORT_DISSIPATED,
    E_SUPPORT_ELASTIC,
    ENERGY_TERMS,
    STOPPED,
    WORK_DAMPING,
    WORK_FRICTION,
    WORK_RAM,
    WORK_SIZE,
    WORK_SKIN,
    WORK_SUPPORT,
    Problem,
    SimulationResult,
    segment_moment,
)


@dataclass(frozen=True)
class State:
    """Batch state: coordinates and velocities (N, 2 + B), step index, accumulated work."""

    q: np.ndarray
    v: np.ndarray  # the half step before the state's time (staggered, as leapfrog's)
    k: int
    work: np.ndarray  # (N, WORK_SIZE) J: ram work, then the four dissipations (WORK_*)
    acc: np.ndarray  # the previous step's accelerations, for the velocities at time k


def rotate(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rotate 2-vectors v (..., 2) by angles with cosines c and sines s (broadcast)."""
    u = c * v[..., 0] - s * v[..., 1]
    w = s * v[..., 0] + c * v[..., 1]
    # filled in place: np.stack costs more than the arithmetic on a design's few points
    out = np.empty(u.shape + (2,), dtype=np.result_type(u, w))
    out[..., 0] = u
    out[..., 1] = w
    return out


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def perp(a: np.ndarray) -> np.ndarray:
    return np.stack([-a[..., 1], a[..., 0]], axis=-1)


@dataclass(frozen=True)
class Pose:
    """Kinematics of a batch at coordinates q: trig, world links, parent points."""

    c: np.ndarray  # (N, B)
    s: np.ndarray
    links: np.ndarray  # (N, B - 2, 2) world link of body k = 1..B-2
    parent: np.ndarray  # (N, B, 2)


def pose(q: np.ndarray, link_local: np.ndarray) -> Pose:
    """Body angles' trig, world links and parent points for coordinates q (N, 2 + B)."""
    th = q[:, 2:]
    c, s = np.cos(th), np.sin(th)
    n, nb = th.shape
    parent = np.empty((n, nb, 2))
    parent[:, 0] = parent[:, 1] = q[:, 0:2]
    links = np.empty((n, max(nb - 2, 0), 2))
    for k in range(1, nb - 1):
        links[:, k - 1] = rotate(link_local[k - 1], c[:, k], s[:, k])
        parent[:, k + 1] = parent[:, k] + links[:, k - 1]
    return Pose(c, s, links, parent)


def parent_velocity(v: np.ndarray, ps: Pose) -> np.ndarray:
    """(N, B, 2) velocities of the parent points for velocities v."""
    n, nb = ps.c.shape
    pv = np.empty((n, nb, 2))
    pv[:, 0] = pv[:, 1] = v[:, 0:2]
    for k in range(1, nb - 1):
        pv[:, k + 1] = pv[:, k] + v[:, 2 + k, None] * perp(ps.links[:, k - 1])
    return pv


def point_velocity(pv: np.ndarray, v: np.ndarray, body: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Velocity of points at world offsets r (N, M, 2) from their bodies' parent points."""
    return pv[:, body] + v[:, 2 + body, None] * perp(r)


def mass_matrix(p: Problem, ps: Pose, rcg: np.ndarray) -> np.ndarray:
    """The (N, 2 + B, 2 + B) mass matrix of the chain at a pose."""
    m = p.rig.body_mass
    n, nb = ps.c.shape
    tail = np.concatenate([np.cumsum(m[::-1])[::-1][1:], [0.0]])  # mass beyond body j
    mm = np.zeros((n, nb + 2, nb + 2))
    mm[:, 0, 0] = mm[:, 1, 1] = m.sum()
    for j in range(nb):
        col = m[j] * perp(rcg[:, j])
        if 1 <= j <= nb - 2:
            col = col + tail[j] * perp(ps.links[:, j - 1])
        mm[:, 0:2, 2 + j] = col
        mm[:, 2 + j, 0:2] = col
        diag = p.rig.body_inertia[j] + m[j] * np.sum(p.cg_local[j] ** 2)
        if 1 <= j <= nb - 2:
            diag += tail[j] * np.sum(p.link_local[j - 1] ** 2)
        mm[:, 2 + j, 2 + j] = diag
        if j == 0 or j > nb - 2:
            continue
        a_j = ps.links[:, j - 1]
        for k in range(j + 1, nb):
            val = m[k] * np.sum(a_j * rcg[:, k], axis=-1)
            if k <= nb - 2:
                val = val + tail[k] * np.sum(a_j * ps.links[:, k - 1], axis=-1)
            mm[:, 2 + j, 2 + k] = mm[:, 2 + k, 2 + j] = val
    return mm


def generalised(p: Problem, ps: Pose, body_force: np.ndarray, body_torque: np.ndarray):
    """Generalised forces (N, 2 + B) from per-body forces and torques about parent points."""
    n, nb = ps.c.shape
    gen = np.zeros((n, nb + 2))
    gen[:, 0:2] = body_force.sum(axis=1)
    gen[:, 2:] = body_torque
    beyond = np.cumsum(body_force[:, ::-1], axis=1)[:, ::-1]  # sum over bodies >= b
    for k in range(1, nb - 1):
        gen[:, 2 + k] += cross(ps.links[:, k - 1], beyond[:, k + 1])
    return gen


def _contact(p: Problem, ps: Pose, pv, v, ram_w, ram_v, body_force, body_torque):
    """Impactor-surface facet contact: normal (with damping) and friction forces."""
    rig = p.rig
    n = v.shape[0]
    fb = rig.facet_body
    r_f = rotate(p.facet_local, ps.c[:, fb], ps.s[:, fb])
    pts = ps.parent[:, fb] + r_f
    vel = point_velocity(pv, v, fb, r_f)
    vel_rel = vel - np.stack([np.zeros(n), np.full(n, ram_v)], axis=-1)[:, None, :]
    area = rig.facet_area[None, :]
    radius = rig.nose_radius
    f_total = np.zeros_like(pts)
    elastic_e = np.zeros(n)
    max_pen = np.full(n, -np.inf)
    units, excess, tangential, engaged = [], [], [], []
    c_xs, c_sl = p.c_xs.T[:, :, None], p.c_slopes.T[:, :, None]
    P = p.c_xs.shape[1]
    for u_nose in rig.nose_u:
        d = pts - np.stack([np.full(n, u_nose), ram_w], axis=1)[:, None, :]
        dist = np.sqrt(np.sum(d * d, axis=-1))
        pen = radius - dist
        unit = d / dist[..., None]
        pen_rate = -np.sum(vel_rel * unit, axis=-1)
        f_el = forces.contact_elastic_force(pen, c_xs, c_sl, P, area)
        f_n = forces.contact_normal_force(f_el, pen, pen_rate, p.c_damping[:, None], area)
        tangent = perp(unit)
        slip = np.sum(vel_rel * tangent, axis=-1)
        f_t = forces.friction_force(slip, f_n, rig.contact_friction, rig.friction_velocity)
        f_total += f_n[..., None] * unit + f_t[..., None] * tangent
        elastic_e += np.sum(
            area
            * forces.pwl_energy(
                np.maximum(pen, 0.0), p.c_xs.T[:, :, None], p.c_ys.T[:, :, None], P
            ),
            axis=1,
        )
        units.append(unit)
        excess.append(f_n - f_el)
        tangential.append(f_t)
        engaged.append(np.any(f_n > 0.0, axis=1))
        # a facet past the nose axis (behind it, within its width) counts as deeper than
        # the radius, so an impactor that went through the surface is caught
        through = (d[..., 1] <= 0.0) & (np.abs(d[..., 0]) < radius)
        max_pen = np.maximum(max_pen, np.where(through, radius + dist, pen).max(axis=1))
    onehot = (fb[:, None] == np.arange(ps.c.shape[1])[None, :]).astype(float)
    body_force += np.einsum("nfd,fb->nbd", f_total, onehot)
    body_torque += np.einsum("nf,fb->nb", cross(r_f, f_total), onehot)
    # the grip: while a nose touches, the surface point under it is held axially
    gb = rig.grip_body
    r_g = rotate(p.grip_local, ps.c[:, gb], ps.s[:, gb])
    x = ps.parent[:, gb, 0] + r_g[..., 0] - p.grip_u0
    vel_g = point_velocity(pv, v, gb, r_g)[..., 0]
    on = np.stack(engaged, axis=1)
    grip = on * forces.axial_spring_force(x, vel_g, rig.grip_stiffness, rig.grip_damping, 0.0)
    grip_elastic = on * forces.axial_spring_force(x, 0.0 * x, rig.grip_stiffness, 0.0, 0.0)
    for k, b in enumerate(gb):
        f_g = np.stack([grip[:, k], np.zeros(n)], axis=-1)
        body_force[:, b] += f_g
        body_torque[:, b] += cross(r_g[:, k], f_g)
    elastic_e += np.sum(on * forces.axial_spring_energy(x, rig.grip_stiffness, 0.0), axis=1)
    return {
        "grip_r": r_g,
        "grip_excess": grip - grip_elastic,
        "contact_force": f_total,
        "facet_r": r_f,
        "skin_energy": elastic_e,
        "ram_force": f_total[..., 1].sum(axis=1),
        "axial_force": f_total[..., 0].sum(axis=1),
        "max_pen": max_pen,
        "contact_unit": units,
        "contact_excess": excess,
        "contact_tangential": tangential,
    }


def _supports(p: Problem, ps: Pose, pv, v, body_force, body_torque):
    """Support contacts: normal spring-damper, axial friction and axial springs."""
    rig = p.rig
    sb = rig.support_body
    r_s = rotate(p.support_local, ps.c[:, sb], ps.s[:, sb])
    axle = ps.parent[:, sb] + r_s
    vel = point_velocity(pv, v, sb, r_s)
    depth = axle[..., 1] + rig.roller_radius - rig.plate_w
    normal = forces.support_normal_force(
        depth, vel[..., 1], rig.normal_stiffness, rig.normal_damping, rig.bilateral
    )
    # a sliding roller is loaded at its contact point; a rolling one (or a bearing) at the axle
    lever = r_s + rig.friction_at_contact[None, :, None] * np.array([0.0, rig.roller_radius])
    slide = point_velocity(pv, v, sb, lever)[..., 0]
    friction = forces.friction_force(slide, np.abs(normal), rig.friction, rig.friction_velocity)
    x = axle[..., 0] - p.support_u0
    axial = forces.axial_spring_force(
        x, vel[..., 0], rig.axial_stiffness, rig.axial_damping, rig.axial_gap
    )
    for i, b in enumerate(sb):
        f_axle = np.stack([axial[:, i], -normal[:, i]], axis=-1)
        f_fric = np.stack([friction[:, i], np.zeros_like(friction[:, i])], axis=-1)
        body_force[:, b] += f_axle + f_fric
        body_torque[:, b] += cross(r_s[:, i], f_axle) + cross(lever[:, i], f_fric)
    elastic = forces.support_elastic_energy(
        depth, rig.normal_stiffness, rig.bilateral
    ) + forces.axial_spring_energy(x, rig.axial_stiffness, rig.axial_gap)
    return {
        "reaction": normal,
        "axle": axle,
        "support_r": r_s,
        "lever": lever,
        "friction": friction,
        "normal_excess": normal
        - forces.support_normal_force(depth, 0.0 * depth, rig.normal_stiffness, 0.0, rig.bilateral),
        "axial_excess": axial
        - forces.axial_spring_force(x, 0.0 * x, rig.axial_stiffness, 0.0, rig.axial_gap),
        "support_energy": elastic.sum(axis=1),
    }


def evaluate(
    p: Problem, q: np.ndarray, v_half: np.ndarray, k: int, acc_prev: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """Accelerations and every measured quantity at step k.

    ``v_half`` is the velocity of the half step before (what the step carries), and the
    velocity forces see is it plus half a step of the previous accelerations
    (second order). The joints' damping is the exception: it is implicit midpoint, the
    mean of the two half steps' rates, through its slope on the mass matrix's left side.
    """
    rig = p.rig
    m = rig.body_mass
    n, nb = q.shape[0], q.shape[1] - 2
    h = 0.5 * p.options.dt
    v = v_half if acc_prev is None else v_half + h * acc_prev
    ps = pose(q, p.link_local)
    pv = parent_velocity(v, ps)
    th_dot = v[:, 2:]
    rcg = rotate(p.cg_local, ps.c, ps.s)
    mm = mass_matrix(p, ps, rcg)
    ram_w = p.ram_w0 + p.ram_travel[k]
    ram_v = float(p.ram_velocity[k])

    body_force = np.zeros((n, nb, 2))
    body_torque = np.zeros((n, nb))
    # velocity-product (centripetal) terms enter as inertial forces at the CGs
    cen = th_dot[..., None] ** 2 * rcg
    path = np.zeros((n, 2))
    for b in range(2, nb):
        path = path + th_dot[:, b - 1, None] ** 2 * ps.links[:, b - 2]
        cen[:, b] += path
    inertial = m[None, :, None] * cen
    grav = np.zeros((nb, 2))
    grav[:, 1] = m * p.gravity
    applied = inertial + grav
    body_force += applied
    body_torque += cross(rcg, applied)

    contact = _contact(p, ps, pv, v, ram_w, ram_v, body_force, body_torque)
    support = _supports(p, ps, pv, v, body_force, body_torque)

    phi = q[:, 3:] - q[:, 2:-1]
    rate = v_half[:, 3:] - v_half[:, 2:-1]
    K = p.r_xs.shape[2]
    elastic, damping = forces.restraint_torque(
        phi,
        rate,
        np.moveaxis(p.r_xs, 2, 0),
        np.moveaxis(p.r_slopes, 2, 0),
        K,
        p.damping,
        p.rate_limit,
        p.options.rate_exponent,
    )
    total = elastic + damping
    gen = generalised(p, ps, body_force, body_torque)
    gen[:, 2:-1] += total
    gen[:, 3:] -= total
    slope = forces.damping_slope(rate, p.damping, p.rate_limit, p.options.rate_exponent)
    acc = np.linalg.solve(mm + h * damping_matrix(slope), gen[..., None])[..., 0]
    # the damping at the step's time: D(rate) + D'(rate) h (the rate's acceleration)
    damping = damping + slope * h * (acc[:, 3:] - acc[:, 2:-1])
    phi_dot = v[:, 3:] - v[:, 2:-1]
    arm = np.abs(rig.nose_u[[0, -1]][None, :] - support["axle"][..., 0])
    cg_w = ps.parent[..., 1] + rcg[..., 1]
    return {
        "acc": acc,
        "generalised": gen,  # at the half step's joint rates (before the implicit damping)
        "velocity": v,
        "mass_matrix": mm,
        "phi": phi,
        "phi_dot": phi_dot,
        "elastic": elastic,
        "damping": damping,
        "arm": arm,
        "cg_w": cg_w,
        "ram_v": ram_v,
        "pose": ps,
        **contact,
        **support,
    }


def damping_matrix(slope: np.ndarray) -> np.ndarray:
    """(N, 2 + B, 2 + B): the joints' (N, B - 1) damping slopes on their two angle
    coordinates."""
    n, nj = slope.shape
    out = np.zeros((n, nj + 3, nj + 3))
    for k in range(nj):
        i, j = 2 + k, 3 + k
        out[:, i, i] += slope[:, k]
        out[:, j, j] += slope[:, k]
        out[:, i, j] -= slope[:, k]
        out[:, j, i] -= slope[:, k]
    return out


def dissipation_power(p: Problem, f: dict[str, np.ndarray], v_next: np.ndarray) -> np.ndarray:
    """(N, WORK_SIZE) power of the step's forces over the velocities the step produced."""
    rig = p.rig
    ps = f["pose"]
    pv = parent_velocity(v_next, ps)
    n = v_next.shape[0]
    out = np.zeros((n, WORK_SIZE))
    out[:, WORK_RAM] = f["ram_force"] * f["ram_v"]
    out[:, WORK_DAMPING] = np.sum(f["damping"] * (v_next[:, 3:] - v_next[:, 2:-1]), axis=1)
    sb = rig.support_body
    slide = point_velocity(pv, v_next, sb, f["lever"])[..., 0]
    out[:, WORK_FRICTION] = -np.sum(f["friction"] * slide, axis=1)
    vel = point_velocity(pv, v_next, sb, f["support_r"])
    out[:, WORK_SUPPORT] = np.sum(
        f["normal_excess"] * vel[..., 1] - f["axial_excess"] * vel[..., 0], axis=1
    )
    # contact damping and friction, from each nose's normal and tangential directions
    fb = rig.facet_body
    vel_f = point_velocity(pv, v_next, fb, f["facet_r"])
    vel_f[..., 1] -= f["ram_v"]
    for unit, excess, f_t in zip(
        f["contact_unit"], f["contact_excess"], f["contact_tangential"], strict=True
    ):
        pen_rate = -np.sum(vel_f * unit, axis=-1)
        slip = np.sum(vel_f * perp(unit), axis=-1)
        out[:, WORK_SKIN] += np.sum(excess * pen_rate - f_t * slip, axis=1)
    vel_g = point_velocity(pv, v_next, rig.grip_body, f["grip_r"])[..., 0]
    out[:, WORK_SKIN] -= np.sum(f["grip_excess"] * vel_g, axis=1)
    return out


def step(p: Problem, s: State) -> tuple[State, dict[str, np.ndarray]]:
    """One leapfrog step (semi-implicit Euler on staggered velocities): the next state,
    and the evaluation it used."""
    f = evaluate(p, s.q, s.v, s.k, s.acc)
    dt = p.options.dt
    v1 = s.v + dt * f["acc"]
    q1 = s.q + dt * v1
    work = s.work + dt * dissipation_power(p, f, v1)
    return State(q1, v1, s.k + 1, work, f["acc"]), f


def _stored_energies(p: Problem, f: dict[str, np.ndarray], v: np.ndarray) -> np.ndarray:
    """(N, 4) restraint elastic, skin elastic, support elastic and kinetic energy."""
    K = p.r_xs.shape[2]
    xs_t, ys_t = np.moveaxis(p.r_xs, 2, 0), np.moveaxis(p.r_ys, 2, 0)
    kinetic = 0.5 * np.einsum("ni,nij,nj->n", v, f["mass_matrix"], v)
    restraint = forces.pwl_odd_energy(f["phi"], xs_t, ys_t, K).sum(axis=1)
    return np.column_stack([restraint, f["skin_energy"], f["support_energy"], kinetic])


def run(p: Problem, res: SimulationResult) -> SimulationResult:
    """Run the numpy engine on a prepared problem, filling ``res`` in place.

    ``res`` must come NaN-filled (``allocate(p)``): a design that ended leaves the samples
    after its end as they were. A design whose numbers overflow is flagged DIVERGED by the
    finiteness checks (as in the kernel); its floating-point warnings must not abort the
    batch (``-W error``).
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return _run(p, res)


def _run(p: Problem, res: SimulationResult) -> SimulationResult:
    o = p.options
    n = p.n_designs
    dt = o.dt
    zero = np.zeros_like(p.q0)
    state = State(p.q0.copy(), zero, 0, np.zeros((n, WORK_SIZE)), zero)
    active = np.ones(n, dtype=bool)
    prev_moment = np.full(n, -np.inf)
    prev_total = prev_elastic = np.zeros((n, p.n_bodies - 1))
    e0 = cg_w0 = tare = None
    for k in range(p.n_steps + 1):
        t = k * dt
        new, f = step(p, state)
        if k == 0:
            tare = f["reaction"].copy() if o.tare_load_cells else np.zeros_like(f["reaction"])
        reaction = f["reaction"] - tare
        moment = segment_moment(reaction, f["arm"], p.moment_support)
        record = k % p.record_every == 0
        if record:  # stored energies are only reported at recorded samples
            stored = _stored_energies(p, f, f["velocity"])
        if e0 is None:
            e0, cg_w0 = stored, f["cg_w"]

        total = f["elastic"] + f["damping"]
        crossing = active & (moment >= p.stop_moment) & (k > 0)
        if crossing.any():
            frac = (p.stop_moment - prev_moment) / (moment - prev_moment)
            frac = np.where(np.isfinite(frac), np.clip(frac, 0.0, 1.0), 1.0)
            w = frac[:, None]
            ix = np.flatnonzero(crossing)
            res.stop["time"][ix] = (t - (1 - frac) * dt)[ix]
            res.stop["deflection"][ix] = (
                p.ram_travel[max(k - 1, 0)] + frac * (p.ram_travel[k] - p.ram_travel[max(k - 1, 0)])
            )[ix]
            res.stop["moment"][ix] = p.stop_moment[ix]
            res.stop["restraint_total"][ix] = (prev_total + w * (total - prev_total))[ix]
            res.stop["restraint_elastic"][ix] = (prev_elastic + w * (f["elastic"] - prev_elastic))[
                ix
            ]
            res.status[ix] = STOPPED
            active &= ~crossing
        prev_moment, prev_total, prev_elastic = moment, total, f["elastic"]

        if record:
            s = k // p.record_every
            gravity_work = p.gravity * np.sum(p.rig.body_mass * (f["cg_w"] - cg_w0), axis=1)
            a = active | crossing
            W = state.work
            res.deflection[a, s] = p.ram_travel[k]
            res.ram_force[a, s] = f["ram_force"][a]
            res.support_force[a, s] = reaction.sum(axis=1)[a]
            res.axial_force[a, s] = f["axial_force"][a]
            res.reaction[a, s] = reaction[a]
            res.arm[a, s] = f["arm"][a]
            res.moment[a, s] = moment[a]
            res.angle[a, s] = f["phi"][a]
            res.elastic[a, s] = f["elastic"][a]
            res.damping[a, s] = f["damping"][a]
            d = stored - e0
            energy = np.empty((n, len(ENERGY_TERMS)))
            energy[:, E_RAM_WORK] = W[:, WORK_RAM]
            energy[:, E_GRAVITY_WORK] = gravity_work
            energy[:, E_RESTRAINT_ELASTIC] = d[:, 0]
            energy[:, E_SKIN_ELASTIC] = d[:, 1]
            energy[:, E_SUPPORT_ELASTIC] = d[:, 2]
            energy[:, E_KINETIC] = d[:, 3]
            energy[:, E_DAMPING_DISSIPATED] = W[:, WORK_DAMPING]
            energy[:, E_FRICTION_DISSIPATED] = W[:, WORK_FRICTION]
            energy[:, E_SUPPORT_DISSIPATED] = W[:, WORK_SUPPORT]
            energy[:, E_SKIN_DISSIPATED] = W[:, WORK_SKIN]
            res.energy[a, s] = energy[a]
        if k == p.n_steps or not active.any():
            break
        q1, v1 = new.q, new.v
        bad = ~(
            np.all(np.isfinite(q1), axis=1)
            & np.all(np.isfinite(v1), axis=1)
            & (np.max(np.abs(q1[:, 3:] - q1[:, 2:-1]), axis=1) < o.max_angle)
            & (np.max(np.abs(v1[:, 2:]), axis=1) < o.max_rate)
            & (f["max_pen"] < p.rig.nose_radius)
        )
        res.status[active & bad] = DIVERGED
        active &= ~bad
        keep = active[:, None]
        state = State(
            np.where(keep, q1, state.q),
            np.where(keep, v1, state.v),
            new.k,
            np.where(keep, new.work, state.work),
            np.where(keep, new.acc, state.acc),
        )
    return res
