"""Compiled engine: the equations of :mod:`pedopt.sim.numpy_engine`, a block of designs at once.

Designs run in blocks of :data:`LANES` "lanes". Every per-design quantity is stored
with the lane innermost, and each phase of the step is a loop over the lanes that
repeats, lane by lane, the reference arithmetic in the reference's order. So a
design's numbers do not depend on the block it runs in or on its neighbours (a
diverging lane is frozen and never touches the others), and the batch equals its
designs one by one to the last bit. Tests hold this engine to the numpy reference
within 1e-9 relative.

This module is the driver: :func:`run` splits a batch into blocks on a thread pool,
and ``_block`` takes one block through its time loop (the lanes, their state, the step
in order, the measurements, the stop and the recorded samples). The step's physics is
in :mod:`pedopt.sim.kernel_contact` (facets and the grip; most of the work),
:mod:`pedopt.sim.kernel_chain` (kinematics, mass matrix, restraints, the solve) and
:mod:`pedopt.sim.kernel_supports` (the rollers); what they share is in
:mod:`pedopt.sim.kernel_common`.
"""

from __future__ import annotations

import math
import os
import threading

import numpy as np

from pedopt.sim import kernel_chain, kernel_common, kernel_contact, kernel_supports
from pedopt.sim.jitcache import ensure_fresh_cache
from pedopt.sim.kernel_chain import (
    _advance,
    _body_loads,
    _chain_constants,
    _damping_implicit,
    _damping_midpoint,
    _damping_work,
    _generalised_forces,
    _kinematics,
    _mass_matrix,
    _restraints,
    _solve,
    _stored_energy,
)
from pedopt.sim.kernel_common import (
    LANES,
    _entry_nogil,
    _jit,
    available,
    numba,
)
from pedopt.sim.kernel_contact import (
    F_MAX_PEN,
    F_RAM_W,
    TABLE_SLOTS,
    _contact_start,
    _energies,
    _facets,
    _grip,
    _load_body,
    _skin_work,
    _unload_body,
    _window,
    _window_moved,
    _window_state,
    _workspace,
)
from pedopt.sim.kernel_supports import _support_energies, _support_work, _supports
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
    STOPPED,
    WORK_DAMPING,
    WORK_FRICTION,
    WORK_RAM,
    WORK_SIZE,
    WORK_SKIN,
    WORK_SUPPORT,
    Problem,
    SimulationResult,
)

# the modules compiled into the block besides this one (each guards its own numba cache)
PIECES = (kernel_common, kernel_contact, kernel_chain, kernel_supports)

# Columns of the stop record.
STOP_TIME, STOP_DEFLECTION, STOP_MOMENT = 0, 1, 2  # then J totals, then J elastic torques

# numba's cache sees edits to this file only; drop it when a module it imports (the
# pieces above, forces.py, types.py) changed
ensure_fresh_cache(__file__)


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
        stop_out[i, STOP_DEFLECTION] = travel[step - 1] + frac * (travel[step] - travel[step - 1])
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
        r_en[i, sample, E_RAM_WORK] = work[WORK_RAM, w]
        r_en[i, sample, E_GRAVITY_WORK] = gravity * (wsum[w] - wsum0[w])
        r_en[i, sample, E_RESTRAINT_ELASTIC] = restraint_e[w] - e0[0, w]
        r_en[i, sample, E_SKIN_ELASTIC] = skin_energy[w] - e0[1, w]
        r_en[i, sample, E_SUPPORT_ELASTIC] = support_energy[w] - e0[2, w]
        r_en[i, sample, E_KINETIC] = kin[w] - e0[3, w]
        r_en[i, sample, E_DAMPING_DISSIPATED] = work[WORK_DAMPING, w]
        r_en[i, sample, E_FRICTION_DISSIPATED] = work[WORK_FRICTION, w]
        r_en[i, sample, E_SUPPORT_DISSIPATED] = work[WORK_SUPPORT, w]
        r_en[i, sample, E_SKIN_DISSIPATED] = work[WORK_SKIN, w]


@_entry_nogil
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
    # the facet workspace (each lane's contact table) and the facet pass's mode
    fw, mode = _workspace(di, cxs, cys, cslopes, c_damping, mu_contact, PM, W)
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
    acc = np.zeros((d, W))
    ve = np.zeros((d, W))
    half = 0.5 * dt
    phi = np.empty((nj, W))
    el = np.empty((nj, W))
    dm = np.empty((nj, W))
    ct = np.empty((nj, W))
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
    # the facet window, and the facets of a one-lane block padded by a chunk
    reach, win, fpad, chunk, ref, ref_ram = _window_state(facet_local, facet_range, facet_area, W)
    mtot = tail[0] + m[0]
    last = 0
    for step in range(n_steps + 1):
        last = step
        t = step * dt
        ram_v = velocity[step]
        record = step % every == 0
        # the velocities at the step's time: v is the half step before it
        for j in range(d):
            for w in range(W):
                ve[j, w] = v[j, w] + half * acc[j, w]
        for w in range(W):
            ram_w[w] = lane_ram0[w] + travel[step]
            fw[F_RAM_W * W + w] = ram_w[w]
        # ---------------------------------------------------------- kinematics
        _kinematics(q, ve, cs, sn, links, parent, pv, rcg, link_local, cg_local, W)
        # ---------------------------------------------------------- mass matrix
        _mass_matrix(mm, m, tail, diag, mtot, rcg, links, W)
        # ---------------------------------------------------------- inertia, gravity
        _body_loads(bf, bt, wsum, m, ve, links, rcg, parent, gravity, sa, sb, sc, W)
        # ---------------------------------------------------------- the facet window
        if _window_moved(step, q, parent, ram_w, active, ref, ref_ram, reach, W):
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
        _contact_start(fw, touched, ram_force, axial_force, W)
        for b in range(nb):
            _load_body(fw, b, cs, sn, parent, pv, ve, W)
            lo = win[b, 0]
            hi = win[b, 1]
            if hi > lo:
                for kn in range(nk):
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
                        touched,
                        kn,
                    )
                if record:
                    _energies(fw, W, tslots, facet_local, facet_area, lo, hi, nose_u, radius)
            _unload_body(fw, b, bf, bt, ram_force, axial_force, excess, W)
        _grip(
            fw,
            record,
            cs,
            sn,
            parent,
            pv,
            ve,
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
        )
        # ---------------------------------------------------------- supports
        _supports(
            cs,
            sn,
            parent,
            pv,
            ve,
            support_body,
            support_local,
            nose_u,
            plate_w,
            friction,
            at_contact,
            k_axial,
            c_axial,
            gap_axial,
            lane_axle0,
            (roller_radius, k_normal, c_normal, bilateral, v_reg),
            s_r,
            s_lw,
            s_fric,
            s_nex,
            s_aex,
            s_depth,
            s_x,
            reac,
            arm,
            bf,
            bt,
            W,
        )
        if record:
            _support_energies(
                support_energy, s_depth, s_x, k_normal, bilateral, k_axial, c_axial, gap_axial, W
            )
        # ---------------------------------------------------------- generalised forces
        _generalised_forces(gen, bf, bt, links, sa, sb, W)
        _restraints(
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
        )
        if record:
            _stored_energy(mm, ve, phi, lane_rx, lane_ry, kin, restraint_e, W)
        # ---------------------------------------------------------- solve
        _damping_implicit(mm, ct, half, W)
        _solve(mm, lf, gen, acc, sa, W)
        _damping_midpoint(dm, ct, acc, half, W)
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
        _advance(q, v, qn, vn, acc, pvn, links, dt, W)
        for w in range(W):
            work[WORK_RAM, w] += dt * ram_force[w] * ram_v
        _damping_work(work, dm, vn, dt, W)
        _support_work(work, pvn, vn, support_body, s_lw, s_fric, s_r, s_nex, s_aex, dt, W)
        _skin_work(work, pvn, vn, excess, grip_body, g_r, g_ex, ram_v, dt, sa, W)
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


__all__ = ["LANES", "PIECES", "TABLE_SLOTS", "available", "run"]
