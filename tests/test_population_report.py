"""The population figure and report: ``pedopt report RUN`` on a ``--per-specimen`` folder.

The fixture is a population directory made by hand: small calibrations of the femur
example (a smaller copy of its quick profile) as the corridor fit and two specimens, the
manifest of :mod:`pedopt.population.layout`, and ``population.csv`` /
``population_summary.csv`` filled from the runs' ``selected.json``. The specimens' runs are
not scaled: their length factors are stand-ins, applied only to the tables, so that the
back-scaled columns differ from the raw ones as they will in a real population.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pedopt import cli
from pedopt.config import repo_root
from pedopt.injury import compute_injury, write_injury
from pedopt.optimise.driver import Progress, execute, start_run
from pedopt.optimise.settings import load_settings
from pedopt.population.layout import POPULATION_COLUMNS, SUMMARY_COLUMNS
from pedopt.rundir import open_run

EXAMPLE = repo_root() / "examples" / "femur_pivot_pad"
SMALLER = {"n_initial": 32, "batch_size": 8, "budget": 32, "pop_size": 16, "n_offsprings": 16}
"""The quick profile cut down so that one calibration takes seconds (the test checks the
report, not the fit)."""
GENERATIONS = 5
FACTORS = {"SYN01": 1.0, "SYN02": 1.08}
"""Stand-in length factors of the two specimens (see the module docstring)."""
EXPONENT = {"rad": 0, "Nm": 3, "Nms": 4}
"""Length exponent of each variable unit under equal-stress equal-velocity scaling
(pedopt.similitude: angle 0, moment 3, rotational damping 4)."""
SEEDS = {"corridor": 3, "SYN01": 5, "SYN02": 11}


def _small_profile(folder: Path) -> Path:
    text = (EXAMPLE / "optimise.toml").read_text()
    for key, value in SMALLER.items():
        text, n = re.subn(rf"(?m)^{key} = \d+", f"{key} = {value}", text)
        assert n == 1, key
    text, n = re.subn(r"(?m)^max_generations = \d+", f"max_generations = {GENERATIONS}", text)
    assert n == 1
    path = folder / "optimise.toml"
    path.write_text(text)
    return path


def _calibrate(example: Path, out: Path, seed: int) -> None:
    settings = replace(load_settings("quick", example / "optimise.toml"), seed=seed)
    run = start_run(
        example / "study.toml",
        settings,
        out_dir=out,
        corridor_dir=example / "corridors",
        progress=Progress(False),
    )
    execute(run)
    opened = open_run(out)
    write_injury(opened, compute_injury(opened, "selected"))


def _row(run_dir: Path, specimen: str, factor: float) -> dict:
    run = open_run(run_dir)
    sel = run.require_selected()
    injury = pd.read_csv(run_dir / "injury.csv").set_index("configuration")
    row = {
        "specimen": specimen,
        "status": "done",
        "run": f"specimens/{specimen}",
        "basis": "length",
        "subject": 320.0 * factor,
        "reference": 320.0,
        "length_factor": factor,
        "mass_factor": factor**3,
        **{k: sel[k] for k in ("f1", "f2", "iso18571_mean", "iso18571_grade")},
    }
    for name, m in sel["per_configuration"].items():
        row[f"{name}_nrms"] = m["nrms"]
        row[f"{name}_inside"] = m["inside"]
        row[f"{name}_iso18571"] = m["iso18571"]
        row[f"{name}_injury_Nm"] = injury.loc[name, "injury_moment_Nm"]
    for v in run.study.space.names:
        row[v] = sel["variables"][v]
        row[f"{v}_ref"] = sel["variables"][v] / factor ** EXPONENT[run.study.space.units(v)]
    return row


def _stats(values: np.ndarray, corridor: float) -> dict:
    mean, sd = float(np.mean(values)), float(np.std(values, ddof=1))
    return {
        "n": len(values),
        "mean_ref": mean,
        "sd_ref": sd,
        "cv": sd / abs(mean),
        "min_ref": float(values.min()),
        "max_ref": float(values.max()),
        "corridor_ref": corridor,
        "corridor_inside": bool(values.min() <= corridor <= values.max()),
        "corridor_z": (corridor - mean) / sd,
    }


def write_population(pop: Path, failed: tuple[str, ...] = ()) -> None:
    """population.json, population.csv and population_summary.csv of ``pop`` (a stand-in
    for the coordinator's writer), ``failed`` specimens with no run."""
    ids = [*FACTORS, *failed]
    manifest = {
        "kind": "population",
        "study": str(pop.parent / "example" / "study.toml"),
        "specimens_dir": str(EXAMPLE / "specimens"),
        "basis": "length",
        "reference": {"length_mm": 320.0, "mass_kg": 0.68},
        "measurement_uncertainty": {"relative": 0.05},
        "specimens": [
            {"id": s, "run": f"specimens/{s}", "status": "failed" if s in failed else "done"}
            for s in ids
        ],
        "corridor_run": {"run": "corridor", "status": "done"},
    }
    (pop / "population.json").write_text(json.dumps(manifest, indent=1))
    rows = [_row(pop / "specimens" / s, s, f) for s, f in FACTORS.items()]
    rows += [{"specimen": s, "status": "failed", "run": f"specimens/{s}"} for s in failed]
    frame = pd.DataFrame(rows)
    assert list(frame.columns[: len(POPULATION_COLUMNS)]) == list(POPULATION_COLUMNS)
    frame.to_csv(pop / "population.csv", index=False)
    corridor = open_run(pop / "corridor")
    space, sel = corridor.study.space, corridor.require_selected()
    done = frame[frame["status"] == "done"]
    summary = [
        {
            "variable": v,
            "unit": space.units(v),
            "exponent": EXPONENT[space.units(v)],
            **_stats(done[f"{v}_ref"].to_numpy(float), sel["variables"][v]),
        }
        for v in space.names
    ]
    injury = pd.read_csv(pop / "corridor" / "injury.csv").set_index("configuration")
    for name in corridor.study.configurations:
        values = done[f"{name}_injury_Nm"].to_numpy(float)
        summary.append(
            {
                "variable": f"injury:{name}",
                "unit": "Nm",
                "exponent": 3,
                **_stats(values, float(injury.loc[name, "injury_moment_Nm"])),
            }
        )
    table = pd.DataFrame(summary)
    assert list(table.columns) == list(SUMMARY_COLUMNS)
    table.to_csv(pop / "population_summary.csv", index=False)


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """The members' runs, calibrated once: ROOT/pop/{corridor, specimens/<id>}."""
    root = tmp_path_factory.mktemp("population")
    example = root / "example"
    example.mkdir()
    for name in ("model.toml", "rig.toml", "study.toml"):
        shutil.copy(EXAMPLE / name, example / name)
    shutil.copytree(EXAMPLE / "corridors", example / "corridors")
    _small_profile(example)
    pop = root / "pop"
    for member, seed in SEEDS.items():
        out = pop / "corridor" if member == "corridor" else pop / "specimens" / member
        _calibrate(example, out, seed)
    return pop


@pytest.fixture
def population(base, tmp_path) -> Path:
    """A fresh copy of the population (next to the example, as its manifest says)."""
    pop = base.parent / f"pop-{tmp_path.name}"
    shutil.copytree(base, pop)
    return pop


def _report(pop: Path, capsys) -> str:
    assert cli.main(["report", str(pop)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {pop / 'population.png'}" in out and f"wrote {pop / 'report.html'}" in out
    assert (pop / "population.png").read_bytes().startswith(b"\x89PNG")
    return (pop / "report.html").read_text(encoding="utf-8")


def _section(text: str, heading: str) -> str:
    part = text.split(f"<h2>{heading}</h2>", 1)
    assert len(part) == 2, heading
    return part[1].split("<h2>", 1)[0]


def test_the_report_names_every_specimen_and_shows_the_statistics(population, capsys):
    write_population(population)
    text = _report(population, capsys)
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    assert 'src="data:image/png;base64,' in _section(text, "Parameters and fits")
    table = _section(text, "Population")
    for specimen in FACTORS:
        assert f'<td class="text">{specimen}</td>' in table
    summary = pd.read_csv(population / "population_summary.csv")
    stats = _section(text, "Parameter statistics")
    for _, r in summary[~summary["variable"].str.startswith("injury:")].iterrows():
        assert f'<td class="text">{r["variable"]}</td>' in stats
        assert f"<td>{r['mean_ref']:.4g}</td>" in stats and f"<td>{r['sd_ref']:.4g}</td>" in stats
        assert f"<td>{100 * r['cv']:.1f}</td>" in stats
    inside = int(summary["corridor_inside"][~summary["variable"].str.startswith("injury:")].sum())
    against = _section(text, "Corridor against population")
    assert f"<b>{inside} of {len(summary) - 1}</b> corridor-fit parameters" in against
    injury = summary[summary["variable"].str.startswith("injury:")].iloc[0]
    assert f"<td>{injury['corridor_ref']:.1f}</td>" in against
    # the figure's specimens are back-scaled: a specimen with factor 1.08 shows V / 1.08**k
    frame = pd.read_csv(population / "population.csv")
    moment = next(v for v in summary["variable"] if v.endswith("_moment_1"))
    b = frame.set_index("specimen").loc["SYN02"]
    assert b[f"{moment}_ref"] == pytest.approx(b[moment] / 1.08**3)


def test_synthetic_corridors_carry_the_warning(population, capsys):
    write_population(population)
    text = _report(population, capsys)
    warning = text.split('id="provenance-warning"', 1)
    assert len(warning) == 2
    box = warning[1].split("</div>", 1)[0]
    assert "synthetic" in box.lower() and "corridor, SYN01, SYN02" in box


def test_the_identifiability_table_appears_only_with_its_file(population, capsys):
    write_population(population)
    assert "Identifiability per specimen" not in _report(population, capsys)
    pd.DataFrame(
        {
            "variable": ["j1_moment_1", "j1_damping"],
            "unit": ["Nm", "Nms"],
            "corridor_identified": ["no", "no"],
            "corridor_near_spread": [0.61, 0.9],
            "specimens_identified": [2, 0],
            "specimens": [2, 2],
            "specimen_near_spread_median": [0.12, 0.85],
            "specimens_tighter": [2, 1],
        }
    ).to_csv(population / "identifiability_summary.csv", index=False)
    text = _report(population, capsys)
    table = _section(text, "Identifiability per specimen")
    assert '<td class="text">j1_damping</td>' in table and "<td>0.85</td>" in table


def test_a_failed_specimen_still_renders_and_says_so(population, capsys):
    write_population(population, failed=("SYN03",))
    assert not (population / "specimens" / "SYN03").exists()
    text = _report(population, capsys)
    table = _section(text, "Population")
    assert '<td class="text">SYN03</td><td class="text">failed</td><td class="text"></td>' in table
    assert "nan" not in table.lower()
    assert "<b>SYN03</b>: failed: no selected design" in table
    assert '<td class="text">SYN01</td><td class="text">done</td>' in table


def test_members_reports_are_linked_when_present(population, capsys):
    write_population(population)
    assert cli.main(["report", str(population / "specimens" / "SYN01")]) == 0
    table = _section(_report(population, capsys), "Population")
    assert '<a href="specimens/SYN01/report.html">SYN01</a>' in table
    assert '<td class="text">SYN02</td>' in table  # no report of its own: plain text


def test_a_population_refuses_one_runs_options_and_a_missing_summary(population, capsys):
    write_population(population)
    assert cli.main(["report", str(population), "--study", "x.toml"]) == 2
    assert "--study applies to one run" in capsys.readouterr().err
    (population / "population_summary.csv").unlink()
    assert cli.main(["report", str(population)]) == 2
    assert "population_summary.csv: missing" in capsys.readouterr().err


def test_the_figure_draws_back_scaled_values_in_the_reference_bounds(population):
    from pedopt.population import plots

    write_population(population)
    fig = plots.population_figure(population)
    space = open_run(population / "corridor").study.space
    frame = pd.read_csv(population / "population.csv").set_index("specimen")
    top = fig.axes[0]
    assert [t.get_text() for t in top.get_xticklabels()] == [
        f"{n} ({space.units(n)})" for n in space.names
    ]
    for k, specimen in enumerate(FACTORS):  # one scatter per specimen, in population order
        drawn = top.collections[k].get_offsets()[:, 1]
        ref = frame.loc[specimen, [f"{n}_ref" for n in space.names]].to_numpy(float)
        np.testing.assert_allclose(drawn, (ref - space.lower) / (space.upper - space.lower))
    # the small multiples: the corridor fit and each specimen, titled with its NRMS
    titles = [ax.get_title() for ax in fig.axes[1:]]
    assert titles[0].startswith("corridor fit\nNRMS ")
    nrms = 100 * frame.loc["SYN02", "femur_pivot_pad_nrms"]
    assert f"SYN02\nNRMS {nrms:.1f} %" in titles
    assert "SYNTHETIC" in " ".join(t.get_text() for t in fig.texts)


def test_without_a_corridor_fit_the_bounds_are_a_specimens_scaled_back(population):
    from pedopt.population import plots
    from pedopt.population.layout import read_population

    write_population(population)
    manifest = json.loads((population / "population.json").read_text())
    del manifest["corridor_run"]
    (population / "population.json").write_text(json.dumps(manifest))
    frame = pd.read_csv(population / "population.csv")
    frame.loc[frame["specimen"] == "SYN01", "length_factor"] = 1.25
    frame.to_csv(population / "population.csv", index=False)
    pop = read_population(population)
    tables = plots.read_tables(pop)
    lower, upper, units = plots.reference_bounds(tables, plots.open_members(pop))
    space = open_run(population / "specimens" / "SYN01").study.space
    scale = 1.25 ** np.array([EXPONENT[space.units(n)] for n in space.names])
    np.testing.assert_allclose(lower, space.lower / scale)
    np.testing.assert_allclose(upper, space.upper / scale)
    assert units == [space.units(n) for n in space.names]


def test_tables_missing_a_column_are_named_in_one_line(population, capsys):
    write_population(population)
    ident = population / "identifiability_summary.csv"
    ident.write_text("variable,unit,corridor_identified\nj1_damping,Nms,no\n")
    assert cli.main(["report", str(population)]) == 2
    err = capsys.readouterr().err
    assert "identifiability_summary.csv: no column 'corridor_near_spread'" in err
    ident.unlink()
    summary = pd.read_csv(population / "population_summary.csv")
    summary.drop(columns="corridor_ref").to_csv(population / "population_summary.csv", index=False)
    assert cli.main(["report", str(population)]) == 2
    assert "population_summary.csv: no column 'corridor_ref'" in capsys.readouterr().err
