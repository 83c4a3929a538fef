"""The population figure and report: ``pedopt report RUN`` on a ``--per-specimen`` folder.

The fixture is a population directory made by hand: small calibrations of the femur
example (a smaller copy of its quick profile) as the corridor fit and two specimens, the
manifest of :mod:`pedopt.population.layout`, and ``population.csv`` /
``population_summary.csv`` written from the runs by the pipeline's own writer
(:func:`pedopt.population.summary.write_tables`). The specimens' runs are not scaled: their
length factors are stand-ins, applied only to the tables, so that the back-scaled columns
differ from the raw ones as they will in a real population.
"""

from __future__ import annotations

import json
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
from pedopt.population.layout import read_population
from pedopt.population.summary import write_tables
from pedopt.rundir import open_run

EXAMPLE = repo_root() / "examples" / "femur_pivot_pad"
GENERATIONS = 5
"""With a DOE of 32 designs and a population of 16, the quick profile cut down so that one
calibration takes seconds (the test checks the report, not the fit)."""
FACTORS = {"SYN01": 1.0, "SYN02": 1.08}
"""Stand-in length factors of the two specimens (see the module docstring)."""
EXPONENT = {"rad": 0, "Nm": 3, "Nms": 4}
"""Length exponent of each variable unit under equal-stress equal-velocity scaling
(pedopt.similitude: angle 0, moment 3, rotational damping 4)."""
SEEDS = {"corridor": 3, "SYN01": 5, "SYN02": 11}


def _calibrate(example: Path, out: Path, seed: int) -> None:
    s = load_settings("quick", example / "optimise.toml")
    settings = replace(
        s,
        seed=seed,
        doe=replace(s.doe, n_initial=32, batch_size=8, budget=32),
        nsga2=replace(s.nsga2, pop_size=16, n_offsprings=16),
        termination=replace(s.termination, max_generations=GENERATIONS),
    )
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


def write_population(pop: Path, failed: tuple[str, ...] = ()) -> None:
    """population.json as ``optimise --per-specimen`` writes it once its members are done
    (``failed`` specimens with no run), then its tables by the pipeline's own writer."""
    ids = [*FACTORS, *failed]
    specimens = [
        {
            "id": s,
            "run": f"specimens/{s}",
            "inputs": f"inputs/{s}",
            "status": "failed" if s in failed else "done",
            "reason": "the calibration diverged (planted by the test)" if s in failed else "",
            "subject": 320.0 * FACTORS.get(s, 1.1),
            "length_factor": FACTORS.get(s, 1.1),
            "mass_factor": FACTORS.get(s, 1.1) ** 3,
        }
        for s in ids
    ]
    manifest = {
        "kind": "population",
        "study": str(pop.parent / "example" / "study.toml"),
        "segment": "femur",
        "configurations": ["femur_pivot_pad"],
        "specimen_dir": str(EXAMPLE / "specimens"),
        "basis": "length",
        "reference": 320.0,
        "reference_unit": "mm",
        "reference_source": "stated by the test",
        "measurement_uncertainty": 0.05,
        "specimens": specimens,
        "corridor_run": {"run": "corridor", "status": "done", "reason": ""},
    }
    (pop / "population.json").write_text(json.dumps(manifest, indent=1))
    space = open_run(pop / "corridor").study.space
    units = {n: space.units(n) for n in space.names}
    write_tables(read_population(pop), units, ["femur_pivot_pad"])


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """The members' runs, calibrated once: ROOT/pop/{corridor, specimens/<id>}."""
    root = tmp_path_factory.mktemp("population")
    example = root / "example"
    example.mkdir()
    for name in ("model.toml", "rig.toml", "study.toml", "optimise.toml"):
        shutil.copy(EXAMPLE / name, example / name)
    shutil.copytree(EXAMPLE / "corridors", example / "corridors")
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
    about = _section(text, "Summary")
    assert "320.0 mm (stated by the test)" in about and "+- 0.05 x each curve&#x27;s peak" in about
    table = _section(text, "Population")
    for specimen in FACTORS:
        assert f'<td class="text">{specimen}</td>' in table
    summary = pd.read_csv(population / "population_summary.csv")
    stats = _section(text, "Parameter statistics")
    for _, r in summary[~summary["variable"].str.startswith("injury:")].iterrows():
        assert f'<td class="text">{r["variable"]}</td>' in stats
        assert f"<td>{r['mean_ref']:.4g}</td>" in stats and f"<td>{r['sd_ref']:.4g}</td>" in stats
        assert f"<td>{100 * r['cv']:.1f}</td>" in stats
    variables = summary[~summary["variable"].str.startswith("injury:")]
    inside = int((variables["corridor_inside"] == "yes").sum())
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
    row = table.split('<td class="text">SYN03</td><td class="text">failed</td>', 1)
    assert len(row) == 2 and "<td>&ndash;</td>" in row[1].split("</tr>", 1)[0]  # no f1
    assert "nan" not in table.lower()
    assert "<b>SYN03</b>: failed: the calibration diverged (planted by the test)" in table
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
