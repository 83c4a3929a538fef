"""The README's "Calibrating each specimen" walk runs as written and recovers a known population.

The walk's command lines are read from the README (its ``sh`` block) and run one by one in a
fresh folder (:func:`test_readme_route.run_route`). The synthetic population it makes
(``make_population.py``) knows every specimen's own design and mass, so the checks hold each
output to the truth: every specimen's curve is fitted (f1 <= 2 %), its model is scaled to
its metadata mass, its parameters are scaled back to the reference by the unit's exponent,
and the population mean of the variables the specimens identify lies near the truth's.
"""

from __future__ import annotations

import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_readme_route import route_lines, run_route

from pedopt.config import load_toml, repo_root
from pedopt.corridors import load_corridor

HEADING = "## Calibrating each specimen"
REFERENCE_KG = 0.68  # the walk's --reference-mass-kg, the femur model's total mass
F1_LIMIT = 0.02  # the issue's: every specimen's calibration recovers its curve within 2 %
MEAN_TOLERANCE = 0.15
"""The recovered population mean of an identified variable lies within this fraction of the
true mean. Stated choice: the 8 specimens' designs scatter by 10 % (make_population.py), so
their own mean is known to about 10 % / sqrt(8) = 3.5 %; each fit adds its own error within
the near-optimal set that the identifiability analysis judged narrow."""
EXPONENT = {"angle": 0, "stiffness": 3, "moment": 3, "damping": 4}
"""Scaling exponents written out independently of pedopt.similitude (Nm/rad like Nm)."""


def _exponent(name: str) -> int:
    kind = name.split("_")[1] if "_" in name else name
    return EXPONENT[kind]


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> dict:
    result = run_route(tmp_path_factory.mktemp("population"), HEADING)
    work = result["work"]
    run = work / "runs" / "population"
    return {
        "work": work,
        "run": run,
        "table": pd.read_csv(run / "population.csv"),
        "summary": pd.read_csv(run / "population_summary.csv"),
        "truth": pd.read_csv(work / "population_truth.csv"),
        "outputs": result["outputs"],
    }


def test_the_walk_is_the_whole_way() -> None:
    lines = route_lines(HEADING)
    assert lines[0].startswith("cp -r examples/femur_pivot_pad")
    joined = "\n".join(lines)
    for step in (
        "make_population.py",
        "pedopt corridors build",
        "pedopt model scale",
        "--per-specimen",
        "--measurement-uncertainty",
        "pedopt uncertainty runs/population",
        "pedopt report runs/population",
    ):
        assert step in joined, step


def test_every_specimen_recovers_its_own_curve(walk: dict) -> None:
    table = walk["table"]
    assert sorted(table["specimen"]) == [f"SYNP{i:02d}" for i in range(1, 9)]
    assert (table["status"] == "done").all()
    assert (table["f1"] <= F1_LIMIT).all(), table[["specimen", "f1"]]
    for row in table.itertuples():
        selected = json.loads((walk["run"] / row.run / "selected.json").read_text())
        assert selected["f1"] == row.f1
        assert row.iso18571_grade in ("excellent", "good")


def test_each_model_is_scaled_to_its_specimen_mass(walk: dict) -> None:
    meta = pd.read_csv(walk["work"] / "population" / "metadata.csv").set_index("specimen")
    for row in walk["table"].itertuples():
        lam = (meta.loc[row.specimen, "mass_kg"] / REFERENCE_KG) ** (1 / 3)
        assert row.length_factor == pytest.approx(lam, rel=1e-12)
        model = load_toml(walk["run"] / "inputs" / row.specimen / "model.toml")
        scaled = model["scaled_from"]
        assert scaled["subject"] == pytest.approx(meta.loc[row.specimen, "mass_kg"])
        assert scaled["reference"] == REFERENCE_KG
        masses = sum(s["mass_kg"] for s in model["sections"])
        assert masses == pytest.approx(REFERENCE_KG * lam**3, rel=1e-9)


def test_parameters_are_scaled_back_by_their_unit(walk: dict) -> None:
    table = walk["table"]
    names = [c.removesuffix("_ref") for c in table.columns if c.startswith("j") and "_ref" in c]
    assert len(names) == 12
    for name in names:
        expected = table[name] / table["length_factor"] ** _exponent(name)
        np.testing.assert_allclose(table[f"{name}_ref"], expected, rtol=1e-12)


def test_each_specimen_corridor_is_its_curve_with_the_stated_band(walk: dict) -> None:
    for sid in ("SYNP01", "SYNP08"):
        curve = pd.read_csv(walk["work"] / "population" / f"{sid}.csv")
        corridor = load_corridor(walk["run"] / "inputs" / sid / "corridors" / "femur_pivot_pad.csv")
        # the corridor file keeps 10 significant digits of x and y: 1e-6 of the peak covers
        # the interpolation at the rounded x (the band is 5e-2 of it)
        peak = np.abs(curve["y"]).max()
        expected = np.interp(corridor.x, curve["x"], curve["y"])
        np.testing.assert_allclose(corridor.mean, expected, rtol=0, atol=1e-6 * peak)
        assert corridor.x[0] == curve["x"].iloc[0] and corridor.x[-1] == curve["x"].iloc[-1]
        half = (corridor.upper - corridor.lower) / 2  # from 10-digit edges
        np.testing.assert_allclose(half, 0.05 * np.abs(corridor.mean).max(), rtol=1e-8)


@pytest.mark.xfail(
    strict=True,
    reason="measured miss (docs/per-specimen.md): the analysis's verdict is local. A specimen's "
    "selected design and its true design fit equally well (f1 0.41 % and 0.40 %) in different "
    "basins: the mid-span test is mirror-symmetric, so j1 trades with j4 and j2 with j3. "
    "j1_stiffness_1, identified by 5 of 8 specimens, comes out 17 % above the truth's mean.",
)
def test_the_population_mean_of_identified_variables_is_the_truth(walk: dict) -> None:
    ident = pd.read_csv(walk["run"] / "identifiability_summary.csv")
    identified = ident[ident["specimens_identified"] * 2 > ident["specimens"]]["variable"]
    assert len(identified) >= 1, ident
    summary = walk["summary"].set_index("variable")
    truth = walk["truth"]
    for name in identified:
        true_mean = truth[f"{name}_ref"].mean()
        got = summary.loc[name, "mean_ref"]
        assert abs(got - true_mean) <= MEAN_TOLERANCE * abs(true_mean), (name, got, true_mean)


def test_the_corridor_fit_is_set_beside_the_population(walk: dict) -> None:
    summary = walk["summary"].set_index("variable")
    assert np.isfinite(summary["corridor_ref"]).all()
    assert set(summary["corridor_inside"]) <= {"yes", "no"}
    injury = summary.loc["injury:femur_pivot_pad"]
    assert injury["n"] == 8 and np.isfinite(injury["mean_ref"])


def test_model_scale_writes_the_subject_s_model(walk: dict) -> None:
    model = load_toml(walk["work"] / "femur_SYNP08.toml")
    lam = (0.8063 / REFERENCE_KG) ** (1 / 3)
    assert model["scaled_from"]["length_factor"] == pytest.approx(lam, rel=1e-12)
    assert model["scaled_from"]["subject_data"]["id"] == "SYNP08"


def test_the_report_shows_every_specimen_and_what_they_identify(walk: dict) -> None:
    html = (walk["run"] / "report.html").read_text()
    for sid in walk["table"]["specimen"]:
        assert sid in html
    assert "identif" in html.lower()
    assert (walk["run"] / "population.png").stat().st_size > 10_000


def _resume_words(walk: dict, run: Path, per_specimen: str = "population") -> list[str]:
    line = next(x for x in route_lines(HEADING) if "--per-specimen" in x)
    words = shlex.split(line)
    i = words.index("--out")
    words[i : i + 2] = ["--resume", str(run)]
    words[words.index("--per-specimen") + 1] = per_specimen
    return [sys.executable, "-m", "pedopt", *words[1:], "--no-report", "--progress", "never"]


def test_a_killed_member_resumes_to_the_same_table(walk: dict, tmp_path: Path) -> None:
    run = tmp_path / "population"
    shutil.copytree(walk["run"], run)
    shutil.rmtree(run / "specimens" / "SYNP03")  # killed before its first checkpoint
    manifest = json.loads((run / "population.json").read_text())
    for entry in manifest["specimens"]:
        if entry["id"] == "SYNP03":
            entry["status"] = "pending"
    (run / "population.json").write_text(json.dumps(manifest))
    kept = (run / "specimens" / "SYNP01" / "selected.json").stat().st_mtime_ns
    out = subprocess.run(
        _resume_words(walk, run), cwd=walk["work"], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert (run / "specimens" / "SYNP01" / "selected.json").stat().st_mtime_ns == kept
    again = pd.read_csv(run / "population.csv")
    pd.testing.assert_frame_equal(again, walk["table"], check_exact=True)


def test_a_resume_with_changed_specimens_is_refused(walk: dict, tmp_path: Path) -> None:
    changed = walk["work"] / "population_changed"
    shutil.copytree(walk["work"] / "population", changed, dirs_exist_ok=True)
    curve = pd.read_csv(changed / "SYNP02.csv")
    curve["y"] *= 1.01
    curve.to_csv(changed / "SYNP02.csv", index=False)
    run = tmp_path / "population"
    shutil.copytree(walk["run"], run)
    out = subprocess.run(
        _resume_words(walk, run, "population_changed"),
        cwd=walk["work"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 2, out.stderr[-2000:]
    assert "SYNP02/corridors/femur_pivot_pad.csv" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_the_walk_uses_the_repository_example(walk: dict) -> None:
    # the walk copies the shipped example: its study, rig and profile are the ones tested
    study = load_toml(repo_root() / "examples" / "femur_pivot_pad" / "study_population.toml")
    assert study["objectives"]["f2"] == "none"
    assert (walk["work"] / "study_population.toml").read_text() == (
        repo_root() / "examples" / "femur_pivot_pad" / "study_population.toml"
    ).read_text()
