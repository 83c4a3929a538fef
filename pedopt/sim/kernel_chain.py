"""Compiled engine, the chain: kinematics, mass matrix, loads, restraints and the solve.

The bodies form a planar chain (two translations, then one angle per body); the mass
matrix is built from its sparsity and factored per lane (Cholesky), as
:mod:`pedopt.sim.numpy_engine` does for the batch. The restraints' torques are the
piecewise-linear tables of :mod:`pedopt.sim.forces` through their segments, lane by lane.
"""

from __future__ import annotations

import math

import numpy as np

from pedopt.sim.jitcache import ensure_fresh_cache
from pedopt.sim.kernel_common import (
    _damping_slope,
    _damping_torque,
    _energy_extension,
    _energy_segment,
    _entry,
    _extension,
    _inline,
    _jit,
    _segment,
)
from pedopt.sim.types import WORK_DAMPING

# numba's cache sees edits to this file only; drop it when a module it imports changed
ensure_fresh_cache(__file__)


@_entry
def _chain_constants(m, inertia, cg_local, link_local):
    """The angle block's constant diagonal (rotations keep every length), mass beyond."""
    nb = m.shape[0]
    diag = np.empty(nb)
    tail = np.zeros(nb)
    acc = 0.0
    for j in range(nb - 1, -1, -1):
        diag[j] = inertia[j] + m[j] * (cg_local[j, 0] ** 2 + cg_local[j, 1] ** 2)
        if 1 <= j <= nb - 2:
            diag[j] += acc * (link_local[j - 1, 0] ** 2 + link_local[j - 1, 1] ** 2)
        tail[j] = acc
        acc += m[j]
    return diag, tail


@_inline
def _kinematics(q, v, cs, sn, links, parent, pv, rcg, link_local, cg_local, W):
    """Each body's trig, its parent point and that point's velocity, its CG offset."""
    nb = cs.shape[0]
    for b in range(nb):
        for w in range(W):
            cs[b, w] = math.cos(q[2 + b, w])
            sn[b, w] = math.sin(q[2 + b, w])
    for w in range(W):
        parent[0, 0, w] = parent[1, 0, w] = q[0, w]
        parent[0, 1, w] = parent[1, 1, w] = q[1, w]
        pv[0, 0, w] = pv[1, 0, w] = v[0, w]
        pv[0, 1, w] = pv[1, 1, w] = v[1, w]
    for k in range(1, nb - 1):
        for w in range(W):
            lu = cs[k, w] * link_local[k - 1, 0] - sn[k, w] * link_local[k - 1, 1]
            lw = sn[k, w] * link_local[k - 1, 0] + cs[k, w] * link_local[k - 1, 1]
            links[k - 1, 0, w] = lu
            links[k - 1, 1, w] = lw
            parent[k + 1, 0, w] = parent[k, 0, w] + lu
            parent[k + 1, 1, w] = parent[k, 1, w] + lw
            pv[k + 1, 0, w] = pv[k, 0, w] - v[2 + k, w] * lw
            pv[k + 1, 1, w] = pv[k, 1, w] + v[2 + k, w] * lu
    for b in range(nb):
        for w in range(W):
            rcg[b, 0, w] = cs[b, w] * cg_local[b, 0] - sn[b, w] * cg_local[b, 1]
            rcg[b, 1, w] = sn[b, w] * cg_local[b, 0] + cs[b, w] * cg_local[b, 1]


@_inline
def _mass_matrix(mm, m, tail, diag, mtot, rcg, links, W):
    """The lanes' mass matrices (only their structural non-zeros are written)."""
    nb = m.shape[0]
    # from the chain's sparsity (see numpy_engine.mass_matrix); its structural
    # zeros stay as they were set at the start
    for w in range(W):
        mm[0, 0, w] = mtot
        mm[1, 1, w] = mtot
        # a structural zero that _damping_implicit writes: cleared for the kinetic energy
        mm[2, 3, w] = mm[3, 2, w] = 0.0
    for j in range(nb):
        if 1 <= j <= nb - 2:
            for w in range(W):
                cu = -m[j] * rcg[j, 1, w] - tail[j] * links[j - 1, 1, w]
                cw = m[j] * rcg[j, 0, w] + tail[j] * links[j - 1, 0, w]
                mm[0, 2 + j, w] = mm[2 + j, 0, w] = cu
                mm[1, 2 + j, w] = mm[2 + j, 1, w] = cw
        else:
            for w in range(W):
                cu = -m[j] * rcg[j, 1, w]
                cw = m[j] * rcg[j, 0, w]
                mm[0, 2 + j, w] = mm[2 + j, 0, w] = cu
                mm[1, 2 + j, w] = mm[2 + j, 1, w] = cw
        for w in range(W):
            mm[2 + j, 2 + j, w] = diag[j]
        if j == 0 or j > nb - 2:
            continue
        for k in range(j + 1, nb):
            if k <= nb - 2:
                for w in range(W):
                    au = links[j - 1, 0, w]
                    aw = links[j - 1, 1, w]
                    val = m[k] * (au * rcg[k, 0, w] + aw * rcg[k, 1, w]) + tail[k] * (
                        au * links[k - 1, 0, w] + aw * links[k - 1, 1, w]
                    )
                    mm[2 + j, 2 + k, w] = mm[2 + k, 2 + j, w] = val
            else:
                for w in range(W):
                    au = links[j - 1, 0, w]
                    aw = links[j - 1, 1, w]
                    val = m[k] * (au * rcg[k, 0, w] + aw * rcg[k, 1, w])
                    mm[2 + j, 2 + k, w] = mm[2 + k, 2 + j, w] = val


@_inline
def _body_loads(bf, bt, wsum, m, v, links, rcg, parent, gravity, sa, sb, sc, W):
    """Each body's inertial and gravity force and torque about its parent point, and the
    weights' height sum (for gravity's work)."""
    nb = m.shape[0]
    # velocity-product (centripetal) forces and the weights, at the CGs
    for w in range(W):
        sa[w] = 0.0
        sb[w] = 0.0
        sc[w] = 0.0
    for b in range(nb):
        if b >= 2:
            for w in range(W):
                w2 = v[2 + b - 1, w] * v[2 + b - 1, w]
                sa[w] += w2 * links[b - 2, 0, w]
                sb[w] += w2 * links[b - 2, 1, w]
        for w in range(W):
            w2 = v[2 + b, w] * v[2 + b, w]
            fu = m[b] * (w2 * rcg[b, 0, w] + sa[w])
            fv = m[b] * (w2 * rcg[b, 1, w] + sb[w]) + m[b] * gravity
            bf[b, 0, w] = fu
            bf[b, 1, w] = fv
            bt[b, w] = rcg[b, 0, w] * fv - rcg[b, 1, w] * fu
            sc[w] += m[b] * (parent[b, 1, w] + rcg[b, 1, w])
    for w in range(W):
        wsum[w] = sc[w]


@_inline
def _generalised_forces(gen, bf, bt, links, sa, sb, W):
    """The bodies' loads as generalised forces of the chain's coordinates."""
    nb = bt.shape[0]
    for w in range(W):
        sa[w] = 0.0
        sb[w] = 0.0
    for b in range(nb):
        for w in range(W):
            sa[w] += bf[b, 0, w]
            sb[w] += bf[b, 1, w]
            gen[2 + b, w] = bt[b, w]
    for w in range(W):
        gen[0, w] = sa[w]
        gen[1, w] = sb[w]
        sa[w] = 0.0
        sb[w] = 0.0
    for b in range(nb - 1, 1, -1):
        k = b - 1  # link k carries every body beyond it
        for w in range(W):
            sa[w] += bf[b, 0, w]
            sb[w] += bf[b, 1, w]
            gen[2 + k, w] += links[k - 1, 0, w] * sb[w] - links[k - 1, 1, w] * sa[w]


@_inline
def _restraints(
    gen,
    phi,
    el,
    dm,
    q,
    v,
    lane_rx,
    lane_rslope,
    lane_damping,
    lane_limit,
    linear,
    rate_exp,
    ct,
    sa,
    sb,
    sc,
    sx,
    W,
):
    """Each joint's elastic torque, and its damping torque at the half step's rate
    (``v``, the velocities of the half step before), added to the generalised forces;
    ``ct`` gets the damping's slope for the implicit midpoint (:func:`_damping_implicit`)."""
    nj = phi.shape[0]
    K = lane_rx.shape[1]
    for k in range(nj):
        # forces.pwl_odd_with_slopes, through its segments, lane by lane
        for w in range(W):
            phi[k, w] = q[3 + k, w] - q[2 + k, w]
            sx[w] = np.abs(phi[k, w])
            sa[w] = 0.0 * sx[w]
            sb[w] = 0.0 * lane_rx[k, 0, w]
            sc[w] = 0.0 * sx[w]
        for p in range(K):
            for w in range(W):
                sc[w] = lane_rslope[k, p, w]
                sa[w] = _segment(sa[w], sx[w], sb[w], lane_rx[k, p, w], sc[w])
                sb[w] = lane_rx[k, p, w]
        for w in range(W):
            el[k, w] = np.sign(phi[k, w]) * _extension(sa[w], sx[w], sb[w], sc[w])
        if linear:  # (|rate| / inf) ** e = 1 ** e = 1 for every e: no power
            for w in range(W):
                rate = v[3 + k, w] - v[2 + k, w]
                dm[k, w] = _damping_torque(rate, lane_damping[k, w], lane_limit[k, w], 0.0)
                ct[k, w] = lane_damping[k, w]
        else:
            for w in range(W):
                rate = v[3 + k, w] - v[2 + k, w]
                dm[k, w] = _damping_torque(rate, lane_damping[k, w], lane_limit[k, w], rate_exp)
                ct[k, w] = _damping_slope(rate, lane_damping[k, w], lane_limit[k, w], rate_exp)
        for w in range(W):
            gen[2 + k, w] += el[k, w] + dm[k, w]
            gen[3 + k, w] -= el[k, w] + dm[k, w]


@_inline
def _damping_implicit(mm, ct, h, W):
    """Add h times the joints' damping slopes to the mass matrix (implicit midpoint).

    The damping torque at the step's time is that at the mean of the half steps'
    rates, D(rate) + D'(rate) h (a[3 + k] - a[2 + k]) with h = dt / 2: moved to the left
    of M a = gen, it adds h D' to the two joint coordinates' block. Unconditionally
    stable in the damping, and second order with the staggered velocities.
    """
    nj = ct.shape[0]
    for k in range(nj):
        for w in range(W):
            hc = h * ct[k, w]
            mm[2 + k, 2 + k, w] += hc
            mm[3 + k, 3 + k, w] += hc
            mm[2 + k, 3 + k, w] -= hc
            mm[3 + k, 2 + k, w] -= hc


@_inline
def _damping_midpoint(dm, ct, acc, h, W):
    """The damping torques at the step's time, from the solved accelerations."""
    nj = dm.shape[0]
    for k in range(nj):
        for w in range(W):
            dm[k, w] += ct[k, w] * h * (acc[3 + k, w] - acc[2 + k, w])


@_jit
def _stored_energy(mm, v, phi, lane_rx, lane_ry, kin, restraint_e, W):
    """Kinetic energy v . M v / 2 and the restraints' elastic energy, per lane."""
    d = v.shape[0]
    nj = phi.shape[0]
    K = lane_rx.shape[1]
    sa = np.empty(W)
    sb = np.empty(W)
    sc = np.empty(W)
    sx = np.empty(W)
    sy = np.empty(W)
    sz = np.empty(W)
    for w in range(W):
        sz[w] = 0.0
    for r in range(d):
        for w in range(W):
            sy[w] = 0.0
        for c in range(d):
            for w in range(W):
                sy[w] += mm[r, c, w] * v[c, w]
        for w in range(W):
            sz[w] += v[r, w] * sy[w]
    for w in range(W):
        kin[w] = 0.5 * sz[w]
        sz[w] = 0.0
    for k in range(nj):
        # forces.pwl_odd_energy, through its segments
        for w in range(W):
            sx[w] = np.abs(phi[k, w])
            sa[w] = 0.0 * sx[w]
            sb[w] = 0.0
            sy[w] = 0.0
            sc[w] = 0.0 * sx[w]
        for p in range(K):
            for w in range(W):
                sc[w] = (lane_ry[k, p, w] - sy[w]) / (lane_rx[k, p, w] - sb[w])
                sa[w] = _energy_segment(sa[w], sx[w], sb[w], lane_rx[k, p, w], sc[w])
                sb[w] = lane_rx[k, p, w]
                sy[w] = lane_ry[k, p, w]
        for w in range(W):
            sz[w] += _energy_extension(sa[w], sx[w], sb[w], sc[w])
    for w in range(W):
        restraint_e[w] = sz[w]


@_inline
def _solve(mm, lf, gen, acc, sa, W):
    """The lanes' accelerations: mm acc = gen, through mm's Cholesky factor."""
    d = mm.shape[0]
    # Cholesky factor of each lane's matrix (lf, lower triangle); its diagonal is
    # kept inverted so the solve multiplies; a non-positive pivot (only from a
    # corrupted state) gives NaN, which the divergence check catches
    for j in range(d):
        for w in range(W):
            sa[w] = mm[j, j, w]
        for k in range(j):
            for w in range(W):
                sa[w] -= lf[j, k, w] * lf[j, k, w]
        for w in range(W):
            lf[j, j, w] = 1.0 / math.sqrt(sa[w]) if sa[w] > 0.0 else math.nan
        for r in range(j + 1, d):
            for w in range(W):
                sa[w] = mm[r, j, w]
            for k in range(j):
                for w in range(W):
                    sa[w] -= lf[r, k, w] * lf[j, k, w]
            for w in range(W):
                lf[r, j, w] = sa[w] * lf[j, j, w]
    for r in range(d):
        for w in range(W):
            sa[w] = gen[r, w]
        for k in range(r):
            for w in range(W):
                sa[w] -= lf[r, k, w] * acc[k, w]
        for w in range(W):
            acc[r, w] = sa[w] * lf[r, r, w]
    for r in range(d - 1, -1, -1):
        for w in range(W):
            sa[w] = acc[r, w]
        for k in range(r + 1, d):
            for w in range(W):
                sa[w] -= lf[k, r, w] * acc[k, w]
        for w in range(W):
            acc[r, w] = sa[w] * lf[r, r, w]


@_inline
def _advance(q, v, qn, vn, acc, pvn, links, dt, W):
    """The step's new coordinates and velocities, and the parent points' new velocities."""
    d = q.shape[0]
    nb = pvn.shape[0]
    # semi-implicit Euler; work over the step is each force at its start times
    # the velocity the step produced (the contact's dissipative excess through
    # its per-body sums)
    for j in range(d):
        for w in range(W):
            vn[j, w] = v[j, w] + dt * acc[j, w]
            qn[j, w] = q[j, w] + dt * vn[j, w]
    for w in range(W):
        pvn[0, 0, w] = pvn[1, 0, w] = vn[0, w]
        pvn[0, 1, w] = pvn[1, 1, w] = vn[1, w]
    for k in range(1, nb - 1):
        for w in range(W):
            pvn[k + 1, 0, w] = pvn[k, 0, w] - vn[2 + k, w] * links[k - 1, 1, w]
            pvn[k + 1, 1, w] = pvn[k, 1, w] + vn[2 + k, w] * links[k - 1, 0, w]


@_inline
def _damping_work(work, dm, vn, dt, W):
    """The joints' damping work over the step."""
    nj = dm.shape[0]
    for k in range(nj):
        for w in range(W):
            work[WORK_DAMPING, w] += dt * dm[k, w] * (vn[3 + k, w] - vn[2 + k, w])
