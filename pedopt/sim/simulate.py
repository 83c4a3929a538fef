"""Batched dynamic bending simulation of N designs of one configuration.

:func:`prepare` resolves a rig, the designs' characteristics and the options
into a :class:`~pedopt.sim.types.Problem`: the prescribed impactor motion, the
static equilibrium the specimen starts from, and the tables both engines read.
:func:`simulate` hands it to the ``run`` of the compiled kernel (:mod:`pedopt.sim.kernel`)
or of the numpy reference (:mod:`pedopt.sim.numpy_engine`); the two agree to 1e-9.

The segment moment is measured as in the experiments: a support reaction times
the current (dynamic) axial distance from that support to the nearest nose.
"""

from __future__ import annotations

import numpy as np

from pedopt.model.space import Characteristics
from pedopt.sim import forces, numpy_engine
from pedopt.sim.numpy_engine import cross, pose, rotate
from pedopt.sim.rig import Rig, RigSpec
from pedopt.sim.types import (
    ENERGY_TERMS,
    MOMENT_SUPPORTS,
    Problem,
    SimOptions,
    SimulationResult,
)


def ram_travel(t: np.ndarray | float, speed: float, ramp: float) -> np.ndarray | float:
    """Impactor displacement at time t: constant speed, optionally after a smooth start."""
    if ramp <= 0:
        return speed * t
    return np.where(t < ramp, 0.5 * speed * t * t / ramp, speed * (t - 0.5 * ramp))


def ram_velocity(t: np.ndarray | float, speed: float, ramp: float) -> np.ndarray | float:
    """Impactor speed at time t (see :func:`ram_travel`)."""
    if ramp <= 0:
        return speed + 0.0 * np.asarray(t)
    return speed * np.minimum(np.asarray(t) / ramp, 1.0)


AUTO_TRAVEL_PER_STEP_M = 50e-6
"""``dt = "auto"``: the most impactor travel per step (assumption, from measurements of
numerics version 3 against converged references: 37.5-50 um a step keeps the moment's RMS
error at 0.004-0.03 % of peak at 1.5 and 5 m/s on the shipped configurations, and under
that of the version-2 step of 1e-5 s at every quantile over random designs; see
docs/performance.md, "Accuracy at the default step")."""
AUTO_MAX_STEP_S = 5e-5
"""``dt = "auto"`` never steps longer than this (assumption: the slow and quasi-static
tests, where the travel rule alone would allow milliseconds; the contacts and restraints
are explicit, stable at 5e-5 s on every shipped configuration's parameter space)."""


def max_ram_speed(spec: RigSpec, ram_speed: float | None = None) -> float:
    """The fastest the impactor moves (m/s): the given or the rig's speed, or the steepest
    segment of the rig's displacement table (a given speed replaces a table, as in
    :func:`motion`)."""
    if ram_speed is None and spec.motion_table is not None:
        ts, ds = (np.asarray(a, dtype=float) for a in spec.motion_table)
        return float(np.max(np.abs(np.diff(ds) / np.diff(ts))))
    return float(ram_speed or spec.speed_m_s)


def auto_step(max_speed_m_s: float, interval_s: float) -> float:
    """The step of ``dt = "auto"``: a whole division of the sample interval ``interval_s``
    that moves the impactor at most :data:`AUTO_TRAVEL_PER_STEP_M` and is at most
    :data:`AUTO_MAX_STEP_S` (1e-4 s gives 3.33e-5 s at 1.5 m/s, 1e-5 s at 5 m/s and 5e-5 s
    at 0.01 m/s)."""
    if not (max_speed_m_s > 0 and interval_s > 0):
        raise ValueError(
            f"auto_step needs a positive speed and interval, not {max_speed_m_s}, {interval_s}"
        )
    # a hair below each bound's exact division (1.5 m/s x 1e-4 s is 3 steps, not 4)
    n = max(
        np.ceil(interval_s / AUTO_MAX_STEP_S - 1e-9),
        np.ceil(max_speed_m_s * interval_s / AUTO_TRAVEL_PER_STEP_M - 1e-9),
        1.0,
    )
    return interval_s / float(n)


MIN_CORRIDOR_SAMPLES = 200
"""Fewest history samples wanted over a corridor's duration (assumption, issue 22: at 6 m/s
the 1e-4 s default gave five samples to fracture); :func:`output_interval_for`."""


def time_to_travel(
    spec: RigSpec, reach_m: float, ram_speed: float | None = None, ramp_s: float | None = None
) -> float:
    """When the impactor has travelled ``reach_m`` (s): the rig's table, else its speed.

    ``ram_speed``/``ramp_s`` override the rig's constant speed and ramp (and, as in
    :func:`motion`, a given speed replaces a table). A table that ends short of
    ``reach_m`` gives its last time, where the simulation ends.
    """
    if ram_speed is None and spec.motion_table is not None:
        ts, ds = (np.asarray(a, dtype=float) for a in spec.motion_table)
        if reach_m >= ds[-1]:
            return float(ts[-1])
        i = int(np.searchsorted(ds, reach_m, side="left"))  # first point at or past the reach
        if i == 0:
            return 0.0
        return float(ts[i - 1] + (reach_m - ds[i - 1]) / (ds[i] - ds[i - 1]) * (ts[i] - ts[i - 1]))
    speed = float(ram_speed or spec.speed_m_s)
    ramp = float(spec.ramp_s if ramp_s is None else ramp_s)
    if ramp <= 0:
        return reach_m / speed
    if reach_m < 0.5 * speed * ramp:  # still easing up to speed (see ram_travel)
        return float(np.sqrt(2.0 * reach_m * ramp / speed))
    return reach_m / speed + 0.5 * ramp


def output_interval_for(duration_s: float, dt: float, ceiling_s: float) -> float:
    """The history sample interval for a corridor lasting ``duration_s``.

    ``ceiling_s`` (the settings' ``output_interval_s``, else 1e-4 s) unless that gives the
    corridor fewer than :data:`MIN_CORRIDOR_SAMPLES` samples; then ``duration_s / 200``
    rounded down to a whole number of steps ``dt``, and never below one step.
    """
    if duration_s / MIN_CORRIDOR_SAMPLES >= ceiling_s:
        return ceiling_s
    return max(int(np.floor(duration_s / MIN_CORRIDOR_SAMPLES / dt + 1e-9)), 1) * dt


def motion(rig: Rig, options: SimOptions) -> tuple[int, np.ndarray, np.ndarray, int]:
    """Steps, impactor travel and velocity at every step, and the recording interval.

    A constant speed (the rig's or ``options.ram_speed``) runs until ``travel``; a
    displacement table runs until ``travel`` or the table's end, whichever comes first.
    """
    spec = rig.spec
    dt = options.dt
    every = max(int(round(options.output_interval / dt)), 1)
    table = spec.motion_table if options.ram_speed is None else None
    if table is None:
        speed = float(options.ram_speed or spec.speed_m_s)
        ramp = float(spec.ramp_s if options.ram_ramp_time is None else options.ram_ramp_time)
        t_end = options.travel / speed + (0.5 * ramp if ramp > 0 else 0.0)
        n = int(np.ceil(t_end / dt - 1e-9))
        n = int(np.ceil(n / every) * every)
        t = np.arange(n + 1) * dt
        return n, np.asarray(ram_travel(t, speed, ramp), float), ram_velocity(t, speed, ramp), every
    ts, ds = (np.asarray(a, dtype=float) for a in table)
    reach = min(options.travel, float(ds[-1]))
    t_end = float(np.interp(reach, ds, ts)) if ds[-1] > 0 else float(ts[-1])
    n = int(np.ceil(t_end / dt - 1e-9))
    n = int(np.ceil(n / every) * every)
    t = np.arange(n + 1) * dt
    travel = np.interp(t, ts, ds)
    slopes = np.diff(ds) / np.diff(ts)
    seg = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(slopes) - 1)
    velocity = np.where(t < ts[-1], slopes[seg], 0.0)
    return n, travel, velocity, every


def _axles(ps, rig: Rig, support_local: np.ndarray) -> np.ndarray:
    sb = rig.support_body
    return ps.parent[:, sb] + rotate(support_local, ps.c[:, sb], ps.s[:, sb])


def equilibrium(
    rig: Rig,
    r_xs: np.ndarray,
    r_ys: np.ndarray,
    cg_local: np.ndarray,
    link_local: np.ndarray,
    support_local: np.ndarray,
    gravity: float,
) -> np.ndarray:
    """Initial coordinates: the specimen at rest on its supports under its own weight.

    Support reactions and joint moments follow from the statics of the specimen
    (reactions along the loading axis at the axles, weights at the CGs); joint angles
    from inverting the (monotone) elastic characteristics. The statics are re-evaluated
    in the sagged, turned pose a few times (each pass shrinks the error by about the
    sag angle times the lateral offsets over the length), so the start is at rest to
    rounding. Along the specimen the free axial mode is fixed by placement: on rollers
    the specimen is set so the loading keeps its fraction of the span; on pivots the
    proximal axle sits on its pin.
    """
    n, nb = r_xs.shape[0], cg_local.shape[0]
    weight = rig.body_mass * gravity
    q = np.zeros((n, nb + 2))
    q[:, 0:2] = rig.joint[0]
    if gravity == 0.0:
        return q
    ua0, ub0 = rig.support_u
    fraction = (rig.ram_u - ua0) / (ub0 - ua0)
    K = r_xs.shape[2]
    xs_t = np.moveaxis(r_ys, 2, 0)  # inverse function: swap the tables
    ys_t = np.moveaxis(r_xs, 2, 0)
    slopes_t = forces.pwl_slopes(xs_t, ys_t, K)  # the same tables in every pass
    for _ in range(4):
        ps = pose(q, link_local)
        # rotate(cg_local, ps.c, ps.s)[..., 0], without its unused w half
        ucg = ps.parent[..., 0] + (ps.c * cg_local[:, 0] - ps.s * cg_local[:, 1])
        axles = _axles(ps, rig, support_local)
        ua, ub = axles[:, 0, 0], axles[:, 1, 0]
        rb = np.sum(weight * (ucg - ua[:, None]), axis=1) / (ub - ua)
        ra = weight.sum() - rb
        uj = ps.parent[:, 1:, 0]  # joint k is the parent point of body k + 1
        moments = np.stack(
            [
                ra * (uj[:, k] - ua)
                - np.sum(weight[: k + 1] * (uj[:, k, None] - ucg[:, : k + 1]), axis=1)
                for k in range(nb - 1)
            ],
            axis=1,
        )
        phi = -forces.pwl_odd_with_slopes(moments, xs_t, slopes_t, K)
        q = np.zeros((n, nb + 2))
        q[:, 0:2] = rig.joint[0]
        q[:, 3:] = np.cumsum(phi, axis=1)
        # Turn and lower the sagged specimen rigidly so each support sits at the static
        # deflection of its own reaction (ra proximal, rb distal).
        ps = pose(q, link_local)
        centre = _axles(ps, rig, support_local)
        target = rig.plate_w - rig.roller_radius
        target = target + np.stack([ra, rb], axis=1) / rig.normal_stiffness
        du = centre[:, 1, 0] - centre[:, 0, 0]
        dw = centre[:, 1, 1] - centre[:, 0, 1]
        rise = target[:, 1] - target[:, 0]
        beta = np.arcsin(rise / np.hypot(du, dw)) - np.arctan2(dw, du)
        cb, sb = np.cos(beta), np.sin(beta)
        pivot = centre[:, 0]
        q[:, 0:2] = pivot + rotate(q[:, 0:2] - pivot, cb, sb)
        q[:, 2:] += beta[:, None]
        q[:, 1] += target[:, 0] - pivot[:, 1]
        if rig.bilateral:
            q[:, 0] += ua0 - pivot[:, 0]
        else:
            # on rollers the loading keeps its fraction of the (sag-changed) span, as a
            # specimen is positioned under the ram; this also keeps mirror symmetry
            span = np.sqrt(du**2 + dw**2 - rise**2)
            q[:, 0] += rig.ram_u - fraction * span - pivot[:, 0]
    return q


def _table_slopes(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Segment slopes of tables (N, ..., K) along the last axis."""
    K = xs.shape[-1]
    if K == 0:
        return np.empty_like(xs)
    # an absurd table may overflow its slopes; that design then diverges and is flagged
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        return np.moveaxis(
            forces.pwl_slopes(np.moveaxis(xs, -1, 0), np.moveaxis(ys, -1, 0), K), 0, -1
        )


def prepare(rig: Rig, chars: Characteristics, options: SimOptions) -> Problem:
    """Resolve the options and per-design tables into a :class:`Problem`."""
    options.validate()
    n = chars.n_designs
    nb = rig.n_bodies
    if chars.restraint_angle.shape[1] != nb - 1:
        raise ValueError(
            f"designs carry {chars.restraint_angle.shape[1]} restraints; the rig's specimen "
            f"has {nb - 1} joints"
        )
    n_steps, travel, velocity, every = motion(rig, options)
    parent0 = rig.parent_point()
    cg_local = rig.body_cg - parent0
    link_local = np.diff(rig.joint, axis=0)  # joint k-1 -> joint k, on body k
    facet_local = rig.facet_point - parent0[rig.facet_body]
    support_local = rig.support_point - parent0[rig.support_body]
    gravity = rig.gravity if options.gravity else 0.0
    r_xs = np.ascontiguousarray(chars.restraint_angle, dtype=float)
    r_ys = np.ascontiguousarray(chars.restraint_moment, dtype=float)
    q0 = equilibrium(rig, r_xs, r_ys, cg_local, link_local, support_local, gravity)

    if rig.has_pad:
        c_xs = np.broadcast_to(rig.pad_xs, (n, rig.pad_xs.size))
        c_ys = np.broadcast_to(rig.pad_ys, (n, rig.pad_ys.size))
        c_damping = np.zeros(n)
    else:
        c_xs, c_ys = chars.skin_penetration, chars.skin_stress
        c_damping = chars.skin_damping

    # The impactor starts where it just touches the nearest facet (first contact at t = 0).
    ps = pose(q0, link_local)
    b = rig.facet_body
    pts = ps.parent[:, b] + rotate(facet_local, ps.c[:, b], ps.s[:, b])
    reach = np.full(pts.shape[:2], np.inf)
    for u_nose in rig.nose_u:
        du = pts[..., 0] - u_nose
        reach = np.minimum(
            reach,
            np.where(
                np.abs(du) < rig.nose_radius,
                pts[..., 1] - np.sqrt(np.maximum(rig.nose_radius**2 - du**2, 0.0)),
                np.inf,
            ),
        )
    ram_w0 = reach.min(axis=1) - options.ram_offset
    support_u0 = _axles(ps, rig, support_local)[..., 0]
    grip_local = rig.grip_point - parent0[rig.grip_body]
    gb = rig.grip_body
    grip_u0 = (ps.parent[:, gb] + rotate(grip_local, ps.c[:, gb], ps.s[:, gb]))[..., 0]

    def per_design(value, shape):
        # an owned, writable copy: numba compiles a second kernel for read-only arrays
        return np.array(np.broadcast_to(np.asarray(value, dtype=float), shape), order="C")

    stop = np.inf if options.stop_moment is None else options.stop_moment
    support = options.moment_support or rig.spec.moment_support
    return Problem(
        rig=rig,
        options=options,
        n_steps=n_steps,
        record_every=every,
        moment_support=MOMENT_SUPPORTS[support],
        ram_travel=np.ascontiguousarray(travel),
        ram_velocity=np.ascontiguousarray(velocity, dtype=float),
        q0=q0,
        ram_w0=ram_w0,
        support_u0=np.ascontiguousarray(support_u0),
        r_xs=r_xs,
        r_ys=r_ys,
        r_slopes=np.ascontiguousarray(_table_slopes(r_xs, r_ys)),
        damping=np.ascontiguousarray(chars.damping, dtype=float),
        rate_limit=per_design(options.rate_limit, (n, nb - 1)),
        c_xs=np.array(c_xs, dtype=float, order="C"),
        c_ys=np.array(c_ys, dtype=float, order="C"),
        c_slopes=np.ascontiguousarray(_table_slopes(np.asarray(c_xs), np.asarray(c_ys))),
        c_damping=np.ascontiguousarray(c_damping, dtype=float),
        stop_moment=per_design(stop, (n,)),
        cg_local=cg_local,
        link_local=np.ascontiguousarray(link_local[: max(nb - 2, 0)]),
        facet_local=np.ascontiguousarray(facet_local),
        support_local=np.ascontiguousarray(support_local),
        grip_local=np.ascontiguousarray(grip_local),
        grip_u0=np.ascontiguousarray(grip_u0),
        gravity=gravity,
    )


def allocate(p: Problem, filled: bool = True) -> SimulationResult:
    """An all-NaN result of the problem's size, for an engine to fill.

    ``filled=False`` leaves the histories uninitialised, for an engine that writes every
    sample itself (the compiled kernel): filling ~50 MB for 1024 designs costs as much
    as a tenth of simulating them.
    """
    n = p.n_designs
    nj = p.n_bodies - 1
    n_samples = p.n_steps // p.record_every + 1

    def nan(shape):
        return np.full(shape, np.nan) if filled else np.empty(shape)

    return SimulationResult(
        configuration=p.rig.configuration,
        restraint_names=p.rig.restraint_names,
        time=np.arange(n_samples) * p.record_every * p.options.dt,
        deflection=nan((n, n_samples)),
        ram_force=nan((n, n_samples)),
        support_force=nan((n, n_samples)),
        axial_force=nan((n, n_samples)),
        reaction=nan((n, n_samples, 2)),
        arm=nan((n, n_samples, 2)),
        moment=nan((n, n_samples)),
        angle=nan((n, n_samples, nj)),
        elastic=nan((n, n_samples, nj)),
        damping=nan((n, n_samples, nj)),
        energy=nan((n, n_samples, len(ENERGY_TERMS))),
        status=np.zeros(n, dtype=np.int8),
        stop={
            "time": nan(n),
            "deflection": nan(n),
            "moment": nan(n),
            "restraint_total": nan((n, nj)),
            "restraint_elastic": nan((n, nj)),
        },
    )


def simulate(rig: Rig, chars: Characteristics, options: SimOptions) -> SimulationResult:
    """Simulate every design in ``chars`` on ``rig``; no Python loop over designs."""
    problem = prepare(rig, chars, options)
    engine = options.engine
    if engine == "auto":
        from pedopt.sim import kernel

        engine = "numba" if kernel.available() else "numpy"
    if engine == "numba":
        from pedopt.sim import kernel

        res = kernel.run(problem, allocate(problem, filled=False))
    else:
        res = numpy_engine.run(problem, allocate(problem))
    res.force_channel = rig.spec.force_channel
    return res


__all__ = [
    "MIN_CORRIDOR_SAMPLES",
    "allocate",
    "cross",
    "equilibrium",
    "motion",
    "output_interval_for",
    "prepare",
    "ram_travel",
    "simulate",
    "time_to_travel",
]
