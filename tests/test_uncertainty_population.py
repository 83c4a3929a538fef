"""``pedopt uncertainty`` of a population run (issue 23, section 3): every member analysed
into its own folder, then identifiability.csv and identifiability_summary.csv side by side.

The population is made here, small: tiny calibrations of the synthetic femur example's
``study_population.toml`` (its quick profile cut to 6 generations of 16) to the shipped
synthetic corridor (the corridor fit and specimen A, another seed) and to a corridor
simulated from a stiffer known design (specimen B), plus a specimen C listed in the
manifest with no run. Everything is driven from the command line's words.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tomli_w

from pedopt import cli
from pedopt.config import load_toml, repo_root
from pedopt.corridors import load_corridor, synthetic_corridor, write_corridor
from pedopt.optimise.settings import load_settings
from pedopt.population.layout import MANIFEST
from pedopt.synthetic import known_curve
from pedopt.uncertainty import files
from pedopt.uncertainty.population import (
    LONG,
    LONG_COLUMNS,
    SUMMARY,
    SUMMARY_COLUMNS,
    identifiability_markdown,
    summary_table,
)

EXAMPLE = repo_root() / "examples" / "femur_pivot_pad"
ANALYSIS = ["--profile", "quick", "--seeds", "1", "--corridor-scatter", "none"]
ANALYSIS += ["--sobol-n-base", "16"]  # half the quick profile's Sobol' rows: seconds a member
MEMBERS = {"corridor": "corridor", "A": "specimens/A", "B": "specimens/B"}


def _pedopt(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def _tiny_profile(path: Path, name: str = "quick") -> None:
    """The example's quick profile cut to a few seconds a calibration, under ``name``."""
    table = load_settings("quick", EXAMPLE / "optimise.toml").to_dict()
    table.pop("profile")
    table["doe"] |= {"n_initial": 24, "batch_size": 8, "budget": 32}
    table["nsga2"] |= {"pop_size": 16, "n_offsprings": 16}
    table["termination"] |= {"max_generations": 6, "max_evaluations": 200}
    path.write_text(tomli_w.dumps({name: table}))


def _known_corridors(folder: Path, design: Path, rigs: dict[str, tuple[str, float]]) -> Path:
    """Synthetic corridors of ``design`` on each rig (configuration -> rig file, speed)."""
    template = load_corridor(EXAMPLE / "corridors" / "femur_pivot_pad.csv")
    for name, (rig, speed) in rigs.items():
        x, y = known_curve(
            folder / "model.toml",
            folder / rig,
            design,
            travel_m=0.022,
            quantity="force",
            abscissa="deflection",
            cfc=180.0,
        )
        like = dataclasses.replace(template, name=name, ram_speed_m_s=speed)
        write_corridor(synthetic_corridor(name, x, y, template=like), folder / "corridors")
    return folder / "corridors"


@pytest.fixture(scope="module")
def population(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("population")
    for name in ("model.toml", "rig.toml", "study_population.toml"):
        shutil.copy(EXAMPLE / name, tmp / name)
    _tiny_profile(tmp / "optimise.toml", "population")  # the study's own profile
    # specimen B: the known design with every restraint moment 25 % higher
    design = load_toml(EXAMPLE / "known_design.toml")
    stiffer = {k: v * 1.25 if "_moment_" in k else v for k, v in design.items()}
    (tmp / "stiffer").mkdir()
    shutil.copy(tmp / "model.toml", tmp / "stiffer" / "model.toml")
    shutil.copy(tmp / "rig.toml", tmp / "stiffer" / "rig.toml")
    (tmp / "stiffer" / "design.toml").write_text(tomli_w.dumps(stiffer))
    b_corridors = _known_corridors(
        tmp / "stiffer", tmp / "stiffer" / "design.toml", {"femur_pivot_pad": ("rig.toml", 1.0)}
    )
    run = tmp / "RUN"
    study = tmp / "study_population.toml"
    for member, corridors, seed in (
        ("corridor", EXAMPLE / "corridors", "7"),
        ("A", EXAMPLE / "corridors", "8"),
        ("B", b_corridors, "7"),
    ):
        rc, _, err = _pedopt(
            "optimise",
            "--study",
            study,
            "--corridors",
            corridors,
            "--seed",
            seed,
            "--out",
            run / MEMBERS[member],
            "--no-report",
            "--progress",
            "never",
        )
        assert rc == 0, err
    manifest = {
        "kind": "population",
        "study": str(study),
        "specimens": [
            {"id": "A", "run": "specimens/A", "status": "done"},
            {"id": "B", "run": "specimens/B", "status": "done"},
            {"id": "C", "run": "specimens/C", "status": "failed"},
        ],
        "corridor_run": {"run": "corridor", "status": "done"},
    }
    (run / MANIFEST).write_text(json.dumps(manifest, indent=2))
    rc, out, err = _pedopt("uncertainty", run, *ANALYSIS)
    assert rc == 0, err
    return {"tmp": tmp, "run": run, "out": out, "err": err}


def _member_table(run: Path, member: str) -> pd.DataFrame:
    return pd.read_csv(run / MEMBERS[member] / files.FOLDER / files.IDENTIFIABILITY)


def test_every_member_is_analysed_in_its_own_folder_with_the_options_given(population):
    run = population["run"]
    for member, where in MEMBERS.items():
        config = json.loads((run / where / files.FOLDER / files.CONFIG).read_text())
        settings = config["settings"]
        assert (settings["profile"], settings["seeds"]) == ("quick", 1), member
        assert (settings["corridor_scatter"], settings["sobol_n_base"]) == ("none", 16), member
        assert all((run / where / files.FOLDER / f).is_file() for f in files.OUTPUTS), member
        assert (run / where / "report.html").is_file(), member  # with its uncertainty section
    # each member's own seed: the analysis of A took A's run seed, not the corridor fit's
    seeds = {
        m: json.loads((run / w / "uncertainty/config.json").read_text())["settings"]["seed"]
        for m, w in MEMBERS.items()
    }
    assert seeds == {"corridor": 7, "A": 8, "B": 7}
    err = population["err"]
    assert "corridor fit (1/4): quick profile" in err
    assert "specimen A (2/4): stage 1/8: near_optimal" in err
    assert "specimen B (3/4): stage 8/8: combined" in err


def test_the_population_tables_have_their_columns_and_the_members_counts(population):
    run = population["run"]
    long = pd.read_csv(run / LONG)
    summary = pd.read_csv(run / SUMMARY)
    assert tuple(long.columns) == LONG_COLUMNS
    assert tuple(summary.columns) == SUMMARY_COLUMNS
    assert list(dict.fromkeys(long["member"])) == ["corridor", "A", "B"]
    own = {m: _member_table(run, m).set_index("variable") for m in MEMBERS}
    assert list(summary["variable"]) == list(own["corridor"].index)
    for row in summary.itertuples(index=False):
        v = row.variable
        corridor = own["corridor"].loc[v]
        spreads = [own[s].loc[v, "near_spread"] for s in ("A", "B")]
        assert row.corridor_identified == corridor["identified"]
        assert row.corridor_near_spread == pytest.approx(corridor["near_spread"])
        assert row.specimens == 2
        assert row.specimens_identified == sum(own[s].loc[v, "identified"] == "yes" for s in "AB")
        assert row.specimen_near_spread_median == pytest.approx(np.median(spreads))
        assert row.specimens_tighter == sum(s < corridor["near_spread"] for s in spreads)
        for member in MEMBERS:
            mine = long[(long["member"] == member) & (long["variable"] == v)].iloc[0]
            assert mine["identified"] == own[member].loc[v, "identified"]
            assert mine["near_spread"] == pytest.approx(own[member].loc[v, "near_spread"])
    # the printed table: one line per variable with "k/n specimens identified"
    out = population["out"]
    for row in summary.itertuples(index=False):
        line = next(x for x in out.splitlines() if x.split()[:1] == [row.variable])
        assert f"{row.specimens_identified}/2" in line
        assert f"{row.corridor_identified} ({row.corridor_near_spread:.2f})" in line
        assert line.split()[-1] == f"{row.specimens_tighter}/2"


def test_a_member_without_a_run_is_reported_in_one_line_not_a_crash(population):
    err_lines = [x for x in population["err"].splitlines() if "specimen C" in x]
    assert len(err_lines) == 1, err_lines
    assert "specimen C (4/4): skipped" in err_lines[0]
    assert "specimens/C" in err_lines[0] and "status failed" in err_lines[0]
    assert "skipped specimen C (4/4)" in population["out"]
    assert "C" not in set(pd.read_csv(population["run"] / LONG)["member"])


def test_resume_keeps_finished_members_and_resumes_an_interrupted_one(population):
    run = population["run"]
    before = (run / SUMMARY).read_text()
    kept = {
        m: {p: p.stat().st_mtime_ns for p in (run / MEMBERS[m] / files.FOLDER).rglob("*")}
        for m in ("corridor", "A")
    }
    # B as if killed after its last stage: that stage undone, no manifest yet
    b = run / MEMBERS["B"] / files.FOLDER
    state_path = b / files.CHECKPOINT / files.STATE
    state = json.loads(state_path.read_text())
    state["done"].remove("combined")
    state_path.write_text(json.dumps(state))
    (b / files.MANIFEST).unlink()
    rc, _, err = _pedopt("uncertainty", run, "--resume")
    assert rc == 0, err
    for member, stamps in kept.items():
        now = {p: p.stat().st_mtime_ns for p in (run / MEMBERS[member] / files.FOLDER).rglob("*")}
        assert now == stamps, member
    assert "corridor fit (1/4): finished analysis kept" in err
    assert "specimen A (2/4): finished analysis kept" in err
    assert "specimen B (3/4): stage 8/8: combined" in err
    assert "stage 1/8" not in err  # nothing else was repeated
    assert (b / files.MANIFEST).is_file()
    assert "combined" in json.loads(state_path.read_text())["done"]
    assert (run / SUMMARY).read_text() == before


def test_an_existing_analysis_without_resume_or_with_other_options_is_refused(population):
    run = population["run"]
    stamp = (run / SUMMARY).stat().st_mtime_ns
    rc, _, err = _pedopt("uncertainty", run, *ANALYSIS)
    assert rc == 2 and len(err.strip().splitlines()) == 2, err  # the header, then the error
    assert "holds an uncertainty analysis; pass --resume" in err
    rc, _, err = _pedopt("uncertainty", run, "--resume", "--seeds", "2")
    assert rc == 2, err
    assert "refusing to resume" in err and "seeds" in err
    for flag in (["--truth", run / "x.csv"], ["--reuse", run / "corridor"]):
        rc, _, err = _pedopt("uncertainty", run, "--resume", *flag)
        assert rc == 2 and f"{flag[0]} names one run's files" in err, err
    assert (run / SUMMARY).stat().st_mtime_ns == stamp


def test_a_single_run_folder_still_takes_the_single_run_path(population, tmp_path):
    single = tmp_path / "A"
    shutil.copytree(population["run"] / MEMBERS["A"], single)
    rc, out, err = _pedopt("uncertainty", single, "--resume")
    assert rc == 0, err
    assert "identified by the corridors (" in out
    assert f"pedopt: uncertainty of {single} (femur, quick profile" in err
    assert not (single / SUMMARY).exists() and not (single / LONG).exists()


def test_the_markdown_table_is_the_summary_file(population):
    text = identifiability_markdown(population["run"])
    summary = pd.read_csv(population["run"] / SUMMARY)
    lines = text.strip().splitlines()
    assert lines[0].startswith("| variable | corridor fit") and set(lines[1]) <= set("|-")
    assert len(lines) == 2 + len(summary)
    for line, row in zip(lines[2:], summary.itertuples(index=False), strict=True):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[0] == row.variable
        assert cells[1] == f"{row.corridor_identified} ({row.corridor_near_spread:.2f})"
        assert cells[2] == f"{row.specimens_identified}/{row.specimens}"
        assert cells[3] == f"{row.specimen_near_spread_median:.2f}"
        assert cells[4] == f"{row.specimens_tighter}/{row.specimens}"
    assert identifiability_markdown(population["run"] / SUMMARY) == text


# ------------------------------------------------------------------------- the summary rule


def _long(rows: list[tuple[str, str, str, float]]) -> pd.DataFrame:
    return pd.DataFrame(
        [
            {"member": m, "variable": v, "unit": "Nm", "identified": ident, "near_spread": s}
            for m, v, ident, s in rows
        ]
    )


def test_tighter_means_strictly_narrower_and_undetermined_specimens_are_not_counted(tmp_path):
    long = _long(
        [
            ("corridor", "a", "no", 0.4),
            ("S1", "a", "yes", 0.1),  # narrower
            ("S2", "a", "no", 0.4),  # as wide: not tighter
            ("S3", "a", "no", 0.7),  # wider
            ("S4", "a", "undetermined", math.nan),  # no spread to judge
            ("corridor", "b", "yes", 0.2),
            ("S1", "b", "yes", 0.2),
            ("S2", "b", "no", 0.3),
            ("S3", "b", "yes", 0.05),
            ("S4", "b", "undetermined", math.nan),
        ]
    )
    summary = summary_table(long).set_index("variable")
    assert summary.loc["a", "specimens_tighter"] == 1
    assert summary.loc["b", "specimens_tighter"] == 1
    assert list(summary["specimens_identified"]) == [1, 2]
    assert list(summary["specimens"]) == [4, 4]
    assert summary.loc["a", "specimen_near_spread_median"] == pytest.approx(0.4)
    assert summary.loc["b", "specimen_near_spread_median"] == pytest.approx(0.2)
    assert list(summary["corridor_identified"]) == ["no", "yes"]
    # without a corridor fit there is nothing to be tighter than
    alone = summary_table(long[long["member"] != "corridor"])
    assert alone["specimens_tighter"].isna().all()
    assert alone["corridor_near_spread"].isna().all()
    alone.to_csv(tmp_path / SUMMARY, index=False)
    row = identifiability_markdown(tmp_path).strip().splitlines()[2]
    assert [c.strip() for c in row.strip("|").split("|")] == ["a", "-", "1/4", "0.40", "-"]


# --------------------------------------------------------------------------- two speeds


def test_the_two_speed_study_calibrates_both_configurations(tmp_path):
    for name in ("model.toml", "rig.toml", "rig_fast.toml", "study_two_speeds.toml"):
        shutil.copy(EXAMPLE / name, tmp_path / name)
    _tiny_profile(tmp_path / "optimise.toml")
    corridors = _known_corridors(
        tmp_path,
        EXAMPLE / "known_design.toml",
        {"femur_pivot_pad": ("rig.toml", 1.0), "femur_pivot_pad_fast": ("rig_fast.toml", 4.0)},
    )
    rc, out, err = _pedopt(
        "optimise",
        "--study",
        tmp_path / "study_two_speeds.toml",
        "--corridors",
        corridors,
        "--profile",
        "quick",
        "--out",
        tmp_path / "run",
        "--no-report",
        "--progress",
        "never",
    )
    assert rc == 0, err
    assert "fitting 2 of 2 femur configurations" in err
    assert "femur_pivot_pad_fast: normalised RMS" in out
    from pedopt.rundir import open_run

    study = open_run(tmp_path / "run").study
    assert study.configurations == ["femur_pivot_pad", "femur_pivot_pad_fast"]
    assert {n: r.spec.speed_m_s for n, r in study.rigs.items()} == pytest.approx(
        {"femur_pivot_pad": 1.0, "femur_pivot_pad_fast": 4.0}
    )
    from pedopt.uncertainty.settings import failure_scatter

    scatter = failure_scatter(study)  # both declared: the analysis would not refuse either
    assert set(scatter) == {"femur_pivot_pad", "femur_pivot_pad_fast"}
    assert all(s.source.startswith("assumption:") for s in scatter.values())
