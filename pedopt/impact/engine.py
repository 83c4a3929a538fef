"""The planar multibody step of a strike: named state, one force evaluation, pure step.

Every body has (y, z, phi) in maximal coordinates; joints are stiff penalty pins in the
frame of their proximal body A (shear along A's normal, axial along A's axis), so the
knee's latero-medial shear slider is the same law with a soft shear characteristic. The
force laws are those of :mod:`pedopt.sim.forces` (restraints, damping, facet contact,
supports, friction); this module only places them. Semi-implicit Euler: v += dt a, then
q += dt v. A :class:`Plan` lays out what a run's steps share once (a strike's time is
numpy's cost per call on small arrays, not arithmetic).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from pedopt.impact import injuries
from pedopt.impact.model import KNEE, ImpactModel
from pedopt.sim.forces import (
    damping_torque,
    friction_force,
    pwl_energy,
    pwl_odd_energy,
    support_elastic_energy,
    support_normal_force,
)

DT_S = 2e-5
"""Time step. The stiffest mode (a 2e7 N/m pin between the 0.37 kg L4 and the foot) has
omega dt ~ 0.3 at 2e-5 s, inside semi-implicit Euler's stability limit of 2. On the Table
4 strikes (the sedan, with and without its sharp lower ridge) 2e-5 and 1e-5 s give the
same fractures within 0.04 ms; 4e-5 s does not with the ridge (a fracture cascade of the
leg changes), so 2e-5 s is the largest step that converged. A test checks convergence."""


@dataclass(frozen=True)
class Options:
    """Switches for verification: each ``False`` removes one dissipation or event."""

    damping: bool = True
    friction: bool = True
    injuries: bool = True
    vehicle: bool = True
    anchor: bool = False  # the static solve's horizontal tie of the sole (no friction at rest)
    gravity: bool = True


@dataclass(frozen=True)
class State:
    """Everything that changes in a strike; trailing axis N designs."""

    t: float
    q: np.ndarray  # (B, 3, N) y, z, phi
    v: np.ndarray  # (B, 3, N)
    pmax: np.ndarray  # (P, N) deepest series penetration of each facet-band pair so far
    shift: np.ndarray  # (P, N) offset of the unloading curve from that deepest point
    broken: np.ndarray  # (J, N) bool: the joint is a post-fracture free joint
    t_fracture: np.ndarray  # (J, N) time of fracture, NaN while intact
    x_fracture: np.ndarray  # (J, N) |restraint moment| at the fracture (Nm)
    t_knee: np.ndarray  # (3, N) first time of the knee's angle, shear, coupled criterion
    x_knee: np.ndarray  # (3, N) the criterion's value then (rad, m, line sum)
    work: np.ndarray  # (N,) work done on the limb by the vehicle


@dataclass(frozen=True)
class Forces:
    """One evaluation: generalised forces and what the outputs and criteria need."""

    gen: np.ndarray  # (B, 3, N)
    phi: np.ndarray  # (J, N) joint angles phi_B - phi_A
    m_el: np.ndarray  # (J, N) elastic restraint moment
    m_d: np.ndarray  # (J, N) damping restraint moment
    shear: np.ndarray  # (J, N) joint shear displacement along A's normal
    axial: np.ndarray  # (J, N)
    pen: np.ndarray  # (P, N) series penetration, 0 when out of band or clear
    contact: np.ndarray  # (P, N) contact force magnitude (along -Y)
    shift: np.ndarray  # (P, N) the unloading shift after this instant
    ground: np.ndarray  # (S, N) ground normal force


def start_state(m: ImpactModel, q: np.ndarray | None = None) -> State:
    """At rest at ``q`` (default the model's start geometry), nothing broken."""
    n = m.n
    if q is None:
        q = np.repeat(m.q0[:, :, None], n, axis=2)
    j = m.ja.size
    return State(
        0.0,
        q.copy(),
        np.zeros_like(q),
        np.zeros((m.p_facet.size, n)),
        np.zeros((m.p_facet.size, n)),
        np.zeros((j, n), bool),
        np.full((j, n), np.nan),
        np.full((j, n), np.nan),
        np.full((3, n), np.nan),
        np.full((3, n), np.nan),
        np.zeros(n),
    )


def _cross(a, b) -> np.ndarray:
    """cross(a, b) = a_y b_z - a_z b_y of (y, z) pairs: the torque of force b at lever a."""
    return a[0] * b[1] - a[1] * b[0]


def _points(q: np.ndarray, v: np.ndarray, cs: tuple, body: np.ndarray, r: np.ndarray):
    """World position, velocity and lever ((y, z) pairs of (M, N)) of points r (M, 2).

    ``cs`` holds cos and sin of every body's angle (B, N), computed once per evaluation.
    """
    c, s = cs[0][body], cs[1][body]
    ry, rz = r[:, 0:1], r[:, 1:2]
    ly, lz = c * ry - s * rz, s * ry + c * rz
    w = v[body, 2]
    return (q[body, 0] + ly, q[body, 1] + lz), (v[body, 0] - w * lz, v[body, 1] + w * ly), (ly, lz)


def _apply(gen: np.ndarray, inc: np.ndarray, force: tuple, lever: tuple) -> None:
    """Add forces at levers ((y, z) pairs of (M, N)) to gen (B, 3, N); inc (B, M) says where."""
    gen[:, 0] += inc @ force[0]
    gen[:, 1] += inc @ force[1]
    gen[:, 2] += inc @ _cross(lever, force)


class _Table:
    """:func:`pedopt.sim.forces.pwl_with_slopes` of tables, their segments laid out once.

    The same clipped ramps summed in the same order (from ``0 * x``, then the extension),
    so the same bits, but each operation runs on all segments (and all tables) at once: a
    strike reads its tables every step on arrays of a few hundred numbers, where numpy's
    cost per call, not the arithmetic, sets the time. Tables (K, ...) of x's shape are read
    flat (no broadcasting), T of them from x (T, ...); a shared (K,) table (the knee
    slider's) is read against x (N,).
    """

    def __init__(self, tables: list[tuple[np.ndarray, np.ndarray]], n: int) -> None:
        def laid_out(rows: list[np.ndarray]) -> np.ndarray:
            return np.stack(rows).reshape(n, -1 if rows[0].ndim else 1)

        lo = [[0.0 * xs[0]] + [xs[k] for k in range(n - 1)] for xs, _ in tables]
        widths = [[xs[k] - x0[k] for k in range(n)] for (xs, _), x0 in zip(tables, lo, strict=True)]
        self.lo = np.concatenate([laid_out(x0) for x0 in lo], axis=1)
        self.width = np.concatenate([laid_out(w) for w in widths], axis=1)
        self.slopes = np.concatenate([laid_out(list(sl[:n])) for _, sl in tables], axis=1)
        self.last = np.concatenate([np.reshape(xs[n - 1], -1) for xs, _ in tables])
        self.slope_last = self.slopes[-1]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        flat = x.reshape(-1)
        ramps = flat - self.lo
        np.maximum(ramps, 0.0, out=ramps)
        np.minimum(ramps, self.width, out=ramps)
        np.multiply(self.slopes, ramps, out=ramps)
        acc = 0.0 * flat
        for ramp in ramps:  # in the table's order, as the sum of segments adds them
            np.add(acc, ramp, out=acc)
        return (acc + self.slope_last * np.maximum(flat - self.last, 0.0)).reshape(x.shape)


def contact_force(
    tables: tuple[_Table, _Table], pen: np.ndarray, pmax: np.ndarray, shift: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Series skin-band force with hysteresis, and the unloading shift if pen is a new max.

    On unloading from pmax the unloading curve is shifted by ``shift`` so that it passes
    through the loading curve's point at pmax (a permanent set of the front); the force
    never exceeds the loading curve. ``tables``: the loading and unloading tables (read
    together), and the unloading table read backwards (force -> pen). Returns (force,
    shift for a new maximum).
    """
    curves, unload_inv = tables
    x = np.empty((2,) + pen.shape)
    x[0] = pen
    np.maximum(np.subtract(pen, shift, out=x[1]), 0.0, out=x[1])
    f_load, f_unl = curves(x)
    loading = pen >= pmax
    force = (pen > 0) * np.where(loading, f_load, np.minimum(f_load, f_unl))
    new_shift = pen - unload_inv(f_load)
    return force, np.where(loading, new_shift, shift)


@dataclass(frozen=True)
class JointEnds:
    """What the joint laws read of each joint's points on its bodies A and B."""

    d: np.ndarray  # (2, 2, J, N): B's point minus A's, position then velocity, (y, z) each
    la: np.ndarray  # (2, J, N) (y, z) levers on A and on B
    lb: np.ndarray
    cs_a: np.ndarray  # (2, J, N) cos and sin of A's angle
    phi: np.ndarray  # (J, N) phi_B - phi_A
    rate: np.ndarray


def joint_forces(
    m: Any, q: np.ndarray, v: np.ndarray, cs: tuple, broken: np.ndarray, o: Options, gen: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Pins (the knee's a shear slider) and restraints of every joint, added to gen.

    ``m`` needs only the joint fields of :class:`ImpactModel` (the rig check passes a
    chain without a knee: ``slider`` < 0). Returns phi, elastic and damping moments,
    shear and axial displacements, each (J, N).
    """
    pa, va, la = _points(q, v, cs, m.ja, m.ra)
    pb, vb, lb = _points(q, v, cs, m.jb, m.rb)
    d = np.stack(((pb[0] - pa[0], pb[1] - pa[1]), (vb[0] - va[0], vb[1] - va[1])))
    phi, rate = q[m.jb, 2] - q[m.ja, 2], v[m.jb, 2] - v[m.ja, 2]
    cs_a = np.stack((cs[0][m.ja], cs[1][m.ja]))
    ends = JointEnds(d, np.stack(la), np.stack(lb), cs_a, phi, rate)
    return _joint_laws(m, ends, *_joint_tables(m), m.inc_a - m.inc_b, broken, o, gen)


def _joint_tables(m: Any) -> tuple[_Table, _Table | None]:
    """The restraints' loading tables and the knee slider's (None without a slider)."""
    restraint = _Table([(m.r_x, m.r_slope)], m.r_x.shape[0])
    slider = _Table([(m.shear_x, m.shear_s)], m.shear_x.size) if m.slider >= 0 else None
    return restraint, slider


def _joint_laws(
    m: Any,
    e: JointEnds,
    restraint: _Table,
    slider: _Table | None,
    inc_ab: np.ndarray,
    broken: np.ndarray,
    o: Options,
    gen: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """:func:`joint_forces` at the joints' points ``e``; ``inc_ab`` is m.inc_a - m.inc_b.

    Pairs of like terms (y and z, position and velocity, shear and axial) are computed
    as one array each, every term by the operations of its own formula.
    """
    d = e.d
    on_y, on_z = e.cs_a * m.axis[:, 0:1], e.cs_a * m.axis[:, 1:2]  # [c ay, s ay], [c az, s az]
    frame = np.empty((2,) + on_y.shape)  # A's normal nr, then its axis ax at the joint
    nr, ax = frame
    np.subtract(on_y[0], on_z[1], out=ax[0])  # c ay - s az
    np.add(on_y[1], on_z[0], out=ax[1])  # s ay + c az
    np.negative(ax[1], out=nr[0])
    nr[1] = ax[0]
    along = d[:, None] * frame[None]  # (position, velocity) x (nr, ax) x (y, z)
    rel = along[:, :, 0] + along[:, :, 1]  # [[shear, axial], [their rates]]
    b = broken
    any_broken = b.any()
    k = np.where(b, m.res_k, m.pin_k) if any_broken else m.pin_k
    c = (np.where(b, m.res_c, m.pin_c) if any_broken else m.pin_c) * o.damping
    f = k * rel[0] + c * rel[1]  # [shear force, axial force]
    if slider is not None:
        j = m.slider
        shear_j = rel[0, 0, j]
        slide = np.sign(shear_j) * slider(np.abs(shear_j))  # pwl_odd_with_slopes
        f[0, j] = np.where(b[j], f[0, j], slide + m.shear_c * o.damping * rel[1, 0, j])
    f_on_a = f[0] * nr + f[1] * ax  # (y, z)
    # the forces at zero lever (the levers' torques follow below)
    gen[:, 0] += inc_ab @ f_on_a[0]
    gen[:, 1] += inc_ab @ f_on_a[1]
    # torques: levers on A and B, and d x F on A as the law lives in A's frame (zero for
    # an isotropic pin); each lever x F as _cross: l_y F_z - l_z F_y
    moments = np.empty((3,) + f_on_a.shape)
    for i, lev in enumerate((e.la, d[0], e.lb)):
        np.multiply(lev, f_on_a[::-1], out=moments[i])
    cross = moments[:, 0] - moments[:, 1]
    gen[:, 2] += m.inc_a @ (cross[0] + cross[1]) - m.inc_b @ cross[2]

    phi, rate = e.phi, e.rate
    m_el = np.sign(phi) * restraint(np.abs(phi))  # pwl_odd_with_slopes
    m_d = damping_torque(rate, m.r_c, m.r_limit, m.exponent)
    if not o.damping:  # on, the factor is 1 and would change no bit
        m_d = m_d * o.damping
    if any_broken:  # a fractured joint keeps only the residual soft-tissue restraint
        m_el = np.where(b, m.res_bend_k * phi, m_el)
        m_d = np.where(b, m.res_bend_c * rate * o.damping, m_d)
    torque = m_el + m_d
    gen[:, 2] += m.inc_a @ torque - m.inc_b @ torque
    return phi, m_el, m_d, rel[0, 0], rel[0, 1]


class Plan:
    """One model's evaluations under one set of options, with what they share derived once.

    A strike evaluates its model thousands of times on arrays of a few hundred numbers,
    where numpy's cost per call, not the arithmetic, sets the time: so the tables, the
    lever columns, the band limits of each facet and the gravity load are laid out here
    once, and the joints' ends, the sole and the skin facets are placed together (one
    gather, one set of operations). Each value is computed by the same operations in the
    same order as the laws place them point set by point set, so the bits do not change.
    """

    def __init__(self, m: ImpactModel, o: Options) -> None:
        self.m, self.o = m, o
        nj, ns = m.ja.size, m.sole.shape[0]
        foot = np.full(ns, m.n_bodies - 1)
        self.vehicle = bool(o.vehicle and m.p_facet.size)
        bodies, levers = [m.ja, m.jb, foot], [m.ra, m.rb, m.sole]
        if self.vehicle:
            bodies.append(m.f_body[m.p_facet])
            levers.append(m.f_r[m.p_facet])
            self.band_lo = m.band_lo[m.p_band, None]
            self.band_hi = m.band_hi[m.p_band, None]
            # the bands' faces at t = 0 (the front moves along -Y at the set speed)
            self.face0 = (m.y_front0 + m.band_offset)[m.p_band, None]
            k = m.load_x.shape[0]
            self.contact = (
                _Table([(m.load_x, m.load_s), (m.unl_x, m.unl_s)], k),
                _Table([(m.unl_y, m.unl_inv_s)], k),
            )
        self.body = np.concatenate(bodies)
        r = np.concatenate(levers)
        self.ry, self.rz = r[:, 0:1], r[:, 1:2]
        self.a, self.b = slice(0, nj), slice(nj, 2 * nj)
        self.sole, self.facets = slice(2 * nj, 2 * nj + ns), slice(2 * nj + ns, None)
        self.joint_tables = _joint_tables(m)
        self.inc_ab = m.inc_a - m.inc_b
        self.gen0 = np.zeros((m.n_bodies, 3, m.n))
        if o.gravity:
            self.gen0[:, 1] += (m.mass * m.gravity)[:, None]
        if o.anchor:
            self.sole_rest = sole_rest_y(m, foot)[:, None]

    def evaluate(self, s: State) -> Forces:
        """All forces at state s (the one place the laws are applied)."""
        m, o = self.m, self.o
        q, v = s.q, s.v
        n = q.shape[-1]
        gen = self.gen0.copy()

        # every point: world position, velocity and lever of r in its body's frame
        body = self.body
        angle = q[:, 2]
        turn = np.empty((2,) + angle.shape)
        np.cos(angle, out=turn[0])
        np.sin(angle, out=turn[1])
        cs = turn.take(body, 1)  # (2, M, N)
        qt, vt = q.transpose(1, 0, 2).take(body, 1), v.transpose(1, 0, 2).take(body, 1)
        on_y, on_z = cs * self.ry, cs * self.rz  # [c ry, s ry], [c rz, s rz]
        lever = np.empty_like(cs)
        np.subtract(on_y[0], on_z[1], out=lever[0])  # c ry - s rz
        np.add(on_y[1], on_z[0], out=lever[1])  # s ry + c rz
        spun = vt[2] * lever  # [w ly, w lz]
        pv = np.empty((4,) + cs.shape[1:])  # y, z, then their velocities
        np.add(qt[:2], lever, out=pv[:2])
        np.subtract(vt[0], spun[1], out=pv[2])
        np.add(vt[1], spun[0], out=pv[3])

        a, b = self.a, self.b
        d = (pv[:, b] - pv[:, a]).reshape((2, 2) + pv[:, a].shape[1:])
        ends = JointEnds(
            d, lever[:, a], lever[:, b], cs[:, a], qt[2, b] - qt[2, a], vt[2, b] - vt[2, a]
        )
        phi, m_el, m_d, shear, axial = _joint_laws(
            m, ends, *self.joint_tables, self.inc_ab, s.broken, o, gen
        )

        # ground under the sole: unilateral penalty and regularised Coulomb friction
        so = self.sole
        depth, sink = pv[1, so], pv[3, so]
        normal = support_normal_force(depth, sink, m.ground_k, m.ground_c * o.damping, False)
        if o.anchor:
            tangent = -m.ground_k * (pv[0, so] - self.sole_rest)
        else:
            tangent = friction_force(pv[2, so], normal, m.mu * o.friction, m.v_reg)
        gen[-1, 0] += tangent.sum(0)
        gen[-1, 1] -= normal.sum(0)
        gen[-1, 2] += _cross((lever[0, so], lever[1, so]), (tangent, -normal)).sum(0)

        # vehicle bands against the skin facets (series skin + band law, hysteresis)
        if self.vehicle:
            fa = self.facets
            height = -pv[1, fa]
            inband = (height >= self.band_lo) & (height <= self.band_hi)
            pen = np.maximum(pv[0, fa] - (self.face0 - m.speed * s.t), 0.0) * inband
            force, shift = contact_force(self.contact, pen, s.pmax, s.shift)
            gen[:, 0] -= m.inc_pair @ force
            gen[:, 2] += m.inc_pair @ (lever[1, fa] * force)  # cross(lever, (-F, 0)) = lever_z F
        else:
            pen = force = shift = np.zeros((m.p_facet.size, n))
        return Forces(gen, phi, m_el, m_d, shear, axial, pen, force, shift, normal)

    def step(self, s: State, dt: float) -> tuple[State, Forces]:
        """One semi-implicit Euler step; the forces of the step's start come back too."""
        m, o = self.m, self.o
        f = self.evaluate(s)
        v = s.v + dt * f.gen * m.inv_mass
        q = s.q + dt * v
        marks = (s.broken, s.t_fracture, s.x_fracture, s.t_knee, s.x_knee)
        if o.injuries:
            marks = injuries.update(m, f, *marks, s.t)
        work = s.work + dt * m.speed * f.contact.sum(0) if o.vehicle else s.work
        pmax = np.maximum(s.pmax, f.pen)
        return State(s.t + dt, q, v, pmax, f.shift, *marks, work), f


def evaluate(m: ImpactModel, s: State, o: Options) -> Forces:
    """All forces at state s (:meth:`Plan.evaluate`; a run of many keeps one plan)."""
    return Plan(m, o).evaluate(s)


def sole_rest_y(m: ImpactModel, foot: np.ndarray) -> np.ndarray:
    """The sole points' Y in the start geometry (where the static solve ties them)."""
    lever = m.sole
    return m.q0[foot, 0] + lever[:, 0]


def step(m: ImpactModel, s: State, dt: float, o: Options) -> tuple[State, Forces]:
    """One semi-implicit Euler step (:meth:`Plan.step`; a run of many keeps one plan)."""
    return Plan(m, o).step(s, dt)


def energy(m: ImpactModel, s: State, o: Options) -> dict[str, np.ndarray]:
    """Energy terms (N,) of an intact, hysteresis-free model: kinetic, potential, work."""
    mm = 1.0 / m.inv_mass
    kinetic = 0.5 * (mm * s.v**2).sum(axis=(0, 1))
    gravity = -(m.mass[:, None] * m.gravity * s.q[:, 1]).sum(0) if o.gravity else 0.0
    f = evaluate(m, s, replace(o, damping=False))
    pin = 0.5 * m.pin_k * (f.shear**2 + f.axial**2)
    pin[KNEE] = 0.5 * m.pin_k * f.axial[KNEE] ** 2 + pwl_odd_energy(
        f.shear[KNEE], m.shear_x, m.shear_y, m.shear_x.size
    )
    restraint = pwl_odd_energy(f.phi, m.r_x, m.r_y, m.r_x.shape[0])
    foot = np.full(m.sole.shape[0], m.n_bodies - 1)
    cs = (np.cos(s.q[:, 2]), np.sin(s.q[:, 2]))
    ps, _, _ = _points(s.q, s.v, cs, foot, m.sole)
    ground = support_elastic_energy(ps[1], m.ground_k, False).sum(0)
    contact = pwl_energy(f.pen, m.load_x, m.load_y, m.load_x.shape[0]).sum(0)
    stored = pin.sum(0) + restraint.sum(0) + ground + contact
    return {
        "kinetic": kinetic,
        "potential": gravity + stored,
        "work": s.work,
        "total": kinetic + gravity + stored - s.work,
    }
