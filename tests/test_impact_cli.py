"""``pedopt impact`` end to end on a short strike, and the export it reads."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from test_impact_engine import limb

from pedopt.cli import COMMANDS, main
from pedopt.export import _mirror, damping_table
from pedopt.impact import strike
from pedopt.impact.model import limb_from_exports


@pytest.fixture
def fast_table4(monkeypatch):
    """Table 4 without the bending simulations that find its damping rate limits."""
    monkeypatch.setattr(strike, "table4_limb", lambda segment: limb(segment))


def test_impact_is_a_command():
    assert "impact" in dict(COMMANDS)


def test_the_command_writes_every_file_with_the_papers_targets_beside(
    tmp_path, fast_table4, capsys
):
    out = tmp_path / "strike"
    assert main(["impact", "--duration", "16", "--out", str(out)]) == 0
    for name in ("histories.csv", "events.csv", "targets.csv", "impact.png", "frames.png"):
        assert (out / name).stat().st_size > 0, name
    targets = pd.read_csv(out / "targets.csv")
    assert targets["paper"].tolist() == [5.9, 14.4, 3.0, 107.0, 54.0, 82.0, 170.0]
    # the report: self-contained (both pictures embedded), the targets beside the paper's
    page = (out / "report.html").read_text()
    assert page.count('src="data:image/png;base64,') == 2 and "<link" not in page
    for _, r in targets.iterrows():
        assert r["quantity"] in page and f"<td>{r['paper']:.1f}</td>" in page
    assert "no contralateral leg" in page and "no torso" in page
    hist = pd.read_csv(out / "histories.csv")
    assert {"knee_valgus_deg", "knee_shear_mm", "leg_az_g_cfc180", "leg_vy_m_s"} <= set(hist)
    assert hist["time_ms"].iloc[-1] == pytest.approx(16.0)
    events = pd.read_csv(out / "events.csv")
    assert list(events.columns) == [
        "design",
        "label",
        "time_ms",
        "place",
        "criterion",
        "value",
        "unit",
    ]
    # what the terminal says is what events.csv holds
    printed = capsys.readouterr().out
    for _, e in events.iterrows():
        assert f"{e['time_ms']:6.2f} ms  {e['place']}" in printed


def test_a_bad_speed_is_one_line(tmp_path, fast_table4, capsys):
    assert main(["impact", "--speed", "45", "--out", str(tmp_path / "x")]) == 2
    assert "--speed 45" in capsys.readouterr().err


def test_the_export_is_read_as_it_is_written():
    t4 = limb("leg")
    exports = []
    for i in range(1):
        restraints = {}
        for k, r in enumerate(("prox", "mid", "distal")):
            angle, moment = _mirror([0.0, *t4.angle[k, :, i]], [0.0, *t4.moment[k, :, i]])
            rate, torque = damping_table(
                float(t4.damping[k, i]), float(t4.rate_limit[k, i]), max_factor=20, n_points=12
            )
            restraints[r] = {
                "loading": {"angle_rad": angle, "moment_Nm": moment},
                "damping": {
                    "coefficient_Nms": float(t4.damping[k, i]),
                    "rate_limit_rad_s": float(t4.rate_limit[k, i]),
                    "exponent": 0.06,
                    "rate_rad_s": rate,
                    "torque_Nm": torque,
                },
            }
        exports.append(
            {
                "segment": "leg",
                "design": {"eval": 7},
                "restraints": restraints,
                "skin": {
                    "penetration_m": [0.0, *t4.skin_pen[:, i]],
                    "stress_Pa": [0.0, *t4.skin_stress[:, i]],
                },
                "injury_thresholds": {
                    "restraints": {
                        r: {"moment_Nm": None if np.isnan(v) else float(v)}
                        for r, v in zip(("prox", "mid", "distal"), t4.injury_Nm[:, i], strict=True)
                    }
                },
                "provenance": {"run_dir": "runs/leg-x"},
            }
        )
    back = limb_from_exports(exports)
    for name in ("angle", "moment", "damping", "rate_limit", "skin_pen", "skin_stress"):
        assert np.array_equal(getattr(back, name), getattr(t4, name)), name
    assert np.array_equal(back.injury_Nm, t4.injury_Nm, equal_nan=True)
    assert back.labels == ("7",)
    assert back.model is None  # an export without a model block: the model file is read


def test_an_exports_model_is_rebuilt_as_it_was_resolved():
    from pedopt.impact.model import segment_from_export
    from pedopt.model.segment import load_segment

    for segment in ("leg", "thigh"):
        model = load_segment(segment)
        back = segment_from_export(json.loads(json.dumps(model.to_dict())))
        assert back.to_dict() == json.loads(json.dumps(model.to_dict())), segment


def test_the_strike_uses_the_exports_model_not_a_model_file(monkeypatch):
    """A limb carrying its export's model is struck without any model file being read."""
    from pedopt.impact.files import load_pedestrian
    from pedopt.impact.model import segment_from_export
    from pedopt.model.segment import load_segment

    models = {s: json.loads(json.dumps(load_segment(s).to_dict())) for s in ("leg", "thigh")}
    models["leg"]["bodies"][0]["mass_kg"] *= 1.5  # a model no shipped file holds
    thigh, leg = (
        replace(limb(s), model=segment_from_export(models[s]), model_file="/nonexistent.toml")
        for s in ("thigh", "leg")
    )

    def refuse(*args, **kwargs):
        raise AssertionError("a model file was read although the export holds the model")

    monkeypatch.setattr(strike, "load_segment", refuse)
    m, _ = strike.prepare(load_pedestrian(), thigh, leg, None)
    assert m.mass[5] == pytest.approx(models["leg"]["bodies"][0]["mass_kg"])
    assert m.mass[1] == pytest.approx(models["thigh"]["bodies"][0]["mass_kg"])


def test_the_bench_times_one_strike_and_a_front_sized_batch(monkeypatch, fast_table4):
    """The bench entry's shape: a single strike and a batch of the stated size (short runs)."""
    from pedopt import bench
    from pedopt.impact import pipeline

    monkeypatch.setattr(pipeline, "DEFAULT_DURATION_S", 1e-3)
    rec = bench.impact_timing(repeats=2, front_repeats=1, n_front=3)
    assert rec["single"]["designs"] == 1 and rec["front"]["designs"] == 3
    assert len(rec["single"]["all_s"]) == 2 and len(rec["front"]["all_s"]) == 1
    for key in ("single", "front"):
        r = rec[key]
        assert r["median_s"] == pytest.approx(r["standing_s"] + r["strike_s"])


def test_ankle_injury_is_judged_only_with_a_risk_function_and_at_its_50_percent_angle(
    tmp_path, fast_table4
):
    from pedopt.impact.files import default_pedestrian_path

    plain = tmp_path / "plain"
    assert main(["impact", "--duration", "16", "--no-plots", "--out", str(plain)]) == 0
    ankle = pd.read_csv(plain / "ankle.csv")
    assert "inversion_risk" not in ankle and "eversion_risk" not in ankle
    assert "ankle" not in set(pd.read_csv(plain / "events.csv")["place"])
    # a risk function whose 50 % angle lies inside this strike's ankle motion
    peak = max(ankle["peak_inversion_deg"][0], ankle["peak_eversion_deg"][0])
    direction = "inversion" if ankle["peak_inversion_deg"][0] >= peak else "eversion"
    at50 = 0.5 * peak
    ped = tmp_path / "pedestrian.toml"
    ped.write_text(
        default_pedestrian_path()
        .read_text()
        .replace(
            "# [ankle.risk]",
            f'[ankle.risk.{direction}]\nmodel = "logistic"\nb0 = {-at50}\nb1_per_deg = 1.0\n'
            'source = "made up for the test"',
        )
    )
    out = tmp_path / "risk"
    argv = ["impact", "--duration", "16", "--no-plots", "--pedestrian", str(ped)]
    assert main([*argv, "--out", str(out)]) == 0
    risk = pd.read_csv(out / "ankle.csv")[f"{direction}_risk"][0]
    assert risk == pytest.approx(1 / (1 + np.exp(-(peak - at50))))
    events = pd.read_csv(out / "events.csv")
    row = events[events["place"] == "ankle"]
    assert len(row) == 1 and direction in row["criterion"].iloc[0]
    hist = pd.read_csv(plain / "histories.csv")
    angle_col = next(c for c in hist.columns if "ankle" in c and "deg" in c)
    angle = hist[angle_col].to_numpy() * (1 if direction == "inversion" else -1)
    first = hist["time_ms"].to_numpy()[np.flatnonzero(angle >= at50)[0]]
    assert row["value"].iloc[0] >= at50 and row["time_ms"].iloc[0] == pytest.approx(first, abs=0.05)
