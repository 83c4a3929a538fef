"""docs/model.md against the code: its generated tables, and its equations reimplemented.

The tables between ``generated`` markers must be what tools/model_tables.py computes
now (the rig-speed column of the arm-drift table here, the whole table in a slow
test). The geometry of docs/model.md section 4 (plane map, axles, levelling, cups,
skin offset, facets, grip anchors) and the laws of section 5 are rebuilt here in
plain numpy from the page's equations and compared with pedopt's, so the page and
the code cannot drift apart silently.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from pedopt.model import load_segment
from pedopt.sim import forces
from pedopt.sim.rig import build_rig, load_rig_spec, skin_polyline
from pedopt.sim.simulate import prepare, simulate
from pedopt.sim.types import SimOptions
from pedopt.vocab import CONFIGURATIONS, LOCATIONS

REPO = Path(__file__).resolve().parent.parent
PAGE = REPO / "docs" / "model.md"
_spec = importlib.util.spec_from_file_location("model_tables", REPO / "tools" / "model_tables.py")
tables = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tables)

STATIC_TABLES = [name for name in tables.TABLES if name != "arm-drift"]


def page() -> str:
    return PAGE.read_text(encoding="utf-8")


# --- the generated tables ----------------------------------------------------------


@pytest.mark.parametrize("name", STATIC_TABLES)
def test_generated_table_is_current(name):
    """Each table without a long run, recomputed, equals the page's block exactly."""
    assert tables.block(page(), name) == tables.TABLES[name](), (
        f"docs/model.md block {name!r} is stale: run python tools/model_tables.py"
    )


def drift_rows() -> dict[str, list[str]]:
    """The page's arm-drift table: configuration -> its drift cells (one per speed)."""
    rows = {}
    for line in tables.block(page(), "arm-drift").splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = [c.strip() for c in cells[1].split("/")]
    return rows


def test_arm_drift_at_the_rig_speed_is_current():
    """The 1.5 m/s column (five runs of ~2700 steps), recomputed, equals the page's."""
    column = tables.DRIFT_SPEEDS.index(tables.FAST_SPEED)
    rows = drift_rows()
    assert sorted(rows) == sorted(name for name, _ in tables.configurations())
    for name, st in tables.configurations():
        [(cell, _)] = tables.drift_cells(name, st, (tables.FAST_SPEED,))
        assert rows[name][column] == cell, (name, rows[name], cell)


@pytest.mark.slow
def test_arm_drift_table_is_current():
    """The whole arm-drift table (20 runs, the slowest ~420 000 steps) equals the page's."""
    assert tables.block(page(), "arm-drift") == tables.arm_drift_table()


def test_block_replacement_round_trips():
    """Rewriting a block with its own body changes nothing; a new body lands in place."""
    text = page()
    body = tables.block(text, "levelling")
    assert tables.replace_block(text, "levelling", body) == text
    changed = tables.replace_block(text, "levelling", "| x |")
    assert tables.block(changed, "levelling") == "| x |"
    assert tables.block(changed, "bodies") == tables.block(text, "bodies")


# --- section 4: the geometry, rebuilt from the page's equations ---------------------


def rotation(angle: float) -> np.ndarray:
    """R(theta) of section 2: a positive angle turns +u toward +w."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def spec_offset_vertices(line: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Section 4.5 by the other construction it states: each interior vertex is where the
    two neighbouring bone segments' lines, each moved o_i toward -w, intersect."""
    d = np.diff(line, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n = np.column_stack([-d[:, 1], d[:, 0]])
    n[n[:, 1] > 0] *= -1.0
    out = np.empty_like(line)
    out[0] = line[0] + offset[0] * n[0]
    out[-1] = line[-1] + offset[-1] * n[-1]
    for i in range(1, len(line) - 1):
        # n_{i-1} . (S - P_i) = o_i and n_i . (S - P_i) = o_i
        a = np.vstack([n[i - 1], n[i]])
        out[i] = line[i] + np.linalg.solve(a, np.array([offset[i], offset[i]]))
    return out


def test_skin_offset_is_perpendicular_to_each_strip_on_random_chains():
    rng = np.random.default_rng(20)
    for _ in range(200):
        nb = int(rng.integers(2, 9))
        du = rng.uniform(0.03, 0.12, nb)
        kinks = rng.uniform(-0.4, 0.4, nb)  # segment directions within +-23 deg of +u
        steps = np.column_stack([du * np.cos(kinks), du * np.sin(kinks)])
        line = np.vstack([rng.uniform(-0.1, 0.1, 2), steps]).cumsum(axis=0)
        offset = rng.uniform(0.0, 0.08, nb + 1)
        got = skin_polyline(line, offset)
        np.testing.assert_allclose(got, spec_offset_vertices(line, offset), rtol=0, atol=1e-12)


def plane(model, points_m: np.ndarray) -> np.ndarray:
    """Section 2: latero-medial u = Z, w = -Y; antero-posterior u = Z, w = -X."""
    axis = 1 if model.bending_plane == "latero-medial" else 0
    p = np.atleast_2d(points_m)
    return np.column_stack([p[:, 2], -p[:, axis]])


def spec_layout(segment: str, location: str) -> dict[str, np.ndarray]:
    """Sections 3 and 4 of docs/model.md, from the shipped model and rig files."""
    model = load_segment(segment)
    rig = load_rig_spec(f"ivarsson_{segment}")
    line = plane(model, model.bone_line_m())
    cg = plane(model, np.vstack([s.cg_m for s in model.sections]))
    skin = spec_offset_vertices(line, model.surface.offset_m)
    # 4.2: each axle along its end chord, dropped toward +w
    axles = []
    for end, (a, b) in enumerate(((line[0], line[1]), (line[-1], line[-2]))):
        e = (b - a) / np.linalg.norm(b - a)
        n = np.array([-e[1], e[0]])
        n = n if n[1] > 0 else -n
        axles.append(a + rig.inset_m[end] * e + rig.drop_m * n)
    axles = np.array(axles)
    # 4.3: turn everything by -level about the proximal axle
    level = np.arctan2(axles[1, 1] - axles[0, 1], axles[1, 0] - axles[0, 0])
    rot = rotation(-level)

    def turned(p):
        return (p - axles[0]) @ rot.T + axles[0]

    line, cg, skin, axles = turned(line), turned(cg), turned(skin), turned(axles)
    # 3: cups as point masses at the axles, with their own inertia about them
    axis = 0 if model.bending_plane == "latero-medial" else 1
    mass = np.array([s.mass_kg for s in model.sections])
    inertia = np.array([s.inertia_kgm2[axis] for s in model.sections])
    for end, b in enumerate((0, model.n_bodies - 1)):
        m2 = mass[b] + rig.cup_mass_kg
        cg2 = (mass[b] * cg[b] + rig.cup_mass_kg * axles[end]) / m2
        inertia[b] += (
            mass[b] * np.sum((cg[b] - cg2) ** 2)
            + rig.cup_inertia_kgm2
            + rig.cup_mass_kg * np.sum((axles[end] - cg2) ** 2)
        )
        mass[b], cg[b] = m2, cg2
    # 4.4: the nose at its span fraction; the contact radius (no pad on the shipped rigs)
    nose = axles[0, 0] + LOCATIONS[location] * (axles[1, 0] - axles[0, 0])
    radius = rig.nose_radius_m
    # 4.6: facets of each strip, kept within R + 15 mm of the nose along u
    points, areas, owners = [], [], []
    for i in range(model.n_bodies):
        a, b = skin[i], skin[i + 1]
        length = np.linalg.norm(b - a)
        k = max(round(length / model.surface.facet_length_m), 1)
        for j in range(k):
            centre = a + (j + 0.5) / k * (b - a)
            if abs(centre[0] - nose) <= radius + 0.015:
                points.append(centre)
                areas.append(length / k * model.surface.facet_width_m)
                owners.append(i)
    # 4.7: the grip on the section whose bone chord spans the nose's u (ties proximal)
    g = next(i for i in range(model.n_bodies) if line[i, 0] < nose <= line[i + 1, 0])
    t = (nose - line[g, 0]) / (line[g + 1, 0] - line[g, 0])
    return {
        "level_angle_rad": np.array(level),
        "support_point": axles,
        "body_mass": mass,
        "body_inertia": inertia,
        "body_cg": cg,
        "joint": line[1:-1],
        "nose_u": np.array([nose]),
        "facet_point": np.array(points),
        "facet_area": np.array(areas),
        "facet_body": np.array(owners),
        "grip_body": np.array([g]),
        "grip_point": (line[g] + t * (line[g + 1] - line[g]))[None, :],
        "plate_w": axles[:, 1] + rig.roller_radius_m,
    }


@pytest.mark.parametrize("configuration", list(CONFIGURATIONS))
def test_rig_layout_follows_the_page(configuration):
    """build_rig's arrays equal sections 3-4 of docs/model.md recomputed from the files."""
    segment, location = CONFIGURATIONS[configuration]
    rig = build_rig(
        load_segment(segment),
        load_rig_spec(f"ivarsson_{segment}"),
        configuration=configuration,
        location=location,
    )
    expected = spec_layout(segment, location)
    for field, value in expected.items():
        got = np.asarray(getattr(rig, field))
        assert got.shape == value.shape, field
        if got.dtype.kind in "iu":
            np.testing.assert_array_equal(got, value, err_msg=field)
        else:
            np.testing.assert_allclose(got, value, rtol=1e-12, atol=1e-12, err_msg=field)
    # levelled: both axles (and so both plates) at the same w
    assert abs(rig.support_point[1, 1] - rig.support_point[0, 1]) < 1e-12


# --- section 5: the force laws, from the page's equations --------------------------


def spec_pwl(x: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Section 5.1 by interpolation: through (0, 0) and the table, last slope continued."""
    px, py = np.concatenate([[0.0], xs]), np.concatenate([[0.0], ys])
    last = (py[-1] - py[-2]) / (px[-1] - px[-2])
    return np.where(x <= px[-1], np.interp(x, px, py), py[-1] + last * (x - px[-1]))


def test_characteristics_and_restraint_torque_follow_the_page():
    rng = np.random.default_rng(51)
    for _ in range(100):
        k = int(rng.integers(2, 6))
        xs = np.cumsum(rng.uniform(0.001, 0.15, k))
        ys = np.cumsum(rng.uniform(0.5, 600.0, k))
        phi = rng.uniform(-1.2 * xs[-1], 1.2 * xs[-1], 50)
        rate = rng.uniform(-40.0, 40.0, 50)
        c, limit = rng.uniform(0.0, 40.0), rng.uniform(0.5, 20.0)
        elastic, damping = forces.restraint_torque(
            phi, rate, xs, forces.pwl_slopes(xs, ys, k), k, c, limit, 0.06
        )
        np.testing.assert_allclose(
            elastic, np.sign(phi) * spec_pwl(np.abs(phi), xs, ys), rtol=1e-12, atol=1e-9
        )
        # 5.2: linear up to the rate limit, c r (|rate| / r)^0.06 beyond it, odd
        r = np.abs(rate)
        law = np.where(r <= limit, c * r, c * limit * (r / limit) ** 0.06)
        np.testing.assert_allclose(damping, np.sign(rate) * law, rtol=1e-12, atol=1e-12)
        linear = forces.damping_torque(rate, c, np.inf, 0.06)
        np.testing.assert_allclose(linear, c * rate, rtol=1e-12, atol=1e-12)


def test_support_and_grip_laws_follow_the_page():
    rng = np.random.default_rng(56)
    depth = rng.uniform(-1e-4, 1e-4, 500)
    rate = rng.uniform(-0.5, 0.5, 500)
    k, c = 2e7, 2000.0
    # 5.6 rollers: only pushes, the damper never pulls; pivots: both ways
    roller = forces.support_normal_force(depth, rate, k, c, False)
    expected = np.where(depth > 0, np.maximum(k * depth + c * rate, 0.0), 0.0)
    np.testing.assert_allclose(roller, expected, rtol=1e-12, atol=1e-9)
    assert np.any((depth > 0) & (k * depth + c * rate < 0)), "the sample has pulling dampers"
    pin = forces.support_normal_force(depth, rate, k, c, True)
    np.testing.assert_allclose(pin, k * depth + c * rate, rtol=1e-12, atol=1e-9)
    # 5.6 axial stop: free within +-gap (each side), spring and damper beyond either end
    x = rng.uniform(-3e-3, 3e-3, 500)
    gap = 1e-3
    stop = forces.axial_spring_force(x, rate, 1e5, 50.0, gap)
    expected = np.select(
        [x > gap, x < -gap],
        [-(1e5 * (x - gap) + 50.0 * rate), -(1e5 * (x + gap) + 50.0 * rate)],
        0.0,
    )
    np.testing.assert_allclose(stop, expected, rtol=1e-12, atol=1e-12)
    # 5.5 grip: the same law with gap 0, a spring about the rest position
    grip = forces.axial_spring_force(x, rate, 1e7, 1000.0, 0.0)
    np.testing.assert_allclose(grip, -(1e7 * x + 1000.0 * rate), rtol=1e-12, atol=1e-9)


def test_facet_normal_force_follows_the_page():
    """5.4: sigma(delta) A, plus the damping stress c_s A delta_dot, never pulling."""
    rng = np.random.default_rng(54)
    xs = np.array([0.012, 0.024, 0.06])
    ys = np.array([25774.0, 225000.0, 5e8])
    area = 2e-4
    pen = rng.uniform(-0.005, 0.03, 400)
    rate = rng.uniform(-2.0, 2.0, 400)
    c_s = 1e6
    elastic = forces.contact_elastic_force(pen, xs, forces.pwl_slopes(xs, ys, 3), 3, area)
    np.testing.assert_allclose(
        elastic, spec_pwl(np.maximum(pen, 0.0), xs, ys) * area, rtol=1e-12, atol=1e-12
    )
    normal = forces.contact_normal_force(elastic, pen, rate, c_s, area)
    expected = np.where(pen > 0, np.maximum(elastic + c_s * area * rate, 0.0), 0.0)
    np.testing.assert_allclose(normal, expected, rtol=1e-12, atol=1e-12)


# --- sections 6.1 and 8: the start pose, checked with the page's kinematics and statics


def spec_point(q: np.ndarray, rig, body: int, start: np.ndarray) -> np.ndarray:
    """Section 6.1: a point fixed to ``body`` (given in the start geometry) at coordinates q."""
    theta = q[2:]
    joint = [q[0:2]]
    for k in range(1, rig.n_bodies - 1):
        link = rig.joint[k] - rig.joint[k - 1]
        joint.append(joint[-1] + rotation(theta[k]) @ link)
    parent = 0 if body == 0 else body - 1
    return joint[parent] + rotation(theta[body]) @ (start - rig.joint[parent])


@pytest.mark.parametrize("configuration", ["leg_proximal_third", "thigh_mid_span"])
def test_start_is_the_static_equilibrium_of_the_page(configuration):
    st = tables.study(CONFIGURATIONS[configuration][0])
    rig = st.rigs[configuration]
    chars = st.space.decode(st.space.table4())
    p = prepare(rig, chars, SimOptions(travel=0.01))
    q = p.q0[0]
    nb = rig.n_bodies
    g = rig.gravity
    axles = np.array(
        [spec_point(q, rig, b, rig.support_point[i]) for i, b in enumerate([0, nb - 1])]
    )
    cg = np.array([spec_point(q, rig, b, rig.body_cg[b]) for b in range(nb)])
    joints = np.array([spec_point(q, rig, k + 1, rig.joint[k]) for k in range(nb - 1)])
    weight = rig.body_mass * g
    ua, ub = axles[:, 0]
    r_d = np.sum(weight * (cg[:, 0] - ua)) / (ub - ua)
    r_p = weight.sum() - r_d
    # four passes leave the statics satisfied to rounding (measured < 1e-10 relative)
    # step 3: each axle pressed into its plate by its own reaction over k_n
    depth = axles[:, 1] + rig.roller_radius - rig.plate_w
    np.testing.assert_allclose(depth * rig.normal_stiffness, [r_p, r_d], rtol=1e-9)
    # step 2: each joint angle is the inverse of its restraint at the sagging moment
    phi = np.diff(q[2:])
    for k in range(nb - 1):
        moment = r_p * (joints[k, 0] - ua) - np.sum(
            weight[: k + 1] * (joints[k, 0] - cg[: k + 1, 0])
        )
        xs, ys = chars.restraint_angle[0, k], chars.restraint_moment[0, k]
        np.testing.assert_allclose(
            -np.sign(phi[k]) * spec_pwl(abs(phi[k]), xs, ys), moment, rtol=1e-9
        )
        assert phi[k] < 0  # sagging: section 2's sign convention
    # step 4 (rollers): the ram centre at its fraction of the horizontal span
    fraction = (rig.ram_u - ua) / (ub - ua)
    np.testing.assert_allclose(fraction, rig.ram_position, rtol=0, atol=1e-12)
    # the ram just touches the nearest facet; the rest positions are the start pose's
    facets = np.array(
        [spec_point(q, rig, b, f) for b, f in zip(rig.facet_body, rig.facet_point, strict=True)]
    )
    du = facets[:, 0] - rig.nose_u[0]
    under = np.abs(du) < rig.nose_radius
    touch = np.min(facets[under, 1] - np.sqrt(rig.nose_radius**2 - du[under] ** 2))
    np.testing.assert_allclose(p.ram_w0[0], touch, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p.support_u0[0], axles[:, 0], rtol=0, atol=1e-12)
    grip = spec_point(q, rig, int(rig.grip_body[0]), rig.grip_point[0])
    np.testing.assert_allclose(p.grip_u0[0, 0], grip[0], rtol=0, atol=1e-12)


# --- sections 5 to 9 together: a few hundred steps of the page's equations -----------


def perp(a: np.ndarray) -> np.ndarray:
    return np.array([-a[1], a[0]])


class SpecChain:
    """Sections 5-7 and 9 of docs/model.md for one design, written from the page alone.

    The mass matrix and the generalised forces come from point Jacobians (section 6.2's
    kinetic energy, the virtual work of each force) rather than the closed forms the
    engines use, so agreement checks the page's formulas, not a copy of the code.
    """

    def __init__(self, rig, chars, problem) -> None:
        self.rig, self.p = rig, problem
        self.xs, self.ys = chars.restraint_angle[0], chars.restraint_moment[0]
        self.c = chars.damping[0]
        self.skin = (chars.skin_penetration[0], chars.skin_stress[0], chars.skin_damping[0])
        self.nb = rig.n_bodies
        self.parent_start = rig.joint[np.maximum(np.arange(self.nb) - 1, 0)]

    def kinematics(self, q, v):
        nb, th, thd = self.nb, q[2:], v[2:]
        joint, vjoint, links = [q[:2]], [v[:2]], {}
        for k in range(1, nb - 1):
            links[k] = rotation(th[k]) @ (self.rig.joint[k] - self.rig.joint[k - 1])
            joint.append(joint[-1] + links[k])
            vjoint.append(vjoint[-1] + thd[k] * perp(links[k]))
        parent = [joint[max(b - 1, 0)] for b in range(nb)]
        vparent = [vjoint[max(b - 1, 0)] for b in range(nb)]
        return parent, vparent, links

    def jacobian(self, b, r, links):
        """d(point)/dq for a point at world offset r from body b's parent point."""
        jac = np.zeros((2, 2 + self.nb))
        jac[:, :2] = np.eye(2)
        jac[:, 2 + b] = perp(r)
        for k in range(1, b):
            jac[:, 2 + k] = perp(links[k])
        return jac

    def evaluate(self, q, v, v_half, n):
        """6.4: every force at the velocity v of the step's time, but the restraints'
        damping at the half step's rates (v_half), implicit midpoint through its slope."""
        rig, p, nb = self.rig, self.p, self.nb
        th, thd = q[2:], v[2:]
        parent, vparent, links = self.kinematics(q, v)
        mass = np.zeros((2 + nb, 2 + nb))
        gen = np.zeros(2 + nb)

        def apply(b, r, force):
            nonlocal gen
            gen = gen + self.jacobian(b, r, links).T @ force

        for b in range(nb):
            r = rotation(th[b]) @ (rig.body_cg[b] - self.parent_start[b])
            jac = self.jacobian(b, r, links)
            mass += rig.body_mass[b] * jac.T @ jac
            mass[2 + b, 2 + b] += rig.body_inertia[b]
            quad = thd[b] ** 2 * r + sum(thd[k] ** 2 * links[k] for k in range(1, b))
            apply(b, r, rig.body_mass[b] * (quad + np.array([0.0, rig.gravity])))
        # 5.4 facets and 5.5 grips
        w_ram, v_ram = p.ram_w0[0] + p.ram_travel[n], p.ram_velocity[n]
        xs, ys, c_s = self.skin
        ram_force = 0.0
        fb = rig.facet_body
        r_f = np.array(
            [
                rotation(th[b]) @ (f - self.parent_start[b])
                for b, f in zip(fb, rig.facet_point, strict=True)
            ]
        )
        p_f = np.array([parent[b] for b in fb]) + r_f
        v_f = np.array([vparent[b] for b in fb]) + thd[fb, None] * np.column_stack(
            [-r_f[:, 1], r_f[:, 0]]
        )
        v_rel = v_f - np.array([0.0, v_ram])
        for i, u_n in enumerate(rig.nose_u):
            d = p_f - np.array([u_n, w_ram])
            dist = np.linalg.norm(d, axis=1)
            delta = rig.nose_radius - dist
            unit = d / dist[:, None]
            tangent = np.column_stack([-unit[:, 1], unit[:, 0]])
            elastic = spec_pwl(np.maximum(delta, 0.0), xs, ys)
            rate = -np.sum(v_rel * unit, axis=1)
            f_n = np.where(delta > 0, np.maximum((elastic + c_s * rate) * rig.facet_area, 0.0), 0.0)
            slip = np.sum(v_rel * tangent, axis=1)
            v_reg = rig.friction_velocity
            f_t = -rig.contact_friction * f_n * slip / np.sqrt(slip**2 + v_reg**2)
            force = f_n[:, None] * unit + f_t[:, None] * tangent
            ram_force += force[:, 1].sum()
            engaged = bool(np.any(f_n > 0))
            for j in np.flatnonzero(f_n > 0):
                apply(fb[j], r_f[j], force[j])
            if engaged:
                b = int(rig.grip_body[i])
                r = rotation(th[b]) @ (rig.grip_point[i] - self.parent_start[b])
                x = parent[b][0] + r[0] - p.grip_u0[0, i]
                rate = vparent[b][0] - thd[b] * r[1]
                damp = rig.grip_damping * rate if x != 0 else 0.0
                apply(b, r, np.array([-(rig.grip_stiffness * x + damp), 0.0]))
        # 5.6 supports: rolling rollers on the shipped rigs (friction at the axle, no stop)
        reaction, axle_u = np.zeros(2), np.zeros(2)
        for i, b in enumerate((0, nb - 1)):
            r = rotation(th[b]) @ (rig.support_point[i] - self.parent_start[b])
            axle = parent[b] + r
            vel = vparent[b] + thd[b] * perp(r)
            depth = axle[1] + rig.roller_radius - rig.plate_w[i]
            normal = max(rig.normal_stiffness * depth + rig.normal_damping * vel[1], 0.0)
            normal *= depth > 0
            v_reg = rig.friction_velocity
            friction = -rig.friction[i] * normal * vel[0] / np.sqrt(vel[0] ** 2 + v_reg**2)
            apply(b, r, np.array([friction, -normal]))
            reaction[i], axle_u[i] = normal, axle[0]
        # 5.2 restraints, linear damping at the half step's rates; 6.4 adds dt/2 times
        # the damping's slope c to the joint's block of M
        phi, phid = np.diff(th), np.diff(v_half[2:])
        h = 0.5 * p.options.dt
        for k in range(nb - 1):
            torque = np.sign(phi[k]) * spec_pwl(abs(phi[k]), self.xs[k], self.ys[k])
            torque += self.c[k] * phid[k]
            gen[2 + k] += torque
            gen[3 + k] -= torque
            block = h * self.c[k] * np.array([[1.0, -1.0], [-1.0, 1.0]])
            mass[2 + k : 4 + k, 2 + k : 4 + k] += block
        arm = np.abs(np.array([rig.nose_u[0], rig.nose_u[-1]]) - axle_u)
        out = {"ram_force": ram_force, "reaction": reaction, "arm": arm, "angle": phi}
        return np.linalg.solve(mass, gen), out

    def run(self, n_steps: int) -> dict[str, np.ndarray]:
        q, v = self.p.q0[0].copy(), np.zeros_like(self.p.q0[0])
        acc = np.zeros_like(v)
        dt = self.p.options.dt
        history: dict[str, list] = {}
        tare = None
        for n in range(n_steps + 1):
            # 6.4: v is the half step before t_n; forces see v + dt/2 times the last step's
            # accelerations
            acc, out = self.evaluate(q, v + 0.5 * dt * acc, v, n)
            tare = out["reaction"] if tare is None else tare
            out["reaction"] = out["reaction"] - tare
            out["moment"] = np.mean(out["reaction"] * out["arm"])
            for key, value in out.items():
                history.setdefault(key, []).append(value)
            v = v + dt * acc  # 6.4: the next half step's velocity, then the position
            q = q + dt * v
        return {key: np.array(value) for key, value in history.items()}


@pytest.mark.parametrize("configuration", ["thigh_mid_span"])  # its grip sits by a joint
def test_page_equations_reproduce_the_simulation(configuration):
    """400 steps (6 mm of ram travel at 1.5 m/s, skin and grip engaged) of SpecChain agree
    with pedopt's numpy engine sample for sample (1e-9 of each signal's largest value)."""
    st = tables.study(CONFIGURATIONS[configuration][0])
    rig = st.rigs[configuration]
    assert rig.spec.roller_mode == "rolling" and rig.spec.axial_stop is None  # SpecChain's case
    chars = st.space.decode(st.space.table4())
    n_steps = 400
    options = SimOptions(travel=n_steps * 1.5e-5, output_interval=1e-5, engine="numpy")
    problem = prepare(rig, chars, options)
    assert problem.n_steps == n_steps
    ours = SpecChain(rig, chars, problem).run(n_steps)
    res = simulate(rig, chars, options)
    theirs = {
        "ram_force": res.ram_force[0],
        "reaction": res.reaction[0],
        "arm": res.arm[0],
        "angle": res.angle[0],
        "moment": res.moment[0],
    }
    assert ours["ram_force"][-1] > 20.0  # into the skin (~50 N at 6 mm), so every law acts
    for key, value in theirs.items():
        scale = np.abs(value).max()
        np.testing.assert_allclose(ours[key], value, rtol=0, atol=1e-9 * scale, err_msg=key)
