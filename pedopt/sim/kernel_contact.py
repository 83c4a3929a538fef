"""Compiled engine, the contact: the facets against the noses, and the skin's grip.

A body's facets meet each nose in one branch-free loop over the lanes that LLVM turns
into SIMD instructions (a block of one lane vectorises it over the facets instead, and
sums in facet order). Only facets that can touch a nose before the bodies move
:data:`WINDOW_MARGIN` are visited; the window is rebuilt when they have. The facet
arithmetic is the numpy reference's (:func:`pedopt.sim.forces.contact_normal_force`
and the contact table through its segments), lane by lane.
"""

from __future__ import annotations

import math

import numpy as np

from pedopt.sim.jitcache import ensure_fresh_cache
from pedopt.sim.kernel_common import (
    LANE_TOKEN,
    LANES,
    _axial_energy,
    _axial_force,
    _contact_normal,
    _energy_extension,
    _energy_segment,
    _extension,
    _friction,
    _inline,
    _jit,
    _segment,
)
from pedopt.sim.types import WORK_SKIN

TABLE_SLOTS = 3  # contact-table segments in the vector loop (skins have 3); longer: 8, 16...
WINDOW_MARGIN = 1.0e-3  # m: facets this far from touching a nose stay out of the loop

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
F_TABLES = 18  # then PM slots each of xs, force slopes, energy slopes (see kernel.run)

# A one-lane block takes its facets CHUNK at a time (see _facet_pass_one); the rows
# of its chunk scratch hold each facet's share of the sums.
CHUNK = 16
FT_DEPTH, FT_TOUCH, FT_FU, FT_FV, FT_TORQUE, FT_XU, FT_XV, FT_XT = range(8)
FT_ROWS = 8

# numba's cache sees edits to this file only; drop it when a module it imports changed
ensure_fresh_cache(__file__)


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
    touched,
    kn,
):
    """:func:`_facet_pass` compiled for the block's lane count and mode (0 or 1); one
    lane runs :func:`_facet_pass_one`. ``touched[kn]`` notes the lanes the nose touched."""
    for w in range(W):
        fw[F_TOUCH * W + w] = 0.0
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
    for w in range(W):
        touched[kn, w] = touched[kn, w] | (fw[F_TOUCH * W + w] != 0.0)


@_jit
def _energies(fw, W, tslots, facet_local, facet_area, lo, hi, noses, radius):
    """:func:`_facet_energy` compiled for the block's lane count."""
    if W == LANES:
        _facet_energy(fw, LANE_TOKEN, tslots, facet_local, facet_area, lo, hi, noses, radius)
    else:
        _facet_energy(fw, (0,), tslots, facet_local, facet_area, lo, hi, noses, radius)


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


@_inline
def _workspace(di, cxs, cys, cslopes, c_damping, mu_contact, PM, W):
    """The facet workspace of a block's lanes, and the facet pass's mode (see _facet_pass)."""
    P = cxs.shape[1]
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
    return fw, mode


@_inline
def _window_state(facet_local, facet_range, facet_area, W):
    """A block's facet window (empty until built), each body's reach, the one-lane scratch."""
    nb = facet_range.shape[0] - 1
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
    return reach, win, fpad, chunk, ref, ref_ram


@_inline
def _window_moved(step, q, parent, ram_w, active, ref, ref_ram, reach, W):
    """True when the facet window must be rebuilt: a body may have moved a facet into reach."""
    nb = reach.shape[0]
    half_margin = 0.5 * WINDOW_MARGIN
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
    return rebuild


# The step's pieces: the block loads each body, calls _facets for each nose, unloads it.


@_inline
def _contact_start(fw, touched, ram_force, axial_force, W):
    """Clear the step's contact sums and touches."""
    nk = touched.shape[0]
    # with two noses a body's facets meet the first nose, then the second
    for w in range(W):
        fw[F_MAX_PEN * W + w] = -math.inf
        fw[F_ENERGY * W + w] = 0.0
        ram_force[w] = 0.0
        axial_force[w] = 0.0
    for kn in range(nk):
        for w in range(W):
            touched[kn, w] = False


@_inline
def _load_body(fw, b, cs, sn, parent, pv, v, W):
    """Body b into the facet workspace (trig, parent point and velocity), its sums cleared."""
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


@_inline
def _unload_body(fw, b, bf, bt, ram_force, axial_force, excess, W):
    """Body b's contact sums onto its loads, the ram's force and its dissipative excess."""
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


@_inline
def _grip(
    fw,
    record,
    cs,
    sn,
    parent,
    pv,
    v,
    grip_body,
    grip_local,
    lane_grip0,
    touched,
    k_grip,
    c_grip,
    g_r,
    g_x,
    g_ex,
    bf,
    bt,
    skin_energy,
    W,
):
    """The grip of each nose that touched; the skin's elastic energy when recording."""
    nk = grip_body.shape[0]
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


@_inline
def _skin_work(work, pvn, vn, excess, grip_body, g_r, g_ex, ram_v, dt, sa, W):
    """The skin's dissipated work over the step: the contact's excess, then the grip's."""
    nb = pvn.shape[0]
    nk = grip_body.shape[0]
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
