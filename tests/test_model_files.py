"""Model, rig and study files: every rule a file can break gets one clear error.

Each error names the file, the field and the rule it broke. The files are made from
the shipped ones (or the test builders) with one change each.
"""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import pytest
from simcases import (
    REPO,
    four_point_rig_dict,
    pivot_pad_rig_dict,
    shipped_model_dict,
    shipped_rig_dict,
    uniform_model_dict,
    write,
)

from pedopt.model import load_segment
from pedopt.model.segment import ModelFileError
from pedopt.sim.rig import build_rig, load_rig_spec
from pedopt.study import load_study


def expect(exc_info: pytest.ExceptionInfo, path: Path, *parts: str) -> None:
    msg = str(exc_info.value)
    assert msg.startswith(str(path)), msg
    for part in parts:
        assert part in msg, f"{part!r} not in {msg!r}"


# --- model files -------------------------------------------------------------------


def _model_case(name: str) -> tuple[dict, tuple[str, ...]]:  # noqa: C901 - a table of cases
    m = shipped_model_dict("leg")
    if name == "missing":
        del m["surface"]
        return m, ("missing field(s) surface",)
    if name == "unknown":
        m["bogus"] = 1
        return m, ("unknown field(s) bogus",)
    if name == "one_section":
        return uniform_model_dict(1), ("sections", "1 section(s); expected 2 to 8")
    if name == "nine_sections":
        return uniform_model_dict(9), ("sections", "9 section(s); expected 2 to 8")
    if name == "overlapping":
        m["joints"][1]["position_mm"][2] = m["joints"][0]["position_mm"][2] - 1.0
        return m, ("joints", "overlapping sections")
    if name == "joint_outside":
        m["joints"][0]["position_mm"][2] = 556.0  # past the L2 CG at 554.4 mm
        return m, ("joints[0].position_mm", "lies outside its sections")
    if name == "metres":
        for s in m["sections"]:
            s["cg_mm"] = [v / 1000 for v in s["cg_mm"]]
        for j in m["joints"]:
            j["position_mm"] = [v / 1000 for v in j["position_mm"]]
        lm = m["landmarks"]
        lm["proximal_centre_mm"] = [v / 1000 for v in lm["proximal_centre_mm"]]
        lm["distal_centre_mm"] = [v / 1000 for v in lm["distal_centre_mm"]]
        return m, ("landmarks", "look like metres: lengths in model files are in mm")
    if name == "plane":
        m["bending_plane"] = "sagittal"
        return m, ("bending_plane", "'sagittal'; expected one of latero-medial")
    if name == "restraint_names":
        m["restraints"]["names"] = ["a", "b", "c"]
        return m, ("restraints.names", "one restraint per joint")
    if name == "between":
        m["joints"][1]["between"] = ["L1", "L3"]
        return m, ("joints[1].between", "sections in order")
    if name == "offsets":
        m["surface"]["offset_mm"] = [40.0, 35.0]
        return m, ("surface.offset_mm", "expected 5 finite numbers")
    if name == "mass":
        m["sections"][2]["mass_kg"] = -0.7
        return m, ("sections[2].mass_kg", "expected a finite number > 0")
    if name == "skin_bounds":
        del m["bounds"]["skin_stress_1_Pa"]
        return m, ("bounds", "missing field(s) skin_stress_1_Pa")
    raise AssertionError(name)


MODEL_RULES = [
    "missing",
    "unknown",
    "one_section",
    "nine_sections",
    "overlapping",
    "joint_outside",
    "metres",
    "plane",
    "restraint_names",
    "between",
    "offsets",
    "mass",
    "skin_bounds",
]


@pytest.mark.parametrize("rule", MODEL_RULES)
def test_model_file_rule(rule, tmp_path):
    data, parts = _model_case(rule)
    path = write(tmp_path, "model", data)
    with pytest.raises(ModelFileError) as info:
        load_segment(data.get("segment", "beam"), path)
    expect(info, path, *parts)


def test_model_variant_extends_its_base(tmp_path):
    base = write(tmp_path, "base", shipped_model_dict("leg"))
    variant = tmp_path / "variant.toml"
    variant.write_text(f'extends = "{base.name}"\n[bounds]\nskin_damping_Pa_s_m = [0.0, 1.0e6]\n')
    model = load_segment("variant", variant)
    assert model.skin_damping_is_variable and model.n_bodies == 4
    assert model.bounds["damping_Nms"] == [0.0, 15.0]  # the base's bounds are kept
    loop = tmp_path / "loop.toml"
    loop.write_text('extends = "loop.toml"\n')
    with pytest.raises(ModelFileError, match="extends itself"):
        load_segment("loop", loop)


# --- rig files ---------------------------------------------------------------------


def _rig_case(name: str) -> tuple[dict, dict, tuple[str, ...], str]:
    """(model, rig, expected parts, where it fails: 'spec' or 'build')."""
    leg, rig = shipped_model_dict("leg"), shipped_rig_dict("leg")
    bone = uniform_model_dict(5)
    if name == "missing":
        del rig["supports"]["kind"]
        return leg, rig, ("supports", "missing field(s) kind"), "spec"
    if name == "unknown":
        rig["loading"]["ram_colour"] = "red"
        return leg, rig, ("loading", "unknown field(s) ram_colour"), "spec"
    if name == "kind":
        rig["supports"]["kind"] = "clamps"
        return leg, rig, ("supports.kind", "'clamps'; expected one of rollers, pivots"), "spec"
    if name == "support_outside":
        rig["supports"]["inset_mm"] = [35.0, 120.0]
        return leg, rig, ("supports", "distal support lies outside the specimen"), "build"
    if name == "ram_too_wide":
        rig["loading"]["nose_radius_mm"] = 160.0
        rig["loading"]["position"] = 0.5
        return leg, rig, ("loading", "wider than the span"), "build"
    if name == "noses_overlap":
        r = four_point_rig_dict(spacing_mm=20.0)
        return bone, r, ("loading.nose_spacing_mm", "would overlap"), "spec"
    if name == "four_point_spacing":
        r = four_point_rig_dict()
        del r["loading"]["nose_spacing_mm"]
        return bone, r, ("loading.nose_spacing_mm", "a four-point impactor needs it"), "spec"
    if name == "pad_too_deep":
        r = pivot_pad_rig_dict()
        r["pad"]["penetration_mm"] = [2.0, 6.0, 20.0]
        return bone, r, ("pad.penetration_mm", "deeper than the pad is thick"), "spec"
    if name == "pad_with_skin":
        return leg, pivot_pad_rig_dict(), ("pad", "in series with skin is not modelled"), "build"
    if name == "no_pad_no_skin":
        r = pivot_pad_rig_dict()
        del r["pad"]
        return bone, r, ("pad", "has no skin, so the impactor needs a pad"), "build"
    if name == "motion_both":
        rig["motion"]["table_ms_mm"] = [[0.0, 0.0], [10.0, 15.0]]
        return leg, rig, ("motion", "exactly one of speed_m_s or table_ms_mm"), "spec"
    if name == "motion_back":
        rig["motion"] = {"table_ms_mm": [[0.0, 0.0], [10.0, 15.0], [20.0, 10.0]]}
        return leg, rig, ("motion.table_ms_mm", "must not move back"), "spec"
    if name == "position":
        rig["loading"]["position"] = 1.4
        return leg, rig, ("loading.position", "1.4; expected a fraction in (0, 1)"), "spec"
    if name == "negative_friction":
        rig["supports"]["friction_coefficient"] = -0.1
        return leg, rig, ("supports.friction_coefficient", "expected >= 0"), "spec"
    raise AssertionError(name)


RIG_RULES = [
    "missing",
    "unknown",
    "kind",
    "support_outside",
    "ram_too_wide",
    "noses_overlap",
    "four_point_spacing",
    "pad_too_deep",
    "pad_with_skin",
    "no_pad_no_skin",
    "motion_both",
    "motion_back",
    "position",
    "negative_friction",
]


@pytest.mark.parametrize("rule", RIG_RULES)
def test_rig_file_rule(rule, tmp_path):
    model_d, rig_d, parts, stage = _rig_case(rule)
    rig_path = write(tmp_path, "rig", copy.deepcopy(rig_d))
    model = load_segment(model_d["segment"], write(tmp_path, "model", model_d))
    with pytest.raises(ModelFileError) as info:
        spec = load_rig_spec(rig_path)
        assert stage == "build", "the rig file should have been refused on reading"
        build_rig(model, spec, location="mid_span")
    expect(info, rig_path, *parts)


# --- study files -------------------------------------------------------------------


def _study(tmp: Path, **changes) -> Path:
    shutil.copy(REPO / "configs" / "leg.toml", tmp / "leg.toml")
    shutil.copy(REPO / "configs" / "rigs" / "ivarsson_leg.toml", tmp / "rig.toml")
    data = {
        "model": "leg.toml",
        "rig": "rig.toml",
        "configurations": [{"name": "leg_mid_span", "location": "mid_span"}],
    }
    data.update(changes)
    return write(tmp, "study", {k: v for k, v in data.items() if v is not None})


@pytest.mark.parametrize(
    ("changes", "parts"),
    [
        ({"model": None}, ("missing field(s) model",)),
        ({"colour": "red"}, ("unknown field(s) colour",)),
        ({"configurations": []}, ("configurations", "at least one [[configurations]]")),
        (
            {"configurations": [{"name": "leg_mid_span"}, {"name": "leg_mid_span"}]},
            ("configurations[1]", "appears twice"),
        ),
        ({"rig": None}, ("configurations[0]", "no rig")),
        (
            {"configurations": [{"name": "leg_mid_span", "location": "knee"}]},
            ("configurations[0].location", "'knee'; expected one of"),
        ),
        (
            {"configurations": [{"name": "leg_mid_span", "corridor": "nope.csv"}]},
            ("configurations[0].corridor", "does not exist"),
        ),
        (
            {"configurations": [{"name": "leg_mid_span", "location": "distal_third"}]},
            ("configurations.leg_mid_span", "is at 'mid_span', the configuration at"),
        ),
    ],
)
def test_study_file_rule(changes, parts, tmp_path):
    path = _study(tmp_path, **changes)
    with pytest.raises(ModelFileError) as info:
        load_study(path)
    expect(info, path, *parts)


def test_corridor_and_rig_speeds_must_agree(tmp_path):
    path = _study(tmp_path)
    rig = shipped_rig_dict("leg")
    rig["motion"]["speed_m_s"] = 3.0
    write(tmp_path, "rig", rig)
    with pytest.raises(ModelFileError) as info:
        load_study(path)
    expect(info, path, "measured at 1.5 m/s", "runs at 3 m/s")
