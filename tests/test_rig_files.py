"""Every field of a rig file, from the text a user writes to the physics it must produce.

Each test takes the text of the shipped leg rig file (or, for what a skinned specimen
cannot carry, a pad or a two-nosed impactor, the text of a made-up rig on a straight
bone), changes one option in that text, reads it the way pedopt does (load_rig_spec and
build_rig, a study file, or ``pedopt simulate --study``) and checks what the option must
do to the physics: the forces of the numpy engine at a chosen state, against the same
forces worked out here by hand from the numbers written in the file, or the motion of a
short simulation. An option that is read and then ignored, or applied with the wrong
sign or at the wrong point, fails its test (issue 20: a sliding roller's friction at
the axle and an axial stop's gap of the wrong sign escaped every test before).

States: ``du``/``dw`` move the whole specimen rigidly from where prepare() starts it,
``vu``/``vw`` give it that rigid velocity, so every force below has a closed form. With
``touching=False`` the impactor starts 5 mm short of the skin, so only the supports act.
"""

from __future__ import annotations

import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from simcases import (
    BOTTOMING,
    REPO,
    four_point_rig_dict,
    pivot_pad_rig_dict,
    shipped,
    shipped_model_dict,
    uniform_model_dict,
    write,
)

from pedopt import cli
from pedopt.cli.simulate import histories
from pedopt.model import ParameterSpace, load_segment
from pedopt.model.segment import ModelFileError, SegmentModel
from pedopt.model.space import Characteristics
from pedopt.objectives import measured_channel, measured_moment
from pedopt.optimise.settings import load_settings
from pedopt.sim import numpy_engine
from pedopt.sim.rig import Rig, build_rig, load_rig_spec
from pedopt.sim.simulate import prepare, simulate, time_to_travel
from pedopt.sim.types import Problem, SimOptions
from pedopt.study import load_study

LEG_TEXT = (REPO / "configs" / "rigs" / "ivarsson_leg.toml").read_text()
STUDY_TEXT = (REPO / "configs" / "studies" / "leg.toml").read_text()
CLEAR_M = 0.005  # impactor start short of the skin for support-only states
MM = 1e-3
B = 4  # bodies of the shipped leg and of the straight test bone


# --------------------------------------------------------------------------- the text


def set_option(text: str, table: str, key: str, value: str | None) -> str:
    """``text`` with ``key = value`` (TOML) in ``[table]`` ('' for the top level).

    An existing key is replaced (``None`` removes it); a missing one is added under the
    table's header (the table is appended when the file has none).
    """
    lines = text.splitlines()
    section, header, hits = "", None, []
    for i, line in enumerate(lines):
        s = line.strip()
        if s.startswith("["):
            section = s.strip("[]").strip()
            header = i if section == table else header
        elif section == table and re.match(rf"{re.escape(key)}\s*=", s):
            hits.append(i)
    assert len(hits) <= 1, f"{key} appears {len(hits)} times in [{table}]"
    if hits:
        if value is None:
            del lines[hits[0]]
        else:
            lines[hits[0]] = f"{key} = {value}"
        return "\n".join(lines) + "\n"
    assert value is not None, f"no {key} in [{table}] to remove"
    if table == "":
        lines.insert(0, f"{key} = {value}")
    elif header is None:
        lines += ["", f"[{table}]", f"{key} = {value}"]
    else:
        lines.insert(header + 1, f"{key} = {value}")
    return "\n".join(lines) + "\n"


def edit(text: str, *changes: tuple[str, str, str | None]) -> str:
    for table, key, value in changes:
        text = set_option(text, table, key, value)
    return text


def toml_text(data: dict) -> str:
    """A made-up rig's dict as a rig file's text, one ``key = value`` line per field."""
    top = [f"{k} = {json.dumps(v)}" for k, v in data.items() if not isinstance(v, dict)]
    tables = [
        "\n".join([f"[{name}]", *(f"{k} = {json.dumps(v)}" for k, v in table.items())])
        for name, table in data.items()
        if isinstance(table, dict)
    ]
    return "\n\n".join(["\n".join(top), *tables]) + "\n"


def leg(*changes: tuple[str, str, str | None]) -> str:
    """The shipped leg rig file's text with some options changed."""
    return edit(LEG_TEXT, *changes)


def from_text(
    tmp_path: Path,
    text: str,
    model: SegmentModel | None = None,
    location: str = "mid_span",
    name: str = "rig",
) -> Rig:
    """Write the rig text to a file and read it back as pedopt does."""
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return build_rig(
        model or shipped("leg")[0],
        load_rig_spec(path),
        configuration=f"case_{location}",
        location=location,
    )


def values(text: str) -> dict:
    """The file's numbers, read independently of pedopt, for the hand computations."""
    return tomllib.loads(text)


def leg_chars() -> Characteristics:
    _, space = shipped("leg")
    return space.decode(space.table4())


def beam(tmp_path: Path) -> tuple[SegmentModel, Characteristics]:
    """A straight 360 mm bone of four equal sections, with no skin (the rig needs a pad)."""
    model = load_segment("beam", write(tmp_path, "beam", uniform_model_dict(B)))
    space = ParameterSpace(model, None)
    return model, space.decode(space.midpoint())


# --------------------------------------------------------------------------- a state


@dataclass(frozen=True)
class Snapshot:
    problem: Problem
    forces: dict
    gen: np.ndarray  # (2 + B,) generalised forces on design 0: (u, w), then body torques
    k: int  # step of the impactor motion


def snapshot(
    rig: Rig,
    chars: Characteristics,
    *,
    du: float = 0.0,
    dw: float = 0.0,
    vu: float = 0.0,
    vw: float = 0.0,
    travel: float = 0.0,
    touching: bool = True,
    gravity: bool = True,
) -> Snapshot:
    """The numpy engine's forces with the specimen moved and moving rigidly."""
    options = SimOptions(
        travel=travel + 2e-3,
        gravity=gravity,
        ram_offset=0.0 if touching else CLEAR_M,
        engine="numpy",
    )
    p = prepare(rig, chars.take([0]), options)
    k = int(round(travel / (rig.spec.speed_m_s * options.dt)))
    q = p.q0.copy()
    q[:, 0] += du
    q[:, 1] += dw
    v = np.zeros_like(q)
    v[:, 0], v[:, 1] = vu, vw
    f = numpy_engine.evaluate(p, q, v, k)
    gen = f["generalised"][0]
    if not touching:
        assert f["ram_force"][0] == 0.0
    return Snapshot(p, f, gen, k)


def coulomb(slip, normal, mu: float, v_reg: float):
    """Regularised Coulomb friction against the slip, written out by hand."""
    return -mu * np.abs(normal) * slip / np.sqrt(slip**2 + v_reg**2)


def skin_table(segment: str = "leg") -> tuple[np.ndarray, np.ndarray]:
    """The Table 4 design's skin characteristic from the model file and the design vector."""
    skin = shipped_model_dict(segment)["skin"]
    _, space = shipped(segment)
    x = dict(zip(space.names, space.table4()[0], strict=True))
    pen = np.array([x["skin_penetration_1"], BOTTOMING[segment], skin["last_point"][0]])
    stress = np.array([x["skin_stress_1"], skin["bottoming_stress_Pa"], skin["last_point"][1]])
    return pen, stress


def contact_by_hand(
    points: np.ndarray,
    area: np.ndarray,
    noses_u: np.ndarray,
    ram_w: float,
    radius: float,
    xs: np.ndarray,
    ys: np.ndarray,
) -> list[dict]:
    """Per nose: each facet's radial penetration, its stress x area and direction."""
    out = []
    for u in noses_u:
        d = points - np.array([u, ram_w])
        dist = np.hypot(d[:, 0], d[:, 1])
        pen = radius - dist
        on = pen > 0
        assert pen.max() < xs[-1], "keep the hand computation inside the table"
        normal = np.interp(np.where(on, pen, 0.0), np.r_[0.0, xs], np.r_[0.0, ys]) * area * on
        out.append({"pen": pen, "on": on, "normal": normal, "unit": d / dist[:, None]})
    return out


# --------------------------------------------------------------------------- [supports]


def test_sliding_roller_takes_its_friction_at_the_contact_point(tmp_path):
    """``roller = "sliding"``: the plate's friction acts R below the axle, not at it.

    Same coefficient both ways (rolling_resistance set to friction_coefficient), so the
    axial forces agree and only the moment of the friction about each axle tells the two
    apart: (0, R) x (f, 0) = -R f on each end body, R the file's roller radius.
    """
    common = (("supports", "roller_radius_mm", "15.0"), ("supports", "rolling_resistance", "0.05"))
    rolling_text = leg(*common)
    sliding_text = leg(*common, ("supports", "roller", '"sliding"'))
    rolling = from_text(tmp_path, rolling_text, name="rolling")
    sliding = from_text(tmp_path, sliding_text, name="sliding")

    sup = values(sliding_text)["supports"]
    mu, v_reg, radius = sup["friction_coefficient"], sup["friction_velocity_m_s"], 15.0 * MM
    chars = leg_chars()
    vu = 0.01  # m/s, the specimen sliding distally on its plates
    a = snapshot(sliding, chars, vu=vu, touching=False)
    b = snapshot(rolling, chars, vu=vu, touching=False)
    friction = coulomb(vu, a.forces["reaction"][0], mu, v_reg)
    assert np.all(np.abs(friction) > 0.5)  # N: a real force, opposing the slide
    np.testing.assert_allclose(a.gen[0], friction.sum(), rtol=1e-9)
    np.testing.assert_allclose(b.gen[0], friction.sum(), rtol=1e-9)
    expected = np.zeros(2 + B)
    expected[[2, 2 + B - 1]] = -radius * friction
    np.testing.assert_allclose(a.gen - b.gen, expected, rtol=0, atol=1e-9)
    assert sliding.friction_at_contact.tolist() == [True, True]
    assert rolling.friction_at_contact.tolist() == [False, False]
    assert sliding.to_dict()["supports"][0]["friction_at"] == "contact point"


@pytest.mark.parametrize("mode", ["rolling", "sliding"])
def test_roller_friction_coefficient_and_regularisation_from_the_file(mode, tmp_path):
    """Rolling uses ``rolling_resistance``, sliding ``friction_coefficient``; at a slide of
    ``friction_velocity_m_s`` the regularised law gives 1/sqrt(2) of mu N."""
    text = leg(
        ("supports", "roller", f'"{mode}"'),
        ("supports", "rolling_resistance", "0.01"),
        ("supports", "friction_coefficient", "0.08"),
        ("supports", "friction_velocity_m_s", "4.0e-3"),
    )
    rig = from_text(tmp_path, text)
    mu = 0.08 if mode == "sliding" else 0.01
    s = snapshot(rig, leg_chars(), vu=-4.0e-3, touching=False)
    normal = np.abs(s.forces["reaction"][0])
    np.testing.assert_allclose(s.gen[0], mu * normal.sum() / np.sqrt(2.0), rtol=1e-9)


@pytest.mark.parametrize("bearing", ["none", "proximal", "distal", "both", None])
def test_pivots_pin_the_ends_without_a_bearing_and_let_the_bearing_ends_slide(bearing, tmp_path):
    """``kind = "pivots"``: an end on the ``axial_bearing`` slides with the file's friction,
    the others are held by the file's pivot spring and damper (default bearing: distal)."""
    text = leg(
        ("supports", "kind", '"pivots"'),
        ("supports", "roller_radius_mm", None),
        *([] if bearing is None else [("supports", "axial_bearing", f'"{bearing}"')]),
        ("supports", "pivot_stiffness_N_m", "3.0e6"),
        ("supports", "pivot_damping_Ns_m", "500.0"),
        ("supports", "friction_coefficient", "0.1"),
    )
    rig = from_text(tmp_path, text)
    slides = {"none": [0, 0], "proximal": [1, 0], "distal": [0, 1], "both": [1, 1]}
    on_bearing = np.array(slides[bearing or "distal"], dtype=bool)
    du, vu = 2e-4, 0.01
    s = snapshot(rig, leg_chars(), du=du, vu=vu, touching=False)
    v_reg = values(text)["supports"]["friction_velocity_m_s"]
    per_end = np.where(
        on_bearing,
        coulomb(vu, s.forces["reaction"][0], 0.1, v_reg),
        -(3.0e6 * du + 500.0 * vu),
    )
    np.testing.assert_allclose(s.gen[0], per_end.sum(), rtol=1e-9)
    np.testing.assert_allclose(rig.axial_stiffness, np.where(on_bearing, 0.0, 3.0e6))


@pytest.mark.parametrize("kind", ["rollers", "pivots"])
def test_support_kind_and_normal_stiffness_and_damping(kind, tmp_path):
    """Rollers only push on their plates; pivot pins hold both ways. Pressed in by dw at
    dw/dt = vw, each support's reaction grows by the file's k dw + c vw."""
    text = leg(("supports", "stiffness_N_m", "3.0e7"), ("supports", "damping_Ns_m", "2500.0"))
    if kind == "pivots":
        text = edit(text, ("supports", "kind", '"pivots"'), ("supports", "roller_radius_mm", None))
    rig = from_text(tmp_path, text)
    chars = leg_chars()
    rest = snapshot(rig, chars, touching=False).forces["reaction"][0]
    np.testing.assert_allclose(rest.sum(), rig.total_mass * 9.81, rtol=1e-9)
    pressed = snapshot(rig, chars, dw=1e-5, vw=2e-3, touching=False).forces["reaction"][0]
    np.testing.assert_allclose(pressed - rest, 3.0e7 * 1e-5 + 2500.0 * 2e-3, rtol=1e-9)
    lifted = snapshot(rig, chars, dw=-1e-4, touching=False).forces["reaction"][0]
    if kind == "rollers":
        np.testing.assert_array_equal(lifted, [0.0, 0.0])  # off the plates: no pull
        assert rig.plate_w.tolist() == pytest.approx((rig.support_point[:, 1] + 0.01).tolist())
    else:
        np.testing.assert_allclose(lifted - rest, -3.0e7 * 1e-4, rtol=1e-9)  # the pin pulls


def test_cup_mass_and_inertia_join_the_end_bodies(tmp_path):
    """Each end body carries a cup: the mass at its axle, the inertia about it."""
    base = from_text(tmp_path, LEG_TEXT, name="base")
    heavy = from_text(tmp_path, leg(("supports", "cup_mass_kg", "0.9")), name="heavy")
    stiff = from_text(tmp_path, leg(("supports", "cup_inertia_kgm2", "1.4e-3")), name="stiff")
    sections = sum(s["mass_kg"] for s in shipped_model_dict("leg")["sections"])
    assert base.total_mass == pytest.approx(sections + 2 * 0.4, rel=1e-12)
    assert heavy.total_mass == pytest.approx(sections + 2 * 0.9, rel=1e-12)
    chars = leg_chars()
    # the rest reactions carry the cups' weight too
    rest = snapshot(heavy, chars, touching=False).forces["reaction"][0]
    assert rest.sum() == pytest.approx((sections + 1.8) * 9.81, rel=1e-9)
    mm = {
        name: snapshot(rig, chars, touching=False, gravity=False).forces["mass_matrix"][0]
        for name, rig in (("base", base), ("heavy", heavy), ("stiff", stiff))
    }
    # the inertia about each axle adds to the end body's diagonal, and nothing else
    expected = np.zeros((2 + B, 2 + B))
    expected[2, 2] = expected[2 + B - 1, 2 + B - 1] = 1.4e-3 - 4.0e-4
    np.testing.assert_allclose(mm["stiff"] - mm["base"], expected, rtol=0, atol=1e-12)
    # 0.5 kg more at each axle: 1 kg more to translate, 0.5 kg x (axle to parent)^2 to turn
    d = mm["heavy"] - mm["base"]
    assert d[0, 0] == pytest.approx(1.0, rel=1e-12) and d[1, 1] == pytest.approx(1.0, rel=1e-12)
    arm0 = np.sum((base.support_point[0] - base.joint[0]) ** 2)
    arm1 = np.sum((base.support_point[1] - base.joint[-1]) ** 2)
    assert d[2, 2] == pytest.approx(0.5 * arm0, rel=1e-9)
    assert d[2 + B - 1, 2 + B - 1] == pytest.approx(0.5 * arm1, rel=1e-9)


def test_inset_moves_each_axle_along_its_end_section(tmp_path):
    base = from_text(tmp_path, LEG_TEXT, name="base")
    moved = from_text(tmp_path, leg(("supports", "inset_mm", "[30.0, 45.0]")), name="moved")

    def to_joint(rig: Rig) -> np.ndarray:
        return np.linalg.norm(rig.support_point - rig.joint[[0, -1]], axis=1)

    # 5 mm further from the proximal end, 10 mm further from the distal end
    np.testing.assert_allclose(to_joint(moved) - to_joint(base), [5e-3, -10e-3], atol=1e-12)
    s = snapshot(moved, leg_chars(), touching=False, gravity=False)
    np.testing.assert_allclose(s.forces["arm"][0].sum(), moved.span, rtol=1e-12)
    assert moved.span < base.span


def test_span_and_drop_place_the_axles(tmp_path):
    """On a straight bone: ``span_mm`` is the axles' distance, ``drop_mm`` their offset
    from the bone line on the plate side (+w)."""
    model, chars = beam(tmp_path)
    text = edit(
        toml_text(pivot_pad_rig_dict()),
        ("supports", "inset_mm", None),
        ("supports", "span_mm", "300.0"),
        ("supports", "drop_mm", "10.0"),
    )
    rig = from_text(tmp_path, text, model=model)
    assert rig.span == pytest.approx(0.300, rel=1e-12)
    np.testing.assert_allclose(rig.support_point[:, 0], [0.030, 0.330], atol=1e-12)
    np.testing.assert_allclose(rig.support_point[:, 1] - rig.joint[0, 1], [0.010, 0.010])
    np.testing.assert_allclose(rig.joint[:, 1], 0.0, atol=1e-12)
    s = snapshot(rig, chars, touching=False, gravity=False)
    np.testing.assert_allclose(s.forces["arm"][0], [0.150, 0.150], rtol=1e-9)


# --------------------------------------------------------------------------- [axial_stop]


AXIAL_STOP = (
    '\n[axial_stop]\nsupport = "{}"\nstiffness_N_m = 1.0e5\ndamping_Ns_m = 50.0\ngap_mm = 2.0\n'
)


@pytest.mark.parametrize("support", ["proximal", "distal"])
def test_axial_stop_arrays_hold_the_gap_at_the_stated_support(support, tmp_path):
    rig = from_text(tmp_path, LEG_TEXT + AXIAL_STOP.format(support))
    i = 0 if support == "proximal" else 1
    np.testing.assert_array_equal(rig.axial_stiffness, np.eye(2)[i] * 1.0e5)
    np.testing.assert_array_equal(rig.axial_damping, np.eye(2)[i] * 50.0)
    np.testing.assert_array_equal(rig.axial_gap, np.eye(2)[i] * 2.0e-3)


@pytest.mark.parametrize("du_mm", [-3.0, -1.9, -1.0, 1.0, 1.9, 3.0])
@pytest.mark.parametrize("vu", [0.0, 0.02])
def test_axial_stop_acts_only_beyond_its_free_travel(du_mm, vu, tmp_path):
    """The stop's spring and damper act after 2 mm of free travel, either way: inside the
    gap only the rollers' rolling resistance acts; beyond it the spring pushes back by
    k (|x| - gap) towards rest (+ on the proximal side, - on the distal) plus c v."""
    text = LEG_TEXT + AXIAL_STOP.format("distal")
    rig = from_text(tmp_path, text)
    du = du_mm * MM
    s = snapshot(rig, leg_chars(), du=du, vu=vu, touching=False)
    sup = values(text)["supports"]
    rolling = coulomb(vu, s.forces["reaction"][0], sup["rolling_resistance"], 1e-3).sum()
    gap = 2.0 * MM
    stop = 0.0 if abs(du) <= gap else -(1.0e5 * np.sign(du) * (abs(du) - gap) + 50.0 * vu)
    np.testing.assert_allclose(s.gen[0], rolling + stop, rtol=1e-9, atol=1e-12)
    if abs(du) > gap:
        assert np.sign(s.gen[0] - rolling) == -np.sign(du)  # back towards rest


# --------------------------------------------------------------------------- [loading]


@pytest.mark.parametrize(
    ("position", "location", "fraction"),
    [
        ("0.4", "mid_span", 0.4),
        ('"distal_third"', "mid_span", 2 / 3),
        ('"corridor"', "proximal_third", 1 / 3),
    ],
)
def test_loading_position_puts_the_ram_at_its_fraction_of_the_span(
    position, location, fraction, tmp_path
):
    rig = from_text(tmp_path, leg(("loading", "position", position)), location=location)
    assert rig.ram_position == pytest.approx(fraction, rel=1e-12)
    s = snapshot(rig, leg_chars(), touching=False)  # at rest, sagged under gravity
    a, b = s.forces["arm"][0]
    assert a / (a + b) == pytest.approx(fraction, rel=1e-9)


@pytest.mark.parametrize("radius_mm", [40.0, 30.0])
@pytest.mark.parametrize("travel_mm", [1.0, 4.0, 10.0, 16.0, 22.0])
def test_skin_force_is_the_characteristic_on_every_facet(radius_mm, travel_mm, tmp_path):
    """The ram's force is the skin characteristic at each facet's radial penetration (the
    file's nose radius) times its area, summed along the radial directions; to 1e-9 at
    every depth, so a characteristic off by a few per cent anywhere cannot pass."""
    text = leg(("loading", "nose_radius_mm", f"{radius_mm}"))
    rig = from_text(tmp_path, text)
    s = snapshot(rig, leg_chars(), travel=travel_mm * MM, gravity=False)
    p = s.problem
    ram_w = p.ram_w0[0] + p.ram_travel[s.k]
    assert p.ram_travel[s.k] == pytest.approx(travel_mm * MM, rel=0.01)
    xs, ys = skin_table()
    (nose,) = contact_by_hand(
        rig.facet_point, rig.facet_area, rig.nose_u, ram_w, radius_mm * MM, xs, ys
    )
    assert nose["on"].sum() >= 3
    assert shipped_model_dict("leg")["skin"].get("damping_Pa_s_m", 0.0) == 0.0
    np.testing.assert_allclose(
        s.forces["ram_force"][0], np.sum(nose["normal"] * nose["unit"][:, 1]), rtol=1e-9
    )
    np.testing.assert_allclose(
        s.forces["axial_force"][0], np.sum(nose["normal"] * nose["unit"][:, 0]), rtol=1e-9
    )


@pytest.mark.parametrize("form", ["stress_Pa", "force_N"])
def test_pad_characteristic_and_thickness_make_the_contact(form, tmp_path):
    """A pad thickens the nose by its thickness; its table (stress, or force over the
    stated area) is the contact characteristic."""
    model, chars = beam(tmp_path)
    text = toml_text(pivot_pad_rig_dict())
    if form == "force_N":
        stress = values(text)["pad"]["stress_Pa"]
        text = edit(
            text,
            ("pad", "stress_Pa", None),
            ("pad", "area_mm2", "2500.0"),
            ("pad", "force_N", str([s * 2500.0e-6 for s in stress])),
        )
    text = edit(text, ("pad", "thickness_mm", "13.0"))
    rig = from_text(tmp_path, text, model=model)
    pad = values(text)["pad"]
    radius = (values(text)["loading"]["nose_radius_mm"] + 13.0) * MM
    assert rig.nose_radius == pytest.approx(radius, rel=1e-12)
    xs = np.array(pad["penetration_mm"]) * MM
    ys = np.array(pad["stress_Pa"] if form == "stress_Pa" else np.array(pad["force_N"]) / 2500e-6)
    for travel in (1.5e-3, 4e-3, 9e-3):
        s = snapshot(rig, chars, travel=travel, gravity=False)
        ram_w = s.problem.ram_w0[0] + s.problem.ram_travel[s.k]
        (nose,) = contact_by_hand(
            rig.facet_point, rig.facet_area, rig.nose_u, ram_w, radius, xs, ys
        )
        assert nose["on"].sum() >= 3
        np.testing.assert_allclose(
            s.forces["ram_force"][0], np.sum(nose["normal"] * nose["unit"][:, 1]), rtol=1e-9
        )


@pytest.mark.parametrize("spacing_mm", [110.0, 80.0])
def test_four_point_noses_stand_nose_spacing_apart_and_both_push(spacing_mm, tmp_path):
    model, chars = beam(tmp_path)
    text = edit(toml_text(four_point_rig_dict()), ("loading", "nose_spacing_mm", f"{spacing_mm}"))
    rig = from_text(tmp_path, text, model=model)
    # 360 mm bone, 15 mm insets: a 330 mm span, the noses about its middle
    np.testing.assert_allclose(
        rig.nose_u, [0.015 + 0.165 - spacing_mm * MM / 2, 0.015 + 0.165 + spacing_mm * MM / 2]
    )
    s = snapshot(rig, chars, travel=1e-3, gravity=False)
    arm = 0.165 - spacing_mm * MM / 2
    np.testing.assert_allclose(s.forces["arm"][0], [arm, arm], rtol=1e-9)
    pad = values(text)["pad"]
    radius = (values(text)["loading"]["nose_radius_mm"] + pad["thickness_mm"]) * MM
    ram_w = s.problem.ram_w0[0] + s.problem.ram_travel[s.k]
    noses = contact_by_hand(
        rig.facet_point,
        rig.facet_area,
        rig.nose_u,
        ram_w,
        radius,
        np.array(pad["penetration_mm"]) * MM,
        np.array(pad["stress_Pa"]),
    )
    per_nose = [np.sum(n["normal"] * n["unit"][:, 1]) for n in noses]
    assert min(per_nose) > 0.3 * max(per_nose) > 0  # both noses push
    np.testing.assert_allclose(s.forces["ram_force"][0], sum(per_nose), rtol=1e-9)


# --------------------------------------------------------------------------- [contact]


@pytest.mark.parametrize("vu", [0.0, 0.01])
def test_grip_holds_the_point_under_the_ram_with_the_files_stiffness(vu, tmp_path):
    """The grip's own axial force, from the difference with and without it: -(k x + c v)
    while the ram touches, with k and c from the file; nothing while it does not."""
    gripped = from_text(
        tmp_path,
        leg(("contact", "grip_stiffness_N_m", "3.0e7"), ("contact", "grip_damping_Ns_m", "800.0")),
        name="gripped",
    )
    free = from_text(
        tmp_path,
        leg(("contact", "grip_stiffness_N_m", None), ("contact", "grip_damping_Ns_m", None)),
        name="free",
    )
    assert free.grip_stiffness == 0.0
    chars = leg_chars()
    du = 1e-4
    state = {"du": du, "vu": vu, "travel": 5e-3, "gravity": False}
    a, b = snapshot(gripped, chars, **state), snapshot(free, chars, **state)
    grip = a.gen[0] - b.gen[0]
    assert grip == pytest.approx(-(3.0e7 * du + 800.0 * vu), rel=1e-9)
    clear = {**state, "travel": 0.0, "touching": False}
    a, b = snapshot(gripped, chars, **clear), snapshot(free, chars, **clear)
    assert a.gen[0] - b.gen[0] == pytest.approx(0.0, abs=1e-9)


def test_contact_friction_coefficient_acts_along_the_skin(tmp_path):
    """``[contact] friction_coefficient``: each facet in contact adds -mu N slip-direction
    along its tangent (the slip of the skin sliding past the nose)."""
    chars = leg_chars()
    sliding = from_text(tmp_path, leg(("contact", "friction_coefficient", "0.3")), name="mu")
    plain = from_text(tmp_path, LEG_TEXT, name="plain")
    vu = 0.01
    state = {"vu": vu, "travel": 6e-3, "gravity": False}
    a, b = snapshot(sliding, chars, **state), snapshot(plain, chars, **state)
    p = a.problem
    ram_w = p.ram_w0[0] + p.ram_travel[a.k]
    xs, ys = skin_table()
    radius = values(LEG_TEXT)["loading"]["nose_radius_mm"] * MM
    (nose,) = contact_by_hand(
        sliding.facet_point, sliding.facet_area, sliding.nose_u, ram_w, radius, xs, ys
    )
    unit = nose["unit"]
    tangent = np.column_stack([-unit[:, 1], unit[:, 0]])
    rel_velocity = np.array([vu, -p.ram_velocity[a.k]])
    slip = tangent @ rel_velocity
    v_reg = values(LEG_TEXT)["supports"]["friction_velocity_m_s"]
    f_t = coulomb(slip, nose["normal"], 0.3, v_reg)
    assert np.abs(f_t).sum() > 1.0
    np.testing.assert_allclose(a.gen[0] - b.gen[0], np.sum(f_t * tangent[:, 0]), rtol=1e-9)
    np.testing.assert_allclose(
        a.forces["ram_force"][0] - b.forces["ram_force"][0],
        np.sum(f_t * tangent[:, 1]),
        rtol=1e-9,
    )


# --------------------------------------------------------------------------- [motion]


def short_run(rig: Rig, travel: float = 3e-3, **changes) -> object:
    return simulate(rig, leg_chars(), SimOptions(travel=travel, engine="numpy", **changes))


@pytest.mark.parametrize("option", ["speed", "ramp", "table"])
def test_motion_moves_the_impactor_as_the_file_says(option, tmp_path):
    if option == "speed":
        text = leg(("motion", "speed_m_s", "2.0"))

        def travel(t):
            return 2.0 * t
    elif option == "ramp":
        text = leg(("motion", "ramp_ms", "1.0"))

        def travel(t):
            return np.where(t < 1e-3, 0.5 * 1.5 * t**2 / 1e-3, 1.5 * (t - 0.5e-3))
    else:
        text = leg(
            ("motion", "speed_m_s", None), ("motion", "table_ms_mm", "[[0, 0], [1, 1.5], [2, 4]]")
        )

        def travel(t):
            return np.interp(t, [0.0, 1e-3, 2e-3], [0.0, 1.5e-3, 4e-3])

    res = short_run(from_text(tmp_path, text))
    ok = np.isfinite(res.deflection[0])
    assert res.status[0] == 0 and res.time[ok][-1] > 1.4e-3
    np.testing.assert_allclose(res.deflection[0, ok], travel(res.time[ok]), rtol=1e-9, atol=1e-12)
    assert np.nanmax(res.ram_force[0]) > 10.0  # the impactor really pushed the leg


# --------------------------------------------------------------------------- [measurement]


@pytest.mark.parametrize("support", ["proximal", "distal", "mean"])
def test_moment_support_chooses_whose_reaction_makes_the_moment(support, tmp_path):
    rig = from_text(
        tmp_path, leg(("measurement", "moment_support", f'"{support}"')), location="proximal_third"
    )
    res = short_run(rig, travel=10e-3)
    ok = np.isfinite(res.moment[0])
    per_support = res.reaction[0, ok] * res.arm[0, ok]
    expected = (
        per_support.mean(axis=1)
        if support == "mean"
        else per_support[:, ["proximal", "distal"].index(support)]
    )
    scale = np.abs(per_support).max()
    assert scale > 1.0
    np.testing.assert_allclose(res.moment[0, ok], expected, rtol=0, atol=1e-9 * scale)
    # the estimates differ here (the loading is far from static), so a wrong choice shows
    assert np.abs(per_support[:, 0] - per_support[:, 1]).max() > 0.05 * scale


@pytest.mark.parametrize("channel", ["impactor", "supports"])
def test_force_channel_is_what_the_rig_measures(channel, tmp_path):
    res = short_run(from_text(tmp_path, leg(("measurement", "force", f'"{channel}"'))))
    ok = np.isfinite(res.deflection[0])
    expected = res.support_force if channel == "supports" else res.ram_force
    np.testing.assert_array_equal(res.measured_force[0, ok], expected[0, ok])
    # inertia makes the two channels differ during the impact
    assert np.abs(res.ram_force[0, ok] - res.support_force[0, ok]).max() > 1.0


def test_a_force_measuring_rig_is_not_fitted_to_moment_corridors(tmp_path):
    (tmp_path / "rig.toml").write_text(leg(("measurement", "quantity", '"force"')))
    study = STUDY_TEXT.replace('"../leg.toml"', f'"{REPO / "configs" / "leg.toml"}"')
    study = study.replace('"../rigs/ivarsson_leg.toml"', '"rig.toml"')
    (tmp_path / "study.toml").write_text(study)
    with pytest.raises(ModelFileError, match="quantity"):
        load_study(tmp_path / "study.toml")


# --------------------------------------------------------------------------- top level


@pytest.mark.parametrize("g", [0.0, 5.0])
def test_gravity_loads_the_supports_with_the_specimens_weight(g, tmp_path):
    rig = from_text(tmp_path, leg(("", "gravity_m_s2", f"{g}")))
    s = snapshot(rig, leg_chars(), touching=False)
    np.testing.assert_allclose(s.forces["reaction"][0].sum(), rig.total_mass * g, rtol=1e-9)
    if g == 0.0:
        np.testing.assert_array_equal(s.forces["reaction"][0], [0.0, 0.0])


def test_name_names_the_rig(tmp_path):
    rig = from_text(tmp_path, leg(("", "name", '"my_rig"')))
    assert rig.spec.name == "my_rig" and rig.to_dict()["rig"] == "my_rig"


# --------------------------------------------------------------------------- both engines


def test_the_compiled_engine_applies_the_rig_files_options_as_the_numpy_one(tmp_path):
    """The tests above read the numpy engine; the compiled kernel takes the same Rig. On a
    rig file with every option away from its default the two agree to 1e-9, and the
    axial stop really acts in this test (without it the moment differs)."""
    text = leg(
        ("supports", "roller", '"sliding"'),
        ("supports", "friction_coefficient", "0.1"),
        ("contact", "friction_coefficient", "0.2"),
        ("contact", "grip_stiffness_N_m", "3.0e6"),
        ("measurement", "moment_support", '"distal"'),
        ("measurement", "force", '"supports"'),
        ("motion", "ramp_ms", "1.0"),
    )
    # the axles move ~0.01 mm along the bone in this short test: a small gap, a stiff stop
    stop = '\n[axial_stop]\nsupport = "distal"\nstiffness_N_m = 2.0e7\ngap_mm = 0.01\n'
    rig = from_text(tmp_path, text + stop, location="proximal_third", name="stop")
    chars = leg_chars()
    options = SimOptions(travel=15e-3, engine="numpy")
    ref = simulate(rig, chars, options)
    fast = simulate(rig, chars, SimOptions(travel=15e-3, engine="numba"))
    assert ref.status[0] == 0 and fast.status[0] == 0
    for name in ("moment", "measured_force", "ram_force", "axial_force", "reaction", "arm"):
        a, b = getattr(ref, name), getattr(fast, name)
        scale = np.nanmax(np.abs(a))
        assert np.nanmax(np.abs(a - b)) <= 1e-9 * scale, name
    free = simulate(from_text(tmp_path, text, location="proximal_third"), chars, options)
    assert np.nanmax(np.abs(free.moment - ref.moment)) > 1e-3 * np.nanmax(ref.moment)


# --------------------------------------------------------------------------- study, CLI


def write_study(tmp_path: Path, rig_text: str, position: str | None = None) -> Path:
    (tmp_path / "rig.toml").write_text(rig_text)
    study = STUDY_TEXT.replace('"../leg.toml"', f'"{REPO / "configs" / "leg.toml"}"')
    study = study.replace('"../rigs/ivarsson_leg.toml"', '"rig.toml"')
    if position is not None:
        study = study.replace(
            'location = "mid_span"', f'location = "mid_span"\nposition = {position}'
        )
    (tmp_path / "study.toml").write_text(study)
    return tmp_path / "study.toml"


def test_a_study_file_applies_its_rig_files_options(tmp_path):
    text = leg(("supports", "roller", '"sliding"'), ("measurement", "moment_support", '"distal"'))
    study = load_study(write_study(tmp_path, text, position="0.45"))
    rig = study.rigs["leg_mid_span"]
    assert rig.friction_at_contact.tolist() == [True, True]
    assert rig.ram_position == pytest.approx(0.45, rel=1e-12)
    assert study.rigs["leg_proximal_third"].ram_position == pytest.approx(1 / 3, rel=1e-12)
    res = simulate(
        rig,
        study.space.decode(study.space.table4()),
        study.sim_options("leg_mid_span", travel=3e-3, engine="numpy"),
    )
    ok = np.isfinite(res.moment[0])
    np.testing.assert_allclose(
        res.moment[0, ok], res.reaction[0, ok, 1] * res.arm[0, ok, 1], rtol=0, atol=1e-9
    )


def test_pedopt_simulate_study_measures_as_its_rig_file_says(tmp_path):
    text = leg(("measurement", "moment_support", '"proximal"'))
    study = write_study(tmp_path, text)
    out = tmp_path / "h.csv"
    argv = ["simulate", "--study", str(study), "--configuration", "leg_proximal_third"]
    assert cli.main([*argv, "--out", str(out), "--cfc", "0"]) == 0
    h = pd.read_csv(out)
    moment = h["reaction_proximal_N"] * h["arm_proximal_mm"] * 1e-3
    np.testing.assert_allclose(h["moment_Nm"], moment, rtol=0, atol=1e-9 * moment.abs().max())
    assert (h["moment_Nm"] - h["reaction_distal_N"] * h["arm_distal_mm"] * 1e-3).abs().max() > 1.0


# --------------------------------------------------------------------------- output interval


def test_the_shipped_configurations_keep_their_1e4_s_sampling():
    # 37-40 mm at 1.5 m/s is 25-27 ms: 1e-4 s already gives each corridor over 200 samples
    settings = load_settings("default")
    for segment in ("leg", "thigh"):
        study = load_study(segment)
        for name in study.configurations:
            assert study.sim_options(name).output_interval == 1e-4
            assert study.options_from_settings(name, settings).output_interval == 1e-4
            assert study.corridor_duration(name) / 1e-4 > 200


def test_a_short_test_is_sampled_at_least_200_times_over_its_corridor():
    study = load_study("leg")
    # 40 mm at 6 m/s lasts 6.7 ms: 1e-4 s would give 67 samples; 200 need 3.3e-5 s, which
    # rounds down to 3 steps of 1e-5 s
    options = study.sim_options("leg_mid_span", ram_speed=6.0, dt=1e-5)
    assert options.output_interval == pytest.approx(3e-5, rel=1e-12)
    assert study.corridor_duration("leg_mid_span", 6.0) / options.output_interval >= 200
    # dt = "auto" at 6 m/s: 1e-4 s / 12 (50 um a step), and 3.3e-5 s is 4 of those steps
    auto = study.sim_options("leg_mid_span", ram_speed=6.0)
    assert auto.dt == pytest.approx(1e-4 / 12, rel=1e-12)
    assert auto.output_interval == pytest.approx(4e-4 / 12, rel=1e-12)
    # a finer step refines it further; the interval is never finer than one step
    assert study.sim_options("leg_mid_span", ram_speed=6.0, dt=1e-6).output_interval == (
        pytest.approx(33e-6, rel=1e-12)
    )
    assert study.sim_options("leg_mid_span", ram_speed=300.0, dt=1e-5).output_interval == 1e-5
    # an explicit interval is kept
    assert study.sim_options("leg_mid_span", ram_speed=6.0, output_interval=1e-4).output_interval
    assert study.sim_options("leg_mid_span", output_interval=5e-5).output_interval == 5e-5


def test_the_duration_follows_the_rigs_motion(tmp_path):
    # a ramp: 0.5 v T of travel while easing up, then v; a table: the time it reaches the end
    ramp = load_rig_spec(_written(tmp_path, "ramp", leg(("motion", "ramp_ms", "2.0"))))
    assert time_to_travel(ramp, 1.5e-3) == pytest.approx(2e-3, rel=1e-12)  # 0.5 x 1.5 x 2
    assert time_to_travel(ramp, 30e-3) == pytest.approx(20e-3 + 1e-3, rel=1e-12)
    table = leg(
        ("motion", "speed_m_s", None), ("motion", "table_ms_mm", "[[0, 0], [2, 4], [6, 6]]")
    )
    spec = load_rig_spec(_written(tmp_path, "table", table))
    assert time_to_travel(spec, 5e-3) == pytest.approx(4e-3, rel=1e-12)
    assert time_to_travel(spec, 9e-3) == pytest.approx(6e-3, rel=1e-12)  # the table's end
    assert time_to_travel(spec, 5e-3, ram_speed=2.0) == pytest.approx(2.5e-3, rel=1e-12)


def _written(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _simulate_cli(tmp_path: Path, *extra: str) -> pd.DataFrame:
    out = tmp_path / "h.csv"
    argv = ["simulate", "leg", "--location", "mid_span", "--out", str(out), *extra]
    assert cli.main(argv) == 0
    return pd.read_csv(out)


def test_simulate_output_interval_sets_the_histories_sampling(tmp_path, capsys):
    h = _simulate_cli(tmp_path, "--output-interval", "5e-5", "--cfc", "0")
    np.testing.assert_allclose(np.diff(h["time_s"]), 5e-5, rtol=1e-9)
    assert "sampled every 5e-05 s (533 samples over the corridor)" in capsys.readouterr().out
    # without it, a 6 m/s test is sampled finer than the default 1e-4 s
    h = _simulate_cli(tmp_path, "--speed", "6", "--cfc", "0")
    np.testing.assert_allclose(np.diff(h["time_s"]), 3e-5, rtol=1e-9)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--output-interval", "0"], "--output-interval 0: expected a sample interval in s, at"),
        (["--output-interval", "5e-6"], "at least the time step --dt 1e-05 s"),
        (["--output-interval", "1.5e-5"], "--output-interval 1.5e-05: expected a whole number"),
        (["--output-interval", "nan"], "--output-interval nan: expected a sample interval"),
        (
            ["--output-interval", "2e-4", "--cfc", "1000"],
            "--output-interval 0.0002: expected less than 0.00012 s, the coarsest sampling "
            "CFC 1000 can filter",
        ),
        # the study's own class (180) resolves 2e-4 s but not 8e-4 s
        (["--output-interval", "8e-4"], "the coarsest sampling CFC 180 can filter"),
    ],
)
def test_simulate_refuses_a_bad_output_interval(extra, message, monkeypatch, capsys):
    monkeypatch.setattr("pedopt.sim.simulate.simulate", _no_simulation)
    assert cli.main(["simulate", "leg", "--location", "mid_span", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def _no_simulation(*args, **kwargs):
    raise AssertionError("simulated before the option was checked")


# --------------------------------------------------------------------------- filtered channel


def test_simulate_out_holds_the_filtered_channel_f1_compares(tmp_path, capsys):
    h = _simulate_cli(tmp_path)
    columns = list(h.columns)
    assert columns[columns.index("moment_Nm") + 1] == "moment_filtered_cfc180_Nm"
    assert "filtered channel: moment_filtered_cfc180_Nm (SAE J211 CFC 180)" in (
        capsys.readouterr().out
    )
    # the objective's own computation on the same run (the study's moment_filter_cfc)
    study = load_study("leg")
    settings = load_settings("default")
    assert settings.objectives.moment_filter_cfc == 180
    res = simulate(
        study.rigs["leg_mid_span"],
        study.space.decode(study.space.table4()),
        study.sim_options("leg_mid_span", dt=1e-5),
    )
    expected = measured_moment(res, settings.objectives.moment_filter_cfc)[0]
    np.testing.assert_allclose(h["moment_Nm"], res.moment[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(h["moment_filtered_cfc180_Nm"], expected, rtol=0, atol=1e-9)
    # and it is filtered: the raw moment rings, the filtered one much less
    assert np.abs(h["moment_filtered_cfc180_Nm"] - h["moment_Nm"]).max() > 1.0
    # --cfc names the class; 0 writes the raw channels only
    h = _simulate_cli(tmp_path, "--cfc", "60")
    expected60 = measured_moment(res, 60.0)[0]
    np.testing.assert_allclose(h["moment_filtered_cfc60_Nm"], expected60, rtol=0, atol=1e-9)
    assert not any("filtered" in c for c in _simulate_cli(tmp_path, "--cfc", "0").columns)


@pytest.mark.parametrize("channel", ["impactor", "supports"])
def test_a_force_rigs_histories_hold_the_filtered_force_beside_its_raw_one(channel, tmp_path):
    res = short_run(from_text(tmp_path, leg(("measurement", "force", f'"{channel}"'))))
    corridor = SimpleNamespace(quantity="force", abscissa="time")
    table = histories(res, corridor, 1000.0)
    raw = "support_force_N" if channel == "supports" else "ram_force_N"
    columns = list(table.columns)
    assert columns[columns.index(raw) + 1] == "force_filtered_cfc1000_N"
    expected = measured_channel(res, "force", "time", 1000.0)[1][0]
    ok = np.isfinite(res.deflection[0])
    np.testing.assert_allclose(table["force_filtered_cfc1000_N"], expected[ok], rtol=0, atol=0)
    np.testing.assert_array_equal(table[raw], res.measured_force[0, ok])


def test_simulate_filters_with_the_studys_own_class(tmp_path, capsys):
    # a study whose optimiser profile compares CFC 60: its histories carry that channel
    settings = (REPO / "configs" / "optimise.toml").read_text()
    assert settings.count("moment_filter_cfc = 180") == 2  # default and quick profiles
    (tmp_path / "mine.toml").write_text(
        settings.replace("moment_filter_cfc = 180", "moment_filter_cfc = 60")
    )
    study = write_study(tmp_path, LEG_TEXT)
    study.write_text('optimiser = "mine.toml"\n' + study.read_text())
    out = tmp_path / "h.csv"
    argv = ["simulate", "--study", str(study), "--configuration", "leg_mid_span"]
    assert cli.main([*argv, "--out", str(out)]) == 0
    assert "moment_filtered_cfc60_Nm" in pd.read_csv(out).columns
    # a study folder copied without its settings: the shipped class, and a note saying so
    (tmp_path / "mine.toml").unlink()
    capsys.readouterr()
    assert cli.main([*argv, "--out", str(out)]) == 0
    assert "moment_filtered_cfc180_Nm" in pd.read_csv(out).columns
    assert f"note: the study's optimiser settings {tmp_path / 'mine.toml'} do not exist" in (
        capsys.readouterr().out
    )
