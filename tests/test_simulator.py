"""Verification of the batched bending simulator, on the shipped rig and on other rigs.

Every check runs on today's three-point roller rig, a four-point rig and a pivot rig
with a pad: the two engines agree, a batch equals its designs one by one, the time
step converges, the quasi-static limit is beam statics, and energy balances.
"""

from __future__ import annotations

import dataclasses
import warnings
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from simcases import (
    BOTTOMING,
    REPO,
    four_point_rig_dict,
    load,
    pivot_pad_rig_dict,
    random_designs,
    shipped,
    shipped_model_dict,
    shipped_rig,
    shipped_rig_dict,
    uniform_model_dict,
    write,
)

from pedopt.model import Characteristics, ParameterSpace, load_segment
from pedopt.sim.numpy_engine import evaluate
from pedopt.sim.rig import Rig, build_rig, load_rig_spec
from pedopt.sim.simulate import prepare, simulate
from pedopt.sim.types import (
    DIVERGED,
    ENERGY_INPUTS,
    ENERGY_TERMS,
    OK,
    STOPPED,
    SimOptions,
    SimulationResult,
)

FIELDS = (
    "deflection",
    "ram_force",
    "support_force",
    "axial_force",
    "reaction",
    "arm",
    "moment",
    "angle",
    "elastic",
    "damping",
    "energy",
)
SHIPPED = [
    ("leg", "proximal_third"),
    ("leg", "mid_span"),
    ("leg", "distal_third"),
    ("thigh", "distal_third"),
    ("thigh", "mid_span"),
]


@pytest.fixture(scope="module")
def other_rigs(tmp_path_factory):
    """(model, space, rig) of a 6-section four-point and a 5-section pivot-with-pad case."""
    tmp = tmp_path_factory.mktemp("rigs")
    return {
        "four_point": load(tmp / "fp", uniform_model_dict(6), four_point_rig_dict()),
        "pivot_pad": load(tmp / "pv", uniform_model_dict(5), pivot_pad_rig_dict()),
    }


def corridor_end(configuration: str) -> float:
    """Last deflection of the reconstructed corridor, m."""
    csv = pd.read_csv(REPO / "corridors" / f"{configuration}.csv")
    return float(csv["deflection_mm"].iloc[-1]) * 1e-3


def concat(*chars: Characteristics) -> Characteristics:
    return Characteristics(
        *(
            np.concatenate([getattr(c, f) for c in chars])
            for f in Characteristics.__dataclass_fields__
        )
    )


def stiff(chars: Characteristics, factor: float = 1e9) -> Characteristics:
    """Absurdly stiff restraints: the explicit step cannot follow them (diverges)."""
    return dataclasses.replace(chars, restraint_angle=chars.restraint_angle / factor)


def max_rel_diff(a: np.ndarray, b: np.ndarray, floor: np.ndarray | None = None) -> float:
    """Largest |a - b| relative to max |a|, per design (leading axis), same NaNs in both.

    ``floor`` (per design) is the least scale: a signal that is only rounding, such as the
    joints' damping at rest (the implicit damping's slope times accelerations of 1e-13),
    is measured against the size of what it rounds in, not against itself.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    worst = 0.0
    rows = zip(a.reshape(a.shape[0], -1), b.reshape(b.shape[0], -1), strict=True)
    for i, (row_a, row_b) in enumerate(rows):
        if not np.isfinite(row_a).any():
            continue
        scale = np.nanmax(np.abs(row_a))
        if floor is not None:
            scale = max(scale, floor[i])
        diff = np.nanmax(np.abs(row_a - row_b))
        worst = max(worst, float(diff / scale) if scale > 0 else float(diff))
    return worst


def peaks(a: np.ndarray) -> np.ndarray:
    """Each design's largest |value| (0 for a design with no samples)."""
    flat = np.asarray(a, float).reshape(a.shape[0], -1)
    return np.array([np.nanmax(np.abs(r)) if np.isfinite(r).any() else 0.0 for r in flat])


def assert_results_equal(ref: SimulationResult, other: SimulationResult, rtol: float) -> float:
    """Every signal (each relative to its own max magnitude), status and stop record."""
    np.testing.assert_array_equal(ref.status, other.status)
    np.testing.assert_array_equal(ref.time, other.time)
    worst = 0.0
    # signals that are only rounding in some designs, measured against a millionth of
    # the larger quantity they are part of: the joints' damping where a design never
    # moves (one that diverges at its first step; 1e-13 Nm against 1 Nm of elastic
    # torque), the axial force of rolling rollers (4e-4 N against the support force)
    floors = {
        "damping": 1e-6 * peaks(ref.elastic),
        "axial_force": 1e-6 * peaks(ref.support_force),
    }
    for f in FIELDS:
        d = max_rel_diff(getattr(ref, f), getattr(other, f), floors.get(f))
        assert d <= rtol, (f, d)
        worst = max(worst, d)
    for key, val in ref.stop.items():
        d = max_rel_diff(val, other.stop[key])
        assert d <= rtol, ("stop", key, d)
        worst = max(worst, d)
    return worst


def take(res: SimulationResult, i: int) -> SimulationResult:
    """Design i of a batch result as a one-design result."""
    return SimulationResult(
        configuration=res.configuration,
        restraint_names=res.restraint_names,
        time=res.time,
        **{f: getattr(res, f)[i : i + 1] for f in FIELDS},
        status=res.status[i : i + 1],
        stop={k: v[i : i + 1] for k, v in res.stop.items()},
    )


def with_skin_damping(chars: Characteristics, value: float) -> Characteristics:
    return dataclasses.replace(chars, skin_damping=np.full(chars.n_designs, value))


# --- 1. engines -----------------------------------------------------------------


def engine_case(case: str, other_rigs):
    if case == "leg_default_stop":
        _, space = shipped("leg")
        X = np.vstack([space.table4(), space.lower, space.upper, random_designs(space, 2, 7)])
        chars = concat(space.decode(X), stiff(space.decode(space.table4())))
        stop = np.array([150.0, np.inf, 200.0, np.inf, 90.0, np.inf])
        options = SimOptions(travel=0.03, stop_moment=stop)
        return shipped_rig("leg", "mid_span"), chars, options
    if case == "thigh_all_options":
        _, space = shipped("thigh")
        X = np.vstack([space.table4(), random_designs(space, 3, 11)])
        chars = concat(space.decode(X), stiff(space.decode(X[:1])))
        chars = with_skin_damping(chars, 2.0e5)
        options = SimOptions(
            travel=0.02,
            dt=8e-6,
            output_interval=4e-5,
            moment_support="proximal",
            stop_moment=np.array([np.inf, 60.0, np.inf, np.inf, np.inf]),
            rate_limit=np.array([[3.0, 5.0, 8.0]]),
            rate_exponent=0.2,
            ram_speed=2.0,
            ram_ramp_time=2e-3,
            ram_offset=1e-3,
            tare_load_cells=False,
        )
        rig = shipped_rig("thigh", "distal_third")
        rig = rig.with_options(
            friction=np.array([0.2, 0.1]),
            friction_at_contact=np.array([True, False]),
            contact_friction=0.2,
        )
        return rig, chars, options
    _, space, rig = other_rigs[case]
    X = np.vstack([space.midpoint(), random_designs(space, 3, 13)])
    chars = concat(space.decode(X), stiff(space.decode(X[:1])))
    stop = np.array([np.inf, 40.0, np.inf, np.inf, np.inf])
    return rig, chars, SimOptions(travel=0.012, stop_moment=stop)


@pytest.mark.parametrize(
    "case", ["leg_default_stop", "thigh_all_options", "four_point", "pivot_pad"]
)
def test_numba_equals_numpy(case, other_rigs):
    rig, chars, options = engine_case(case, other_rigs)
    ref = simulate(rig, chars, dataclasses.replace(options, engine="numpy"))
    fast = simulate(rig, chars, dataclasses.replace(options, engine="numba"))
    # the batch exercises all three outcomes
    assert set(ref.status.tolist()) == {OK, DIVERGED, STOPPED}, ref.status
    assert_results_equal(ref, fast, rtol=1e-9)


# --- 2. batch independence ------------------------------------------------------


@pytest.mark.parametrize(
    ("case", "engine", "travel"),
    [
        ("thigh", "numpy", 0.006),
        ("thigh", "numba", 0.037),
        ("four_point", "numba", 0.012),
        ("pivot_pad", "numba", 0.012),
    ],
)
def test_batch_equals_one_by_one(case, engine, travel, other_rigs):
    if case == "thigh":
        _, space = shipped("thigh")
        rig = shipped_rig("thigh", "distal_third")
    else:
        _, space, rig = other_rigs[case]
    chars = space.decode(random_designs(space, 12, seed=3))
    options = SimOptions(travel=travel, engine=engine)
    batch = simulate(rig, chars, options)
    assert np.isfinite(batch.moment).all() and (batch.status == OK).all()
    for i in range(12):
        alone = simulate(rig, chars.take([i]), options)
        assert_results_equal(alone, take(batch, i), rtol=1e-10)


# --- 3. time-step convergence ---------------------------------------------------


@pytest.mark.parametrize("case", ["leg_mid_span", "thigh_distal_third", "four_point", "pivot_pad"])
def test_time_step_convergence(case, other_rigs):
    if case in ("four_point", "pivot_pad"):
        _, space, rig = other_rigs[case]
        chars = space.decode(space.midpoint())
        travel = 0.015
    else:
        segment, location = case.split("_", 1)
        _, space = shipped(segment)
        rig = shipped_rig(segment, location)
        chars = space.decode(space.table4())
        travel = corridor_end(case)
    curves = []
    grid = np.linspace(0.0, travel, 801)
    for dt in (1e-5, 2.5e-6):
        res = simulate(rig, chars, SimOptions(travel=travel, dt=dt, engine="numba"))
        assert res.status[0] == OK
        ok = np.isfinite(res.deflection[0])
        assert res.deflection[0, ok][-1] >= travel - 1e-12
        curves.append(np.interp(grid, res.deflection[0, ok], res.moment[0, ok]))
    peak = np.abs(curves[1]).max()
    assert peak > 20.0  # a real bending response, not a trivially small one
    rms = np.sqrt(np.mean((curves[0] - curves[1]) ** 2))
    assert rms < 0.01 * peak, rms / peak


# --- 4. quasi-static analytic limit ---------------------------------------------


QS_STIFFNESS = 2000.0  # Nm/rad, linear restraints
QS_SKIN = 3e9  # Pa/m, linear and stiff skin
QS_TRAVEL = 0.004  # m


def quasi_static_options(travel: float) -> SimOptions:
    return SimOptions(
        travel=travel,
        ram_speed=0.01,
        ram_ramp_time=0.2,
        output_interval=2e-3,
        engine="numba",
    )


def chain_levers(rig: Rig, res: SimulationResult, chars: Characteristics) -> np.ndarray:
    """(S, J) axial distance of each joint from the proximal axle, from the outputs only.

    The chain's shape follows from the recorded restraint angles; it is turned so that
    its two axles sit at the static deflection of their recorded reactions.
    """
    p = prepare(rig, chars, SimOptions(travel=1e-3))
    phi = res.angle[0]
    n_s, nj = phi.shape
    theta = np.zeros((n_s, nj + 1))
    theta[:, 1:] = np.cumsum(phi, axis=1)

    def rot(v, th):
        c, s = np.cos(th)[..., None], np.sin(th)[..., None]
        return np.concatenate(
            [c * v[..., :1] - s * v[..., 1:], s * v[..., :1] + c * v[..., 1:]], -1
        )

    joints = [np.zeros((n_s, 2))]
    for k in range(1, nj):
        joints.append(joints[-1] + rot(p.link_local[k - 1], theta[:, k]))
    joints = np.stack(joints, axis=1)
    parent = joints[:, np.maximum(np.arange(nj + 1) - 1, 0)]
    sb = rig.support_body
    axles = parent[:, sb] + rot(p.support_local, theta[:, sb])
    target = rig.plate_w - rig.roller_radius + res.reaction[0] / rig.normal_stiffness
    d = axles[:, 1] - axles[:, 0]
    beta = np.arcsin((target[:, 1] - target[:, 0]) / np.hypot(d[:, 0], d[:, 1]))
    beta -= np.arctan2(d[:, 1], d[:, 0])
    rel = joints - axles[:, :1]
    return rot(rel, np.broadcast_to(beta[:, None], rel.shape[:-1]))[..., 0]


def statics_case(name: str, other_rigs):
    if name in ("four_point", "pivot_pad"):
        _, space, rig = other_rigs[name]
        return rig, space.decode(space.midpoint()), 0.012
    segment, location = name.split("_", 1)
    model, _ = shipped(segment)
    # Beam statics hold for small rotations: linear restraints and a stiff linear skin,
    # a few mm of travel, and a level surface. (The shipped surface tapers: the ram then
    # pushes the specimen axially with 4-9 % of its force, and that force's couple with
    # the grip 60 mm below moves the reactions by 2-7 % from the lever rule: README,
    # "Supports and contact".)
    k = model.n_restraint_points
    angle = np.linspace(0.1, 0.5, k)
    angle[-1] = 0.6
    pen = np.array([1e-4, 2e-4, 0.06])
    chars = Characteristics(
        restraint_angle=np.broadcast_to(angle, (1, 3, k)).copy(),
        restraint_moment=np.broadcast_to(QS_STIFFNESS * angle, (1, 3, k)).copy(),
        damping=np.zeros((1, 3)),
        skin_penetration=pen[None],
        skin_stress=QS_SKIN * pen[None],
        skin_damping=np.zeros(1),
    )
    rig = shipped_rig(segment, location)
    facets = rig.facet_point.copy()
    facets[:, 1] = facets[:, 1].min()
    return rig.with_options(facet_point=facets), chars, QS_TRAVEL


@pytest.mark.parametrize(
    "name",
    [f"{s}_{loc}" for s, loc in SHIPPED if s == "leg"] + ["four_point", "pivot_pad"],
)
def test_quasi_static_limit_is_beam_statics(name, other_rigs):
    """At 0.01 m/s: the lever rule, M = P a b / L, and each joint carries its statics moment."""
    rig, chars, travel = statics_case(name, other_rigs)
    res = simulate(rig, chars, quasi_static_options(travel))
    assert res.status[0] == OK
    loaded = res.ram_force[0] > 0.2 * np.nanmax(res.ram_force[0])
    P = res.ram_force[0][loaded]
    r_a, r_b = res.reaction[0][loaded].T
    a, b = res.arm[0][loaded].T  # current distances of the supports to the nearest nose
    if rig.spec.loading == "four_point":
        # two equal noses: each support carries half, the moment is flat between the noses
        np.testing.assert_allclose(r_a, P / 2, rtol=0.02)
        np.testing.assert_allclose(r_b, P / 2, rtol=0.02)
        np.testing.assert_allclose(res.moment[0][loaded], P / 2 * (a + b) / 2, rtol=0.02)
    else:
        L = a + b
        np.testing.assert_allclose(r_a, P * b / L, rtol=0.02)  # lever rule
        np.testing.assert_allclose(r_b, P * a / L, rtol=0.02)
        np.testing.assert_allclose(res.moment[0][loaded], P * a * b / L, rtol=0.02)
    # every joint carries the moment of the reactions about it: rising from each support
    # to its nose, linear between two noses
    u_j = chain_levers(rig, res, chars)[loaded]
    span = (a + b + rig.spec.nose_spacing_m)[:, None]
    a_, b_ = a[:, None], b[:, None]
    m_a, m_b = (r_a * a)[:, None], (r_b * b)[:, None]
    between = m_a + (u_j - a_) / np.maximum(span - b_ - a_, 1e-12) * (m_b - m_a)
    static = np.where(
        u_j <= a_,
        r_a[:, None] * u_j,
        np.where(u_j >= span - b_, r_b[:, None] * (span - u_j), between),
    )
    elastic = -res.elastic[0][loaded]  # sagging bends the joints to negative angles
    peak = np.abs(elastic).max(axis=0)
    assert np.all(peak > 5.0)
    err = np.abs(static - elastic).max(axis=0) / np.abs(elastic).max()
    assert np.all(err < 0.02), err


def test_uniform_chain_approaches_euler_bernoulli(tmp_path):
    """Quasi-static mid-span deflection of n rigid sections with joint springs k = EI / l.

    As the number of sections grows the chain's bending deflection under a point load
    approaches the beam's P L^3 / (48 EI); the error falls with n.
    """
    EI, L = 150.0, 0.36  # N m^2, m
    errors = {}
    for n in (2, 4, 6, 8):
        model = uniform_model_dict(n, length_mm=L * 1e3, n_points=2)
        k = EI / (L / n)
        model["restraints"]["last_point"] = [0.6, 0.6 * k]
        model["bounds"]["angle_increment_rad"] = [[0.001, 0.5]]
        model["bounds"]["moment_increment_Nm"] = [[0.01, 0.5 * k]]
        rig = pivot_pad_rig_dict(bearing="distal")
        rig["supports"]["inset_mm"] = [0.0, 0.0]
        rig["supports"]["stiffness_N_m"] = 1e9
        rig["supports"]["pivot_stiffness_N_m"] = 1e9
        rig["pad"] = {"thickness_mm": 1.0, "penetration_mm": [0.5], "stress_Pa": [5e8]}
        rig["gravity_m_s2"] = 0.0
        m, space, r = load(tmp_path / f"n{n}", model, rig)
        # a linear restraint: the free point on the line M = k phi
        x = space.midpoint()
        x[0, 0::3] = 0.3
        x[0, 1::3] = 0.3 * k
        x[0, 2::3] = 0.0
        chars = space.decode(x)
        res = simulate(r, chars, quasi_static_options(0.004))
        assert res.status[0] == OK
        s = np.flatnonzero(np.isfinite(res.deflection[0]))[-1]
        P = res.ram_force[0, s]
        # bending deflection under the load: the joint rotations times their levers
        u = chain_levers(r, take(res, 0), chars)[s]
        span = res.arm[0, s].sum()
        c = res.arm[0, s, 0]
        lever = np.where(u <= c, u * (span - c) / span, c * (span - u) / span)
        bending = -np.sum(res.angle[0, s] * lever)
        errors[n] = abs(bending - P * span**3 / (48 * EI)) / (P * span**3 / (48 * EI))
    values = [errors[n] for n in (2, 4, 6, 8)]
    assert all(b < a for a, b in zip(values, values[1:], strict=False)), errors
    assert values[-1] < 0.05, errors


# --- 5. energy balance ----------------------------------------------------------


@pytest.mark.parametrize(
    "case",
    [
        "leg_proximal_third",
        "leg_mid_span",
        "thigh_distal_third",
        "leg_skin_damping",
        "four_point",
        "pivot_pad",
    ],
)
def test_energy_balance(case, other_rigs):
    if case in ("four_point", "pivot_pad"):
        _, space, rig = other_rigs[case]
        chars = space.decode(
            np.vstack([space.midpoint(), space.lower, random_designs(space, 1, 2)])
        )
        travel = 0.015
    else:
        segment, location = (
            ("leg", "mid_span") if case == "leg_skin_damping" else case.split("_", 1)
        )
        _, space = shipped(segment)
        rig = shipped_rig(segment, location)
        chars = space.decode(np.vstack([space.table4(), space.lower, space.upper]))
        if case == "leg_skin_damping":
            chars = with_skin_damping(chars, 5.0e5)
        travel = corridor_end(f"{segment}_{location}")
    res = simulate(rig, chars, SimOptions(travel=travel, gravity=True, engine="numba"))
    assert (res.status == OK).all()
    e = {name: res.energy[..., i] for i, name in enumerate(ENERGY_TERMS)}
    supplied = sum(e[k] for k in ENERGY_INPUTS)
    stored = sum(e[k] for k in ENERGY_TERMS if k not in ENERGY_INPUTS)
    ram_work = e["ram_work"][:, -1]
    assert np.all(ram_work > 0.05) and np.all(np.abs(e["gravity_work"][:, -1]) > 1e-4)
    for name in (
        "damping_dissipated",
        "friction_dissipated",
        "support_dissipated",
        "skin_dissipated",
    ):
        assert np.all(e[name] >= -1e-6 * ram_work[:, None]), name
    if case == "leg_skin_damping":
        assert np.all(e["skin_dissipated"][:, -1] > 0.01 * ram_work)  # the damping works
    err = np.abs(supplied - stored).max(axis=1) / ram_work
    assert np.all(err < 0.01), err


def test_equations_of_motion_balance_power(other_rigs):
    """Kinetic energy and the velocity-product terms of the engine's equations of motion.

    With the impactor and supports out of reach and gravity off, only the restraints
    act, so a correct Lagrangian system has d(KE)/dt = v . Q_restraint exactly:
    v . (M a) = v . Q - (1/2) v' (dM/dt) v. The mass matrix itself must give the
    kinetic energy of the CG velocities computed independently from the rig geometry.
    """
    for rig, space in (
        (shipped_rig("thigh", "mid_span"), shipped("thigh")[1]),
        (other_rigs["four_point"][2], other_rigs["four_point"][1]),
    ):
        chars = space.decode(random_designs(space, 6, seed=9))
        p = prepare(rig, chars, SimOptions(travel=0.01, gravity=False, ram_offset=2.0))
        nb = rig.n_bodies
        rng = np.random.default_rng(4)
        q = p.q0.copy()
        q[:, 1] -= 0.5  # lifted well off the supports
        q[:, 2:] += rng.normal(0.0, 0.15, (6, nb))
        v = rng.normal(0.0, 1.0, (6, nb + 2)) * np.r_[0.5, 0.5, np.full(nb, 20.0)]

        def cg_positions(q, p=p, nb=nb):
            th = q[:, 2:]
            joints = [q[:, None, 0:2]]
            for k in range(1, nb - 1):
                c, s = np.cos(th[:, k : k + 1]), np.sin(th[:, k : k + 1])
                a = p.link_local[k - 1]
                joints.append(joints[-1] + np.stack([c * a[0] - s * a[1], s * a[0] + c * a[1]], -1))
            joints = np.concatenate(joints, axis=1)
            parent = joints[:, np.maximum(np.arange(nb) - 1, 0)]
            c, s = np.cos(th), np.sin(th)
            r = p.cg_local
            return parent + np.stack([c * r[:, 0] - s * r[:, 1], s * r[:, 0] + c * r[:, 1]], -1)

        eps = 1e-7
        v_cg = (cg_positions(q + eps * v) - cg_positions(q - eps * v)) / (2 * eps)
        kinetic = 0.5 * np.einsum("b,nbd->n", rig.body_mass, v_cg**2)
        kinetic += 0.5 * np.einsum("b,nb->n", rig.body_inertia, v[:, 2:] ** 2)
        pa = p
        f = evaluate(pa, q, v, 0)
        mass = f["mass_matrix"]
        np.testing.assert_allclose(0.5 * np.einsum("ni,nij,nj->n", v, mass, v), kinetic, rtol=1e-8)
        assert np.all(np.linalg.eigvalsh(mass) > 0)
        assert np.all(f["reaction"] == 0) and np.all(f["ram_force"] == 0)
        torque = f["elastic"] + f["damping"]
        power_restraints = -np.sum(torque * f["phi_dot"], axis=1)
        m_dot = (
            evaluate(pa, q + eps * v, v, 0)["mass_matrix"]
            - evaluate(pa, q - eps * v, v, 0)["mass_matrix"]
        ) / (2 * eps)
        power = np.einsum("ni,nij,nj->n", v, mass, f["acc"]) + 0.5 * np.einsum(
            "ni,nij,nj->n", v, m_dot, v
        )
        scale = np.abs(power_restraints) + 0.5 * np.abs(np.einsum("ni,nij,nj->n", v, m_dot, v))
        assert np.all(np.abs(power - power_restraints) < 1e-6 * scale)


# --- 6. mirror symmetry and rest --------------------------------------------------


@cache
def symmetric_case(tmp: str):
    """A straight uniform 4-section specimen with skin, supports and ram placed symmetrically."""
    from pathlib import Path

    from simcases import shipped_rig_dict

    rig = shipped_rig_dict("leg")
    rig["loading"]["position"] = "mid_span"
    return load(Path(tmp), uniform_model_dict(4, skin=True, offset_mm=30.0), rig, "mid_span")


def mirrored(chars: Characteristics) -> Characteristics:
    """The distal restraint made the mirror image of the proximal one."""
    a, m, c = chars.restraint_angle.copy(), chars.restraint_moment.copy(), chars.damping.copy()
    a[:, 2], m[:, 2], c[:, 2] = a[:, 0], m[:, 0], c[:, 0]
    return dataclasses.replace(chars, restraint_angle=a, restraint_moment=m, damping=c)


def test_mirror_symmetric_specimen_loads_symmetrically(tmp_path_factory):
    _, space, rig = symmetric_case(str(tmp_path_factory.mktemp("sym")))
    chars = mirrored(space.decode(np.vstack([space.midpoint(), space.lower])))

    def asymmetry(dt, **kw):
        res = simulate(rig, chars, SimOptions(travel=0.02, dt=dt, engine="numba", **kw))
        assert (res.status == OK).all()
        scale = np.nanmax(np.abs(res.reaction))
        assert scale > 100.0
        return res, np.nanmax(np.abs(res.reaction[..., 0] - res.reaction[..., 1])) / scale

    res, asym = asymmetry(1e-5)
    assert asym < 1e-5
    assert np.nanmax(np.abs(res.arm[..., 0] - res.arm[..., 1])) < 1e-5 * np.nanmax(res.arm)
    assert np.nanmax(np.abs(res.angle[..., 0] - res.angle[..., 2])) < 1e-6
    # What is left is the time discretisation (the step is taken in coordinates that
    # are not mirror symmetric): it halves with the step, unlike a modelling asymmetry.
    _, asym_half = asymmetry(5e-6)
    assert asym_half < 0.6 * asym
    for support in ("proximal", "distal"):
        one, _ = asymmetry(1e-5, moment_support=support)
        assert max_rel_diff(res.moment, one.moment) < 1e-5


def test_supports_are_told_apart_on_an_asymmetric_test():
    """On the proximal third the proximal support carries 2/3 of the load: R_a a = R_b b."""
    _, space = shipped("leg")
    rig = shipped_rig("leg", "proximal_third")
    chars = space.decode(space.table4())
    base = SimOptions(travel=0.03, ram_speed=0.1, output_interval=1e-3, engine="numba")
    res = {
        s: simulate(rig, chars, dataclasses.replace(base, moment_support=s))
        for s in ("proximal", "distal", "mean")
    }
    r = res["mean"].reaction[0]
    loaded = res["mean"].ram_force[0] > 100.0
    assert np.all(r[loaded, 0] > 1.6 * r[loaded, 1])  # the near support takes more
    arm = res["mean"].arm[0]
    assert np.all(arm[loaded, 0] < 0.6 * arm[loaded, 1])
    np.testing.assert_allclose(res["proximal"].moment[0], r[:, 0] * arm[:, 0], rtol=1e-12)
    np.testing.assert_allclose(res["distal"].moment[0], r[:, 1] * arm[:, 1], rtol=1e-12)


@pytest.mark.parametrize("which", ["symmetric", "leg_mid_span", "thigh_distal_third", "pivot_pad"])
def test_specimen_at_rest_carries_its_weight(which, tmp_path_factory, other_rigs):
    if which == "symmetric":
        _, space, rig = symmetric_case(str(tmp_path_factory.mktemp("sym")))
        chars = mirrored(space.decode(np.vstack([space.midpoint(), space.lower])))
    elif which == "pivot_pad":
        _, space, rig = other_rigs["pivot_pad"]
        chars = space.decode(np.vstack([space.midpoint(), space.lower]))
    else:
        name, location = which.split("_", 1)
        _, space = shipped(name)
        rig = shipped_rig(name, location)
        chars = space.decode(np.vstack([space.table4(), space.lower, space.upper]))
    options = SimOptions(travel=0.1, ram_offset=1.0, tare_load_cells=False, engine="numba")
    res = simulate(rig, chars, options)
    assert (res.status == OK).all()
    assert np.all(res.ram_force == 0.0)  # the impactor never arrives
    weight = rig.total_mass * rig.gravity
    total = res.reaction.sum(axis=-1)
    # the equilibrium start: exactly the weight, shared as the statics of the rig say
    np.testing.assert_allclose(total[:, 0], weight, rtol=1e-9)
    u_a, u_b = rig.support_u
    r_b = np.sum(rig.body_mass * rig.gravity * (rig.body_cg[:, 0] - u_a)) / (u_b - u_a)
    np.testing.assert_allclose(res.reaction[:, 0, 1], r_b, rtol=2e-3)
    # ... and it stays put: no transient, no creep of the joints, no motion
    assert np.abs(total / weight - 1).max() < 1e-6
    assert np.abs(res.reaction - res.reaction[:, :1]).max() < 1e-6 * weight
    assert np.abs(res.angle - res.angle[:, :1]).max() < 1e-8
    assert np.abs(res.angle[:, 0]).max() > 1e-5  # it did sag under gravity
    assert np.abs(res.energy[:, :, ENERGY_TERMS.index("kinetic")]).max() < 1e-9
    if which == "symmetric":
        assert np.abs(res.reaction[..., 0] - res.reaction[..., 1]).max() < 1e-6 * weight
    # tared load cells read zero on the resting specimen, so does the segment moment
    tared = simulate(rig, chars, dataclasses.replace(options, tare_load_cells=True))
    assert np.abs(tared.reaction).max() < 1e-6 * weight
    assert np.abs(tared.moment).max() < 1e-6 * weight * rig.span


# --- 7. the specimen stays under the ram at every speed ---------------------------

SPEEDS = (0.01, 0.1, 1.5, 5.0)
BOWED_THIGH = (
    "the thigh's bone line is bowed in the bending plane (joint frames turned 8.1-12.2 deg "
    "for the femoral curvature, the hip centre off the shaft), so a restraint's rotation "
    "moves the proximal axle along its plate at first order; the Table 4 thigh's compliant "
    "proximal restraint turns 0.25-0.28 rad at quasi-static speed and the proximal arm grows "
    "by ~3 mm (geometry of the rollers, which the paper's arms follow dynamically; see "
    "README, 'Supports')"
)


def arm_cases():
    for segment, location in SHIPPED:
        for speed in SPEEDS:
            marks = ()
            if segment == "thigh" and speed <= 0.1:
                marks = pytest.mark.xfail(strict=True, reason=BOWED_THIGH)
            yield pytest.param(
                segment, location, speed, marks=marks, id=f"{segment}_{location}-{speed}"
            )


def arm_history(segment: str, location: str, speed: float):
    _, space = shipped(segment)
    rig = shipped_rig(segment, location)
    options = SimOptions(
        travel=corridor_end(f"{segment}_{location}") + 0.002,
        ram_speed=speed,
        output_interval=max(1e-4, 1.5e-4 / speed),
        engine="numba",
    )
    res = simulate(rig, space.decode(space.table4()), options)
    assert res.status[0] == OK
    d = res.deflection[0]
    keep = np.isfinite(d) & (d <= corridor_end(f"{segment}_{location}") + 1e-12)
    return res, keep


@pytest.mark.parametrize(("segment", "location", "speed"), list(arm_cases()))
def test_moment_arms_stay_within_2_mm(segment, location, speed):
    res, keep = arm_history(segment, location, speed)
    arm = res.arm[0][keep]
    drift = np.abs(arm - arm[0]).max(axis=0)
    assert np.all(drift < 0.002), drift


def straightened_thigh(tmp: Path) -> tuple:
    """The shipped thigh with its joints moved onto the hip-knee line: no bow."""
    data = shipped_model_dict("thigh")
    a = np.array(data["landmarks"]["proximal_centre_mm"], dtype=float)
    b = np.array(data["landmarks"]["distal_centre_mm"], dtype=float)
    axis = (b - a) / np.linalg.norm(b - a)
    for joint in data["joints"]:
        p = np.array(joint["position_mm"], dtype=float)
        joint["position_mm"] = (a + ((p - a) @ axis) * axis).tolist()
    model = load_segment("thigh", write(tmp, "model", data))
    spec = load_rig_spec(write(tmp, "rig", shipped_rig_dict("thigh")))
    return model, ParameterSpace(model, BOTTOMING["thigh"]), spec


@pytest.mark.parametrize("location", ["distal_third", "mid_span"])
def test_thigh_arm_drift_is_the_geometry_of_the_bowed_femur(location, tmp_path):
    """Why the thigh misses 2 mm: the bow moves the proximal axle out, a straight bone in.

    On rollers the arms follow the specimen's geometry (the paper measured them
    dynamically for that reason). A straight specimen's chord can only shorten, so both
    arms shrink; the bowed thigh's proximal arm grows instead, at first order in the
    proximal restraint's rotation. Either way no slip is involved: the ram keeps its
    fraction of the span (test_ram_keeps_its_place_on_the_span).
    """
    end = corridor_end(f"thigh_{location}")
    options = SimOptions(travel=end + 0.002, ram_speed=0.01, output_interval=0.015, engine="numba")

    def drift(model_space_spec) -> np.ndarray:
        model, space, spec = model_space_spec
        rig = build_rig(model, spec, configuration=f"thigh_{location}", location=location)
        res = simulate(rig, space.decode(space.table4()), options)
        d = res.deflection[0]
        arm = res.arm[0][np.isfinite(d) & (d <= end + 1e-12)]
        return (arm[-1] - arm[0]) * 1e3  # mm

    model, space = shipped("thigh")
    bowed = drift((model, space, load_rig_spec("ivarsson_thigh")))
    straight = drift(straightened_thigh(tmp_path))
    assert bowed[0] > 2.0, bowed  # the proximal axle rolls out, away from the ram
    assert np.all(straight < 0.0), straight  # chord shortening: both axles roll in
    assert abs(bowed[1]) < 1.0, bowed  # the distal half is nearly straight


@pytest.mark.parametrize("speed", SPEEDS)
@pytest.mark.parametrize(("segment", "location"), SHIPPED)
def test_ram_keeps_its_place_on_the_span(segment, location, speed):
    """No squeeze-out: the load stays at its span fraction and the ram stays in contact."""
    res, keep = arm_history(segment, location, speed)
    arm = res.arm[0][keep]
    fraction = arm[:, 0] / arm.sum(axis=1)
    assert np.abs(fraction - fraction[0]).max() < 0.01
    force = res.ram_force[0][keep]
    assert force[-1] > 0.0  # still in contact at the corridor's end
    # the axial pull of the tapered surface is a modest share of the ram force
    share = np.abs(res.axial_force[0][keep]).max() / force.max()
    assert share < 0.25, share


# --- 8. robustness ----------------------------------------------------------------


def robustness_batch():
    _, space = shipped("leg")
    even = np.arange(space.n_var) % 2 == 0
    X = np.vstack(
        [
            space.lower,
            space.upper,
            np.where(even, space.lower, space.upper),
            np.where(even, space.upper, space.lower),
            space.table4(),
        ]
    )
    good = space.decode(X)
    t4 = good.take([4])
    floppy = dataclasses.replace(
        t4, restraint_moment=t4.restraint_moment * 1e-6, damping=t4.damping * 0
    )
    mush = dataclasses.replace(t4, skin_stress=t4.skin_stress * 1e-9)  # the ram goes through
    # finite inputs whose contact slopes overflow: inf and NaN appear inside the step
    overflow = dataclasses.replace(t4, skin_stress=t4.skin_stress * 1e299)
    return good, concat(good, stiff(t4), floppy, mush, overflow)


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_pathological_designs_are_contained(engine):
    good, chars = robustness_batch()
    n_good = good.n_designs
    rig = shipped_rig("leg", "mid_span")
    options = SimOptions(travel=0.05, engine=engine)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not even a warning leaks out
        res = simulate(rig, chars, options)
    assert (res.status[:n_good] == OK).all(), res.status
    assert (res.status[n_good:] == DIVERGED).all(), res.status
    for f in FIELDS:
        assert np.isfinite(getattr(res, f)[:n_good]).all(), f
    for i in range(n_good, chars.n_designs):
        ok = np.isfinite(res.deflection[i])
        assert ok[0] and not ok[-1]
        # samples stop at divergence and never resume
        assert np.all(np.diff(ok.astype(int)) <= 0)
    alone = simulate(rig, good, options)
    for i in range(n_good):
        assert_results_equal(take(alone, i), take(res, i), rtol=1e-10)


def test_too_large_a_step_is_flagged_not_raised():
    # the implicit joint damping keeps real designs stable at 1 ms (inaccurate, not
    # diverging), so the restraints are made too stiff for an explicit elastic step
    _, space = shipped("leg")
    chars = stiff(space.decode(np.vstack([space.table4(), space.upper])), 1e3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = simulate(
            shipped_rig("leg", "mid_span"),
            chars,
            SimOptions(travel=0.03, dt=1e-3, output_interval=1e-3),
        )
    assert (res.status == DIVERGED).all()


# --- 9. stop condition and motion -------------------------------------------------


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_stop_at_moment(engine):
    _, space = shipped("leg")
    X = np.vstack([space.table4(), random_designs(space, 2, 5)])
    targets = np.array([100.0, 60.0, 1e6])
    dt = 1e-5
    options = SimOptions(travel=0.03, dt=dt, output_interval=dt, stop_moment=targets, engine=engine)
    rig = shipped_rig("leg", "mid_span")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = simulate(rig, space.decode(X), options)
    np.testing.assert_array_equal(res.status, [STOPPED, STOPPED, OK])
    total = res.elastic + res.damping
    for i in (0, 1):
        assert res.stop["moment"][i] == targets[i]
        k = np.flatnonzero(np.isfinite(res.moment[i]))[-1]  # the crossing sample
        assert np.isnan(res.moment[i, k + 1 :]).all()
        assert res.moment[i, k - 1] < targets[i] <= res.moment[i, k]
        assert np.all(res.moment[i, 1:k] < targets[i])
        t_stop = res.stop["time"][i]
        assert res.time[k - 1] <= t_stop <= res.time[k]
        assert res.stop["deflection"][i] == pytest.approx(rig.spec.speed_m_s * t_stop, rel=1e-12)
        for key, series in (("restraint_total", total), ("restraint_elastic", res.elastic)):
            lo = np.minimum(series[i, k - 1], series[i, k])
            hi = np.maximum(series[i, k - 1], series[i, k])
            got = res.stop[key][i]
            assert np.all((lo - 1e-12 <= got) & (got <= hi + 1e-12)), (key, lo, got, hi)
            # at the same fraction of the step as the moment reached its target
            frac = (targets[i] - res.moment[i, k - 1]) / (res.moment[i, k] - res.moment[i, k - 1])
            want = series[i, k - 1] + frac * (series[i, k] - series[i, k - 1])
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
        assert t_stop == pytest.approx(res.time[k - 1] + frac * dt, rel=1e-12)
    assert np.isnan(res.stop["moment"][2]) and np.isfinite(res.moment[2]).all()


def test_displacement_table_motion(tmp_path):
    """A prescribed displacement table is followed, and equals constant speed when linear."""
    from simcases import shipped_model_dict, shipped_rig_dict

    rig_d = shipped_rig_dict("leg")
    rig_d["loading"]["position"] = "mid_span"
    const = load(tmp_path / "c", shipped_model_dict("leg"), rig_d, "mid_span")
    rig_d = dict(rig_d, motion={"table_ms_mm": [[0.0, 0.0], [10.0, 15.0], [40.0, 30.0]]})
    table = load(tmp_path / "t", shipped_model_dict("leg"), rig_d, "mid_span")
    space = const[1]
    chars = space.decode(space.table4())
    a = simulate(const[2], chars, SimOptions(travel=0.012, engine="numba"))
    b = simulate(table[2], chars, SimOptions(travel=0.012, engine="numba"))
    assert_results_equal(a, b, rtol=1e-9)  # 1.5 m/s for the first 10 ms in both
    c = simulate(table[2], chars, SimOptions(travel=0.025, engine="numba", output_interval=1e-3))
    ok = np.isfinite(c.deflection[0])
    np.testing.assert_allclose(
        c.deflection[0, ok], np.interp(c.time[ok], [0, 0.01, 0.04], [0, 0.015, 0.03]), atol=1e-12
    )
    assert c.deflection[0, ok][-1] == pytest.approx(0.025, abs=1e-9)
