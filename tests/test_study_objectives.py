"""What a study owns, from the text of its file: its own f2 target or f2 off, restraint
stiffness bounds in Nm/rad, the skin's bottoming-out point and the failure-moment scatter
of ``pedopt uncertainty`` (issue 22, section 4 and the failure points).

The runs are tiny calibrations of the synthetic femur example (examples/femur_pivot_pad,
its shipped synthetic corridor) through ``pedopt optimise``; the leg's shipped studies
must keep their numbers.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import tomli_w

from pedopt import cli
from pedopt.config import load_toml, repo_root
from pedopt.doe import maximin_lhs, scale_to_bounds
from pedopt.errors import UserError
from pedopt.objectives import SCHREIBER_RATIO
from pedopt.optimise.settings import load_settings
from pedopt.run_settings import settings_from_dict
from pedopt.study import load_study

REPO = repo_root()
EXAMPLE = REPO / "examples" / "femur_pivot_pad"
LEG_CONFIGS = ("leg_proximal_third", "leg_mid_span", "leg_distal_third")
LEG_TARGET_SOURCE = "assumption: a test figure for this study"


def _tiny(path: Path) -> Path:
    """The example's quick profile cut to a few generations (seconds, not a minute)."""
    table = load_settings("quick", EXAMPLE / "optimise.toml").to_dict()
    table.pop("profile")
    table["doe"] |= {"n_initial": 12, "batch_size": 4, "budget": 16}
    table["nsga2"] |= {"pop_size": 8, "n_offsprings": 8}
    table["termination"] |= {"max_generations": 3, "max_evaluations": 60}
    path.write_text(tomli_w.dumps({"tiny": table}))
    return path


def _femur(tmp: Path, extra: str = "") -> Path:
    """The femur example in ``tmp`` with ``extra`` TOML appended to its study file."""
    tmp.mkdir(parents=True, exist_ok=True)
    for name in ("model.toml", "rig.toml", "study.toml"):
        shutil.copy(EXAMPLE / name, tmp / name)
    shutil.copytree(EXAMPLE / "corridors", tmp / "corridors", dirs_exist_ok=True)
    _tiny(tmp / "tiny.toml")
    study = tmp / "study.toml"
    text = study.read_text().replace('optimiser = "optimise.toml"', 'optimiser = "tiny.toml"')
    study.write_text(text.replace('profile = "quick"', 'profile = "tiny"') + "\n" + extra)
    return study


def _pedopt(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pedopt", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=False,
    )


# --------------------------------------------------------------------- the f2 target


STUDY_TARGET = (
    "[objectives]\n"
    "target_ratio = 1.5\n"
    'target_source = "assumption: femoral shafts, a test figure"\n'
    "[bounds]\n"
    "restraint_stiffness_Nm_per_rad = [2000.0, 12000.0]\n"
    "pad_stress_scale = [0.5, 2.0]\n"
)


def _optimise(tmp: Path, study: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    r = _pedopt(
        "optimise",
        "--study",
        str(study),
        "--corridors",
        str(tmp / "corridors"),
        "--out",
        str(tmp / "run"),
        "--progress",
        "never",
        *extra,
    )
    assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def target_run(tmp_path_factory) -> dict[str, Any]:
    """A tiny femur run whose study states its own target and restraint stiffness bounds."""
    tmp = tmp_path_factory.mktemp("target")
    study = _femur(tmp, STUDY_TARGET)
    r = _optimise(tmp, study, "--no-report")
    return {"study": study, "run": tmp / "run", "tmp": tmp, "out": r.stdout, "err": r.stderr}


def test_a_study_states_its_own_target_and_the_run_records_it(target_run):
    assert "f2 target 1.5 (assumption: femoral shafts, a test figure)" in target_run["err"]
    config = load_toml(target_run["run"] / "config.toml")
    assert config["settings"]["objectives"]["target_ratio"] == 1.5
    # the example's profile says 1.69: the study's own figure replaced it
    assert load_settings("quick", EXAMPLE / "optimise.toml").objectives.target_ratio == 1.69
    import json

    manifest = json.loads((target_run["run"] / "manifest.json").read_text())
    assert manifest["f2"].startswith("target 1.5 (assumption: femoral shafts")
    # no skin, so no bottoming-out point to choose; the pad variable is noted
    assert manifest["study_notes"] == [
        "the pad is a variable: pad_stress_scale in [0.5, 2] times the rig's pad stress table"
    ]
    selected = load_toml(target_run["run"] / "config.toml")["settings"]["objectives"]
    assert "f2" not in selected  # the default mode is not written (older runs lack it)


def test_femur_outputs_name_the_study_target_and_no_leg_source(target_run, capsys):
    run = str(target_run["run"])
    assert cli.main(["validate", run]) == 0
    out = capsys.readouterr().out
    assert "study target 1.5" in out
    assert "assumption: femoral shafts, a test figure" in out
    assert cli.main(["injury", run]) == 0
    injury = capsys.readouterr()
    assert "femur_pivot_pad" in injury.out
    assert "Kerrigan" not in injury.out + injury.err
    assert "Ivarsson" not in injury.out + injury.err
    assert cli.main(["report", run]) == 0
    capsys.readouterr()
    report = (target_run["run"] / "report.html").read_text()
    validation = pd.read_csv(target_run["run"] / "validation.csv")
    assert (validation["target_ratio"] == 1.5).all()
    for text in (out, report):
        assert "Schreiber" not in text and "Kerrigan" not in text
    assert "assumption: femoral shafts, a test figure" in report
    assert "paper (Nm)" not in report  # the paper has no femur injury moments
    selected = (target_run["run"] / "selected.json").read_text()
    assert "Kerrigan" not in selected and "paper_source" not in selected


def test_stiffness_bounds_are_the_variables_of_the_run(target_run):
    front = pd.read_csv(target_run["run"] / "pareto.csv")
    study = load_study(target_run["study"], corridor_dir=target_run["tmp"] / "corridors")
    space = study.space
    assert "j1_stiffness_1" in space.names and "j1_moment_1" not in space.names
    assert "j1_stiffness_1" in front.columns
    k = front["j1_stiffness_1"].to_numpy()
    assert ((k >= 2000.0) & (k <= 12000.0)).all()
    columns = pd.read_csv(target_run["run"] / "columns.csv").set_index("column")
    assert columns.loc["j1_stiffness_1", "unit"] == "Nm/rad"
    scale = front["pad_stress_scale"].to_numpy()
    assert ((scale >= 0.5) & (scale <= 2.0)).all()
    assert "the pad is a variable: pad_stress_scale in [0.5, 2]" in target_run["err"]
    import json

    chosen = json.loads((target_run["run"] / "selected.json").read_text())
    pad = chosen["characteristics"]["pad"]
    rig_stress = [0.0, 6.0e4, 4.0e5, 3.0e6, 2.5e7]  # the example rig's [pad] stress_Pa
    np.testing.assert_allclose(
        pad["stress_Pa"], np.array(rig_stress) * chosen["variables"]["pad_stress_scale"]
    )


def test_a_pad_variable_at_1_is_the_rigs_own_pad_to_the_bit(tmp_path):
    from pedopt.sim.simulate import simulate

    fixed = load_study(_femur(tmp_path / "a"), corridor_dir=tmp_path / "a" / "corridors")
    free = load_study(
        _femur(tmp_path / "b", "[bounds]\npad_stress_scale = [0.5, 2.0]\n"),
        corridor_dir=tmp_path / "b" / "corridors",
    )
    assert free.space.names == [*fixed.space.names, "pad_stress_scale"]
    x = fixed.space.midpoint()
    X = np.hstack([np.vstack([x, x]), [[1.0], [2.0]]])
    name = "femur_pivot_pad"
    options = fixed.sim_options(name, dt=1e-5, output_interval=1e-4)
    ref = simulate(fixed.rigs[name], fixed.space.decode(x), options)
    res = simulate(free.rigs[name], free.space.decode(X), options)
    assert np.array_equal(res.measured_force[0], ref.measured_force[0])  # scale 1: the rig's
    assert not np.allclose(res.measured_force[1], ref.measured_force[0])  # a stiffer pad
    np.testing.assert_allclose(free.space.encode(free.space.decode(X)), X, rtol=1e-12)


def test_the_leg_studies_keep_schreibers_target_to_the_bit():
    settings = load_settings("quick")
    for name in ("leg", "thigh"):
        study = load_study(name)
        assert study.objective_settings(settings.objectives) is settings.objectives
        assert settings.objectives.target_ratio == SCHREIBER_RATIO == 1.69
        assert "Schreiber" in study.ratio_source(settings.objectives)
    assert "f2" not in settings.to_dict()["objectives"]


def test_a_profile_target_on_a_femur_is_not_called_schreibers(tmp_path):
    study = load_study(_femur(tmp_path), corridor_dir=tmp_path / "corridors")
    objectives = load_settings("quick", EXAMPLE / "optimise.toml").objectives
    assert objectives.target_ratio == 1.69
    assert "Schreiber" not in study.ratio_source(objectives)
    assert "optimiser profile" in study.ratio_source(objectives)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[objectives]\ntarget_ratio = 1.5\n", "target_ratio needs target_source"),
        ('[objectives]\ntarget_source = "x"\n', "given without target_ratio"),
        ("[objectives]\ntarget_ratio = -1\n", "objectives.target_ratio: -1 is invalid"),
        ('[objectives]\nf2 = "off"\n', "objectives.f2: 'off'; expected one of ratio, none"),
        ("[objectives]\nratio = 1.5\n", "unknown field"),
        ("[bounds]\npad_stress_Pa = [1, 2]\n", "unknown field(s) pad_stress_Pa"),
        (
            "[bounds]\nrestraint_stiffness_Nm_per_rad = [2000.0, 30000.0]\n",
            "at or above the fixed last point 5000 Nm",
        ),
        ("[bounds]\nrestraint_stiffness_Nm_per_rad = [0.0, 100.0]\n", "expected 0 < low < high"),
        (
            "[bounds.restraint_stiffness_Nm_per_rad]\nk9 = [10.0, 100.0]\n",
            "'k9' is not a restraint",
        ),
        ('[bounds]\nrestraint_stiffness_Nm_per_rad = "stiff"\n', "pairs of numbers"),
        ("[skin]\nbottoming_out_mm = 5.0\n", "has no skin; expected no [skin]"),
        ("[bounds]\npad_stress_scale = [2.0, 1.0]\n", "expected [low, high] with 0 < low < high"),
        (
            "[failure_scatter.femur_pivot_pad]\nsd_Nm = 40.0\nmean_Nm = 450.0\nn = 8\n",
            "missing field(s) source",
        ),
        (
            '[failure_scatter.femur]\nfrom = "corridor"\n',
            "'femur' is not a configuration of the study",
        ),
        (
            '[failure_scatter.femur_pivot_pad]\nfrom = "corridor"\n',
            "has no [build.failure] table",
        ),
        (
            "[failure_scatter.femur_pivot_pad]\n"
            'sd_Nm = 40.0\nmean_Nm = 450.0\nn = 1\nsource = "x"\n',
            "expected an integer >= 2",
        ),
    ],
)
def test_a_bad_study_table_is_one_line(tmp_path, text, message):
    study = _femur(tmp_path, text)
    with pytest.raises(UserError, match=re.escape(message)) as refused:
        load_study(study, corridor_dir=tmp_path / "corridors")
    assert "\n" not in str(refused.value)


def test_a_bad_study_table_from_the_command_line_exits_2(tmp_path):
    study = _femur(tmp_path, "[objectives]\ntarget_ratio = 1.5\n")
    r = _pedopt("optimise", "--study", str(study), "--corridors", str(tmp_path / "corridors"))
    assert r.returncode == 2, r.stderr
    assert "target_ratio needs target_source" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


# ------------------------------------------------------------- f2 off: one objective


@pytest.fixture(scope="module")
def single_run(tmp_path_factory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("single")
    study = _femur(tmp, '[objectives]\nf2 = "none"\n')
    r = _optimise(tmp, study, "--no-report")
    return {"study": study, "run": tmp / "run", "tmp": tmp, "out": r.stdout, "err": r.stderr}


def test_f2_none_is_a_single_objective_search_with_the_same_driver(single_run):
    run = single_run["run"]
    evals = pd.read_csv(run / "evaluations.csv")
    doe = pd.read_csv(run / "doe.csv")
    assert len(doe) >= 12 and len(evals) > len(doe)  # the DOE, then NSGA-II generations
    assert (evals["f2"] == 0.0).all()  # f2 is constant, not absent
    front = pd.read_csv(run / "pareto.csv")
    ok = evals[evals["f1"] < 10.0]
    # one objective: the front is the best f1 (ties aside), and the selection is it
    assert front["f1"].min() == ok["f1"].min()
    assert (front["f1"] == ok["f1"].min()).all()
    selected = load_toml(run / "config.toml")["settings"]["objectives"]
    assert selected["f2"] == "none"
    import json

    chosen = json.loads((run / "selected.json").read_text())
    assert chosen["f1"] == ok["f1"].min()
    assert chosen["f2_target"]["mode"] == "none"
    columns = pd.read_csv(run / "columns.csv").set_index("column")
    assert "off" in columns.loc["f2", "meaning"]
    q2 = pd.read_csv(run / "doe_q2.csv")
    assert (q2["q2_f2"] == 1.0).all()  # a constant objective is predicted exactly
    assert (run / "pareto.png").is_file() and (run / "convergence.png").is_file()


def test_f2_none_is_said_in_the_cli_and_the_report(single_run, capsys):
    run = str(single_run["run"])
    assert cli.main(["validate", run]) == 0
    out = capsys.readouterr().out
    assert "f2 off" in out and "not optimised" in out and "Schreiber" not in out
    assert cli.main(["report", run]) == 0
    capsys.readouterr()
    report = (single_run["run"] / "report.html").read_text()
    assert "f2 is off" in report and "f2 off" in report
    assert "f2 = off" in single_run["out"]
    assert 'f2 off (single-objective search, f2 = "none")' in single_run["err"]


def test_f2_none_round_trips_through_config_toml():
    table = load_settings("quick").to_dict()
    table.pop("profile")
    table["objectives"]["f2"] = "none"
    assert settings_from_dict(table, "x", "test").objectives.f2 == "none"
    del table["objectives"]["f2"]  # a run made before f2 existed
    assert settings_from_dict(table, "x", "test").objectives.f2 == "ratio"


# ------------------------------------------------------------- stiffness bounds


def test_stiffness_bounds_round_trip_and_every_sampled_design_is_valid(tmp_path):
    text = (
        "[bounds.restraint_stiffness_Nm_per_rad]\nj1 = [1000.0, 9000.0]\nj3 = [[500.0, 4000.0]]\n"
    )
    study = load_study(_femur(tmp_path, text), corridor_dir=tmp_path / "corridors")
    space = study.space
    i1, i3 = space.names.index("j1_stiffness_1"), space.names.index("j3_stiffness_1")
    assert (space.lower[i1], space.upper[i1]) == (1000.0, 9000.0)
    assert (space.lower[i3], space.upper[i3]) == (500.0, 4000.0)
    assert "j2_moment_1" in space.names  # j2 keeps the model's moment-increment bounds
    assert space.units("j1_stiffness_1") == "Nm/rad"
    X = scale_to_bounds(
        maximin_lhs(400, space.n_var, np.random.default_rng(3)), space.lower, space.upper
    )
    X = np.vstack([X, space.lower, space.upper])  # the box's corners too
    chars = space.decode(X)
    angle, moment = chars.restraint_angle, chars.restraint_moment
    # every design: a monotone characteristic through the origin below the fixed last point
    assert (np.diff(angle, axis=2, prepend=0.0) > 0).all()
    assert (np.diff(moment, axis=2, prepend=0.0) > 0).all()
    slope = moment[:, 0, 0] / angle[:, 0, 0]
    np.testing.assert_allclose(slope, X[:, i1], rtol=1e-12)
    assert (slope >= 1000.0 * (1 - 1e-12)).all() and (slope <= 9000.0 * (1 + 1e-12)).all()
    np.testing.assert_allclose(space.encode(chars), X, rtol=1e-12)


# ------------------------------------------------------------- skin bottoming-out


def _leg(tmp: Path, extra: str, mid_bottoming_mm: float | None = None) -> tuple[Path, Path]:
    """The shipped leg study in ``tmp`` (paths made absolute) with its corridors."""
    text = (REPO / "configs" / "studies" / "leg.toml").read_text()
    text = text.replace('"../leg.toml"', f'"{REPO / "configs" / "leg.toml"}"')
    text = text.replace(
        '"../rigs/ivarsson_leg.toml"', f'"{REPO / "configs" / "rigs" / "ivarsson_leg.toml"}"'
    )
    study = tmp / "leg_study.toml"
    study.write_text(text + "\n" + extra)
    corridors = tmp / "corridors"
    corridors.mkdir()
    for name in LEG_CONFIGS:
        for ext in ("csv", "toml"):
            shutil.copy(REPO / "corridors" / f"{name}.{ext}", corridors / f"{name}.{ext}")
    if mid_bottoming_mm is not None:
        sidecar = corridors / "leg_mid_span.toml"
        text = sidecar.read_text()
        old = next(ln for ln in text.splitlines() if ln.startswith("bottoming_out_mm ="))
        # the first: the value (a [sources] entry of the same name comes later)
        sidecar.write_text(text.replace(old, f"bottoming_out_mm = {mid_bottoming_mm}", 1))
    return study, corridors


def test_the_skin_point_is_said_and_can_be_chosen(tmp_path):
    shipped = load_study("leg")
    mean = shipped.space.bottoming_out_m
    assert f"{mean * 1e3:g} mm penetration: the mean bottoming-out" in shipped.describe()
    study, corridors = _leg(tmp_path, "[skin]\nbottoming_out_mm = 22.5\n", mid_bottoming_mm=21.0)
    chosen = load_study(study, corridor_dir=corridors)
    assert chosen.space.bottoming_out_m == pytest.approx(0.0225)
    assert "22.5 mm penetration: the study's [skin]" in chosen.describe()
    assert chosen.space.decode(chosen.space.midpoint()).skin_penetration[0, 1] == 0.0225


def test_disagreeing_corridors_name_the_skin_key_or_take_one(tmp_path):
    study, corridors = _leg(tmp_path, "", mid_bottoming_mm=21.0)
    with pytest.raises(UserError, match=r"\[skin\] bottoming_out_mm"):
        load_study(study, corridor_dir=corridors)
    study.write_text(study.read_text() + '[skin]\nbottoming_out_from = "leg_mid_span"\n')
    chosen = load_study(study, corridor_dir=corridors)
    assert chosen.space.bottoming_out_m == pytest.approx(0.021)
    assert "leg_mid_span's corridor" in chosen.describe()
    study.write_text(study.read_text().replace('"leg_mid_span"', '"leg_knee"'))
    with pytest.raises(UserError, match="'leg_knee'; expected one of the fitted"):
        load_study(study, corridor_dir=corridors)


# ------------------------------------------------------------- failure-moment scatter

FAILURE_TABLE = """
[build.failure]
method = "peak"
moment_method = "force x the three-point lever arm (hand-written test sidecar)"
n = 4
moment_mean_Nm = 440.0
moment_sd_Nm = 52.0

[[build.failure.points]]
specimen = "SYN01"
x = 11.0
y = 6400.0
time_ms = 11.0
moment_Nm = 432.0
"""


def test_a_declared_scatter_and_one_from_the_corridor_sidecar(tmp_path):
    study = _femur(
        tmp_path,
        "[failure_scatter.femur_pivot_pad]\nsd_Nm = 40.0\nmean_Nm = 450.0\nn = 8\n"
        'source = "assumption: a test figure"\n',
    )
    from pedopt.uncertainty.settings import failure_scatter, risk_target_source

    loaded = load_study(study, corridor_dir=tmp_path / "corridors")
    scatter = failure_scatter(loaded)["femur_pivot_pad"]
    assert (scatter.sd_Nm, scatter.mean_Nm, scatter.n) == (40.0, 450.0, 8)
    sidecar = tmp_path / "corridors" / "femur_pivot_pad.toml"
    sidecar.write_text(sidecar.read_text() + FAILURE_TABLE)
    study.write_text(
        study.read_text().split("[failure_scatter")[0]
        + '[failure_scatter.femur_pivot_pad]\nfrom = "corridor"\n'
    )
    loaded = load_study(study, corridor_dir=tmp_path / "corridors")
    scatter = failure_scatter(loaded)["femur_pivot_pad"]
    assert (scatter.sd_Nm, scatter.mean_Nm, scatter.n) == (52.0, 440.0, 4)
    assert "[build.failure]" in scatter.source and "peak" in scatter.source
    text = risk_target_source(failure_scatter(loaded))
    assert "SD 52 of 440 Nm, n = 4" in text and "Kerrigan" not in text


def test_the_leg_keeps_kerrigans_scatter_unless_its_study_declares_one():
    from pedopt.uncertainty.settings import (
        RISK_TARGET_SOURCE,
        failure_scatter,
        risk_target_sd,
        risk_target_source,
        scatter_sd,
    )

    scatter = failure_scatter(load_study("leg"))
    assert risk_target_source(scatter) == RISK_TARGET_SOURCE
    s = scatter["leg_mid_span"]
    for spread in ("sd", "se"):
        assert scatter_sd(s.sd_Nm, s.mean_Nm, s.n, 344.0, spread) == risk_target_sd(
            "leg", 344.0, spread
        )


def test_uncertainty_refuses_an_own_segment_run_without_a_scatter_then_runs_with_one(
    target_run,
):
    run = target_run["run"]
    r = _pedopt("uncertainty", str(run), "--profile", "quick")
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "[failure_scatter.femur_pivot_pad]" in r.stderr
    assert not (run / "uncertainty").exists()
    sidecar = target_run["tmp"] / "corridors" / "femur_pivot_pad.toml"
    original = sidecar.read_text()
    study = target_run["study"]
    text = study.read_text()
    try:
        sidecar.write_text(original + FAILURE_TABLE)  # the digest counts only the numbers
        study.write_text(text + '[failure_scatter.femur_pivot_pad]\nfrom = "corridor"\n')
        r = _pedopt(
            "uncertainty",
            str(run),
            "--profile",
            "quick",
            "--seeds",
            "1",
            "--corridor-scatter",
            "none",
            "--sobol-method",
            "surrogate",
        )
        assert r.returncode == 0, r.stderr
        targets = pd.read_csv(run / "uncertainty" / "risk_target.csv")
        nominal = targets["nominal_Nm"].iloc[0]
        np.testing.assert_allclose(targets["sd_Nm"], nominal * 52.0 / 440.0)
        assert targets["assumption"].str.contains("SD 52 of 440 Nm, n = 4").all()
        assert not targets["assumption"].str.contains("Kerrigan").any()
        # the criterion restraint is pedopt injury's (nearest the nose), not a leg joint's name
        spread = pd.read_csv(run / "uncertainty" / "injury_spread.csv")
        assert set(spread["restraint"]) <= {"j2", "j3"}, set(spread["restraint"])
    finally:
        sidecar.write_text(original)
        study.write_text(text)


def test_from_corridor_reads_what_corridors_build_cut_at_failure_writes(tmp_path, capsys):
    """The contract with ``corridors build --cut-at-failure``: its sidecar, not a hand-made
    one, feeds a study's ``from = "corridor"``."""
    import tomllib

    from raw_channels import raw_channel, write_folder

    rng = np.random.default_rng(5)
    channels = {
        f"S{i + 1}": raw_channel(rng, 3.0, 150.0, float(rng.uniform(3500.0, 4500.0)))
        for i in range(4)
    }
    raw = write_folder(tmp_path / "raw", channels)
    study = _femur(tmp_path / "study", '[failure_scatter.femur_pivot_pad]\nfrom = "corridor"\n')
    out = tmp_path / "built"
    argv = ["corridors", "build", "--specimens", str(raw), "--configuration", "femur_pivot_pad"]
    argv += ["--segment", "femur", "--location", "mid_span", "--ram-position", "0.5"]
    argv += ["--quantity", "force", "--no-scaling", "--out-dir", str(out), "--synthetic"]
    argv += ["--citation", "synthetic raw channels made by the test (not data)"]
    argv += ["--bottoming-out-mm", "0", "--ram-speed-m-s", "1.0", "--contact-threshold", "100"]
    argv += ["--cut-at-failure", "drop:30", "--moment-arm-mm", "67.5"]  # 270 mm span / 4
    assert cli.main(argv) == 0
    capsys.readouterr()
    failure = tomllib.loads((out / "femur_pivot_pad.toml").read_text())["build"]["failure"]
    from pedopt.uncertainty.settings import failure_scatter

    scatter = failure_scatter(load_study(study, corridor_dir=out))["femur_pivot_pad"]
    assert scatter.n == failure["n"] == 4
    assert scatter.sd_Nm == failure["moment_sd_Nm"]
    assert scatter.mean_Nm == failure["moment_mean_Nm"]
    moments = np.array([p["moment_Nm"] for p in failure["points"]])
    assert scatter.sd_Nm == pytest.approx(moments.std(ddof=1))
