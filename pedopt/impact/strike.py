"""One strike end to end: the designs, the standing equilibrium, the run and its histories.

Designs come from calibration exports (``pedopt export --format json`` content) or, with
no run, from the paper's Table 4 with the paper's injury values; the Table 4 designs'
damping rate limits are their peak joint rates in the shipped bending studies, as the
export computes them for a calibrated design.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import numpy as np

from pedopt.errors import UserError
from pedopt.impact import engine
from pedopt.impact.files import Pedestrian, Vehicle
from pedopt.impact.model import (
    ImpactModel,
    LimbDesigns,
    build_model,
    limb_from_chars,
    repeat_designs,
)
from pedopt.model.segment import load_segment

OUTPUT_INTERVAL_S = 5e-5
"""History sample interval: 20 kHz, fine enough for the CFC 180 filter and the plots."""
STATIC_TOL_N = 1e-6
"""Newton's stop: every generalised force below this (N, Nm) at the standing equilibrium."""


def table4_limb(segment: str) -> LimbDesigns:
    """The paper's Table 4 design of a segment with the paper's injury criteria."""
    from pedopt.export import RATE_EXPONENT, peak_joint_rates
    from pedopt.injury import PAPER_INJURY_MOMENTS_NM
    from pedopt.study import load_study
    from pedopt.vocab import RESTRAINT_AT_LOCATION

    study = load_study(segment)
    x = study.space.table4()
    chars = study.space.decode(x, check_bounds=False)
    # peak_joint_rates reads a run's study and its options; the shipped study stands in
    rates = peak_joint_rates(SimpleNamespace(study=study, sim_options=study.sim_options), x[0])
    restraints = study.space.restraints
    limit = np.array([[max(per[r] for per in rates.values())] for r in restraints])
    injury = np.full((len(restraints), 1), np.nan)
    for config, moment in PAPER_INJURY_MOMENTS_NM.items():
        seg, location = config.split("_", 1)
        if seg == segment:
            injury[restraints.index(RESTRAINT_AT_LOCATION[location]), 0] = moment
    return limb_from_chars(
        segment,
        chars,
        limit,
        RATE_EXPONENT,
        injury,
        ("table4",),
        f"{segment}: the paper's Table 4 design and injury values",
    )


def solve_rest(
    residual: Callable[[np.ndarray, bool], np.ndarray], q: np.ndarray, what: str, max_iter: int = 60
) -> np.ndarray:
    """Positions (B, 3, N) where every generalised force vanishes, by Newton's method.

    ``residual(q, wide)`` gives the generalised forces at q; with ``wide`` q holds each
    design 2 x 3B times over (the central differences of the Jacobian, all in one batch).
    """
    nb, _, n = q.shape
    ndof = 3 * nb
    scale = np.tile([1.0, 1.0, 0.1], nb)  # m, m, rad: similar force changes per step
    h = 1e-7
    for _ in range(max_iter):
        g = residual(q, False).reshape(ndof, n)
        if np.max(np.abs(g)) < STATIC_TOL_N:
            return q
        qq = np.repeat(q.reshape(ndof, n), 2 * ndof, axis=1).reshape(ndof, n, 2 * ndof)
        for k in range(ndof):
            qq[k, :, 2 * k] += h * scale[k]
            qq[k, :, 2 * k + 1] -= h * scale[k]
        gb = residual(qq.reshape(nb, 3, -1), True).reshape(ndof, n, 2 * ndof)
        jac = (gb[:, :, 0::2] - gb[:, :, 1::2]) / (2 * h * scale[None, None, :])  # (dof, N, dof)
        step = np.linalg.solve(np.moveaxis(jac, 1, 0), -g.T[:, :, None])[:, :, 0]  # (N, dof)
        q = q + step.T.reshape(nb, 3, n)
    raise UserError(
        f"no {what} after {max_iter} Newton steps (largest residual force "
        f"{float(np.max(np.abs(g))):.3g} N)"
    )


def standing(m: ImpactModel) -> np.ndarray:
    """The static standing equilibrium (B, 3, N) under gravity.

    The soles are tied horizontally for the solve (friction holds nothing at rest); at
    the solution the tie carries no net force.
    """
    o = engine.Options(vehicle=False, anchor=True, injuries=False)
    big = repeat_designs(m, 6 * m.n_bodies)

    def residual(q: np.ndarray, wide: bool) -> np.ndarray:
        model = big if wide else m
        return engine.evaluate(model, engine.start_state(model, q), o).gen

    q0 = np.repeat(m.q0[:, :, None], m.n, axis=2)
    return solve_rest(
        residual, q0, "standing equilibrium: check the pedestrian file's stance and tables"
    )


@dataclass(frozen=True)
class Strike:
    """A finished strike: the model, the final state, histories (S, ..., N)."""

    model: ImpactModel
    final: engine.State
    time: np.ndarray  # (S,) s
    histories: dict[str, np.ndarray]
    dt: float
    provenance: dict[str, str] = field(default_factory=dict)  # inputs by name, for the report


def prepare(
    ped: Pedestrian,
    thigh_d: LimbDesigns,
    leg_d: LimbDesigns,
    vehicle: Vehicle | None,
    *,
    speed: float | None = None,
    hysteresis: bool = True,
    thigh_file: str | None = None,
    leg_file: str | None = None,
) -> tuple[ImpactModel, engine.State]:
    """The model and its start: standing at rest, the vehicle just touching the skin.

    Each segment's sections, joints and surface are the export's model when the designs
    carry one, else the model file ``thigh_file`` / ``leg_file`` (None: the shipped file).
    """
    thigh = thigh_d.model or load_segment("thigh", thigh_file)
    leg = leg_d.model or load_segment("leg", leg_file)
    m = build_model(ped, thigh, leg, thigh_d, leg_d, vehicle, speed=speed, hysteresis=hysteresis)
    q = standing(m)
    m = touch(m, q)
    return m, engine.start_state(m, q)


def touch(m: ImpactModel, q: np.ndarray) -> ImpactModel:
    """Place the front so that its nearest band just touches the skin at t = 0."""
    if not m.p_facet.size:
        return m
    body = m.f_body[m.p_facet]
    cs = (np.cos(q[:, 2]), np.sin(q[:, 2]))
    pos, _, _ = engine._points(q, np.zeros_like(q), cs, body, m.f_r[m.p_facet])
    height = -pos[1]
    inband = (height >= m.band_lo[m.p_band, None]) & (height <= m.band_hi[m.p_band, None])
    if not inband.any():
        raise UserError("no vehicle band reaches the limb's skin: check the bands' heights")
    gap = np.where(inband, pos[0] - m.band_offset[m.p_band, None], -np.inf)
    return replace(m, y_front0=float(np.max(gap)))


def run(
    m: ImpactModel,
    s: engine.State,
    duration: float,
    *,
    dt: float = engine.DT_S,
    options: engine.Options | None = None,
    every: float = OUTPUT_INTERVAL_S,
) -> Strike:
    """Integrate from s for ``duration`` seconds, sampling the histories every ``every``."""
    o = options or engine.Options()
    n_steps = int(round(duration / dt))
    stride = max(int(round(every / dt)), 1)
    rec: dict[str, list[np.ndarray]] = {
        k: [] for k in ("q", "v", "phi", "m_el", "m_d", "shear", "band", "ground")
    }
    times: list[float] = []
    nbands = m.band_lo.size
    onehot = (m.p_band[None, :] == np.arange(nbands)[:, None]).astype(float)  # (Bd, P)

    def record(s: engine.State, f: engine.Forces) -> None:
        times.append(s.t)
        for key, value in (
            ("q", s.q),
            ("v", s.v),
            ("phi", f.phi),
            ("m_el", f.m_el),
            ("m_d", f.m_d),
            ("shear", f.shear),
            ("band", onehot @ f.contact),
            ("ground", f.ground),
        ):
            rec[key].append(value)

    plan = engine.Plan(m, o)
    for i in range(n_steps):
        new, f = plan.step(s, dt)
        if i % stride == 0:
            record(s, f)
        s = new
    record(s, plan.evaluate(s))
    hist = {k: np.stack(v) for k, v in rec.items()}
    return Strike(m, s, np.asarray(times), hist, dt)


def sensor_kinematics(st: Strike) -> dict[str, np.ndarray]:
    """Velocity and CFC-filtered acceleration (S, 2, N) of the two sensor bodies' CGs."""
    from pedopt.filters import cfc_filter

    out = {}
    dt = float(np.mean(np.diff(st.time)))
    for name, body in zip(("thigh", "leg"), st.model.sensors, strict=True):
        vel = st.histories["v"][:, body, :2, :]
        acc = np.gradient(vel, st.time, axis=0)
        out[f"{name}_velocity"] = vel
        out[f"{name}_acceleration"] = cfc_filter(acc, dt, st.model.cfc, axis=0)
    return out


__all__ = ["Strike", "prepare", "run", "sensor_kinematics", "standing", "table4_limb", "touch"]
