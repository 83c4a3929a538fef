"""Compiled engine: the equations of :mod:`pedopt.sim.numpy_engine`, a block of designs at once.

Designs run in blocks of :data:`LANES` "lanes". Every per-design quantity is stored
with the lane innermost, and each phase of the step is a loop over the lanes that
repeats, lane by lane, the reference arithmetic in the reference's order. So a
design's numbers do not depend on the block it runs in or on its neighbours (a
diverging lane is frozen and never touches the others), and the batch equals its
designs one by one to the last bit. The facet contact, most of the work, is one
branch-free loop over the lanes that LLVM turns into SIMD instructions (a block of one
lane vectorises it over the facets instead, and sums in facet order). Only facets
that can touch a nose before the bodies move :data:`WINDOW_MARGIN` are visited; the
window is rebuilt when they have.

numba compiles the force laws of :mod:`pedopt.sim.forces` from the same source the
numpy engine uses (piecewise-linear tables through their segment functions); only
the chain kinematics are written out here. Tests hold this engine to the numpy
reference within 1e-9 relative.
"""

from __future__ import annotations

import math
import os
import threading

import numpy as np

try:  # numba is a core dependency; the numpy engine still works without it
    import numba
except ImportError:  # pragma: no cover - exercised only on broken installs
    numba = None

from pedopt.sim import forces
from pedopt.sim.jitcache import ensure_fresh_cache
from pedopt.sim.types import DIVERGED, STOPPED, Problem, SimulationResult

LANES = 16  # designs per block (four AVX2 registers of doubles per lane loop)
LANE_TOKEN = (0,) * LANES  # its length tells numba the lane count at compile time
TABLE_SLOTS = 3  # contact-table segments in the vector loop (skins have 3); longer: 8, 16...
WINDOW_MARGIN = 1.0e-3  # m: facets this far from touching a nose stay out of the loop

# Slots of the accumulated work (J), as numpy_engine.State.work.
WORK_RAM, WORK_DAMPING, WORK_FRICTION, WORK_SUPPORT, WORK_SKIN = 0, 1, 2, 3, 4
WORK_SIZE = 5

# Columns of the stop record.
STOP_TIME, STOP_DEFLECTION, STOP_MOMENT = 0, 1, 2  # then J totals, then J elastic torques

# Slots of the facet workspace, each one value per lane: the body whose facets are in
# the loop (trig, parent point and its velocity, angular velocity), the lane's ram, its
# contact damping, the sums the facets add to, then the contact tables.
(
    F_COS,
    F_SIN,
    F_PU,
    F_PW,
    F_VU,
    F_VW,
    F_OMEGA,
    F_RAM_W,
    F_DAMPING,
    F_FORCE_U,
    F_FORCE_W,
    F_TORQUE,
    F_EXCESS_U,
    F_EXCESS_W,
    F_EXCESS_T,
    F_MAX_PEN,
    F_ENERGY,
    F_TOUCH,
) = range(18)
F_TABLES = 18  # then PM slots each of xs, force slopes, energy slopes (see run)

# A one-lane block takes its facets CHUNK at a time (see _facet_pass_one); the rows
# of its chunk scratch hold each facet's share of the sums.
CHUNK = 16
FT_DEPTH, FT_TOUCH, FT_FU, FT_FV, FT_TORQUE, FT_XU, FT_XV, FT_XT = range(8)
FT_ROWS = 8

# numba's cache sees edits to this file only; drop it when forces.py or types.py changed
ensure_fresh_cache(__file__)


def available() -> bool:
    """True when the compiled engine can be used."""
    return numba is not None


if numba is not None:
    # numpy error model: a division by zero gives inf/NaN (caught by the divergence
    # checks) instead of a per-division Python exception check
    _options = dict(cache=True, error_model="numpy")
    # called only from compiled code: no Python or C entry points to build
    _jit = numba.njit(**_options, no_cpython_wrapper=True, no_cfunc_wrapper=True)

    def _law(func):
        # a law of forces.py compiled for scalars; small, so LLVM inlines it where called
        return _jit(func)

    _segment = _law(forces.pwl_segment)
    _extension = _law(forces.pwl_extension)
    _energy_segment = _law(forces.pwl_energy_segment)
    _energy_extension = _law(forces.pwl_energy_extension)
    _damping_torque = _law(forces.damping_torque)
    _contact_normal = _law(forces.contact_normal_force)
    _friction = _law(forces.friction_force)
    _support_normal = _law(forces.support_normal_force)
    _support_energy = _law(forces.support_elastic_energy)
    _axial_force = _law(forces.axial_spring_force)
    _axial_energy = _law(forces.axial_spring_energy)

    # ------------------------------------------------------------------ facet contact

    @_jit
    def _facet_pass(
        fw,
        lanes,
        tslots,
        mode,
        facet_local,
        facet_area,
        lo,
        hi,
        nose,
        radius,
        ram_v,
        mu,
        v_reg,
    ):
        """Facets lo..hi of the body in the workspace against one nose, in every lane.

        The loop over the lanes is branch-free with every workspace access at a fixed
        offset, so LLVM vectorises it. A facet beside the nose or clear of it (as the
        reference skips it) and a facet out of contact add exactly nothing. The length
        of ``mode`` (a compile-time constant) leaves out what is exactly 0 in a block:
        0, no contact damping, no friction and no negative table slope (so the normal
        force is the elastic one and nothing dissipates); 1, everything.
        """
        W = len(lanes)
        PM = len(tslots)
        full = len(mode) == 1  # a compile-time constant
        r2 = radius * radius
        cx = F_TABLES * W
        cs = (F_TABLES + PM) * W
        for f in range(lo, hi):
            a0 = facet_local[f, 0]
            a1 = facet_local[f, 1]
            area = facet_area[f]
            for w in range(W):
                c = fw[F_COS * W + w]
                s = fw[F_SIN * W + w]
                ru = c * a0 - s * a1
                rw = s * a0 + c * a1
                du = fw[F_PU * W + w] + ru - nose
                dw = fw[F_PW * W + w] + rw - fw[F_RAM_W * W + w]
                d2 = du * du + dw * dw
                skip = (du >= radius) | (du <= -radius) | ((dw > 0.0) & (d2 >= r2))
                dist = math.sqrt(d2)
                pen = radius - dist
                # past the nose axis counts as deeper than the radius: through the surface
                depth = radius + dist if dw <= 0.0 else pen
                deepest = fw[F_MAX_PEN * W + w]
                fw[F_MAX_PEN * W + w] = depth if (not skip) & (depth > deepest) else deepest
                on = (not skip) & (pen > 0.0)
                nu = du / dist
                nw = dw / dist
                # forces.contact_elastic_force: the table at max(pen, 0), times the area;
                # the leading zero-width segments of a short table add exactly 0
                x = np.maximum(pen, 0.0)
                acc = 0.0 * x
                x0 = 0.0 * fw[cx + w]
                slope = 0.0 * x
                for k in range(PM):
                    slope = fw[cs + k * W + w]
                    x1 = fw[cx + k * W + w]
                    acc = _segment(acc, x, x0, x1, slope)
                    x0 = x1
                f_el = _extension(acc, x, x0, slope) * area
                if full:
                    vu = fw[F_VU * W + w] - fw[F_OMEGA * W + w] * rw
                    vw = fw[F_VW * W + w] + fw[F_OMEGA * W + w] * ru - ram_v
                    rate = -(vu * nu + vw * nw)
                    f_n = _contact_normal(f_el, pen, rate, fw[F_DAMPING * W + w], area)
                    slip = -vu * nw + vw * nu
                    f_t = _friction(slip, f_n, mu, v_reg)
                else:
                    f_n = _contact_normal(f_el, pen, 0.0, 0.0, area)
                    f_t = 0.0
                excess = f_n - f_el  # the dissipative part of the normal force
                fu = f_n * nu - f_t * nw
                fv = f_n * nw + f_t * nu
                xu = excess * nu - f_t * nw
                xv = excess * nw + f_t * nu
                fu = fu if on else 0.0
                fv = fv if on else 0.0
                xu = xu if on else 0.0
                xv = xv if on else 0.0
                touched = fw[F_TOUCH * W + w]
                fw[F_TOUCH * W + w] = 1.0 if on & (f_n > 0.0) else touched
                fw[F_FORCE_U * W + w] += fu
                fw[F_FORCE_W * W + w] += fv
                fw[F_TORQUE * W + w] += ru * fv - rw * fu
                if full:
                    fw[F_EXCESS_U * W + w] += xu
                    fw[F_EXCESS_W * W + w] += xv
                    fw[F_EXCESS_T * W + w] += ru * xv - rw * xu

    @_jit
    def _facet_energy(fw, lanes, tslots, facet_local, facet_area, lo, hi, noses, radius):
        """Elastic energy of the contact of facets lo..hi, added to the lanes' F_ENERGY."""
        W = len(lanes)
        PM = len(tslots)
        cx = F_TABLES * W
        ce = (F_TABLES + 2 * PM) * W
        r2 = radius * radius
        for f in range(lo, hi):
            a0 = facet_local[f, 0]
            a1 = facet_local[f, 1]
            area = facet_area[f]
            for kn in range(noses.shape[0]):
                nose = noses[kn]
                for w in range(W):
                    c = fw[F_COS * W + w]
                    s = fw[F_SIN * W + w]
                    ru = c * a0 - s * a1
                    rw = s * a0 + c * a1
                    du = fw[F_PU * W + w] + ru - nose
                    dw = fw[F_PW * W + w] + rw - fw[F_RAM_W * W + w]
                    d2 = du * du + dw * dw
                    skip = (du >= radius) | (du <= -radius) | ((dw > 0.0) & (d2 >= r2))
                    pen = radius - math.sqrt(d2)
                    on = (not skip) & (pen > 0.0)
                    # forces.pwl_energy(pen, xs, ys, n), with its slopes taken once per design
                    acc = 0.0 * pen
                    x0 = 0.0
                    slope = 0.0 * pen
                    for k in range(PM):
                        slope = fw[ce + k * W + w]
                        x1 = fw[cx + k * W + w]
                        acc = _energy_segment(acc, pen, x0, x1, slope)
                        x0 = x1
                    e = area * _energy_extension(acc, pen, x0, slope)
                    fw[F_ENERGY * W + w] += e if on else 0.0

    @_jit
    def _facet_pass_one(fw, tslots, mode, fpad, chunk, lo, hi, nose, radius, ram_v, mu, v_reg):
        """:func:`_facet_pass` for a block of one lane, vectorised over the facets instead.

        Facets go :data:`CHUNK` at a time. The first loop is :func:`_facet_pass`'s
        arithmetic, facet by facet with no sum across facets, into the rows of
        ``chunk`` (an array of its own: stores into ``fw``, which the loop reads, would
        keep LLVM from vectorising it); the second adds each facet's share in facet
        order, as the lane loop does: the same numbers to the last bit. ``fpad`` holds
        the facets' local coordinates and areas, padded by a chunk.
        """
        PM = len(tslots)
        full = len(mode) == 1  # a compile-time constant
        r2 = radius * radius
        c = fw[F_COS]
        s = fw[F_SIN]
        pu = fw[F_PU]
        pw = fw[F_PW]
        ram_w = fw[F_RAM_W]
        vu0 = fw[F_VU]
        vw0 = fw[F_VW]
        omega = fw[F_OMEGA]
        damping = fw[F_DAMPING]
        for f0 in range(lo, hi, CHUNK):
            for j in range(CHUNK):
                a0 = fpad[0, f0 + j]
                a1 = fpad[1, f0 + j]
                area = fpad[2, f0 + j]
                ru = c * a0 - s * a1
                rw = s * a0 + c * a1
                du = pu + ru - nose
                dw = pw + rw - ram_w
                d2 = du * du + dw * dw
                skip = (du >= radius) | (du <= -radius) | ((dw > 0.0) & (d2 >= r2))
                dist = math.sqrt(d2)
                pen = radius - dist
                depth = radius + dist if dw <= 0.0 else pen
                on = (not skip) & (pen > 0.0)
                nu = du / dist
                nw = dw / dist
                x = np.maximum(pen, 0.0)
                acc = 0.0 * x
                x0 = 0.0 * fw[F_TABLES]
                slope = 0.0 * x
                for k in range(PM):
                    slope = fw[F_TABLES + PM + k]
                    x1 = fw[F_TABLES + k]
                    acc = _segment(acc, x, x0, x1, slope)
                    x0 = x1
                f_el = _extension(acc, x, x0, slope) * area
                if full:
                    vu = vu0 - omega * rw
                    vw = vw0 + omega * ru - ram_v
                    rate = -(vu * nu + vw * nw)
                    f_n = _contact_normal(f_el, pen, rate, damping, area)
                    slip = -vu * nw + vw * nu
                    f_t = _friction(slip, f_n, mu, v_reg)
                else:
                    f_n = _contact_normal(f_el, pen, 0.0, 0.0, area)
                    f_t = 0.0
                excess = f_n - f_el
                fu = f_n * nu - f_t * nw
                fv = f_n * nw + f_t * nu
                xu = excess * nu - f_t * nw
                xv = excess * nw + f_t * nu
                fu = fu if on else 0.0
                fv = fv if on else 0.0
                xu = xu if on else 0.0
                xv = xv if on else 0.0
                chunk[FT_DEPTH * CHUNK + j] = depth if not skip else -math.inf
                chunk[FT_TOUCH * CHUNK + j] = 1.0 if on & (f_n > 0.0) else 0.0
                chunk[FT_FU * CHUNK + j] = fu
                chunk[FT_FV * CHUNK + j] = fv
                chunk[FT_TORQUE * CHUNK + j] = ru * fv - rw * fu
                if full:
                    chunk[FT_XU * CHUNK + j] = xu
                    chunk[FT_XV * CHUNK + j] = xv
                    chunk[FT_XT * CHUNK + j] = ru * xv - rw * xu
            for j in range(min(CHUNK, hi - f0)):
                depth = chunk[FT_DEPTH * CHUNK + j]
                deepest = fw[F_MAX_PEN]
                fw[F_MAX_PEN] = depth if depth > deepest else deepest
                fw[F_TOUCH] = 1.0 if chunk[FT_TOUCH * CHUNK + j] != 0.0 else fw[F_TOUCH]
                fw[F_FORCE_U] += chunk[FT_FU * CHUNK + j]
                fw[F_FORCE_W] += chunk[FT_FV * CHUNK + j]
                fw[F_TORQUE] += chunk[FT_TORQUE * CHUNK + j]
                if full:
                    fw[F_EXCESS_U] += chunk[FT_XU * CHUNK + j]
                    fw[F_EXCESS_W] += chunk[FT_XV * CHUNK + j]
                    fw[F_EXCESS_T] += chunk[FT_XT * CHUNK + j]

    @_jit
    def _facets(
        fw,
        W,
        tslots,
        mode,
        facet_local,
        facet_area,
        lo,
        hi,
        nose,
        radius,
        ram_v,
        mu,
        v_reg,
        fpad,
        chunk,
    ):
        """:func:`_facet_pass` compiled for the block's lane count and mode (0 or 1); one
        lane runs :func:`_facet_pass_one`."""
        if W == LANES:
            if mode == 0:
                _facet_pass(
                    fw,
                    LANE_TOKEN,
                    tslots,
                    (),
                    facet_local,
                    facet_area,
                    lo,
                    hi,
                    nose,
                    radius,
                    ram_v,
                    mu,
                    v_reg,
                )
            else:
                _facet_pass(
                    fw,
                    LANE_TOKEN,
                    tslots,
                    (0,),
                    facet_local,
                    facet_area,
                    lo,
                    hi,
                    nose,
                    radius,
                    ram_v,
                    mu,
                    v_reg,
                )
        elif mode == 0:
            _facet_pass_one(fw, tslots, (), fpad, chunk, lo, hi, nose, radius, ram_v, mu, v_reg)
        else:
            _facet_pass_one(fw, tslots, (0,), fpad, chunk, lo, hi, nose, radius, ram_v, mu, v_reg)

    @_jit
    def _energies(fw, W, tslots, facet_local, facet_area, lo, hi, noses, radius):
        """:func:`_facet_energy` compiled for the block's lane count."""
        if W == LANES:
            _facet_energy(fw, LANE_TOKEN, tslots, facet_local, facet_area, lo, hi, noses, radius)
        else:
            _facet_energy(fw, (0,), tslots, facet_local, facet_area, lo, hi, noses, radius)

    # ------------------------------------------------------------------ chain

    @numba.njit(**_options)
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

    @_jit
    def _window(
        q,
        cs,
        sn,
        parent,
        ram_w,
        facet_local,
        facet_range,
        nose_u,
        radius,
        active,
        win,
        ref,
        ref_ram,
        W,
    ):
        """Each body's range of facets that may touch or pass a nose in some active lane."""
        nb = cs.shape[0]
        nk = nose_u.shape[0]
        wide = radius + WINDOW_MARGIN
        for b in range(nb):
            lo = facet_range[b + 1]
            hi = facet_range[b]
            for f in range(facet_range[b], facet_range[b + 1]):
                keep = False
                for w in range(W):
                    if not active[w]:
                        continue
                    ru = cs[b, w] * facet_local[f, 0] - sn[b, w] * facet_local[f, 1]
                    rw = sn[b, w] * facet_local[f, 0] + cs[b, w] * facet_local[f, 1]
                    dw = parent[b, 1, w] + rw - ram_w[w]
                    for kn in range(nk):
                        du = parent[b, 0, w] + ru - nose_u[kn]
                        far = abs(du) >= wide or (
                            dw > WINDOW_MARGIN and du * du + dw * dw >= wide * wide
                        )
                        keep = keep or not far
                if keep:
                    lo = min(lo, f)
                    hi = max(hi, f + 1)
            win[b, 0] = lo
            win[b, 1] = max(hi, lo)
            for w in range(W):
                ref[b, 0, w] = parent[b, 0, w]
                ref[b, 1, w] = parent[b, 1, w]
                ref[b, 2, w] = q[2 + b, w]
        for w in range(W):
            ref_ram[w] = ram_w[w]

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

    @_jit
    def _stop(
        di,
        crossing,
        mom,
        prev_m,
        el,
        dm,
        prev_tot,
        prev_el,
        stops,
        travel,
        step,
        t,
        dt,
        status,
        stop_out,
        W,
    ):
        """The stop record of each lane whose segment moment reached its target this step."""
        nj = el.shape[0]
        for w in range(W):
            if not crossing[w]:
                continue
            i = di[w]
            frac = (stops[i] - prev_m[w]) / (mom[w] - prev_m[w])
            if not math.isfinite(frac):
                frac = 1.0
            frac = min(max(frac, 0.0), 1.0)
            stop_out[i, STOP_TIME] = t - (1.0 - frac) * dt
            stop_out[i, STOP_DEFLECTION] = travel[step - 1] + frac * (
                travel[step] - travel[step - 1]
            )
            stop_out[i, STOP_MOMENT] = stops[i]
            for k in range(nj):
                tot = el[k, w] + dm[k, w]
                stop_out[i, 3 + k] = prev_tot[k, w] + frac * (tot - prev_tot[k, w])
                stop_out[i, 3 + nj + k] = prev_el[k, w] + frac * (el[k, w] - prev_el[k, w])
            status[i] = STOPPED

    @_jit
    def _blank(
        i,
        lo,
        hi,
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
    ):
        """NaN in samples lo..hi - 1 of design i: the samples after it ended."""
        for s in range(lo, hi):
            r_defl[i, s] = math.nan
            r_force[i, s] = math.nan
            r_support[i, s] = math.nan
            r_axial[i, s] = math.nan
            r_mom[i, s] = math.nan
            for j in range(2):
                r_reac[i, s, j] = math.nan
                r_arm[i, s, j] = math.nan
            for k in range(r_ang.shape[2]):
                r_ang[i, s, k] = math.nan
                r_el[i, s, k] = math.nan
                r_dmp[i, s, k] = math.nan
            for k in range(r_en.shape[2]):
                r_en[i, s, k] = math.nan

    @_jit
    def _record(
        di,
        nl,
        active,
        crossing,
        sample,
        deflection,
        reac,
        tare0,
        tare1,
        arm,
        mom,
        ram_force,
        axial_force,
        phi,
        el,
        dm,
        work,
        gravity,
        wsum,
        wsum0,
        restraint_e,
        skin_energy,
        support_energy,
        kin,
        e0,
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
        W,
    ):
        """One output sample of every lane still running (or stopping this step); NaN in
        the sample of a real lane (of the first ``nl``) that has ended."""
        nj = el.shape[0]
        for w in range(W):
            i = di[w]
            if not (active[w] or crossing[w]):
                if w < nl:
                    _blank(
                        i,
                        sample,
                        sample + 1,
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
                    )
                continue
            r0 = reac[0, w] - tare0[w]
            r1 = reac[1, w] - tare1[w]
            r_defl[i, sample] = deflection
            r_force[i, sample] = ram_force[w]
            r_support[i, sample] = r0 + r1
            r_axial[i, sample] = axial_force[w]
            r_reac[i, sample, 0] = r0
            r_reac[i, sample, 1] = r1
            r_arm[i, sample, 0] = arm[0, w]
            r_arm[i, sample, 1] = arm[1, w]
            r_mom[i, sample] = mom[w]
            for k in range(nj):
                r_ang[i, sample, k] = phi[k, w]
                r_el[i, sample, k] = el[k, w]
                r_dmp[i, sample, k] = dm[k, w]
            r_en[i, sample, 0] = work[WORK_RAM, w]
            r_en[i, sample, 1] = gravity * (wsum[w] - wsum0[w])
            r_en[i, sample, 2] = restraint_e[w] - e0[0, w]
            r_en[i, sample, 3] = skin_energy[w] - e0[1, w]
            r_en[i, sample, 4] = support_energy[w] - e0[2, w]
            r_en[i, sample, 5] = kin[w] - e0[3, w]
            r_en[i, sample, 6] = work[WORK_DAMPING, w]
            r_en[i, sample, 7] = work[WORK_FRICTION, w]
            r_en[i, sample, 8] = work[WORK_SUPPORT, w]
            r_en[i, sample, 9] = work[WORK_SKIN, w]

    # ------------------------------------------------------------------ one block

    @numba.njit(**_options, nogil=True)
    def _block(
        i0,
        nl,
        nw,
        single,
        tslots,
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
        diag,
        tail,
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
        """Designs i0 .. i0 + nl - 1 in the nw lanes of one block, to their ends.

        Loops run over the lanes innermost, on arrays with the lane last, so LLVM
        vectorises most of them; every lane's arithmetic is the reference's, in order.
        """
        # one design alone: a lane count known at compile time makes every lane loop a
        # single pass (a block of its own: the batch's loops run over nw lanes)
        W = 1 if len(single) == 1 else nw
        PM = len(tslots)
        nb = m.shape[0]
        nj = nb - 1
        d = nb + 2
        nk = nose_u.shape[0]
        P = cxs.shape[1]
        K = rxs.shape[2]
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
        # ------------------------------------------------------------------ the lanes
        # a spare lane repeats the block's first design; it never writes a result
        di = np.empty(W, dtype=np.int64)
        active = np.zeros(W, dtype=np.bool_)
        for w in range(W):
            di[w] = i0 + w if w < nl else i0
            active[w] = w < nl
        # each lane's design data, lane last
        lane_ram0 = np.empty(W)
        lane_stop = np.empty(W)
        lane_grip0 = np.empty((nk, W))
        lane_axle0 = np.empty((2, W))
        lane_damping = np.empty((nj, W))
        lane_limit = np.empty((nj, W))
        lane_rx = np.empty((nj, K, W))
        lane_ry = np.empty((nj, K, W))
        lane_rslope = np.empty((nj, K, W))
        linear = True  # every lane's damping linear (rate limit inf)
        for w in range(W):
            i = di[w]
            lane_ram0[w] = ram_w0[i]
            lane_stop[w] = stops[i]
            for kn in range(nk):
                lane_grip0[kn, w] = grip_u0[i, kn]
            for j in range(2):
                lane_axle0[j, w] = support_u0[i, j]
            for k in range(nj):
                lane_damping[k, w] = damping[i, k]
                lane_limit[k, w] = rate_limits[i, k]
                linear = linear and rate_limits[i, k] == math.inf
                for p in range(K):
                    lane_rx[k, p, w] = rxs[i, k, p]
                    lane_ry[k, p, w] = rys[i, k, p]
                    lane_rslope[k, p, w] = rslopes[i, k, p]
        # the facet workspace; contact tables led by zero-width segments (they add 0)
        fw = np.zeros((F_TABLES + 3 * PM) * W)
        cx = F_TABLES * W
        cf = (F_TABLES + PM) * W
        ce = (F_TABLES + 2 * PM) * W
        for w in range(W):
            i = di[w]
            x0 = 0.0
            y0 = 0.0
            for k in range(P):
                slot = (PM - P + k) * W + w
                fw[cx + slot] = cxs[i, k]
                fw[cf + slot] = cslopes[i, k]
                # forces.pwl_energy's own slope expression
                fw[ce + slot] = (cys[i, k] - y0) / (cxs[i, k] - x0)
                x0 = cxs[i, k]
                y0 = cys[i, k]
            fw[F_DAMPING * W + w] = c_damping[i]
        # what the facet pass may leave out in this block (see _facet_pass)
        with_rates = mu_contact != 0.0
        monotone = True
        for w in range(W):
            with_rates = with_rates or c_damping[di[w]] != 0.0
            for k in range(P):
                monotone = monotone and cslopes[di[w], k] >= 0.0
        mode = 0 if monotone and not with_rates else 1
        # ------------------------------------------------------------------ state
        q = np.empty((d, W))
        v = np.zeros((d, W))
        for j in range(d):
            for w in range(W):
                q[j, w] = q0[di[w], j]
        qn = np.empty((d, W))
        vn = np.empty((d, W))
        cs = np.empty((nb, W))
        sn = np.empty((nb, W))
        links = np.zeros((max(nb - 2, 1), 2, W))
        parent = np.empty((nb, 2, W))
        pv = np.empty((nb, 2, W))
        pvn = np.empty((nb, 2, W))
        rcg = np.empty((nb, 2, W))
        bf = np.empty((nb, 2, W))
        bt = np.empty((nb, W))
        excess = np.zeros((nb, 3, W))
        mm = np.zeros((d, d, W))
        lf = np.empty((d, d, W))
        gen = np.empty((d, W))
        acc = np.empty((d, W))
        phi = np.empty((nj, W))
        el = np.empty((nj, W))
        dm = np.empty((nj, W))
        s_r = np.empty((2, 2, W))
        s_lw = np.empty((2, W))
        s_fric = np.empty((2, W))
        s_nex = np.empty((2, W))
        s_aex = np.empty((2, W))
        s_depth = np.empty((2, W))
        s_x = np.empty((2, W))
        reac = np.empty((2, W))
        arm = np.empty((2, W))
        g_r = np.empty((nk, 2, W))
        g_ex = np.zeros((nk, W))
        g_x = np.zeros((nk, W))
        touched = np.zeros((nk, W), dtype=np.bool_)
        work = np.zeros((WORK_SIZE, W))
        e0 = np.zeros((4, W))
        wsum = np.empty(W)
        wsum0 = np.zeros(W)
        tare0 = np.zeros(W)
        tare1 = np.zeros(W)
        mom = np.empty(W)
        prev_m = np.full(W, -math.inf)
        prev_tot = np.zeros((nj, W))
        prev_el = np.zeros((nj, W))
        crossing = np.zeros(W, dtype=np.bool_)
        bad = np.zeros(W, dtype=np.bool_)
        ram_w = np.empty(W)
        ram_force = np.empty(W)
        axial_force = np.empty(W)
        skin_energy = np.empty(W)
        support_energy = np.empty(W)
        restraint_e = np.zeros(W)
        kin = np.zeros(W)
        # per-lane scratch: running sums and table state of the lane loops
        sa = np.empty(W)
        sb = np.empty(W)
        sc = np.empty(W)
        sx = np.empty(W)
        # the facet window: each body's facet farthest from its parent point
        reach = np.zeros(nb)
        for b in range(nb):
            for f in range(facet_range[b], facet_range[b + 1]):
                r = math.sqrt(facet_local[f, 0] ** 2 + facet_local[f, 1] ** 2)
                reach[b] = max(reach[b], r)
        win = np.zeros((nb, 2), dtype=np.int64)
        # a one-lane block's facets: local coordinates and areas, padded by a chunk
        fpad = np.zeros((3, facet_local.shape[0] + CHUNK))
        for f in range(facet_local.shape[0]):
            fpad[0, f] = facet_local[f, 0]
            fpad[1, f] = facet_local[f, 1]
            fpad[2, f] = facet_area[f]
        chunk = np.empty(FT_ROWS * CHUNK)
        ref = np.zeros((nb, 3, W))
        ref_ram = np.zeros(W)
        half_margin = 0.5 * WINDOW_MARGIN
        mtot = tail[0] + m[0]
        last = 0
        for step in range(n_steps + 1):
            last = step
            t = step * dt
            ram_v = velocity[step]
            record = step % every == 0
            for w in range(W):
                ram_w[w] = lane_ram0[w] + travel[step]
                fw[F_RAM_W * W + w] = ram_w[w]
            # ---------------------------------------------------------- kinematics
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
            # ---------------------------------------------------------- mass matrix
            # from the chain's sparsity (see numpy_engine.mass_matrix); its structural
            # zeros stay as they were set at the start
            for w in range(W):
                mm[0, 0, w] = mtot
                mm[1, 1, w] = mtot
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
            # ---------------------------------------------------------- inertia, gravity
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
            # ---------------------------------------------------------- the facet window
            # A facet left out is, in every active lane and for every nose, at least
            # radius + margin beside it, or more than margin above its axis and radius +
            # margin from it: until a point of its body moves margin relative to the
            # nose, the reference skips it too. A body point moved less than its parent
            # point's travel plus the rotation times the reach; the window is rebuilt
            # when that bound reaches half the margin in some active lane.
            rebuild = step == 0
            for b in range(nb):
                for w in range(W):
                    moved = (
                        abs(parent[b, 0, w] - ref[b, 0, w])
                        + abs(parent[b, 1, w] - ref[b, 1, w])
                        + abs(q[2 + b, w] - ref[b, 2, w]) * reach[b]
                        + abs(ram_w[w] - ref_ram[w])
                    )
                    rebuild = rebuild | (active[w] & (not moved <= half_margin))
            if rebuild:
                _window(
                    q,
                    cs,
                    sn,
                    parent,
                    ram_w,
                    facet_local,
                    facet_range,
                    nose_u,
                    radius,
                    active,
                    win,
                    ref,
                    ref_ram,
                    W,
                )
            # ---------------------------------------------------------- facet contact
            # with two noses a body's facets meet the first nose, then the second
            for w in range(W):
                fw[F_MAX_PEN * W + w] = -math.inf
                fw[F_ENERGY * W + w] = 0.0
                ram_force[w] = 0.0
                axial_force[w] = 0.0
            for kn in range(nk):
                for w in range(W):
                    touched[kn, w] = False
            for b in range(nb):
                for w in range(W):
                    fw[F_COS * W + w] = cs[b, w]
                    fw[F_SIN * W + w] = sn[b, w]
                    fw[F_PU * W + w] = parent[b, 0, w]
                    fw[F_PW * W + w] = parent[b, 1, w]
                    fw[F_VU * W + w] = pv[b, 0, w]
                    fw[F_VW * W + w] = pv[b, 1, w]
                    fw[F_OMEGA * W + w] = v[2 + b, w]
                    fw[F_FORCE_U * W + w] = 0.0
                    fw[F_FORCE_W * W + w] = 0.0
                    fw[F_TORQUE * W + w] = 0.0
                    fw[F_EXCESS_U * W + w] = 0.0
                    fw[F_EXCESS_W * W + w] = 0.0
                    fw[F_EXCESS_T * W + w] = 0.0
                lo = win[b, 0]
                hi = win[b, 1]
                if hi > lo:
                    for kn in range(nk):
                        for w in range(W):
                            fw[F_TOUCH * W + w] = 0.0
                        _facets(
                            fw,
                            W,
                            tslots,
                            mode,
                            facet_local,
                            facet_area,
                            lo,
                            hi,
                            nose_u[kn],
                            radius,
                            ram_v,
                            mu_contact,
                            v_reg,
                            fpad,
                            chunk,
                        )
                        for w in range(W):
                            touched[kn, w] = touched[kn, w] | (fw[F_TOUCH * W + w] != 0.0)
                    if record:
                        _energies(fw, W, tslots, facet_local, facet_area, lo, hi, nose_u, radius)
                for w in range(W):
                    fu = fw[F_FORCE_U * W + w]
                    fv = fw[F_FORCE_W * W + w]
                    bf[b, 0, w] += fu
                    bf[b, 1, w] += fv
                    bt[b, w] += fw[F_TORQUE * W + w]
                    ram_force[w] += fv
                    axial_force[w] += fu
                    excess[b, 0, w] = fw[F_EXCESS_U * W + w]
                    excess[b, 1, w] = fw[F_EXCESS_W * W + w]
                    excess[b, 2, w] = fw[F_EXCESS_T * W + w]
            # the grip: while a nose touches, the surface point under it is held axially
            for w in range(W):
                skin_energy[w] = fw[F_ENERGY * W + w]
            for kn in range(nk):
                b = grip_body[kn]
                for w in range(W):
                    ru = cs[b, w] * grip_local[kn, 0] - sn[b, w] * grip_local[kn, 1]
                    rw = sn[b, w] * grip_local[kn, 0] + cs[b, w] * grip_local[kn, 1]
                    g_r[kn, 0, w] = ru
                    g_r[kn, 1, w] = rw
                    x = parent[b, 0, w] + ru - lane_grip0[kn, w]
                    g_x[kn, w] = x
                    vu = pv[b, 0, w] - v[2 + b, w] * rw
                    fg = _axial_force(x, vu, k_grip, c_grip, 0.0)
                    ex = fg - _axial_force(x, 0.0, k_grip, 0.0, 0.0)
                    on = touched[kn, w]
                    g_ex[kn, w] = ex if on else 0.0
                    bf[b, 0, w] += fg if on else 0.0
                    bt[b, w] -= rw * fg if on else 0.0
                if record:
                    for w in range(W):
                        e = _axial_energy(g_x[kn, w], k_grip, 0.0)
                        skin_energy[w] += e if touched[kn, w] else 0.0
            # ---------------------------------------------------------- supports
            for j in range(2):
                b = support_body[j]
                nose = nose_u[0] if j == 0 else nose_u[nk - 1]
                axial = k_axial[j] != 0.0 or c_axial[j] != 0.0  # else its force is exactly 0
                for w in range(W):
                    ru = cs[b, w] * support_local[j, 0] - sn[b, w] * support_local[j, 1]
                    rw = sn[b, w] * support_local[j, 0] + cs[b, w] * support_local[j, 1]
                    s_r[j, 0, w] = ru
                    s_r[j, 1, w] = rw
                    vu = pv[b, 0, w] - v[2 + b, w] * rw
                    vw = pv[b, 1, w] + v[2 + b, w] * ru
                    depth = parent[b, 1, w] + rw + roller_radius - plate_w[j]
                    s_depth[j, w] = depth
                    fn = _support_normal(depth, vw, k_normal, c_normal, bilateral)
                    s_nex[j, w] = fn - _support_normal(depth, 0.0, k_normal, 0.0, bilateral)
                    # a sliding roller is loaded at its contact point, a rolling one at the axle
                    lw = rw + roller_radius if at_contact[j] else rw
                    s_lw[j, w] = lw
                    slide = pv[b, 0, w] - v[2 + b, w] * lw
                    ft = _friction(slide, abs(fn), friction[j], v_reg)
                    s_fric[j, w] = ft
                    x = parent[b, 0, w] + ru - lane_axle0[j, w]
                    s_x[j, w] = x
                    fa = _axial_force(x, vu, k_axial[j], c_axial[j], gap_axial[j])
                    aex = fa - _axial_force(x, 0.0, k_axial[j], 0.0, gap_axial[j])
                    fa = fa if axial else 0.0
                    s_aex[j, w] = aex if axial else 0.0
                    bf[b, 0, w] += fa + ft
                    bf[b, 1, w] -= fn
                    bt[b, w] += ru * -fn - rw * fa + (-lw * ft)
                    reac[j, w] = fn
                    arm[j, w] = abs(nose - (parent[b, 0, w] + ru))
            if record:
                for w in range(W):
                    support_energy[w] = 0.0
                for j in range(2):
                    axial = k_axial[j] != 0.0 or c_axial[j] != 0.0
                    for w in range(W):
                        support_energy[w] += _support_energy(s_depth[j, w], k_normal, bilateral)
                        if axial:
                            support_energy[w] += _axial_energy(s_x[j, w], k_axial[j], gap_axial[j])
            # ---------------------------------------------------------- generalised forces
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
                else:
                    for w in range(W):
                        rate = v[3 + k, w] - v[2 + k, w]
                        dm[k, w] = _damping_torque(
                            rate, lane_damping[k, w], lane_limit[k, w], rate_exp
                        )
                for w in range(W):
                    gen[2 + k, w] += el[k, w] + dm[k, w]
                    gen[3 + k, w] -= el[k, w] + dm[k, w]
            if record:
                _stored_energy(mm, v, phi, lane_rx, lane_ry, kin, restraint_e, W)
            # ---------------------------------------------------------- solve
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
            # ---------------------------------------------------------- measurements
            if step == 0 and tare:
                for w in range(W):
                    tare0[w] = reac[0, w]
                    tare1[w] = reac[1, w]
            crossed = False
            for w in range(W):
                r0 = reac[0, w] - tare0[w]
                r1 = reac[1, w] - tare1[w]
                if support == 0:
                    mo = r0 * arm[0, w]
                elif support == 1:
                    mo = r1 * arm[1, w]
                else:
                    mo = 0.5 * (r0 * arm[0, w] + r1 * arm[1, w])
                mom[w] = mo
                cross = active[w] & (mo >= lane_stop[w]) & (step > 0)
                crossing[w] = cross
                crossed = crossed | cross
            if step == 0:
                for w in range(W):
                    e0[0, w] = restraint_e[w]
                    e0[1, w] = skin_energy[w]
                    e0[2, w] = support_energy[w]
                    e0[3, w] = kin[w]
                    wsum0[w] = wsum[w]
            if crossed:
                _stop(
                    di,
                    crossing,
                    mom,
                    prev_m,
                    el,
                    dm,
                    prev_tot,
                    prev_el,
                    stops,
                    travel,
                    step,
                    t,
                    dt,
                    status,
                    stop_out,
                    W,
                )
            for w in range(W):
                prev_m[w] = mom[w]
            for k in range(nj):
                for w in range(W):
                    prev_tot[k, w] = el[k, w] + dm[k, w]
                    prev_el[k, w] = el[k, w]
            if record:
                _record(
                    di,
                    nl,
                    active,
                    crossing,
                    step // every,
                    travel[step],
                    reac,
                    tare0,
                    tare1,
                    arm,
                    mom,
                    ram_force,
                    axial_force,
                    phi,
                    el,
                    dm,
                    work,
                    gravity,
                    wsum,
                    wsum0,
                    restraint_e,
                    skin_energy,
                    support_energy,
                    kin,
                    e0,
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
                    W,
                )
            alive = False
            for w in range(W):
                active[w] = active[w] & (not crossing[w])
                alive = alive | active[w]
            if step == n_steps or not alive:
                break
            # ---------------------------------------------------------- integrate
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
            for w in range(W):
                work[WORK_RAM, w] += dt * ram_force[w] * ram_v
            for k in range(nj):
                for w in range(W):
                    work[WORK_DAMPING, w] += dt * dm[k, w] * (vn[3 + k, w] - vn[2 + k, w])
            for j in range(2):
                b = support_body[j]
                for w in range(W):
                    slide = pvn[b, 0, w] - vn[2 + b, w] * s_lw[j, w]
                    work[WORK_FRICTION, w] -= dt * s_fric[j, w] * slide
                    vu = pvn[b, 0, w] - vn[2 + b, w] * s_r[j, 1, w]
                    vw = pvn[b, 1, w] + vn[2 + b, w] * s_r[j, 0, w]
                    work[WORK_SUPPORT, w] += dt * (s_nex[j, w] * vw - s_aex[j, w] * vu)
            for w in range(W):
                sa[w] = 0.0
            for b in range(nb):
                for w in range(W):
                    sa[w] += (
                        pvn[b, 0, w] * excess[b, 0, w]
                        + (pvn[b, 1, w] - ram_v) * excess[b, 1, w]
                        + vn[2 + b, w] * excess[b, 2, w]
                    )
            for w in range(W):
                work[WORK_SKIN, w] -= dt * sa[w]
            for kn in range(nk):
                b = grip_body[kn]
                for w in range(W):
                    vu = pvn[b, 0, w] - vn[2 + b, w] * g_r[kn, 1, w]
                    work[WORK_SKIN, w] -= dt * g_ex[kn, w] * vu
            # take the step in each lane that stayed sane; flag and freeze the others
            for w in range(W):
                bad[w] = fw[F_MAX_PEN * W + w] >= radius
            for j in range(d):
                for w in range(W):
                    bad[w] = bad[w] | (not (math.isfinite(qn[j, w]) and math.isfinite(vn[j, w])))
            for k in range(nj):
                for w in range(W):
                    bad[w] = bad[w] | (abs(qn[3 + k, w] - qn[2 + k, w]) >= max_angle)
            for j in range(2, d):
                for w in range(W):
                    bad[w] = bad[w] | (abs(vn[j, w]) >= max_rate)
            alive = False
            for w in range(W):
                if active[w] and bad[w]:
                    status[di[w]] = DIVERGED
                    active[w] = False
                alive = alive | active[w]
            if not alive:
                break
            for j in range(d):
                for w in range(W):
                    q[j, w] = qn[j, w] if active[w] else q[j, w]
                    v[j, w] = vn[j, w] if active[w] else v[j, w]
        # the samples after the block's last step are NaN (the result came unfilled)
        for w in range(nl):
            _blank(
                di[w],
                last // every + 1,
                r_defl.shape[1],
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
            )


_POOL: tuple[int, object] | None = None
_POOL_LOCK = threading.Lock()


def _pool(threads: int):
    """A thread pool for the blocks, made again after a fork (threads do not survive one)."""
    global _POOL
    from concurrent.futures import ThreadPoolExecutor

    with _POOL_LOCK:
        if _POOL is None or _POOL[0] != os.getpid() or _POOL[1]._max_workers < threads:
            _POOL = (os.getpid(), ThreadPoolExecutor(threads, thread_name_prefix="pedopt-sim"))
        return _POOL[1]


def _array(a, dtype=np.float64) -> np.ndarray:
    # one compiled signature: C-ordered, writeable (a read-only view would be another type)
    return np.require(a, dtype=dtype, requirements=["C", "W"])


def run(p: Problem, res: SimulationResult) -> SimulationResult:
    """Run the compiled engine on a prepared problem, filling ``res`` in place.

    Every sample of every history is written (NaN after a design ended), so ``res`` may
    come uninitialised (``allocate(p, filled=False)``).

    Blocks of :data:`LANES` designs (one lane when simulating a single design) run on
    ``numba.get_num_threads()`` threads.
    """
    rig = p.rig
    o = p.options
    nj = p.n_bodies - 1
    n = p.n_designs
    if np.any(np.diff(rig.facet_body) < 0):
        raise ValueError("rig facets must be grouped by body (facet_body sorted) for the kernel")
    if rig.nose_u.size not in (1, 2):
        raise ValueError(f"the kernel handles 1 or 2 impactor noses, not {rig.nose_u.size}")
    stop_out = np.full((n, 3 + 2 * nj), np.nan)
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
    mass = _array(rig.body_mass)
    inertia = _array(rig.body_inertia)
    cg_local = _array(p.cg_local)
    link_local = _array(p.link_local.reshape(-1, 2))
    args = (
        _array(p.q0),
        _array(p.ram_w0),
        _array(p.support_u0),
        _array(p.r_xs),
        _array(p.r_ys),
        _array(p.r_slopes),
        _array(p.damping),
        _array(p.rate_limit),
        _array(p.c_xs),
        _array(p.c_ys),
        _array(p.c_slopes),
        _array(p.c_damping),
        _array(p.stop_moment),
        mass,
        inertia,
        cg_local,
        link_local,
        _array(p.facet_local),
        # facet_body sorted: each body's [start, end) facet range
        _array(np.searchsorted(rig.facet_body, np.arange(p.n_bodies + 1)), np.int64),
        _array(rig.facet_area),
        _array(p.support_local),
        _array(rig.support_body, np.int64),
        _array(p.grip_local),
        _array(rig.grip_body, np.int64),
        _array(p.grip_u0),
        _array(rig.nose_u),
        _array(rig.plate_w),
        _array(rig.friction),
        _array(rig.friction_at_contact, np.bool_),
        _array(rig.axial_stiffness),
        _array(rig.axial_damping),
        _array(rig.axial_gap),
        scalars,
        bool(rig.bilateral),
        _array(p.ram_travel),
        _array(p.ram_velocity),
        int(p.n_steps),
        int(p.record_every),
        int(p.moment_support),
        float(o.rate_exponent),
        float(o.max_angle),
        float(o.max_rate),
        bool(o.tare_load_cells),
    )
    outs = (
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
    diag, tail = _chain_constants(mass, inertia, cg_local, link_local)
    P = p.c_xs.shape[1]
    # the segments' slot count, a compile-time constant: one compiled block serves every
    # table of up to TABLE_SLOTS points, another up to 8, ...
    slots = TABLE_SLOTS if P <= TABLE_SLOTS else 8 * math.ceil(P / 8)
    tslots = (0,) * slots
    W = 1 if n == 1 else LANES
    single = (0,) if W == 1 else ()
    n_blocks = -(-n // W)

    def blocks(start: int, stride: int) -> None:
        # the compiled block releases the GIL: threads run their blocks side by side
        for blk in range(start, n_blocks, stride):
            i0 = blk * W
            _block(i0, min(W, n - i0), W, single, tslots, *args, diag, tail, *outs)

    threads = max(1, min(numba.get_num_threads(), n_blocks))
    if threads == 1:
        blocks(0, 1)
    else:
        pool = _pool(threads)
        for job in [pool.submit(blocks, k, threads) for k in range(threads)]:
            job.result()
    res.stop["time"] = stop_out[:, STOP_TIME]
    res.stop["deflection"] = stop_out[:, STOP_DEFLECTION]
    res.stop["moment"] = stop_out[:, STOP_MOMENT]
    res.stop["restraint_total"] = stop_out[:, 3 : 3 + nj]
    res.stop["restraint_elastic"] = stop_out[:, 3 + nj : 3 + 2 * nj]
    return res
