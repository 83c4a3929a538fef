"""Scaling a model and its rig to a subject (``pedopt model scale``, issue 23 section 1).

Everything starts from the text a user writes: the command line, and model, rig and
study files. The femur example (pivots, a foam pad on the impactor, no skin) and the
shipped leg (rollers, skin, a grip) are scaled; the checks are that lambda = 1 changes
nothing to the bit, that scaling there and back returns the numbers, and that a scaled
model on its scaled rig simulates the reference curve mapped by the similitude laws.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pedopt import cli
from pedopt.config import load_toml, repo_root
from pedopt.corridors.units import EESV_EXPONENT, eesv_factors, length_ratio
from pedopt.errors import UserError
from pedopt.model.scaling import content_sha256
from pedopt.model.segment import load_segment, read_with_base
from pedopt.model.space import ParameterSpace
from pedopt.sim import rig as rig_module
from pedopt.sim.rig import build_rig, load_rig_spec
from pedopt.sim.rig_scaling import RIG_RULES
from pedopt.sim.simulate import simulate
from pedopt.sim.types import SimOptions
from pedopt.similitude import EXPONENT, SubjectScale, unit_exponent

REPO = repo_root()
FEMUR = REPO / "examples" / "femur_pivot_pad"
LEG_MODEL = REPO / "configs" / "leg.toml"
LEG_RIG = REPO / "configs" / "rigs" / "ivarsson_leg.toml"
LEG_BOTTOMING_M = 0.024  # Table 4's second skin point (tests/simcases.py BOTTOMING)
TRAVEL_M = 0.006  # a few ms of travel: 6 ms at the femur's 1 m/s, 4 ms at the leg's 1.5
EXACT = 1e-9
"""Tolerance (of the peak) of the similarity without gravity, on a time step scaled by
lambda: the discrete equations are then exactly similar, so only rounding differs
(measured: 1e-14 femur, 4e-11 leg)."""
WITH_GRAVITY = 5e-3
"""Tolerance (of the peak) with gravity and the default 1e-5 s step for both, the scaled
curve interpolated onto the reference's times: gravity is not similar (the weight goes
with lambda^3, the forces with lambda^2) and the steps differ. Measured: at most 8e-4
(femur, lambda 0.90 and 1.10), 4e-4 (leg, lambda 1.05)."""
ROUND_TRIP = 1e-12
"""Relative tolerance of scaling to a subject and back (each factor is rounded once)."""


@dataclasses.dataclass(frozen=True)
class Result:
    status: int
    out: str
    err: str


def pedopt(*argv: str | Path) -> Result:
    """``pedopt ARGV`` in this process: exit status and what it printed."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = cli.main([str(a) for a in argv])
        except SystemExit as exc:  # argparse usage errors
            status = exc.code if isinstance(exc.code, int) else 1
    return Result(status, out.getvalue(), err.getvalue())


def scale(model: Path, out: Path, *options: str | Path) -> Result:
    result = pedopt("model", "scale", model, *options, "--out", out)
    assert result.status == 0, result.err
    return result


def refused(result: Result, *parts: str) -> None:
    """Exit 2 with one line that names every part."""
    assert result.status == 2, (result.status, result.out, result.err)
    lines = result.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.err, result.err
    for part in parts:
        assert part in lines[0], f"{part!r} not in {lines[0]!r}"


def model_arrays(path: Path) -> dict[str, object]:
    """Every number a loaded model holds."""
    m = load_segment(path)
    out: dict[str, object] = {
        "mass": [s.mass_kg for s in m.sections],
        "inertia": np.array([s.inertia_kgm2 for s in m.sections]),
        "cg": np.array([s.cg_m for s in m.sections]),
        "joints": m.bone_line_m(),
        "rotation": [j.rotation_x_rad for j in m.joints],
        "offset": m.surface.offset_m,
        "facets": [m.surface.facet_width_m, m.surface.facet_length_m],
        "restraint_last": list(m.restraint_last_point),
        "bounds": m.bounds,
        "table4": m.table4,
    }
    if m.skin is not None:
        out["skin"] = [m.skin.bottoming_stress_Pa, *m.skin.last_point, m.skin.damping_Pa_s_m]
    return out


def spec_numbers(path: Path) -> dict[str, object]:
    """Every field of a rig spec but its source (path, raw text)."""
    spec = load_rig_spec(path)
    return {
        f.name: getattr(spec, f.name)
        for f in dataclasses.fields(spec)
        if f.name not in ("source_path", "raw", "name")
    }


def design(space: ParameterSpace, variables: dict[str, float], lam: float) -> np.ndarray:
    """A reference design mapped onto a subject: each variable x lambda^(its unit's power)."""
    x = [variables[n] * lam ** unit_exponent(space.units(n)) for n in space.names]
    return space.check(np.array([x]))


def femur_run(model: Path, rig: Path, lam: float, dt_scale: float) -> object:
    m = load_segment(model)
    space = ParameterSpace(m, None)
    x = design(space, load_toml(FEMUR / "known_design.toml"), lam)
    built = build_rig(m, load_rig_spec(rig), configuration="femur")
    options = SimOptions(
        travel=TRAVEL_M * lam, dt=1e-5 * dt_scale, output_interval=1e-4 * dt_scale, engine="numpy"
    )
    return simulate(built, space.decode(x), options)


def leg_run(model: Path, rig: Path, lam: float, dt_scale: float) -> object:
    m = load_segment(model)
    space = ParameterSpace(m, LEG_BOTTOMING_M * lam)
    built = build_rig(m, load_rig_spec(rig), configuration="leg", location="mid_span")
    options = SimOptions(
        travel=TRAVEL_M * lam, dt=1e-5 * dt_scale, output_interval=1e-4 * dt_scale, engine="numpy"
    )
    return simulate(built, space.decode(space.table4()), options)


def rig_text_without_gravity(source: Path, folder: Path) -> Path:
    """The rig as a user would edit it: the same file with ``gravity_m_s2 = 0.0``."""
    text = source.read_text()
    assert "gravity_m_s2 = 9.81" in text
    out = folder / source.name
    out.write_text(text.replace("gravity_m_s2 = 9.81", "gravity_m_s2 = 0.0", 1))
    return out


CHANNELS = {"deflection": "length", "ram_force": "force", "support_force": "force"}
CHANNELS |= {"moment": "moment", "time": "time"}
"""Unfiltered channels and their quantities (a fixed CFC frequency is not similar)."""


# ------------------------------------------------------------------ lambda = 1
@pytest.mark.parametrize("case", ["femur", "leg"])
def test_lambda_one_changes_nothing_to_the_bit(case: str, tmp_path: Path) -> None:
    model, rig = (
        (FEMUR / "model.toml", FEMUR / "rig.toml") if case == "femur" else (LEG_MODEL, LEG_RIG)
    )
    m = load_segment(model)
    # the subject's size as text, exactly the model's own: by mass (femur), by length (leg)
    size = (
        ["--mass-kg", repr(m.total_mass_kg)]
        if case == "femur"
        else ["--length-mm", repr(m.length_m() * 1e3)]
    )
    result = scale(
        model, tmp_path / "m.toml", *size, "--rig", rig, "--rig-out", tmp_path / "r.toml"
    )
    assert result.out.startswith("lambda_L 1, lambda_m 1 ")
    assert load_toml(tmp_path / "m.toml")["scaled_from"]["length_factor"] == 1.0
    a, b = model_arrays(model), model_arrays(tmp_path / "m.toml")
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert np.array_equal(a[key], b[key]), key
        else:
            assert a[key] == b[key], key
    assert spec_numbers(rig) == spec_numbers(tmp_path / "r.toml")
    bottoming = None if case == "femur" else LEG_BOTTOMING_M
    s0 = ParameterSpace(load_segment(model), bottoming)
    s1 = ParameterSpace(load_segment(tmp_path / "m.toml"), bottoming)
    assert s0.names == s1.names
    assert np.array_equal(s0.lower, s1.lower) and np.array_equal(s0.upper, s1.upper)
    assert np.array_equal(s0.table4(), s1.table4())
    run = femur_run if case == "femur" else leg_run
    r0 = run(model, rig, 1.0, 1.0)
    r1 = run(tmp_path / "m.toml", tmp_path / "r.toml", 1.0, 1.0)
    for channel in CHANNELS:
        assert np.array_equal(getattr(r0, channel), getattr(r1, channel)), channel


def test_lambda_one_keeps_a_motion_table_csv_to_the_bit(tmp_path: Path) -> None:
    m = load_segment(FEMUR / "model.toml")
    rig = FEMUR / "rig_raw.toml"  # [motion] table_ms_mm = "motion_table.csv"
    argv = ["--mass-kg", repr(m.total_mass_kg), "--rig", rig, "--rig-out", tmp_path / "r.toml"]
    scale(FEMUR / "model.toml", tmp_path / "m.toml", *argv)
    assert load_toml(tmp_path / "r.toml")["motion"]["table_ms_mm"] == "r_motion_table.csv"
    assert (tmp_path / "r_motion_table.csv").is_file()
    assert spec_numbers(rig) == spec_numbers(tmp_path / "r.toml")


# ------------------------------------------------------------------ round trip
def test_scaling_there_and_back_returns_the_numbers(tmp_path: Path) -> None:
    model, rig = FEMUR / "model.toml", FEMUR / "rig_raw.toml"
    reference = repr(load_segment(model).total_mass_kg)
    there = ["--mass-kg", "0.93", "--rig", rig, "--rig-out", tmp_path / "r1.toml"]
    scale(model, tmp_path / "m1.toml", *there)
    back = [
        "--mass-kg",
        reference,
        "--rig",
        tmp_path / "r1.toml",
        "--rig-out",
        tmp_path / "r2.toml",
    ]
    scale(tmp_path / "m1.toml", tmp_path / "m2.toml", *back)
    lam = load_toml(tmp_path / "m1.toml")["scaled_from"]["length_factor"]
    assert lam == pytest.approx((0.93 / float(reference)) ** (1 / 3), rel=1e-15)
    a, b, there_arrays = (
        model_arrays(model),
        model_arrays(tmp_path / "m2.toml"),
        model_arrays(tmp_path / "m1.toml"),
    )
    for key in a:
        np.testing.assert_allclose(
            np.asarray(flat(b[key])), np.asarray(flat(a[key])), rtol=ROUND_TRIP, atol=0, err_msg=key
        )
    # the subject's model is not the reference's: masses moved by lambda^3
    assert there_arrays["mass"][0] == pytest.approx(a["mass"][0] * lam**3, rel=1e-14)
    ra, rb = spec_numbers(rig), spec_numbers(tmp_path / "r2.toml")
    for key in ra:
        np.testing.assert_allclose(
            np.asarray(flat(rb[key])),
            np.asarray(flat(ra[key])),
            rtol=ROUND_TRIP,
            atol=0,
            err_msg=key,
        )


def flat(value: object) -> list[float]:
    """The numbers of a nested value (dicts by sorted key, text dropped)."""
    if isinstance(value, dict):
        return [v for k in sorted(value) for v in flat(value[k])]
    if isinstance(value, list | tuple | np.ndarray):
        return [v for item in value for v in flat(item)]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return []
    return [float(value)]


def test_a_length_basis_scales_the_landmark_length(tmp_path: Path) -> None:
    scale(LEG_MODEL, tmp_path / "m.toml", "--length-mm", "400")
    assert load_segment(tmp_path / "m.toml").length_m() == pytest.approx(0.4, rel=1e-14)
    table = load_toml(tmp_path / "m.toml")["scaled_from"]
    assert table["basis"] == "length" and table["unit"] == "mm"
    assert "knee-ankle length" in table["reference_source"]


def test_a_given_reference_replaces_the_model_s_own(tmp_path: Path) -> None:
    # a whole-body mass against the reference subject's (77 kg, an assumed 50th male)
    out = scale(LEG_MODEL, tmp_path / "m.toml", "--mass-kg", "70", "--reference-mass-kg", "77").out
    lam = (70 / 77) ** (1 / 3)
    assert out.startswith(f"lambda_L {lam:.6g}, lambda_m {70 / 77:.6g}")
    table = load_toml(tmp_path / "m.toml")["scaled_from"]
    assert table["reference"] == 77.0 and table["reference_source"] == "--reference-mass-kg"
    m0, m1 = load_segment(LEG_MODEL), load_segment(tmp_path / "m.toml")
    assert m1.total_mass_kg == pytest.approx(m0.total_mass_kg * 70 / 77, rel=1e-14)


# ------------------------------------------------------------------ similarity
def similar(reference: object, scaled: object, lam: float, same_steps: bool) -> dict[str, float]:
    """Largest difference (of the peak) between the reference curve and the scaled one
    mapped back by the laws (deflection / lambda, force / lambda^2, moment / lambda^3,
    time / lambda); on different steps, interpolated onto the reference's times."""
    errors = {}
    t_ref, t_scaled = reference.time, scaled.time / lam
    for channel, quantity in CHANNELS.items():
        if channel == "time":
            continue
        ya = getattr(reference, channel)[0]
        yb = getattr(scaled, channel)[0] / scale_factor(lam, quantity)
        assert np.all(np.isfinite(ya)) and np.all(np.isfinite(yb)), channel
        if same_steps:
            assert np.allclose(t_scaled, t_ref, rtol=1e-12, atol=0)
        else:
            yb = np.interp(t_ref, t_scaled, yb)
        errors[channel] = float(np.max(np.abs(ya - yb)) / np.max(np.abs(ya)))
    return errors


def scale_factor(lam: float, quantity: str) -> float:
    return lam ** EXPONENT[quantity]


@pytest.mark.parametrize("mass_kg", ["0.55", "0.9"])
def test_a_scaled_femur_simulates_the_reference_curve_mapped_by_the_laws(
    mass_kg: str, tmp_path: Path
) -> None:
    """Without gravity, on a step scaled by lambda: exactly similar (to rounding)."""
    model = FEMUR / "model.toml"
    rig = rig_text_without_gravity(FEMUR / "rig.toml", tmp_path)
    argv = ["--mass-kg", mass_kg, "--rig", rig, "--rig-out", tmp_path / "r.toml"]
    scale(model, tmp_path / "m.toml", *argv)
    lam = load_toml(tmp_path / "m.toml")["scaled_from"]["length_factor"]
    assert abs(lam - 1) > 0.05
    reference = femur_run(model, rig, 1.0, 1.0)
    scaled = femur_run(tmp_path / "m.toml", tmp_path / "r.toml", lam, lam)
    errors = similar(reference, scaled, lam, same_steps=True)
    assert max(errors.values()) < EXACT, errors
    assert np.max(np.abs(reference.ram_force)) > 100.0  # the pad is loaded, not only touched


def test_a_scaled_leg_with_skin_on_rollers_is_similar_too(tmp_path: Path) -> None:
    rig = rig_text_without_gravity(LEG_RIG, tmp_path)
    argv = ["--mass-kg", "4.3", "--rig", rig, "--rig-out", tmp_path / "r.toml"]
    scale(LEG_MODEL, tmp_path / "m.toml", *argv)
    lam = load_toml(tmp_path / "m.toml")["scaled_from"]["length_factor"]
    assert abs(lam - 1) > 0.05
    reference = leg_run(LEG_MODEL, rig, 1.0, 1.0)
    scaled = leg_run(tmp_path / "m.toml", tmp_path / "r.toml", lam, lam)
    errors = similar(reference, scaled, lam, same_steps=True)
    assert max(errors.values()) < EXACT, errors


def test_with_gravity_and_the_default_step_the_similarity_holds_to_a_stated_tolerance(
    tmp_path: Path,
) -> None:
    """Gravity is the one broken similarity: its error is bounded, not zero."""
    model, rig = FEMUR / "model.toml", FEMUR / "rig.toml"
    argv = ["--mass-kg", "0.9", "--rig", rig, "--rig-out", tmp_path / "r.toml"]
    scale(model, tmp_path / "m.toml", *argv)
    lam = load_toml(tmp_path / "m.toml")["scaled_from"]["length_factor"]
    assert load_toml(tmp_path / "r.toml")["gravity_m_s2"] == 9.81  # not scaled: it cannot be
    reference = femur_run(model, rig, 1.0, 1.0)
    scaled = femur_run(tmp_path / "m.toml", tmp_path / "r.toml", lam, 1.0)
    errors = similar(reference, scaled, lam, same_steps=False)
    assert max(errors.values()) < WITH_GRAVITY, errors


# ------------------------------------------------------------------ what the files carry
def test_the_scaled_file_states_its_rules_and_carries_scaled_from(tmp_path: Path) -> None:
    model = REPO / "configs" / "variants" / "leg_skin_damping.toml"  # extends ../leg.toml
    scale(model, tmp_path / "m.toml", "--mass-kg", "4.0", "--subject-id", "PMHS-07")
    text = (tmp_path / "m.toml").read_text()
    assert "extends" not in tomllib.loads(text)  # resolved: the file stands alone
    table = tomllib.loads(text)["scaled_from"]
    assert table["source"] == str(model)
    assert table["source_sha256"] == content_sha256(read_with_base(model))
    assert table["subject_data"] == {"id": "PMHS-07", "mass_kg": 4.0}
    assert table["mass_factor"] == pytest.approx(table["length_factor"] ** 3, rel=1e-15)
    head = text.split("\nsegment = ")[0]
    for rule in (
        "sections.inertia_kgm2: inertia x lambda^5",
        "bounds.damping_Nms: rotational_damping x lambda^4",
        "restraints.last_point: angle, kept; moment x lambda^3",
        "skin.last_point: length x lambda^1",
        "bounds.skin_stress_1_Pa: stress, kept",
        "Gravity",
    ):
        assert rule in head, rule
    m0, m1 = load_segment(model), load_segment(tmp_path / "m.toml")
    lam = table["length_factor"]
    assert m1.bounds["skin_damping_Pa_s_m"] == m0.bounds["skin_damping_Pa_s_m"]  # Pa s/m: kept
    assert m1.bounds["damping_Nms"][1] == pytest.approx(m0.bounds["damping_Nms"][1] * lam**4)
    assert m1.skin.last_point[0] == pytest.approx(m0.skin.last_point[0] * lam, rel=1e-14)
    assert m1.skin.last_point[1] == m0.skin.last_point[1]  # a stress: kept
    assert m1.table4["skin_point_1"][0] == pytest.approx(m0.table4["skin_point_1"][0] * lam)
    assert m1.bounds["skin_penetration_1_m"][1] == pytest.approx(
        m0.bounds["skin_penetration_1_m"][1] * lam
    )
    i1 = m1.sections[0].inertia_kgm2
    np.testing.assert_allclose(i1, m0.sections[0].inertia_kgm2 * lam**5, rtol=1e-14)


def test_a_scaled_rig_scales_every_field_with_a_unit(tmp_path: Path) -> None:
    scale(
        LEG_MODEL,
        tmp_path / "m.toml",
        "--mass-kg",
        "4.6",
        "--rig",
        LEG_RIG,
        "--rig-out",
        tmp_path / "r.toml",
    )
    lam = load_toml(tmp_path / "m.toml")["scaled_from"]["length_factor"]
    a, b = load_rig_spec(LEG_RIG), load_rig_spec(tmp_path / "r.toml")
    assert b.inset_m == pytest.approx(tuple(v * lam for v in a.inset_m), rel=1e-14)
    assert b.cup_mass_kg == pytest.approx(a.cup_mass_kg * lam**3, rel=1e-14)
    assert b.cup_inertia_kgm2 == pytest.approx(a.cup_inertia_kgm2 * lam**5, rel=1e-14)
    assert b.roller_radius_m == pytest.approx(a.roller_radius_m * lam, rel=1e-14)
    assert b.normal_stiffness == pytest.approx(a.normal_stiffness * lam, rel=1e-14)
    assert b.normal_damping == pytest.approx(a.normal_damping * lam**2, rel=1e-14)
    assert b.grip_stiffness == pytest.approx(a.grip_stiffness * lam, rel=1e-14)
    assert b.grip_damping == pytest.approx(a.grip_damping * lam**2, rel=1e-14)
    assert b.nose_radius_m == pytest.approx(a.nose_radius_m * lam, rel=1e-14)
    for kept in ("speed_m_s", "friction", "rolling_resistance", "gravity", "position"):
        assert getattr(b, kept) == getattr(a, kept), kept
    assert load_toml(tmp_path / "r.toml")["scaled_from"]["length_factor"] == lam


def test_a_motion_table_csv_is_scaled_beside_the_rig(tmp_path: Path) -> None:
    argv = ["--mass-kg", "0.5", "--rig", FEMUR / "rig_raw.toml", "--rig-out", tmp_path / "r.toml"]
    scale(FEMUR / "model.toml", tmp_path / "m.toml", *argv)
    lam = load_toml(tmp_path / "m.toml")["scaled_from"]["length_factor"]
    a, b = load_rig_spec(FEMUR / "rig_raw.toml"), load_rig_spec(tmp_path / "r.toml")
    np.testing.assert_allclose(b.motion_table[0], np.array(a.motion_table[0]) * lam, rtol=1e-14)
    np.testing.assert_allclose(b.motion_table[1], np.array(a.motion_table[1]) * lam, rtol=1e-14)
    assert (tmp_path / "r_motion_table.csv").read_text().startswith("time_ms,displacement_mm\n")


def test_every_rig_field_has_a_scaling_rule() -> None:
    """A rig field added to the reader without a rule here would be refused, not copied."""
    tables = {"supports", "loading", "motion", "pad", "contact", "measurement", "axial_stop"}
    top = set(rig_module._TOP + rig_module._TOP_OPTIONAL) - tables - {"scaled_from"}
    supports = rig_module._SUPPORT_FIELDS + rig_module._SUPPORT_OPTIONAL
    fields = top | {f"supports.{k}" for k in supports}
    assert not sorted(fields - set(RIG_RULES))


def test_a_model_field_without_a_rule_is_refused_not_copied(tmp_path: Path) -> None:
    text = (FEMUR / "model.toml").read_text() + "\n[table4]\nj1_stiffness_guess = 3.0\n"
    model = tmp_path / "model.toml"
    model.write_text(text)
    result = pedopt("model", "scale", model, "--mass-kg", "0.8", "--out", tmp_path / "m.toml")
    refused(result, "table4.j1_stiffness_guess: no scaling rule")


def test_the_cli_output_is_a_study_s_model_and_rig(tmp_path: Path) -> None:
    argv = ["--mass-kg", "0.8", "--rig", FEMUR / "rig.toml", "--rig-out", tmp_path / "rig.toml"]
    result = scale(FEMUR / "model.toml", tmp_path / "model.toml", *argv)
    assert f"wrote {tmp_path / 'model.toml'}" in result.out
    assert f"wrote {tmp_path / 'rig.toml'}" in result.out
    study = tmp_path / "study.toml"
    study.write_text(
        'model = "model.toml"\nrig = "rig.toml"\n\n[[configurations]]\nname = "femur_pivot_pad"\n'
    )
    shown = pedopt("model", "show", "--study", study, "--corridors", FEMUR / "corridors")
    assert shown.status == 0, shown.err
    assert shown.out.startswith("femur: 5 bodies, total 0.800 kg, 12 decision variables")


# ------------------------------------------------------------------ refusals
def test_a_mass_in_grams_is_refused(tmp_path: Path) -> None:
    result = pedopt(
        "model", "scale", FEMUR / "model.toml", "--mass-kg", "680", "--out", tmp_path / "m.toml"
    )
    refused(result, "--mass-kg 680", "1000 times the reference 0.68 kg", "grams")
    assert not (tmp_path / "m.toml").exists()


def test_a_length_in_metres_is_refused(tmp_path: Path) -> None:
    result = pedopt(
        "model", "scale", LEG_MODEL, "--length-mm", "0.37", "--out", tmp_path / "m.toml"
    )
    refused(result, "--length-mm 0.37", "metres")


def test_both_or_neither_size_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "m.toml"
    both = pedopt("model", "scale", LEG_MODEL, "--mass-kg", "4", "--length-mm", "370", "--out", out)
    refused(both, "--mass-kg", "--length-mm")
    refused(pedopt("model", "scale", LEG_MODEL, "--out", out), "--mass-kg", "--length-mm")
    mixed = pedopt(
        "model", "scale", LEG_MODEL, "--mass-kg", "4", "--reference-length-mm", "370", "--out", out
    )
    refused(mixed, "--reference-length-mm 370", "--reference-mass-kg")
    refused(pedopt("model", "scale", LEG_MODEL, "--mass-kg", "-4", "--out", out), "-4")


def test_bad_paths_are_refused(tmp_path: Path) -> None:
    model = tmp_path / "model.toml"
    model.write_text((FEMUR / "model.toml").read_text())
    onto = pedopt("model", "scale", model, "--mass-kg", "0.7", "--out", model)
    refused(onto, f"--out {model}", "source")
    missing = pedopt(
        "model", "scale", tmp_path / "none.toml", "--mass-kg", "0.7", "--out", tmp_path / "o.toml"
    )
    refused(missing, f"{tmp_path / 'none.toml'}: no such model file")
    no_out = pedopt(
        "model",
        "scale",
        model,
        "--mass-kg",
        "0.7",
        "--out",
        tmp_path / "o.toml",
        "--rig",
        FEMUR / "rig.toml",
    )
    refused(no_out, "--rig needs --rig-out")
    assert not (tmp_path / "o.toml").exists()  # nothing written before the refusal


@pytest.mark.parametrize(
    ("line", "value", "field"),
    [
        ("length_factor = ", '"big"', "scaled_from.length_factor: 'big' is not a number"),
        ("mass_factor = ", "2.0", "scaled_from.mass_factor: 2 is not length_factor^3"),
        ('basis = "mass"', 'basis = "volume"', "scaled_from.basis: 'volume'"),
    ],
)
@pytest.mark.parametrize("kind", ["model", "rig"])
def test_a_bad_scaled_from_table_is_refused(
    kind: str, line: str, value: str, field: str, tmp_path: Path
) -> None:
    argv = ["--mass-kg", "0.8", "--rig", FEMUR / "rig.toml", "--rig-out", tmp_path / "rig.toml"]
    scale(FEMUR / "model.toml", tmp_path / "model.toml", *argv)
    target = tmp_path / f"{kind}.toml"
    lines = target.read_text().splitlines()
    i = next(k for k, text in enumerate(lines) if text.startswith(line))
    lines[i] = line + value if line.endswith("= ") else value
    target.write_text("\n".join(lines) + "\n")
    study = tmp_path / "study.toml"
    study.write_text(
        'model = "model.toml"\nrig = "rig.toml"\n\n[[configurations]]\nname = "femur_pivot_pad"\n'
    )
    shown = pedopt("model", "show", "--study", study, "--corridors", FEMUR / "corridors")
    refused(shown, str(target), field)


# ------------------------------------------------------------------ the rules themselves
def test_the_rules_follow_from_length_stress_and_velocity() -> None:
    """Derived exponents: each from the base rules (length 1, stress 0, velocity 0)."""
    e = EXPONENT
    assert (e["length"], e["stress"], e["velocity"]) == (1, 0, 0)
    assert e["time"] == e["length"] - e["velocity"]
    assert e["area"] == 2 * e["length"]
    assert e["force"] == e["stress"] + e["area"]
    assert e["moment"] == e["force"] + e["length"]
    assert e["mass"] == 3 * e["length"]
    assert e["inertia"] == e["mass"] + 2 * e["length"]
    assert e["angular_velocity"] == e["angle"] - e["time"]
    assert e["rotational_damping"] == e["moment"] - e["angular_velocity"]
    assert e["rotational_stiffness"] == e["moment"] - e["angle"]
    assert e["linear_damping"] == e["force"] - e["velocity"]
    assert e["stiffness"] == e["force"] - e["length"]
    assert e["stress_damping"] == e["stress"] - e["velocity"]
    assert e["acceleration"] == e["velocity"] - e["time"]


def test_the_corridor_scaling_uses_the_same_exponents() -> None:
    assert EESV_EXPONENT == {"deflection": 1, "time": 1, "force": 2, "moment": 3}
    assert eesv_factors(2.0, "moment", "deflection") == (2.0, 8.0)
    # the corridor's lambda maps a specimen onto the reference: the inverse of the model's
    to_reference = length_ratio(specimen=0.9, reference=0.68, basis="mass")
    to_subject = SubjectScale("mass", 0.9, 0.68, "test").length
    assert to_reference * to_subject == pytest.approx(1.0, rel=1e-15)


def test_every_decision_variable_unit_has_an_exponent() -> None:
    units = set()
    for model in (LEG_MODEL, REPO / "configs" / "variants" / "leg_skin_damping.toml"):
        space = ParameterSpace(load_segment(model), LEG_BOTTOMING_M)
        units |= {space.units(n) for n in space.names}
    stiff = ParameterSpace(load_segment(LEG_MODEL), LEG_BOTTOMING_M, {"prox": [10.0, 1000.0]})
    units |= {stiff.units(n) for n in stiff.names}
    assert units == {"rad", "Nm", "Nms", "Pa", "m", "Pa s/m", "Nm/rad"}
    assert {u: unit_exponent(u) for u in units} == {
        "rad": 0,
        "Nm": 3,
        "Nms": 4,
        "Pa": 0,
        "m": 1,
        "Pa s/m": 0,
        "Nm/rad": 3,
    }
    assert unit_exponent("-") == 0
    with pytest.raises(UserError, match="unit 'kg' has no scaling rule"):
        unit_exponent("kg")


def test_a_scaled_value_out_of_its_range_is_refused_naming_the_scaled_file(
    tmp_path: Path,
) -> None:
    text = (FEMUR / "model.toml").read_text()
    assert "facet_width_mm = 30.0" in text
    model = tmp_path / "model.toml"
    model.write_text(text.replace("facet_width_mm = 30.0", "facet_width_mm = 150.0"))
    out = tmp_path / "m.toml"
    result = pedopt("model", "scale", model, "--length-mm", "600", "--out", out)
    refused(result, "scaled by lambda_L 1.875", f"{out}: surface.facet_width_mm", "281.2")
    assert not out.exists() and list(tmp_path.iterdir()) == [model]  # no probe left behind


def test_the_subject_s_data_is_recorded_as_text_and_numbers(tmp_path: Path) -> None:
    from pedopt.model.scaling import scale_model

    data = {"id": "SYN02", "mass_kg": np.float64(0.74), "age": np.int64(61), "sex": "F"}
    data |= {"length_mm": float("nan"), "note": None}  # empty metadata cells: left out
    got = scale_model(FEMUR / "model.toml", tmp_path / "m.toml", mass_kg=0.74, subject=data)
    assert got == SubjectScale("mass", 0.74, got.reference, got.reference_source)
    table = load_toml(tmp_path / "m.toml")["scaled_from"]
    assert table["subject_data"] == {"id": "SYN02", "mass_kg": 0.74, "age": 61, "sex": "F"}
