"""Exports: JSON schema, odd tables, the full-scale damping law, and the MADYMO XML round trip."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import jsonschema
import numpy as np
import pandas as pd
import pytest
from conftest import make_quick_run

from pedopt import cli, export, injury, rundir
from pedopt.sim.simulate import simulate


@pytest.fixture(scope="module")
def leg_run(tmp_path_factory) -> Path:
    return make_quick_run(tmp_path_factory.mktemp("export"), "leg")


@pytest.fixture(scope="module")
def leg_json(leg_run) -> dict:
    path = export.export_design(leg_run, fmt="json")
    return json.loads(path.read_text())


def test_json_export_validates_against_the_shipped_schema(leg_run, leg_json):
    schema = export.schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(leg_json, schema, cls=jsonschema.Draft202012Validator)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    selected = json.loads((leg_run / "selected.json").read_text())
    assert leg_json["design"]["eval"] == selected["eval"] and leg_json["design"]["selected"]
    prov = leg_json["provenance"]
    assert prov["corridor_provenance"] == selected["corridor_provenance"]
    manifest = json.loads((leg_run / "manifest.json").read_text())
    assert prov["git_revision"] == manifest["git_revision"]
    assert any("reconstructed" in w for w in leg_json["warnings"])
    # the resolved model the run calibrated, so a full-scale model needs no model file
    run = rundir.open_run(leg_run)
    assert leg_json["model"] == json.loads(json.dumps(run.study.model.to_dict()))
    # A broken export is refused by the schema (the schema is not vacuous).
    broken = json.loads(json.dumps(leg_json))
    broken["restraints"]["mid"]["damping"]["rate_rad_s"] = "fast"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, schema, cls=jsonschema.Draft202012Validator)
    broken = json.loads(json.dumps(leg_json))
    broken["model"]["bodies"][0]["cg_m"] = [0.0, 0.0]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, schema, cls=jsonschema.Draft202012Validator)


def test_loading_tables_are_the_selected_characteristics_mirrored(leg_run, leg_json):
    chars = json.loads((leg_run / "selected.json").read_text())["characteristics"]
    for r in ("prox", "mid", "distal"):
        load = leg_json["restraints"][r]["loading"]
        angle, moment = np.array(load["angle_rad"]), np.array(load["moment_Nm"])
        n = len(chars[f"{r}_restraint"]["angle_rad"])
        assert len(angle) == 2 * n - 1 and angle[n - 1] == 0.0 and moment[n - 1] == 0.0
        np.testing.assert_array_equal(angle[n - 1 :], chars[f"{r}_restraint"]["angle_rad"])
        np.testing.assert_array_equal(moment[n - 1 :], chars[f"{r}_restraint"]["moment_Nm"])
        np.testing.assert_array_equal(angle, -angle[::-1])
        np.testing.assert_array_equal(moment, -moment[::-1])
        assert np.all(np.diff(angle) > 0) and np.all(np.diff(moment) > 0)
    assert leg_json["skin"]["penetration_m"] == chars["skin"]["penetration_m"]
    assert leg_json["skin"]["stress_Pa"] == chars["skin"]["stress_Pa"]


def test_damping_law_is_linear_to_the_bending_peak_rate_then_power_006(leg_run, leg_json):
    run = rundir.open_run(leg_run)
    rows, X = run.designs("selected")
    chars = run.study.space.decode(X)
    for k, r in enumerate(run.study.space.restraints):
        d = leg_json["restraints"][r]["damping"]
        c, limit = d["coefficient_Nms"], d["rate_limit_rad_s"]
        assert c == pytest.approx(float(chars.damping[0, k]))
        assert d["exponent"] == 0.06
        # The knee is the peak |d angle / dt| of the bending simulations (finite differences
        # of the sampled angle agree within a few per cent of the exact rate used).
        estimate = 0.0
        for name in run.study.configurations:
            res = simulate(run.study.rigs[name], chars, run.sim_options(name))
            ok = np.isfinite(res.deflection[0])
            rate = np.gradient(res.angle[0, ok, k], res.time[ok])
            estimate = max(estimate, float(np.abs(rate).max()))
        assert limit == pytest.approx(estimate, rel=0.05)
        assert limit == max(d["peak_rate_per_configuration_rad_s"].values())
        rate, torque = np.array(d["rate_rad_s"]), np.array(d["torque_Nm"])
        np.testing.assert_array_equal(rate, -rate[::-1])
        np.testing.assert_allclose(torque, -torque[::-1], rtol=0, atol=1e-12)
        low = np.abs(rate) <= limit
        np.testing.assert_allclose(torque[low], c * rate[low], rtol=1e-12)
        high = ~low
        expected = np.sign(rate[high]) * c * limit * (np.abs(rate[high]) / limit) ** 0.06
        np.testing.assert_allclose(torque[high], expected, rtol=1e-12)
        assert np.all(np.diff(rate) > 0) and np.all(np.diff(torque) >= 0)
        assert rate.max() == pytest.approx(export.DEFAULT_MAX_RATE_FACTOR * limit)


def test_thresholds_come_from_the_injury_results(leg_run, leg_json, tmp_path):
    # The module fixture exported before any injury run: computed, and nothing written.
    assert leg_json["injury_thresholds"]["source"] == "computed"
    assert not (leg_run / "injury.csv").exists()
    frame = injury.injury_moments(leg_run)
    data = export.build_export(rundir.open_run(leg_run))
    assert data["injury_thresholds"]["source"] == "selected.json"
    for _, row in frame.iterrows():
        t = data["injury_thresholds"]["restraints"][row["restraint"]]
        assert t["configuration"] == row["configuration"]
        assert t["moment_Nm"] == pytest.approx(row["injury_moment_Nm"], rel=1e-12)
        computed = leg_json["injury_thresholds"]["restraints"][row["restraint"]]["moment_Nm"]
        assert computed == pytest.approx(row["injury_moment_Nm"], rel=1e-12)
    # A non-selected design reads its cached rows from injury.csv.
    chosen = rundir.open_run(leg_run).selected_eval
    evals = pd.read_csv(leg_run / "evaluations.csv")["eval"]
    other = int(evals[evals != chosen].iloc[0])
    injury.injury_moments(leg_run, other)
    data = export.build_export(rundir.open_run(leg_run), other)
    assert data["injury_thresholds"]["source"] == "injury.csv"
    assert data["design"]["eval"] == other and data["design"]["selected"] is False
    written = pd.read_csv(leg_run / "injury.csv")
    assert set(written["eval"]) == {chosen, other}  # earlier rows kept


def _parse_with_comments(text: str) -> tuple[ET.Element, str]:
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.fromstring(text, parser=parser)
    header = text.split("<!--", 1)[1].split("-->", 1)[0]
    return root, header


def test_madymo_xml_round_trips_the_json_tables(leg_run, leg_json, tmp_path, monkeypatch):
    out = tmp_path / "leg.xml"
    assert cli.main(["export", str(leg_run), "--format", "madymo", "--out", str(out)]) == 0
    text = out.read_text()
    root, header = _parse_with_comments(text)
    functions = root.findall("FUNCTION.XY")
    names = [f.get("NAME") for f in functions]
    expected = []
    for r in ("prox", "mid", "distal"):
        expected += [f"leg_{r}_restraint_load", f"leg_{r}_restraint_damping"]
    assert names == [*expected, "leg_skin_contact"]
    assert [int(f.get("ID")) for f in functions] == list(range(1, len(functions) + 1))
    by_name = {}
    for r, entry in leg_json["restraints"].items():
        by_name[f"leg_{r}_restraint_load"] = (
            entry["loading"]["angle_rad"],
            entry["loading"]["moment_Nm"],
        )
        by_name[f"leg_{r}_restraint_damping"] = (
            entry["damping"]["rate_rad_s"],
            entry["damping"]["torque_Nm"],
        )
    by_name["leg_skin_contact"] = (leg_json["skin"]["penetration_m"], leg_json["skin"]["stress_Pa"])
    for f in functions:
        table = f.find("TABLE")
        assert table.get("TYPE") == "XY_PAIR"
        pairs = [tuple(map(float, line.split())) for line in table.text.strip().splitlines()]
        xs, ys = by_name[f.get("NAME")]
        assert [p[0] for p in pairs] == xs  # exact: the text is each double's repr
        assert [p[1] for p in pairs] == ys
    for needle in ("Units: SI", "rad", "Nm", "Pa", str(leg_run.resolve()), "Injury thresholds"):
        assert needle in header
    assert "leg mid restraint:" in header and "WARNING" in header


def test_xml_comments_stay_well_formed_with_dashes(leg_json):
    data = json.loads(json.dumps(leg_json))
    data["provenance"]["run_dir"] = "/tmp/odd--name-"
    data["warnings"] = ["trailing dash -"]
    root, header = _parse_with_comments(export.to_madymo_xml(data, id_start=500))
    assert root.find("FUNCTION.XY").get("ID") == "500"
    assert "--" not in header


def test_export_errors_are_one_clear_message(leg_run, tmp_path, monkeypatch, capsys):
    with pytest.raises(ValueError, match=r"is a 'leg' run; expected a 'thigh' run"):
        export.export_design(leg_run, segment="thigh")
    with pytest.raises(ValueError, match=r"design 123456 is not an evaluation of"):
        export.export_design(leg_run, design=123456)
    with pytest.raises(ValueError, match=r"an export holds one design"):
        export.export_design(leg_run, design="all")
    with pytest.raises(ValueError, match=r"format = 'csv'; expected one of json, madymo"):
        export.export_design(leg_run, fmt="csv")
    copy = tmp_path / "copy"
    shutil.copytree(leg_run, copy, ignore=shutil.ignore_patterns("checkpoint"))
    (copy / "selected.json").unlink()
    with pytest.raises(ValueError, match=r"no selected design"):
        export.export_design(copy)
    argv = ["export", str(leg_run), "--segment", "thigh", "--format", "json"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("pedopt: error: ") and "'leg' run" in err and err.count("\n") == 1
