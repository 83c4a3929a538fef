"""Compiled engine, the supports: the two rollers under the segment, their axial springs.

Each roller presses on its plate (:func:`pedopt.sim.forces.support_normal_force`), rubs
along it (a sliding roller at its contact point, a rolling one at its axle) and may be held
axially by a spring; its normal force and moment arm are the rig's load-cell readings.
"""

from __future__ import annotations

from pedopt.sim.jitcache import ensure_fresh_cache
from pedopt.sim.types import WORK_FRICTION, WORK_SUPPORT

from . import SOURCES
from .kernel_common import (
    _axial_energy,
    _axial_force,
    _friction,
    _inline,
    _support_energy,
    _support_normal,
)

# numba's cache sees edits to this file only; drop it when a module it imports changed
ensure_fresh_cache(__file__, SOURCES)


@_inline
def _supports(
    cs,
    sn,
    parent,
    pv,
    v,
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
    constants,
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
):
    """Both rollers' loads on their bodies, their reactions and moment arms.

    ``constants`` is (roller_radius, k_normal, c_normal, bilateral, v_reg): one argument, as
    Python passes a call of more than 30 arguments as ``*args``, which numba cannot inline.
    """
    roller_radius, k_normal, c_normal, bilateral, v_reg = constants
    nk = nose_u.shape[0]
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


@_inline
def _support_energies(
    support_energy, s_depth, s_x, k_normal, bilateral, k_axial, c_axial, gap_axial, W
):
    """The supports' elastic energy (plates and axial springs)."""
    for w in range(W):
        support_energy[w] = 0.0
    for j in range(2):
        axial = k_axial[j] != 0.0 or c_axial[j] != 0.0
        for w in range(W):
            support_energy[w] += _support_energy(s_depth[j, w], k_normal, bilateral)
            if axial:
                support_energy[w] += _axial_energy(s_x[j, w], k_axial[j], gap_axial[j])


@_inline
def _support_work(work, pvn, vn, support_body, s_lw, s_fric, s_r, s_nex, s_aex, dt, W):
    """The supports' friction and dissipated work over the step."""
    for j in range(2):
        b = support_body[j]
        for w in range(W):
            slide = pvn[b, 0, w] - vn[2 + b, w] * s_lw[j, w]
            work[WORK_FRICTION, w] -= dt * s_fric[j, w] * slide
            vu = pvn[b, 0, w] - vn[2 + b, w] * s_r[j, 1, w]
            vw = pvn[b, 1, w] + vn[2 + b, w] * s_r[j, 0, w]
            work[WORK_SUPPORT, w] += dt * (s_nex[j, w] * vw - s_aex[j, w] * vu)
