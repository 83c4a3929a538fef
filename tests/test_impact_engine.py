"""The impact engine's physics: energy, standing, momentum, time step, fracture switch.

The designs are the paper's Table 4 (decoded from the model files) with an assumed damping
rate limit of 20 rad/s, so no bending simulation runs here.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pedopt.impact import engine, strike
from pedopt.impact.files import load_pedestrian, load_vehicle
from pedopt.impact.model import KNEE, LEG_JOINTS, limb_from_chars
from pedopt.study import load_study

PAPER_INJURY = {"thigh": [np.nan, 492.0, 280.0], "leg": [131.0, 344.0, 177.0]}


def limb(segment: str, n: int = 1, injury: list[float] | None = None):
    study = load_study(segment)
    x = np.repeat(study.space.table4(), n, axis=0)
    chars = study.space.decode(x, check_bounds=False)
    inj = np.repeat(np.array(injury or PAPER_INJURY[segment])[:, None], n, axis=1)
    return limb_from_chars(
        segment, chars, np.full((3, n), 20.0), 0.06, inj, ("t4",) * n, "test: Table 4"
    )


WALL = """
name = "a flat front: one band from the ground to above the hip"
speed_m_s = 11.1
[[bands]]
name = "wall"
height_mm = [0.0, 1200.0]
offset_mm = 0.0
penetration_mm = [20.0, 50.0, 100.0]
loading_N_mm = [5.0, 20.0, 80.0]
unloading_N_mm = [1.0, 8.0, 80.0]
"""


@pytest.fixture(scope="module")
def wall(tmp_path_factory):
    """A band no facet can slide out of: its edges are beyond the limb."""
    path = tmp_path_factory.mktemp("vehicle") / "wall.toml"
    path.write_text(WALL)
    return load_vehicle(path)


@pytest.fixture(scope="module")
def conservative(wall):
    """Table 4 limb struck by the wall, hysteresis off (the model and its standing start)."""
    return strike.prepare(load_pedestrian(), limb("thigh"), limb("leg"), wall, hysteresis=False)


@pytest.fixture(scope="module")
def struck():
    return strike.prepare(load_pedestrian(), limb("thigh"), limb("leg"), load_vehicle())


OFF = engine.Options(damping=False, friction=False, injuries=False)


def test_energy_is_conserved_with_damping_friction_and_hysteresis_off(conservative):
    m, s = conservative
    e0 = engine.energy(m, s, OFF)["total"]
    drift = []
    for i in range(int(round(0.035 / engine.DT_S))):
        s, _ = engine.step(m, s, engine.DT_S, OFF)
        if i % 25 == 0:
            drift.append(engine.energy(m, s, OFF)["total"] - e0)
    work = float(s.work[0])
    # the vehicle does kJ of work; semi-implicit Euler's energy error is O(dt): at
    # dt = 2e-5 s it stays within 0.25 % of that work
    assert work > 1000.0
    assert np.max(np.abs(drift)) < 2.5e-3 * work


def test_the_contact_is_dissipative_with_hysteresis_on(wall):
    m, s = strike.prepare(load_pedestrian(), limb("thigh"), limb("leg"), wall)
    e0 = engine.energy(m, s, OFF)["total"]
    for _ in range(int(round(0.035 / engine.DT_S))):
        s, _ = engine.step(m, s, engine.DT_S, OFF)
    # energy() counts the loading curve's energy, more than an unloading facet holds, so
    # with hysteresis the total can only fall (what the front kept): by 2.8 % of the work
    # here, ten times the conservative case's tolerance
    assert (engine.energy(m, s, OFF)["total"] - e0)[0] < -0.01 * s.work[0]


def test_standing_without_a_vehicle_only_settles(struck):
    m, s = struck
    weight = (m.mass.sum()) * m.gravity
    f = engine.evaluate(m, s, engine.Options(vehicle=False))
    assert f.ground.sum() == pytest.approx(weight, rel=1e-6)  # the ground carries everyone
    # the settling from the unloaded geometry is small: the hip sinks less than 2 mm
    assert 0 < s.q[0, 1, 0] - m.q0[0, 1] < 2e-3
    st = strike.run(m, s, 0.035, options=engine.Options(vehicle=False))
    moved = np.abs(st.histories["q"] - s.q[None]).max()
    assert moved < 1e-6  # m or rad over 35 ms
    assert np.isnan(st.final.t_fracture).all()


def test_a_free_limb_takes_the_impulse_the_band_delivers(struck):
    m, s = struck
    free = replace(m, ground_k=0.0, ground_c=0.0, mu=0.0)
    o = engine.Options(gravity=False, injuries=False)
    impulse = np.zeros(m.n)
    vz = []
    for _ in range(int(round(0.01 / engine.DT_S))):
        s, f = engine.step(free, s, engine.DT_S, o)
        impulse += engine.DT_S * f.contact.sum(0)
        vz.append((m.mass[:, None] * s.v[:, 1]).sum(0))
    momentum_y = (m.mass[:, None] * s.v[:, 0]).sum(0)
    assert impulse[0] > 5.0  # N s: the band really struck
    # the band pushes along -Y, and nothing else acts on the free limb in Y
    assert momentum_y == pytest.approx(-impulse, rel=1e-9)
    # vertical: nothing pushes the free limb along Z
    assert np.max(np.abs(vz)) < 1e-9 * impulse[0]


def test_results_converge_as_the_time_step_halves(struck):
    m, s = struck
    valgus = {}
    dts = (4 * engine.DT_S, 2 * engine.DT_S, engine.DT_S, engine.DT_S / 2)
    for dt in dts:
        st = strike.run(m, s, 0.012, dt=dt, every=8 * engine.DT_S)
        valgus[dt] = -st.histories["phi"][:, KNEE, 0]
    errors = [np.max(np.abs(valgus[a] - valgus[b])) for a, b in zip(dts, dts[1:], strict=False)]
    assert np.degrees(valgus[engine.DT_S]).max() > 2.0  # the knee really bends in 12 ms
    assert errors[0] > errors[1] > errors[2] and np.degrees(errors[2]) < 0.01


def test_the_fractures_converge_as_the_time_step_halves():
    """The sharp lower ridge breaks the leg early (here its mid restraint, at ~10.4 ms)."""
    m, s = strike.prepare(
        load_pedestrian(), limb("thigh"), limb("leg"), load_vehicle(sharp_lower_ridge=True)
    )
    times = {}
    for dt in (engine.DT_S, engine.DT_S / 2):
        st = strike.run(m, s, 0.035, dt=dt, every=1e-3)
        times[dt] = st.final.t_fracture[:, 0]
    a, b = times[engine.DT_S], times[engine.DT_S / 2]
    assert np.isfinite(a[list(LEG_JOINTS)]).any()  # the leg fractures
    assert np.array_equal(np.isfinite(a), np.isfinite(b))  # the same joints, and
    assert np.nanmax(np.abs(a - b)) < 1e-4  # within 0.1 ms


def test_a_restraint_fractures_when_its_moment_reaches_the_criterion(struck):
    m, s0 = struck
    j = LEG_JOINTS[2]  # the distal leg restraint
    no_injury = engine.Options(injuries=False)
    st = strike.run(m, s0, 0.008, options=no_injury, every=engine.DT_S)
    moment = np.abs(st.histories["m_el"][:, j, 0] + st.histories["m_d"][:, j, 0])
    k = int(np.argmax(moment > 0.6 * moment.max()))  # a sample on the rise
    assert 0.001 < st.time[k] < 0.008 and np.all(moment[:k] < moment[k])
    criterion = m.injury_Nm.copy()
    criterion[:] = np.nan
    criterion[j] = moment[k]
    hand = replace(m, injury_Nm=criterion)
    st2 = strike.run(hand, s0, 0.008, every=engine.DT_S)
    assert st2.final.t_fracture[j, 0] == pytest.approx(st.time[k], abs=1e-9)
    assert np.isnan(np.delete(st2.final.t_fracture[:, 0], j)).all()
    # up to the fracture nothing differs; afterwards only the residual restraint acts
    assert np.array_equal(st2.histories["q"][: k + 1], st.histories["q"][: k + 1])
    after = slice(k + 1, None)
    phi = st2.histories["phi"][after, j, 0]
    assert np.allclose(st2.histories["m_el"][after, j, 0], m.res_bend_k * phi)
    assert np.abs(st2.histories["m_el"][after, j, 0]).max() < 0.05 * moment[k]


def test_a_fractured_joint_is_free_in_shear_and_moment(struck):
    m, s = struck
    j = LEG_JOINTS[1]  # between bodies j and j + 1
    o = engine.Options(vehicle=False, gravity=False, damping=False)
    broken = s.broken.copy()
    broken[j] = True
    # shear: every body beyond the joint moved 1 mm along Y, so only joint j is strained
    q = s.q.copy()
    q[j + 1 :, 0] += 1e-3
    pulls = []
    for b in (s.broken, broken):
        f = engine.evaluate(m, replace(s, q=q, broken=b), o)
        pulls.append(-f.gen[j + 1 :, 0, 0].sum())  # the pin's pull on the distal chain
    strain = np.hypot(f.shear[j, 0], f.axial[j, 0])
    assert pulls[0] == pytest.approx(m.pin_k * strain, rel=1e-3)
    assert pulls[1] == pytest.approx(m.res_k * strain, rel=1e-3)
    # moment: the distal body turned 0.05 rad about its CG
    q = s.q.copy()
    q[j + 1, 2] += 0.05
    intact = engine.evaluate(m, replace(s, q=q), o)
    free = engine.evaluate(m, replace(s, q=q, broken=broken), o)
    assert abs(intact.m_el[j, 0]) > 10.0
    assert free.m_el[j, 0] == pytest.approx(m.res_bend_k * free.phi[j, 0])
    assert abs(free.m_el[j, 0]) < 0.05 * abs(intact.m_el[j, 0])


def test_every_design_of_a_batch_strikes_as_it_would_alone(struck):
    m1, s1 = struck
    ped, veh = load_pedestrian(), load_vehicle()
    thigh = limb("thigh", 2)
    leg = limb("leg", 2)
    leg = replace(leg, damping=leg.damping * np.array([1.0, 3.0]))  # design 1 differs
    m2, s2 = strike.prepare(ped, thigh, leg, veh)
    a = strike.run(m1, s1, 0.01, every=1e-3)
    b = strike.run(m2, s2, 0.01, every=1e-3)
    assert np.allclose(b.histories["q"][..., 0], a.histories["q"][..., 0], atol=1e-12)
    assert not np.allclose(b.histories["q"][..., 1], a.histories["q"][..., 0], atol=1e-6)


def test_the_intact_knee_shears_on_its_own_curve_and_holds_axially(struck):
    m, s = struck
    m = replace(m, ground_k=0.0, ground_c=0.0)  # the foot moves with the leg: no ground
    o = engine.Options(vehicle=False, gravity=False, damping=False)
    ped = load_pedestrian()
    phi = s.q[KNEE, 2, 0]  # the thigh's distal section T4 is the knee's body A
    a = m.axis[KNEE]
    axis = np.array(
        [np.cos(phi) * a[0] - np.sin(phi) * a[1], np.sin(phi) * a[0] + np.cos(phi) * a[1]]
    )
    normal = np.array([-axis[1], axis[0]])
    for direction, stiff in ((normal, False), (axis, True)):
        q = s.q.copy()
        q[KNEE + 1 :, :2, 0] += 5e-3 * direction  # the leg and foot moved 5 mm
        f = engine.evaluate(m, replace(s, q=q), o)
        pull = -f.gen[KNEE + 1 :, :2, 0].sum(0) @ direction  # the knee's pull back
        if stiff:  # axially the knee is a stiff pin
            assert pull == pytest.approx(m.pin_k * f.axial[KNEE, 0], rel=1e-3)
        else:  # in shear it follows the Ramet-shaped curve: 500 N at 5 mm
            x = [0.0, *ped.knee_shear.x]
            y = [0.0, *ped.knee_shear.y]
            assert pull == pytest.approx(np.interp(f.shear[KNEE, 0], x, y), rel=1e-3)
            # standing already shears the knee a little (its axis leans 8 deg under weight)
            rest = engine.evaluate(m, s, o).shear[KNEE, 0]
            assert f.shear[KNEE, 0] - rest == pytest.approx(5e-3, rel=1e-6)


def test_restraint_damping_follows_the_full_scale_rate_limited_law(struck):
    m, s = struck
    o = engine.Options(vehicle=False, gravity=False)
    j = LEG_JOINTS[0]
    v = s.v.copy()
    limit = m.r_limit[j, 0]
    v[j + 1, 2] += 10.0 * limit  # the distal body turning at ten times the rate limit
    f = engine.evaluate(m, replace(s, v=v), o)
    c = m.r_c[j, 0]
    # linear up to the limit, then c * limit * (rate / limit) ** 0.06: far below linear
    assert abs(f.m_d[j, 0]) == pytest.approx(c * limit * 10.0**0.06, rel=1e-9)
    assert abs(f.m_d[j, 0]) < 0.2 * c * 10.0 * limit


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def test_the_laid_out_tables_give_the_bits_of_the_segment_sum():
    """A plan's tables (all segments at once) sum their ramps in pwl_with_slopes' order."""
    from pedopt.sim.forces import pwl_odd_with_slopes, pwl_slopes, pwl_with_slopes

    rng = np.random.default_rng(24)
    k, p, n = 6, 40, 3
    tables = []
    for _ in range(2):
        xs = np.cumsum(rng.uniform(1e-3, 2.0, (k, p, n)), axis=0)
        ys = np.cumsum(rng.uniform(0.0, 5.0, (k, p, n)), axis=0)
        tables.append((xs, pwl_slopes(xs, ys, k)))
    # from below zero (the ramps clip) to beyond the last point (the extension)
    x = rng.uniform(-1.0, 1.3, (2, p, n)) * tables[0][0][-1]
    both = engine._Table(tables, k)(x)
    for i, (xs, slopes) in enumerate(tables):
        expected = pwl_with_slopes(x[i], xs, slopes, k)
        assert _same_bits(engine._Table([(xs, slopes)], k)(x[i]), expected)
        assert _same_bits(both[i], expected)
    shared_x, shared_y = np.array([1e-3, 4e-3, 9e-3, 2e-2]), np.array([10.0, 30.0, 45.0, 90.0])
    shared_s = pwl_slopes(shared_x, shared_y, 4)
    shear = rng.uniform(-3e-2, 3e-2, 7)
    expected = pwl_odd_with_slopes(shear, shared_x, shared_s, 4)
    got = np.sign(shear) * engine._Table([(shared_x, shared_s)], 4)(np.abs(shear))
    assert _same_bits(got, expected)


def test_a_plan_places_the_joints_ends_as_the_point_by_point_laws_do(struck):
    """The plan's one gather of every point gives joint_forces' joint laws to the bit."""
    m, s = struck
    st = strike.run(m, s, 2e-3)  # moving, loaded by the front
    s = replace(st.final, broken=st.final.broken.copy())
    s.broken[LEG_JOINTS[1]] = True  # one joint on its residual law too
    o = engine.Options(vehicle=False, gravity=False)
    f = engine.Plan(m, o).evaluate(s)
    gen = np.zeros_like(s.q)
    cs = (np.cos(s.q[:, 2]), np.sin(s.q[:, 2]))
    alone = engine.joint_forces(m, s.q, s.v, cs, s.broken, o, gen)
    for a, b in zip((f.phi, f.m_el, f.m_d, f.shear, f.axial), alone, strict=True):
        assert _same_bits(np.ascontiguousarray(a), np.ascontiguousarray(b))
    # no vehicle and no gravity: above the foot (where the sole acts) the joints are all
    assert _same_bits(f.gen[:-1], gen[:-1])
