"""Risk curves and injury criteria: the 50%-risk stop, the restraint moment, not-reached rows."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import make_quick_run

from pedopt import cli, injury, rundir
from pedopt.corridors import load_corridors

REPO = Path(__file__).resolve().parent.parent
SHIPPED_CURVES = REPO / "corridors" / "risk_curves.toml"


@pytest.fixture(scope="module")
def leg_run(tmp_path_factory) -> Path:
    return make_quick_run(tmp_path_factory.mktemp("injury"), "leg")


@pytest.fixture(scope="module")
def thigh_run(tmp_path_factory) -> Path:
    return make_quick_run(tmp_path_factory.mktemp("injury"), "thigh")


# --------------------------------------------------------------------------- risk curves


@pytest.fixture(scope="module")
def corridors():
    return load_corridors()


def test_shipped_curves_put_fifty_percent_at_the_sidecar_risk50(corridors):
    curves, source = injury.load_risk_curves(corridors, SHIPPED_CURVES)
    assert source == str(SHIPPED_CURVES)
    assert set(curves) == set(corridors)
    for name, c in corridors.items():
        curve = curves[name]
        assert curve.model == "weibull" and curve.shape == 6.0
        assert curve.provenance == "assumption"
        assert curve.moment_at_risk(0.5) == pytest.approx(c.risk50_moment_Nm, rel=1e-12)
        assert curve.risk(c.risk50_moment_Nm) == pytest.approx(0.5, rel=1e-12)
        assert curve.scale_Nm == pytest.approx(c.risk50_moment_Nm / math.log(2) ** (1 / 6))


@pytest.mark.parametrize(
    "curve",
    [
        injury.RiskCurve.weibull_from_median("leg_mid_span", 291.0, 6.0),
        injury.RiskCurve("leg_mid_span", "weibull", "published", "test", shape=2.5, scale_Nm=80),
        injury.RiskCurve(
            "leg_mid_span", "logistic", "published", "test", median_Nm=300.0, width_Nm=40.0
        ),
    ],
    ids=["weibull-median", "weibull-scale", "logistic"],
)
def test_risk_is_monotone_and_inverted_by_moment_at_risk(curve):
    m = np.linspace(0.0, 1500.0, 3001)
    p = curve.risk(m)
    assert np.all(np.diff(p) >= 0) and np.all((p >= 0) & (p <= 1))
    inside = (p > 1e-9) & (p < 1 - 1e-9)
    assert np.all(np.diff(p[inside]) > 0)
    np.testing.assert_allclose(curve.moment_at_risk(p[inside]), m[inside], rtol=1e-8)
    probs = np.array([0.01, 0.25, 0.5, 0.75, 0.99])
    np.testing.assert_allclose(curve.risk(curve.moment_at_risk(probs)), probs, rtol=1e-12)
    assert curve.moment_at_risk(0.5) == pytest.approx(curve.median_Nm, rel=1e-12)
    if curve.model == "weibull":
        assert curve.risk(0.0) == 0.0


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda c: c.moment_at_risk(0.0), r"risk p = 0\.0; expected a probability strictly"),
        (lambda c: c.moment_at_risk(1.0), r"risk p = 1\.0"),
        (lambda c: c.moment_at_risk([0.5, np.nan]), r"risk p = nan"),
        (lambda c: c.risk(-3.0), r"M = -3\.0; expected a finite moment magnitude >= 0"),
        (
            lambda c: injury.RiskCurve.weibull_from_median("leg_mid_span", 291.0, 0.0),
            r"shape = 0\.0; expected > 0",
        ),
        (
            lambda c: injury.RiskCurve("x", "gamma", "assumption", ""),
            r"model = 'gamma'; expected one of",
        ),
        (
            lambda c: injury.RiskCurve("x", "logistic", "assumption", "", median_Nm=1, width_Nm=0),
            r"width_Nm = 0; expected a width > 0",
        ),
    ],
)
def test_risk_curve_validation_names_the_bad_value(call, match):
    curve = injury.RiskCurve.weibull_from_median("leg_mid_span", 291.0)
    with pytest.raises(ValueError, match=match):
        call(curve)


@pytest.mark.parametrize(
    "table, match",
    [
        ('model = "weibull"\nshape = 6.0\nprovenance = "assumption"\nsource = "x"', "exactly one"),
        (
            'model = "weibull"\nshape = 6.0\nmedian_Nm = 1.0\nscale_Nm = 2.0\n'
            'provenance = "assumption"\nsource = "x"',
            "exactly one of scale_Nm or median_Nm",
        ),
        (
            'model = "weibull"\nshape = 6.0\nmedian_Nm = "corridor"\nprovenance = "assumption"\n'
            'source = "x"\ncolour = "red"',
            r"unknown key\(s\) colour",
        ),
        (
            'model = "weibull"\nshape = "six"\nmedian_Nm = "corridor"\nprovenance = "assumption"\n'
            'source = "x"',
            r"shape = 'six'; expected a number",
        ),
        (
            'model = "logistic"\nmedian_Nm = 100.0\nprovenance = "assumption"\nsource = "x"',
            r"missing key\(s\) width_Nm",
        ),
    ],
)
def test_risk_curve_file_errors_name_file_table_and_key(tmp_path, corridors, table, match):
    path = tmp_path / "risk_curves.toml"
    leg = {n: c for n, c in corridors.items() if c.segment == "leg"}
    body = "".join(f"[{n}]\n{table}\n\n" for n in leg)
    path.write_text(body)
    with pytest.raises(ValueError, match=match) as info:
        injury.load_risk_curves(leg, path)
    assert str(path) in str(info.value) and "leg_" in str(info.value)


def test_missing_table_and_builtin_default(tmp_path, corridors):
    path = tmp_path / "risk_curves.toml"
    path.write_text('[leg_mid_span]\nmodel = "weibull"\n')
    with pytest.raises(ValueError, match=r"no risk curve for leg_distal_third"):
        injury.load_risk_curves({"leg_distal_third": corridors["leg_distal_third"]}, path)
    # A corridor folder without the file falls back to the stated built-in assumption.
    folder = tmp_path / "corridors"
    folder.mkdir()
    for name in ("leg_mid_span",):
        for suffix in (".csv", ".toml"):
            shutil.copy(REPO / "corridors" / f"{name}{suffix}", folder)
    only = load_corridors(folder, segment=None)
    curves, source = injury.load_risk_curves(only)
    assert source == "built-in default"
    assert curves["leg_mid_span"].moment_at_risk(0.5) == pytest.approx(291.0)
    assert "assumption" in curves["leg_mid_span"].source


# --------------------------------------------------------------------------- injury runs


def test_restraint_moment_is_taken_at_the_stop_instant(leg_run):
    run = rundir.open_run(leg_run)
    # the step dt = "auto" takes (every configuration is tested at the same speed)
    dt = run.study.options_from_settings(next(iter(run.study.corridors)), run.settings).dt
    result = injury.compute_injury(run, "selected", output_interval=dt)
    injury.write_injury(run, result)
    table = pd.read_csv(leg_run / "injury.csv")
    assert sorted(table["configuration"]) == sorted(run.study.corridors)
    selected = json.loads((leg_run / "selected.json").read_text())
    assert {"variables", "characteristics", "per_configuration"} <= set(selected)
    block = selected["injury"]
    assert block["eval"] == selected["eval"]
    expected = {"leg_proximal_third": "prox", "leg_mid_span": "mid", "leg_distal_third": "distal"}
    for name, restraint in expected.items():
        row = table[table["configuration"] == name].iloc[0]
        assert row["restraint"] == restraint and row["status"] == "reached"
        assert bool(row["selected"]) and row["eval"] == selected["eval"]
        res = result.results[name]
        k = run.study.space.restraints.index(restraint)
        assert res.status[0] == 2  # STOPPED
        m50 = run.study.corridors[name].risk50_moment_Nm
        assert row["risk50_segment_moment_Nm"] == pytest.approx(m50)
        assert res.stop["moment"][0] == pytest.approx(m50)
        stop_total = res.stop["restraint_total"][0, k]
        # The value written is the magnitude of the torque recorded at the stop instant.
        assert row["injury_moment_Nm"] == pytest.approx(abs(stop_total), rel=1e-12)
        assert block["per_configuration"][name]["injury_moment_Nm"] == pytest.approx(
            row["injury_moment_Nm"], rel=1e-12
        )
        assert row["elastic_moment_Nm"] == pytest.approx(
            abs(res.stop["restraint_elastic"][0, k]), rel=1e-12
        )
        # With output_interval == dt the samples bracketing the stop are consecutive steps.
        t_stop = res.stop["time"][0]
        j = int(np.searchsorted(res.time, t_stop))
        assert res.time[j - 1] <= t_stop <= res.time[j]
        assert res.moment[0, j - 1] < m50 <= res.moment[0, j]
        total = res.elastic[0, :, k] + res.damping[0, :, k]
        lo, hi = sorted((total[j - 1], total[j]))
        assert lo - 1e-9 <= stop_total <= hi + 1e-9
        assert row["time_ms"] == pytest.approx(t_stop * 1e3)
        assert row["deflection_mm"] == pytest.approx(res.stop["deflection"][0] * 1e3)
        assert row["paper_injury_moment_Nm"] == injury.PAPER_INJURY_MOMENTS_NM[name]


def test_absurd_target_is_reported_not_reached(thigh_run, tmp_path):
    curves = tmp_path / "absurd.toml"
    curves.write_text(
        "".join(
            f'[{n}]\nmodel = "weibull"\nshape = 6.0\nmedian_Nm = 1.0e6\n'
            f'provenance = "assumption"\nsource = "test: unreachable"\n\n'
            for n in ("thigh_mid_span", "thigh_distal_third")
        )
    )
    frame = injury.injury_moments(thigh_run, risk_curves=curves, travel_factor=1.0)
    assert set(frame["status"]) == {"not_reached"}
    assert frame["injury_moment_Nm"].isna().all() and frame["time_ms"].isna().all()
    written = pd.read_csv(thigh_run / "injury.csv")
    assert set(written["status"]) == {"not_reached"} and written["injury_moment_Nm"].isna().all()
    block = json.loads((thigh_run / "selected.json").read_text())["injury"]
    for entry in block["per_configuration"].values():
        assert entry["status"] == "not_reached" and entry["injury_moment_Nm"] is None


def test_design_all_runs_every_pareto_design_in_one_batch(thigh_run, monkeypatch, capsys):
    pareto = pd.read_csv(thigh_run / "pareto.csv")
    run = rundir.open_run(thigh_run)
    result = injury.compute_injury(run, "all")
    for res in result.results.values():
        assert res.n_designs == len(pareto)
    assert len(result.frame) == 2 * len(pareto)
    assert sorted(set(result.frame["eval"])) == sorted(pareto["eval"])
    chosen = result.frame[result.frame["selected"]]
    assert set(chosen["eval"]) == {run.selected_eval} and len(chosen) == 2
    assert cli.main(["injury", str(thigh_run), "--design", "all"]) == 0
    out = capsys.readouterr().out
    assert "492" in out and "280" in out and "thigh_mid_span" in out
    assert len(pd.read_csv(thigh_run / "injury.csv")) == 2 * len(pareto)


def test_cli_selected_prints_paper_values(leg_run, monkeypatch, capsys):
    assert cli.main(["injury", str(leg_run)]) == 0
    captured = capsys.readouterr()
    for value in ("131", "344", "177"):
        assert value in captured.out
    assert "reconstructed" in captured.err


def test_errors_are_one_clear_message(leg_run, tmp_path, monkeypatch, capsys):
    with pytest.raises(ValueError, match=r"design 99999 is not an evaluation of .*eval id in"):
        injury.injury_moments(leg_run, 99999)
    with pytest.raises(ValueError, match=r"design = 'best'; expected 'selected', 'all' or"):
        rundir.parse_design("best")
    run = rundir.open_run(leg_run)
    with pytest.raises(ValueError, match=r"travel_factor = -1"):
        injury.compute_injury(run, travel_factor=-1)
    with pytest.raises(FileNotFoundError, match=r"not a pedopt run directory"):
        rundir.open_run(tmp_path)
    copy = tmp_path / "copy"
    shutil.copytree(leg_run, copy, ignore=shutil.ignore_patterns("checkpoint"))
    (copy / "selected.json").unlink()
    with pytest.raises(ValueError, match=r"has no selected design \(selected.json missing\)"):
        injury.injury_moments(copy)
    assert cli.main(["injury", str(copy)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pedopt: error: ") and "selected.json missing" in err
