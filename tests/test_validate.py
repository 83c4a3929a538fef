"""``pedopt validate``: peak moment and bending stiffness at test speed and quasi-statically."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from conftest import make_quick_run

from pedopt import cli, rundir
from pedopt.validate import STIFFNESS_WINDOW, peak_and_stiffness, validate


@pytest.fixture(scope="module")
def quick_leg_run(tmp_path_factory):
    return make_quick_run(tmp_path_factory.mktemp("validate"), "leg")


def test_peak_and_stiffness_of_a_hand_made_curve():
    d = np.linspace(0.0, 0.04, 401)  # m
    # flesh phase to 24 mm, then a bone phase of 12 Nm/mm, peak 300 Nm at 38 mm
    m = np.where(d < 0.024, 2500.0 * d, 60.0 + 12.0 * (d - 0.024) * 1e3)
    m = np.minimum(m, 300.0)
    peak, k = peak_and_stiffness(d, m, 0.024, 0.040)
    assert peak == pytest.approx(min(60 + 12 * 16, 300.0))
    assert k == pytest.approx(12.0, rel=1e-9)  # the window ends at 32 mm, before the cap
    assert 0.024 + STIFFNESS_WINDOW * 0.016 == pytest.approx(0.032)
    # a curve that ends before the window is not given a stiffness
    assert np.isnan(peak_and_stiffness(d[:230], m[:230], 0.024, 0.040)[1])


def test_validate_a_run_and_damping_raises_the_dynamic_ratio(quick_leg_run, capsys):
    assert cli.main(["validate", str(quick_leg_run)]) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert "leg_mid_span: peak" in out and "Schreiber 1.69" in out
    # progress on stderr before each configuration's simulations
    lines = [line for line in captured.err.splitlines() if "validating" in line]
    assert [line.split(" (")[0] for line in lines] == [
        f"pedopt: validating leg_{c}" for c in ("proximal_third", "mid_span", "distal_third")
    ]
    assert "(2 of 3): 1 design(s) at 1.5 and 0.01 m/s, elapsed" in lines[1]
    frame = pd.read_csv(quick_leg_run / "validation.csv")
    assert set(frame["configuration"]) == {"leg_proximal_third", "leg_mid_span", "leg_distal_third"}
    assert frame["selected"].all() and (frame["status"] == "ok").all()
    assert np.all(frame["peak_quasi_static_Nm"] > 0) and np.all(frame["peak_ratio"] > 0.5)
    assert (quick_leg_run / "validation.png").read_bytes()[:4] == b"\x89PNG"
    # the same design with its restraint damping scaled up is more rate sensitive
    run = rundir.open_run(quick_leg_run)
    sel = run.require_selected()
    names = run.study.space.names
    x = np.array([sel["variables"][n] for n in names])
    damping = np.array([n.endswith("_damping") and not n.startswith("skin") for n in names])

    def with_damping(values):
        variables = dict(zip(names, np.where(damping, values, x), strict=True))
        return dataclasses.replace(run, selected={**sel, "variables": variables})

    low, high = with_damping(0.0), with_damping(run.study.space.upper)
    r_low = validate(low).frame.set_index("configuration")["peak_ratio"]
    r_high = validate(high).frame.set_index("configuration")["peak_ratio"]
    assert np.all(r_high > r_low), (r_low, r_high)
    # the report shows the validation
    assert cli.main(["report", str(quick_leg_run)]) == 0
    assert "Dynamic and quasi-static response" in (quick_leg_run / "report.html").read_text()


def test_0_01_m_s_is_the_quasi_static_limit():
    """Four times slower changes the Table 4 leg's curve by under 1 % of its peak."""
    from pedopt.sim.simulate import simulate
    from pedopt.study import load_study

    study = load_study("leg")
    name = "leg_mid_span"
    chars = study.space.decode(study.space.table4())
    grid = np.linspace(0.0, study.corridors[name].max_deflection_m, 400)
    curves = []
    for speed in (0.01, 0.0025):
        opts = study.sim_options(name, ram_speed=speed, output_interval=1e-4 * 1.5 / speed)
        res = simulate(study.rigs[name], chars, opts)
        ok = np.isfinite(res.deflection[0])
        curves.append(np.interp(grid, res.deflection[0, ok], res.moment[0, ok]))
    peak = np.abs(curves[1]).max()
    assert peak > 100.0
    rms = np.sqrt(np.mean((curves[0] - curves[1]) ** 2))
    assert rms < 0.01 * peak, rms / peak


def test_ratios_are_dynamic_over_quasi_static_for_a_known_rate_sensitivity(monkeypatch, tmp_path):
    """A specimen whose dynamic curve is 1.5 x its quasi-static one plus 20 Nm: the peak
    ratio is (1.5 P + 20) / P and the bone-phase stiffness ratio 1.5, both above 1.

    The simulations are replaced by those hand-made curves (told apart by the ram speed
    validate asks for), so the ratios and their direction are known without the code.
    """
    from simcases import hand_made_result

    from pedopt.optimise.settings import load_settings
    from pedopt.rundir import RunData
    from pedopt.study import load_study

    study = load_study("leg")
    settings = load_settings("quick")
    settings = dataclasses.replace(
        settings, objectives=dataclasses.replace(settings.objectives, moment_filter_cfc=0.0)
    )
    x = study.space.table4()[0]
    selected = {"eval": 7, "variables": dict(zip(study.space.names, x.tolist(), strict=True))}
    run = RunData(dir=tmp_path, config={}, settings=settings, study=study, selected=selected)
    bottom = {n: c.bottoming_out_m for n, c in study.corridors.items()}
    end = {n: c.max_deflection_m for n, c in study.corridors.items()}

    def quasi_static(name, d):
        # flesh to the bottoming-out deflection, then a bone phase of 10 Nm/mm
        b = bottom[name]
        return np.where(d < b, 2500.0 * d, 2500.0 * b + 10.0e3 * (d - b))

    def fake_simulate(rig, chars, options):
        name = rig.configuration
        # samples on the corridor's end, and beyond it (not counted)
        d = np.r_[np.linspace(0.0, end[name], 400), end[name] + np.linspace(1e-4, 5e-3, 20)]
        m = quasi_static(name, d)[None, :]
        if options.ram_speed is None:  # the rig's own 1.5 m/s
            m = 1.5 * m + 20.0
        zeros = np.zeros((1, d.size, 3))
        return hand_made_result(d, m, zeros, zeros)

    monkeypatch.setattr("pedopt.validate.simulate", fake_simulate)
    frame = validate(run).frame.set_index("configuration")
    assert set(frame.index) == set(study.corridors)
    for name, row in frame.iterrows():
        peak = float(quasi_static(name, np.array(end[name])))
        assert row["peak_quasi_static_Nm"] == pytest.approx(peak, rel=1e-9)
        assert row["peak_dynamic_Nm"] == pytest.approx(1.5 * peak + 20.0, rel=1e-9)
        assert row["peak_ratio"] == pytest.approx((1.5 * peak + 20.0) / peak, rel=1e-9)
        assert row["stiffness_quasi_static_Nm_per_mm"] == pytest.approx(10.0, rel=1e-9)
        assert row["stiffness_ratio"] == pytest.approx(1.5, rel=1e-9)
        assert row["peak_ratio"] > 1.0 and row["stiffness_ratio"] > 1.0
