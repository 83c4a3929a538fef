"""Frozen copy of the compiled kernel as it was before issue 14, for the bench only.

``pedopt bench`` runs it back to back with :mod:`pedopt.sim.kernel`, interleaved, so
the speed-up of the current kernel is a ratio measured in the same run on the same
machine. It lives in the repository, not in the shipped package: :mod:`pedopt.bench`
loads it from this file when the checkout has it. Its physics is the same as the numpy
reference's (it passed the same verification tests at commit 13dd7d6); do not edit its
arithmetic (it left ``pedopt/sim/`` unchanged but for this docstring and its cache guard).
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is a core dependency; the numpy engine still works without it
    import numba
except ImportError:  # pragma: no cover - exercised only on broken installs
    numba = None

from pedopt.sim import forces, types
from pedopt.sim.jitcache import ensure_fresh_cache
from pedopt.sim.types import DIVERGED, STOPPED, Problem, SimulationResult

# Slots of the per-step measurement vector ``out`` (one design, one step).
OUT_REACTION = 0  # 2 slots: proximal, distal support normal force
OUT_ARM = 2  # 2 slots: dynamic moment arms
OUT_RAM_FORCE = 4  # impactor force along w
OUT_AXIAL_FORCE = 5  # axial (u) component of the contact forces
OUT_SKIN_ENERGY = 6  # elastic energy in the contact (skin or pad)
OUT_SUPPORT_ENERGY = 7  # elastic energy in the support springs
OUT_MAX_PEN = 8  # deepest facet penetration (beyond the radius: through the surface)
OUT_WEIGHT_W = 9  # sum of m_b * w_cg_b (gravity work)
OUT_SIZE = 10

# Slots of the accumulated work vector (J), as numpy_engine.State.work.
WORK_RAM, WORK_DAMPING, WORK_FRICTION, WORK_SUPPORT, WORK_SKIN = 0, 1, 2, 3, 4
WORK_SIZE = 5

# Columns of the stop record.
STOP_TIME, STOP_DEFLECTION, STOP_MOMENT = 0, 1, 2  # then J totals, then J elastic torques

# numba's cache sees edits to this file only; drop it when forces.py or types.py changed
# (named here: outside the package, the guard cannot find the pedopt modules on its own)
ensure_fresh_cache(__file__, [forces.__file__, types.__file__])


def available() -> bool:
    """True when the compiled engine can be used."""
    return numba is not None


if numba is not None:
    # numpy error model: a division by zero gives inf/NaN (caught by the divergence
    # checks) instead of a per-division Python exception check
    _jit = numba.njit(cache=True, error_model="numpy")
    # inlined into the time loop: no call overhead
    _inline = numba.njit(cache=True, inline="always", error_model="numpy")
    _pwl_energy = forces.pwl_energy
    _pwl_odd = forces.pwl_odd_with_slopes
    _pwl_odd_energy = forces.pwl_odd_energy
    _damping_torque = forces.damping_torque
    _contact_elastic = forces.contact_elastic_force
    _contact_normal = forces.contact_normal_force
    _friction = forces.friction_force
    _support_normal = forces.support_normal_force
    _support_energy = forces.support_elastic_energy
    _axial_force = forces.axial_spring_force
    _axial_energy = forces.axial_spring_energy

    @_inline
    def _solve(a, b, x, n):
        """Solve the SPD system a x = b (n x n) by Cholesky; a is overwritten.

        The factor's diagonal is stored inverted, so the solve multiplies instead of
        dividing; a non-positive pivot (only from a corrupted state) gives NaN, which
        the divergence check then catches.
        """
        for j in range(n):
            s = a[j, j]
            for k in range(j):
                s -= a[j, k] * a[j, k]
            inv = 1.0 / math.sqrt(s) if s > 0.0 else math.nan
            a[j, j] = inv
            for i in range(j + 1, n):
                s = a[i, j]
                for k in range(j):
                    s -= a[i, k] * a[j, k]
                a[i, j] = s * inv
        for i in range(n):
            s = b[i]
            for k in range(i):
                s -= a[i, k] * x[k]
            x[i] = s * a[i, i]
        for i in range(n - 1, -1, -1):
            s = x[i]
            for k in range(i + 1, n):
                s -= a[k, i] * x[k]
            x[i] = s * a[i, i]

    @_inline
    def _pose(q, link_local, cs, sn, links, parent, nb):
        """Body trig, world links and parent points of coordinates q."""
        for b in range(nb):
            cs[b] = math.cos(q[2 + b])
            sn[b] = math.sin(q[2 + b])
        parent[0, 0] = parent[1, 0] = q[0]
        parent[0, 1] = parent[1, 1] = q[1]
        for k in range(1, nb - 1):
            lu = cs[k] * link_local[k - 1, 0] - sn[k] * link_local[k - 1, 1]
            lw = sn[k] * link_local[k - 1, 0] + cs[k] * link_local[k - 1, 1]
            links[k - 1, 0] = lu
            links[k - 1, 1] = lw
            parent[k + 1, 0] = parent[k, 0] + lu
            parent[k + 1, 1] = parent[k, 1] + lw

    @_inline
    def _parent_velocity(v, links, pv, nb):
        pv[0, 0] = pv[1, 0] = v[0]
        pv[0, 1] = pv[1, 1] = v[1]
        for k in range(1, nb - 1):
            pv[k + 1, 0] = pv[k, 0] - v[2 + k] * links[k - 1, 1]
            pv[k + 1, 1] = pv[k, 1] + v[2 + k] * links[k - 1, 0]

    @_jit
    def _theta_diagonal(m, inertia, cg_local, link_local):
        """Constant diagonal of the angle block (rotations keep every length)."""
        nb = m.shape[0]
        diag = np.empty(nb)
        tail = 0.0
        for j in range(nb - 1, -1, -1):
            diag[j] = inertia[j] + m[j] * (cg_local[j, 0] ** 2 + cg_local[j, 1] ** 2)
            if 1 <= j <= nb - 2:
                diag[j] += tail * (link_local[j - 1, 0] ** 2 + link_local[j - 1, 1] ** 2)
            tail += m[j]
        return diag

    @_inline
    def _mass_matrix(mm, m, tail, diag, rcg, links, nb):
        """The chain's mass matrix from its sparsity (see numpy_engine.mass_matrix)."""
        mtot = tail[0] + m[0]
        d = nb + 2
        for i in range(d):
            for j in range(d):
                mm[i, j] = 0.0
        mm[0, 0] = mtot
        mm[1, 1] = mtot
        for j in range(nb):
            cu = -m[j] * rcg[j, 1]
            cw = m[j] * rcg[j, 0]
            if 1 <= j <= nb - 2:
                cu -= tail[j] * links[j - 1, 1]
                cw += tail[j] * links[j - 1, 0]
            mm[0, 2 + j] = mm[2 + j, 0] = cu
            mm[1, 2 + j] = mm[2 + j, 1] = cw
            mm[2 + j, 2 + j] = diag[j]
            if j == 0 or j > nb - 2:
                continue
            au = links[j - 1, 0]
            aw = links[j - 1, 1]
            for k in range(j + 1, nb):
                val = m[k] * (au * rcg[k, 0] + aw * rcg[k, 1])
                if k <= nb - 2:
                    val += tail[k] * (au * links[k - 1, 0] + aw * links[k - 1, 1])
                mm[2 + j, 2 + k] = mm[2 + k, 2 + j] = val

    @_jit
    def _kinetic(v, mm, d):
        e = 0.0
        for i in range(d):
            row = 0.0
            for j in range(d):
                row += mm[i, j] * v[j]
            e += v[i] * row
        return 0.5 * e

    @numba.njit(cache=True, parallel=True, error_model="numpy")
    def _run(
        q0,
        ram_w0,
        support_u0,
        rxs,
        rys,
        rslopes,
        damping,
        rate_limits,
        cxs,
        cys,
        cslopes,
        c_damping,
        stops,
        m,
        inertia,
        cg_local,
        link_local,
        facet_local,
        facet_range,
        facet_area,
        support_local,
        support_body,
        grip_local,
        grip_body,
        grip_u0,
        nose_u,
        plate_w,
        friction,
        at_contact,
        k_axial,
        c_axial,
        gap_axial,
        scalars,
        bilateral,
        travel,
        velocity,
        n_steps,
        every,
        support,
        rate_exp,
        max_angle,
        max_rate,
        tare,
        r_defl,
        r_force,
        r_support,
        r_axial,
        r_reac,
        r_arm,
        r_mom,
        r_ang,
        r_el,
        r_dmp,
        r_en,
        status,
        stop_out,
    ):
        n = q0.shape[0]
        nb = m.shape[0]
        nj = nb - 1
        d = nb + 2
        nf = facet_local.shape[0]
        nk = nose_u.shape[0]
        K = rxs.shape[2]
        P = cxs.shape[1]
        (
            radius,
            roller_radius,
            k_normal,
            c_normal,
            v_reg,
            mu_contact,
            k_grip,
            c_grip,
            gravity,
            dt,
        ) = scalars
        diag = _theta_diagonal(m, inertia, cg_local, link_local)
        tail = np.zeros(nb)
        acc_m = 0.0
        for j in range(nb - 1, -1, -1):
            tail[j] = acc_m
            acc_m += m[j]
        for i in numba.prange(n):
            q = q0[i].copy()
            v = np.zeros(d)
            qn = np.zeros(d)
            vn = np.zeros(d)
            out = np.zeros(OUT_SIZE)
            mm = np.zeros((d, d))
            gen = np.zeros(d)
            acc = np.zeros(d)
            cs = np.zeros(nb)
            sn = np.zeros(nb)
            links = np.zeros((max(nb - 2, 1), 2))
            parent = np.zeros((nb, 2))
            pv = np.zeros((nb, 2))
            pvn = np.zeros((nb, 2))
            rcg = np.zeros((nb, 2))
            bf = np.zeros((nb, 2))
            bt = np.zeros(nb)
            phi = np.zeros(nj)
            phid = np.zeros(nj)
            el = np.zeros(nj)
            dm = np.zeros(nj)
            fr = np.zeros((nf, 2))  # facet offsets from their parent points
            unit = np.zeros((nk, nf, 2))
            excess = np.zeros((nk, nf))
            ftan = np.zeros((nk, nf))
            s_r = np.zeros((2, 2))
            s_lever = np.zeros((2, 2))
            s_fric = np.zeros(2)
            s_nex = np.zeros(2)
            s_aex = np.zeros(2)
            g_r = np.zeros((nk, 2))
            g_ex = np.zeros(nk)
            touching = np.zeros(nk, dtype=np.bool_)
            work = np.zeros(WORK_SIZE)
            e0 = np.zeros(4)
            wsum0 = 0.0
            tare0 = 0.0
            tare1 = 0.0
            prev_m = -math.inf
            prev_tot = np.zeros(nj)
            prev_el = np.zeros(nj)
            active = True
            for step in range(n_steps + 1):
                t = step * dt
                ram_w = ram_w0[i] + travel[step]
                ram_v = velocity[step]
                record = step % every == 0
                # ---------------------------------------------------------- kinematics
                _pose(q, link_local, cs, sn, links, parent, nb)
                _parent_velocity(v, links, pv, nb)
                for b in range(nb):
                    rcg[b, 0] = cs[b] * cg_local[b, 0] - sn[b] * cg_local[b, 1]
                    rcg[b, 1] = sn[b] * cg_local[b, 0] + cs[b] * cg_local[b, 1]
                _mass_matrix(mm, m, tail, diag, rcg, links, nb)
                # ---------------------------------------------------------- inertia, gravity
                pu = 0.0
                pw = 0.0
                wsum = 0.0
                for b in range(nb):
                    if b >= 2:
                        w2 = v[2 + b - 1] * v[2 + b - 1]
                        pu += w2 * links[b - 2, 0]
                        pw += w2 * links[b - 2, 1]
                    w2 = v[2 + b] * v[2 + b]
                    fu = m[b] * (w2 * rcg[b, 0] + pu)
                    fw = m[b] * (w2 * rcg[b, 1] + pw) + m[b] * gravity
                    bf[b, 0] = fu
                    bf[b, 1] = fw
                    bt[b] = rcg[b, 0] * fw - rcg[b, 1] * fu
                    wsum += m[b] * (parent[b, 1] + rcg[b, 1])
                # ---------------------------------------------------------- contact
                ram_force = 0.0
                axial_force = 0.0
                skin_energy = 0.0
                max_pen = -math.inf
                for kn in range(nk):
                    touching[kn] = False
                for b in range(nb):
                    c = cs[b]
                    s_ = sn[b]
                    fbu = 0.0
                    fbw = 0.0
                    tb = 0.0
                    for f in range(facet_range[b], facet_range[b + 1]):
                        ru = c * facet_local[f, 0] - s_ * facet_local[f, 1]
                        rw = s_ * facet_local[f, 0] + c * facet_local[f, 1]
                        fr[f, 0] = ru
                        fr[f, 1] = rw
                        for kn in range(nk):
                            excess[kn, f] = 0.0
                            ftan[kn, f] = 0.0
                            du = parent[b, 0] + ru - nose_u[kn]
                            if du >= radius or du <= -radius:
                                continue  # beside the nose: cannot touch it or pass its axis
                            dw = parent[b, 1] + rw - ram_w
                            d2 = du * du + dw * dw
                            if dw > 0.0 and d2 >= radius * radius:
                                continue  # clear of the nose: no force, not past its axis
                            dist = math.sqrt(d2)
                            pen = radius - dist
                            depth = radius + dist if dw <= 0.0 else pen
                            if depth > max_pen:
                                max_pen = depth
                            if pen <= 0.0:
                                continue
                            nu = du / dist
                            nw = dw / dist
                            unit[kn, f, 0] = nu
                            unit[kn, f, 1] = nw
                            vu = pv[b, 0] - v[2 + b] * rw
                            vw = pv[b, 1] + v[2 + b] * ru - ram_v
                            rate = -(vu * nu + vw * nw)
                            f_el = _contact_elastic(pen, cxs[i], cslopes[i], P, facet_area[f])
                            f_n = _contact_normal(f_el, pen, rate, c_damping[i], facet_area[f])
                            slip = -vu * nw + vw * nu
                            f_t = _friction(slip, f_n, mu_contact, v_reg)
                            excess[kn, f] = f_n - f_el
                            ftan[kn, f] = f_t
                            if f_n > 0.0:
                                touching[kn] = True
                            fu = f_n * nu - f_t * nw
                            fw = f_n * nw + f_t * nu
                            fbu += fu
                            fbw += fw
                            tb += ru * fw - rw * fu
                            if record:
                                skin_energy += facet_area[f] * _pwl_energy(pen, cxs[i], cys[i], P)
                    bf[b, 0] += fbu
                    bf[b, 1] += fbw
                    bt[b] += tb
                    ram_force += fbw
                    axial_force += fbu
                # the grip: while a nose touches, the surface point under it is held axially
                for kn in range(nk):
                    b = grip_body[kn]
                    ru = cs[b] * grip_local[kn, 0] - sn[b] * grip_local[kn, 1]
                    rw = sn[b] * grip_local[kn, 0] + cs[b] * grip_local[kn, 1]
                    g_r[kn, 0] = ru
                    g_r[kn, 1] = rw
                    g_ex[kn] = 0.0
                    if not touching[kn]:
                        continue
                    x = parent[b, 0] + ru - grip_u0[i, kn]
                    vu = pv[b, 0] - v[2 + b] * rw
                    fg = _axial_force(x, vu, k_grip, c_grip, 0.0)
                    g_ex[kn] = fg - _axial_force(x, 0.0, k_grip, 0.0, 0.0)
                    bf[b, 0] += fg
                    bt[b] -= rw * fg
                    if record:
                        skin_energy += _axial_energy(x, k_grip, 0.0)
                # ---------------------------------------------------------- supports
                support_energy = 0.0
                for j in range(2):
                    b = support_body[j]
                    ru = cs[b] * support_local[j, 0] - sn[b] * support_local[j, 1]
                    rw = sn[b] * support_local[j, 0] + cs[b] * support_local[j, 1]
                    s_r[j, 0] = ru
                    s_r[j, 1] = rw
                    vu = pv[b, 0] - v[2 + b] * rw
                    vw = pv[b, 1] + v[2 + b] * ru
                    depth = parent[b, 1] + rw + roller_radius - plate_w[j]
                    fn = _support_normal(depth, vw, k_normal, c_normal, bilateral)
                    s_nex[j] = fn - _support_normal(depth, 0.0, k_normal, 0.0, bilateral)
                    lu = ru
                    lw = rw + roller_radius if at_contact[j] else rw
                    s_lever[j, 0] = lu
                    s_lever[j, 1] = lw
                    slide = pv[b, 0] - v[2 + b] * lw
                    ft = _friction(slide, abs(fn), friction[j], v_reg)
                    s_fric[j] = ft
                    x = parent[b, 0] + ru - support_u0[i, j]
                    fa = _axial_force(x, vu, k_axial[j], c_axial[j], gap_axial[j])
                    s_aex[j] = fa - _axial_force(x, 0.0, k_axial[j], 0.0, gap_axial[j])
                    bf[b, 0] += fa + ft
                    bf[b, 1] -= fn
                    bt[b] += ru * -fn - rw * fa + (-lw * ft)
                    out[OUT_REACTION + j] = fn
                    nose = nose_u[0] if j == 0 else nose_u[nk - 1]
                    out[OUT_ARM + j] = abs(nose - (parent[b, 0] + ru))
                    if record:
                        support_energy += _support_energy(depth, k_normal, bilateral)
                        support_energy += _axial_energy(x, k_axial[j], gap_axial[j])
                # ---------------------------------------------------------- generalised forces
                gu = 0.0
                gw = 0.0
                for b in range(nb):
                    gu += bf[b, 0]
                    gw += bf[b, 1]
                    gen[2 + b] = bt[b]
                gen[0] = gu
                gen[1] = gw
                bu = 0.0
                bw = 0.0
                for b in range(nb - 1, 1, -1):
                    bu += bf[b, 0]
                    bw += bf[b, 1]
                    k = b - 1  # link k carries every body beyond it
                    gen[2 + k] += links[k - 1, 0] * bw - links[k - 1, 1] * bu
                for k in range(nj):
                    phi[k] = q[3 + k] - q[2 + k]
                    phid[k] = v[3 + k] - v[2 + k]
                    el[k] = _pwl_odd(phi[k], rxs[i, k], rslopes[i, k], K)
                    dm[k] = _damping_torque(phid[k], damping[i, k], rate_limits[i, k], rate_exp)
                    gen[2 + k] += el[k] + dm[k]
                    gen[3 + k] -= el[k] + dm[k]
                out[OUT_RAM_FORCE] = ram_force
                out[OUT_AXIAL_FORCE] = axial_force
                out[OUT_SKIN_ENERGY] = skin_energy
                out[OUT_SUPPORT_ENERGY] = support_energy
                out[OUT_MAX_PEN] = max_pen
                out[OUT_WEIGHT_W] = wsum
                kin = _kinetic(v, mm, d) if record else 0.0
                _solve(mm, gen, acc, d)
                # ---------------------------------------------------------- measurements
                if step == 0 and tare:
                    tare0 = out[OUT_REACTION]
                    tare1 = out[OUT_REACTION + 1]
                r0 = out[OUT_REACTION] - tare0
                r1 = out[OUT_REACTION + 1] - tare1
                if support == 0:
                    mom = r0 * out[OUT_ARM]
                elif support == 1:
                    mom = r1 * out[OUT_ARM + 1]
                else:
                    mom = 0.5 * (r0 * out[OUT_ARM] + r1 * out[OUT_ARM + 1])
                restraint_e = 0.0
                if record:
                    for k in range(nj):
                        restraint_e += _pwl_odd_energy(phi[k], rxs[i, k], rys[i, k], K)
                if step == 0:
                    e0[0] = restraint_e
                    e0[1] = skin_energy
                    e0[2] = support_energy
                    e0[3] = kin
                    wsum0 = wsum
                crossing = active and mom >= stops[i] and step > 0
                if crossing:
                    frac = (stops[i] - prev_m) / (mom - prev_m)
                    if not math.isfinite(frac):
                        frac = 1.0
                    frac = min(max(frac, 0.0), 1.0)
                    stop_out[i, STOP_TIME] = t - (1.0 - frac) * dt
                    stop_out[i, STOP_DEFLECTION] = travel[step - 1] + frac * (
                        travel[step] - travel[step - 1]
                    )
                    stop_out[i, STOP_MOMENT] = stops[i]
                    for k in range(nj):
                        tot = el[k] + dm[k]
                        stop_out[i, 3 + k] = prev_tot[k] + frac * (tot - prev_tot[k])
                        stop_out[i, 3 + nj + k] = prev_el[k] + frac * (el[k] - prev_el[k])
                    status[i] = STOPPED
                prev_m = mom
                for k in range(nj):
                    prev_tot[k] = el[k] + dm[k]
                    prev_el[k] = el[k]
                if record and (active or crossing):
                    s = step // every
                    r_defl[i, s] = travel[step]
                    r_force[i, s] = ram_force
                    r_support[i, s] = r0 + r1
                    r_axial[i, s] = axial_force
                    r_reac[i, s, 0] = r0
                    r_reac[i, s, 1] = r1
                    r_arm[i, s, 0] = out[OUT_ARM]
                    r_arm[i, s, 1] = out[OUT_ARM + 1]
                    r_mom[i, s] = mom
                    for k in range(nj):
                        r_ang[i, s, k] = phi[k]
                        r_el[i, s, k] = el[k]
                        r_dmp[i, s, k] = dm[k]
                    r_en[i, s, 0] = work[WORK_RAM]
                    r_en[i, s, 1] = gravity * (wsum - wsum0)
                    r_en[i, s, 2] = restraint_e - e0[0]
                    r_en[i, s, 3] = skin_energy - e0[1]
                    r_en[i, s, 4] = support_energy - e0[2]
                    r_en[i, s, 5] = kin - e0[3]
                    r_en[i, s, 6] = work[WORK_DAMPING]
                    r_en[i, s, 7] = work[WORK_FRICTION]
                    r_en[i, s, 8] = work[WORK_SUPPORT]
                    r_en[i, s, 9] = work[WORK_SKIN]
                if crossing:
                    active = False
                if step == n_steps or not active:
                    break
                # ---------------------------------------------------------- integrate
                for j in range(d):
                    vn[j] = v[j] + dt * acc[j]
                    qn[j] = q[j] + dt * vn[j]
                # work over the step: its forces times the velocities it produced
                _parent_velocity(vn, links, pvn, nb)
                work[WORK_RAM] += dt * ram_force * ram_v
                for k in range(nj):
                    work[WORK_DAMPING] += dt * dm[k] * (vn[3 + k] - vn[2 + k])
                for j in range(2):
                    b = support_body[j]
                    slide = pvn[b, 0] - vn[2 + b] * s_lever[j, 1]
                    work[WORK_FRICTION] -= dt * s_fric[j] * slide
                    vu = pvn[b, 0] - vn[2 + b] * s_r[j, 1]
                    vw = pvn[b, 1] + vn[2 + b] * s_r[j, 0]
                    work[WORK_SUPPORT] += dt * (s_nex[j] * vw - s_aex[j] * vu)
                for b in range(nb):
                    for f in range(facet_range[b], facet_range[b + 1]):
                        vu = pvn[b, 0] - vn[2 + b] * fr[f, 1]
                        vw = pvn[b, 1] + vn[2 + b] * fr[f, 0] - ram_v
                        for kn in range(nk):
                            if excess[kn, f] == 0.0 and ftan[kn, f] == 0.0:
                                continue
                            nu = unit[kn, f, 0]
                            nw = unit[kn, f, 1]
                            rate = -(vu * nu + vw * nw)
                            slip = -vu * nw + vw * nu
                            work[WORK_SKIN] += dt * (excess[kn, f] * rate - ftan[kn, f] * slip)
                for kn in range(nk):
                    b = grip_body[kn]
                    vu = pvn[b, 0] - vn[2 + b] * g_r[kn, 1]
                    work[WORK_SKIN] -= dt * g_ex[kn] * vu
                bad = max_pen >= radius
                for j in range(d):
                    if not (math.isfinite(qn[j]) and math.isfinite(vn[j])):
                        bad = True
                for k in range(nj):
                    if abs(qn[3 + k] - qn[2 + k]) >= max_angle:
                        bad = True
                for j in range(2, d):
                    if abs(vn[j]) >= max_rate:
                        bad = True
                if bad:
                    status[i] = DIVERGED
                    break
                for j in range(d):
                    q[j] = qn[j]
                    v[j] = vn[j]


def run(p: Problem, res: SimulationResult) -> SimulationResult:
    """Run the compiled engine on a prepared problem, filling ``res`` in place."""
    rig = p.rig
    o = p.options
    nj = p.n_bodies - 1
    stop_out = np.full((p.n_designs, 3 + 2 * nj), np.nan)
    if np.any(np.diff(rig.facet_body) < 0):
        raise ValueError("rig facets must be grouped by body (facet_body sorted) for the kernel")
    scalars = (
        float(rig.nose_radius),
        float(rig.roller_radius),
        float(rig.normal_stiffness),
        float(rig.normal_damping),
        float(rig.friction_velocity),
        float(rig.contact_friction),
        float(rig.grip_stiffness),
        float(rig.grip_damping),
        float(p.gravity),
        float(o.dt),
    )
    _run(
        np.ascontiguousarray(p.q0),
        np.ascontiguousarray(p.ram_w0),
        p.support_u0,
        p.r_xs,
        p.r_ys,
        p.r_slopes,
        p.damping,
        p.rate_limit,
        p.c_xs,
        p.c_ys,
        p.c_slopes,
        p.c_damping,
        p.stop_moment,
        rig.body_mass,
        rig.body_inertia,
        np.ascontiguousarray(p.cg_local),
        np.ascontiguousarray(p.link_local.reshape(-1, 2)),
        p.facet_local,
        # facet_body sorted: hand the kernel each body's [start, end) facet range
        np.searchsorted(rig.facet_body, np.arange(p.n_bodies + 1)).astype(np.int64),
        np.ascontiguousarray(rig.facet_area),
        p.support_local,
        rig.support_body.astype(np.int64),
        p.grip_local,
        rig.grip_body.astype(np.int64),
        p.grip_u0,
        np.ascontiguousarray(rig.nose_u),
        np.ascontiguousarray(rig.plate_w),
        np.ascontiguousarray(rig.friction),
        np.ascontiguousarray(rig.friction_at_contact),
        np.ascontiguousarray(rig.axial_stiffness),
        np.ascontiguousarray(rig.axial_damping),
        np.ascontiguousarray(rig.axial_gap),
        scalars,
        bool(rig.bilateral),
        p.ram_travel,
        p.ram_velocity,
        p.n_steps,
        p.record_every,
        p.moment_support,
        float(o.rate_exponent),
        float(o.max_angle),
        float(o.max_rate),
        bool(o.tare_load_cells),
        res.deflection,
        res.ram_force,
        res.support_force,
        res.axial_force,
        res.reaction,
        res.arm,
        res.moment,
        res.angle,
        res.elastic,
        res.damping,
        res.energy,
        res.status,
        stop_out,
    )
    res.stop["time"] = stop_out[:, STOP_TIME]
    res.stop["deflection"] = stop_out[:, STOP_DEFLECTION]
    res.stop["moment"] = stop_out[:, STOP_MOMENT]
    res.stop["restraint_total"] = stop_out[:, 3 : 3 + nj]
    res.stop["restraint_elastic"] = stop_out[:, 3 + nj : 3 + 2 * nj]
    return res
