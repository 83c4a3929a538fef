"""The pedestrian and vehicle files of the impact model: every rule fails with one line."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pedopt.fields import ModelFileError
from pedopt.impact.files import (
    default_pedestrian_path,
    default_vehicle_path,
    load_pedestrian,
    load_vehicle,
)


def _variant(tmp_path: Path, source: Path, old: str, new: str) -> Path:
    text = source.read_text()
    assert old in text, old
    out = tmp_path / source.name
    out.write_text(text.replace(old, new, 1))
    return out


def test_the_shipped_files_read():
    ped = load_pedestrian()
    veh = load_vehicle()
    assert ped.upper_mass_kg == 25.0 and ped.friction == 0.3
    assert [b.name for b in veh.bands][:2] == ["lower stiffener", "bumper"]
    assert veh.speed_m_s == 11.1


def test_the_sharp_ridge_option_replaces_the_lower_stiffener(tmp_path):
    path = _variant(
        tmp_path, default_vehicle_path(), "sharp_lower_ridge = false", "sharp_lower_ridge = true"
    )
    names = [b.name for b in load_vehicle(path).bands]
    assert names[0] == "sharp lower ridge" and "lower stiffener" not in names


VEHICLE_RULES = [
    ("height_mm = [400.0, 550.0]", "height_mm = [250.0, 550.0]", "overlap in height"),
    (
        "unloading_N_mm = [1.0, 8.0, 80.0]",
        "unloading_N_mm = [1.0, 30.0, 80.0]",
        "above the loading",
    ),
    ("height_mm = [200.0, 300.0]", "height_mm = [0.2, 0.3]", "looks like metres"),
    ("height_mm = [200.0, 300.0]", "height_mm = [300.0, 200.0]", "expected low < high"),
    ("loading_N_mm = [4.0, 15.0, 60.0]", "loading_N_mm = [4.0, 3.0, 60.0]", "strictly increasing"),
    ("loading_N_mm = [4.0, 15.0, 60.0]", "loading_N_mm = [4.0, 15.0]", "as many values"),
    ("speed_m_s = 11.1", "speed_m_s = 40.0", "at most 30"),
    ("offset_mm = 20.0", "offset_mm = -20.0", "expected a length >= 0"),
    ('name = "bumper"', 'name = "bumper"\ncolour = "red"', "unknown field(s) colour"),
    ("sharp_lower_ridge = false", "sharp_lower_ridge = 1", "expected true or false"),
    ('replaces = "lower stiffener"', 'replaces = "spoiler"', "ridge[0].replaces"),
]


@pytest.mark.parametrize(("old", "new", "message"), VEHICLE_RULES)
def test_a_broken_vehicle_file_names_its_rule_in_one_line(tmp_path, old, new, message):
    path = _variant(tmp_path, default_vehicle_path(), old, new)
    if "replaces" in old:
        path = _variant(tmp_path, path, "sharp_lower_ridge = false", "sharp_lower_ridge = true")
    with pytest.raises(ModelFileError) as err:
        load_vehicle(path)
    text = str(err.value)
    assert message in text and "\n" not in text and str(path) in text


PEDESTRIAN_RULES = [
    ("cg_below_ankle_mm = 40.0", "cg_below_ankle_mm = 95.0", "under the ground"),
    ("ankle_height_mm = 90.0", "ankle_height_mm = 0.09", "looks like metres"),
    ("delta_c_mm = 15.0", "delta_c_mm = 0.015", "looks like metres"),
    ("sole_half_width_mm = 45.0", "sole_half_width_mm = 4.5", "looks like centimetres"),
    ('fracture_on = "separate"', 'fracture_on = "coupeld"', "did you mean 'coupled'"),
    (
        "moments_Nm = [10.0, 35.0, 100.0, 300.0]",
        "moments_Nm = [10.0, 5.0, 100.0, 300.0]",
        "strictly increasing",
    ),
    (
        "valgus_angles_deg = [2.0, 8.0, 15.0, 25.0]",
        "valgus_angles_deg = [0.0, 8.0, 15.0, 25.0]",
        "values > 0",
    ),
    ("mass_kg = 25.0", "mass_kg = 25000.0", "expected <= 100"),
    ("friction = 0.3", "friction = -0.3", "expected >= 0"),
    ("cfc = 180", "cfc = 200", "J211"),
    ("pin_stiffness_N_m = 2.0e4", "pin_stiffness_N_m = 3.0e7", "softer than an intact"),
    ('base = "free"', 'base = "fixed"', "expected one of free"),
    ("theta_c_deg = 16.0", "theta_c_deg = 0.0", "expected a finite number > 0"),
    ("[ankle]", "[ankle]\nrisk = 1", "expected a table"),
    (
        "# [ankle.risk]",
        '[ankle.risk.eversion]\nmodel = "logistic"\nb0 = -5.0\nsource = "x"',
        "takes b0 and b1_per_deg",
    ),
    (
        "# [ankle.risk]",
        '[ankle.risk.eversion]\nmodel = "probit"\nsource = "x"',
        "expected one of logistic",
    ),
    (
        "# [ankle.risk]",
        '[ankle.risk.eversion]\nmodel = "weibull"\nshape = 2.0\nscale_deg = 30.0',
        "missing field(s) source",
    ),
    ("# [ankle.risk]", '[ankle.risk.sideways]\nmodel = "weibull"', "unknown field(s) sideways"),
]


@pytest.mark.parametrize(("old", "new", "message"), PEDESTRIAN_RULES)
def test_a_broken_pedestrian_file_names_its_rule_in_one_line(tmp_path, old, new, message):
    path = _variant(tmp_path, default_pedestrian_path(), old, new)
    with pytest.raises(ModelFileError) as err:
        load_pedestrian(path)
    text = str(err.value)
    assert message in text and "\n" not in text and str(path) in text


def test_the_ridge_switch_can_be_overridden_by_the_caller():
    assert load_vehicle(sharp_lower_ridge=True).bands[0].name == "sharp lower ridge"
    assert load_vehicle(sharp_lower_ridge=False).bands[0].name == "lower stiffener"


def test_ankle_risk_functions_read_from_the_file_give_their_stated_values(tmp_path):
    """Funk et al. (2000) fit risk against angle; the file states the form and parameters."""
    risk = (
        '[ankle.risk.inversion]\nmodel = "logistic"\nb0 = -6.0\nb1_per_deg = 0.2\n'
        'source = "made up for the test"\n'
        '[ankle.risk.eversion]\nmodel = "weibull"\nshape = 3.0\nscale_deg = 30.0\n'
        'source = "made up for the test"'
    )
    ped = load_pedestrian(_variant(tmp_path, default_pedestrian_path(), "# [ankle.risk]", risk))
    inv, ev = ped.ankle_risk["inversion"], ped.ankle_risk["eversion"]
    assert inv.risk(30.0) == pytest.approx(0.5)  # b0 + b1 x = 0
    assert inv.risk(40.0) == pytest.approx(1 / (1 + math.exp(-2.0)))
    assert ev.risk(30.0) == pytest.approx(1 - math.exp(-1.0))
    assert ev.risk(0.0) == 0.0 and inv.risk(-5.0) == inv.risk(0.0)  # the other side is 0 deg
    for fn in (inv, ev):
        assert fn.risk(fn.angle_at(0.5)) == pytest.approx(0.5)
    assert load_pedestrian().ankle_risk == {}  # none shipped: no ankle injury is judged
