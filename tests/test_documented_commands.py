"""Every command line the README, the docs pages and the ``--help`` texts show is run here.

:data:`CASES` is the list of command lines this module runs (in-process, through
:func:`pedopt.cli.main`). ``test_every_documented_option_is_run`` reads the fenced
blocks of README.md and of every page under docs/, and every ``--help`` text, and fails
when a documented ``pedopt`` command or option is not among them: documenting a command
without a test fails ``make test``. The ``make`` lines of the same blocks are parsed
against the Makefile (each target and variable must exist there). Expensive runs (one
quick calibration, a handful of tiny ones) are made once per module and shared by the
cases that read them.

The failure modes of the command line (bad files, unwritable outputs) are tested
here too; those of ``optimise`` (Ctrl-C, full disk, finished runs) are in
``test_optimise.py`` and the unreachable scheduler in ``test_parallel.py``.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tomli_w

from pedopt import cli
from pedopt.config import load_toml, repo_root
from pedopt.corridors import load_corridor
from pedopt.optimise.driver import Run
from pedopt.optimise.settings import load_settings

README = repo_root() / "README.md"
DOC_PAGES = (README, *sorted((repo_root() / "docs").rglob("*.md")))
"""Every text whose fenced command lines are checked: the README and the user guide."""
OPTION = re.compile(r"--[a-z][a-z0-9-]*")
WITH_ACTIONS = ("model", "corridors")  # commands whose second word is an action


# ------------------------------------------------------------------ running commands
@dataclass(frozen=True)
class Result:
    status: int
    out: str
    err: str


def pedopt(argv: list[str]) -> Result:
    """``pedopt ARGV`` in this process: exit status and what it printed."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = cli.main(argv)
        except SystemExit as exc:  # argparse: --help, usage errors
            status = exc.code if isinstance(exc.code, int) else 1
    return Result(status, out.getvalue(), err.getvalue())


@contextlib.contextmanager
def ctrl_c_after_first_checkpoint() -> Iterator[None]:
    """Press Ctrl-C (a real SIGINT to this process) once the first checkpoint is written."""
    real = Run.save_checkpoint

    def save_then_interrupt(self: Run) -> None:
        real(self)
        os.kill(os.getpid(), signal.SIGINT)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Run, "save_checkpoint", save_then_interrupt)
        yield


@dataclass(frozen=True)
class Case:
    """One command line (``{name}`` fields filled from the module's paths) and its check."""

    argv: str
    check: Callable[[dict[str, Path], Result], None] | None = None
    status: int = 0
    during: Callable[[], contextlib.AbstractContextManager[None]] | None = None

    def words(self, values: Mapping[str, str]) -> list[str]:
        return shlex.split(self.argv.format_map(values))


class _AnyValue(dict):
    """Fills every field with a placeholder: enough to read a case's command and options."""

    def __missing__(self, key: str) -> str:
        return "VALUE"


def values(paths: dict[str, Path]) -> dict[str, str]:
    """The fields of the command lines: the module's paths, and the quick run's selection."""
    out = {k: str(v) for k, v in paths.items()}
    selected = paths["quick"] / "selected.json"
    if selected.is_file():
        out["selected_eval"] = str(json.loads(selected.read_text())["eval"])
    return out


# ------------------------------------------------------------------ checks
def front(run_dir: Path) -> pd.DataFrame:
    return pd.read_csv(run_dir / "pareto.csv")


def same_front_as_tiny(name: str) -> Callable[[dict[str, Path], Result], None]:
    def check(p: dict[str, Path], r: Result) -> None:
        pd.testing.assert_frame_equal(front(p[name]), front(p["tiny"]))
        evals = pd.read_csv(p[name] / "evaluations.csv")
        pd.testing.assert_frame_equal(evals, pd.read_csv(p["tiny"] / "evaluations.csv"))

    return check


def check_model_text(p: dict[str, Path], r: Result) -> None:
    assert r.out.startswith("leg: 4 bodies, total ") and "29 decision variables" in r.out
    rigs = re.findall(r"^  (leg_\w+): rig ", r.out, flags=re.M)
    assert rigs == ["leg_proximal_third", "leg_mid_span", "leg_distal_third"]


def check_model_json(p: dict[str, Path], r: Result) -> None:
    data = json.loads(r.out)
    assert len(data["variables"]) == 29 and len(data["bodies"]) == 4
    assert set(data["rigs"]) == {"leg_proximal_third", "leg_mid_span", "leg_distal_third"}


def check_corridor_check(p: dict[str, Path], r: Result) -> None:
    names = sorted(line.split()[2] for line in r.out.splitlines() if line.startswith("OK  "))
    assert names == sorted(c.stem for c in (repo_root() / "corridors").glob("*_*.csv"))


def check_show_all(p: dict[str, Path], r: Result) -> None:
    rows = [line.split()[0] for line in r.out.splitlines() if line.startswith(("leg_", "thigh_"))]
    assert len(rows) == 5 and "RECONSTRUCTED" in r.out


def check_show_one(p: dict[str, Path], r: Result) -> None:
    rows = [line for line in r.out.splitlines() if line.startswith(("leg_", "thigh_"))]
    assert [row.split()[0] for row in rows] == ["leg_mid_span"]


def check_import(p: dict[str, Path], r: Result) -> None:
    c = load_corridor(p["mine"] / "leg_mid_span.csv")
    assert c.provenance == "digitized" and c.risk50_moment_Nm == 291.0
    assert c.bottoming_out_mm == 24.0
    assert "replaced the existing reconstructed corridor leg_mid_span" in r.out


def check_import_curves(p: dict[str, Path], r: Result) -> None:
    """The side-by-side file gives the corridor the three files of "corridors import" give."""
    one, three = (load_corridor(d / "leg_mid_span.csv") for d in (p["tmp"] / "wide", p["mine"]))
    for field in ("x", "mean", "lower", "upper"):
        np.testing.assert_array_equal(getattr(one, field), getattr(three, field))
    assert f"read lower: {p['tmp'] / 'all.csv'} (dataset 'Lower')" in r.out


def check_mine(p: dict[str, Path], r: Result) -> None:
    ok = {line.split()[2]: line.split()[3] for line in r.out.splitlines() if line.startswith("OK")}
    assert ok["leg_mid_span"] == "provenance=digitized"
    assert ok["leg_distal_third"] == "provenance=reconstructed"


def check_built(p: dict[str, Path], r: Result) -> None:
    c = load_corridor(p["tmp"] / "built" / "leg_mid_span.csv")
    assert c.provenance == "built" and c.build["method"] == "arclength"
    assert len(c.build["specimens"]) == 10


def check_femur_built(p: dict[str, Path], r: Result) -> None:
    c = load_corridor(p["tmp"] / "femur_built" / "femur_pivot_pad.csv")
    assert (c.segment, c.location, c.provenance, c.kind) == (
        "femur",
        "mid_span",
        "synthetic",
        "force vs deflection",
    )
    assert c.build["reference"]["basis"] == "length"


def check_unscaled(p: dict[str, Path], r: Result) -> None:
    c = load_corridor(p["tmp"] / "unscaled" / "leg_mid_span.csv")
    assert c.build["reference"]["basis"] == "none"
    assert all(s["scale_factor"] == 1.0 for s in c.build["specimens"])


def check_femur_model(p: dict[str, Path], r: Result) -> None:
    assert "femur: 5 bodies" in r.out and "12 decision variables" in r.out
    assert "antero-posterior" in r.out and "pivots, three-point" in r.out


def check_scaled_femur(p: dict[str, Path], r: Result) -> None:
    assert r.out.startswith("lambda_L 1.05567, lambda_m 1.17647 ")
    from pedopt.model.segment import load_segment
    from pedopt.sim.rig import load_rig_spec

    model = load_segment(p["tmp"] / "scaled" / "model.toml")
    assert model.raw["scaled_from"]["subject_data"]["id"] == "SYN03"
    assert abs(model.total_mass_kg - 0.8) < 1e-12
    assert load_rig_spec(p["tmp"] / "scaled" / "rig.toml").raw["scaled_from"]["basis"] == "mass"


def check_scaled_leg(p: dict[str, Path], r: Result) -> None:
    from pedopt.model.segment import load_segment

    model = load_segment(p["tmp"] / "scaled" / "leg.toml")
    assert model.raw["scaled_from"]["reference_source"] == "--reference-length-mm"
    assert abs(model.length_m() - 0.390 * load_segment("leg").length_m() / 0.3688) < 1e-12


def check_femur_run(p: dict[str, Path], r: Result) -> None:
    assert (p["femur_run"] / "pareto.csv").is_file()
    assert "fitting 1 of 1 femur configurations" in r.err


def check_femur_injury(p: dict[str, Path], r: Result) -> None:
    rows = pd.read_csv(p["femur_run"] / "injury.csv")
    assert rows["configuration"].tolist() == ["femur_pivot_pad"]


def check_validated(name: str, schreiber: bool) -> Callable[[dict[str, Path], Result], None]:
    """Schreiber et al.'s whole-leg ratio is named for a leg run only, never for a femur."""

    def check(p: dict[str, Path], r: Result) -> None:
        assert f"{name}: peak" in r.out and "target" in r.out
        assert ("Schreiber" in r.out) is schreiber, r.out

    return check


def check_png(name: str) -> Callable[[dict[str, Path], Result], None]:
    def check(p: dict[str, Path], r: Result) -> None:
        assert (p["tmp"] / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    return check


def check_simulate_default(p: dict[str, Path], r: Result) -> None:
    assert r.out.startswith("design 0: ok, peak segment moment ")
    assert "simulated 1 design(s) of leg_mid_span (Table 4 design" in r.out


def check_simulate_all_options(p: dict[str, Path], r: Result) -> None:
    hist = pd.read_csv(p["tmp"] / "histories.csv")
    assert sorted(hist["design"].unique()) == [0, 1, 2]
    # --speed 1.2 m/s over the 42 mm of travel takes 35 ms; the corridor's 1.5 m/s 28 ms
    assert hist.loc[hist["design"] == 0, "time_s"].max() > 0.042 / 1.3
    assert np.allclose(np.diff(hist.loc[hist["design"] == 0, "time_s"]), 2e-4)  # the interval
    assert "moment_filtered_cfc180_Nm" in hist.columns
    assert "at dt = 2e-05 s" in r.out
    check_png("curve.png")(p, r)
    # --cfc draws the filtered moment over the raw one: not the figure of --cfc 0
    raw = p["tmp"] / "curve-raw.png"
    argv = ["simulate", "leg", "--location", "mid_span", "--params", str(p["tmp"] / "designs.csv")]
    assert (
        pedopt([*argv, "--dt", "2e-5", "--speed", "1.2", "--cfc", "0", "--plot", str(raw)]).status
        == 0
    )
    assert (p["tmp"] / "curve.png").read_bytes() != raw.read_bytes()


def check_simulate_selected(p: dict[str, Path], r: Result) -> None:
    assert f"({p['quick']}/selected.json)" in r.out


def check_quick(p: dict[str, Path], r: Result) -> None:
    run = p["quick"]
    assert load_toml(run / "config.toml")["settings"]["seed"] == 11
    assert json.loads((run / "manifest.json").read_text())["seed"] == 11
    for name in ("pareto.csv", "selected.json", "injury.csv", "report.html", "fits.png"):
        assert (run / name).is_file(), name
    assert "pedopt: leg calibration (quick profile, seed 11)" in r.err
    assert re.search(r"^report: .*report\.html$", r.out, re.M)


def check_tiny(p: dict[str, Path], r: Result) -> None:
    lines = [x for x in r.err.splitlines() if x.startswith("pedopt: NSGA-II generation")]
    assert len(lines) == 2  # --progress-interval 0: one per generation
    assert "best f1" in lines[0] and "elapsed" in lines[0]
    assert not (p["tiny"] / "report.html").exists()  # --no-report


def check_seed8(p: dict[str, Path], r: Result) -> None:
    assert load_toml(p["seed8"] / "config.toml")["settings"]["seed"] == 8
    assert json.loads((p["seed8"] / "manifest.json").read_text())["seed"] == 8
    X8 = pd.read_csv(p["seed8"] / "doe.csv")
    X7 = pd.read_csv(p["tiny"] / "doe.csv")
    assert not np.allclose(X8.iloc[:, 1:30].to_numpy(), X7.iloc[:, 1:30].to_numpy())
    assert not any(x.startswith("pedopt: DOE") for x in r.err.splitlines())  # --progress never


def check_interrupted(p: dict[str, Path], r: Result) -> None:
    last = r.err.strip().splitlines()[-1]
    assert last.startswith("pedopt: interrupted after DOE batch 0 (8 evaluations)")
    assert last.endswith(
        f"resume with: pedopt optimise leg --resume {p['stopped']} --profile quick "
        f"--config {p['tiny_toml']} --no-report"
    )
    assert not (p["stopped"] / "pareto.csv").exists()


def check_resumed(p: dict[str, Path], r: Result) -> None:
    assert "pedopt: resuming the DOE at batch 1 (8 evaluations)" in r.err
    same_front_as_tiny("stopped")(p, r)


def check_seed_refused(p: dict[str, Path], r: Result) -> None:
    assert r.err.strip() == (
        f"pedopt: error: refusing to resume {p['quick']}: the configuration changed: "
        "settings.seed: 11 -> 12"
    )


def check_complete(p: dict[str, Path], r: Result) -> None:
    assert f"{p['quick']} is complete (stopped: max_generations (4)); nothing was changed" in r.err


def check_forced(p: dict[str, Path], r: Result) -> None:
    n = json.loads((p["tiny"] / "manifest.json").read_text())["evaluations"]
    assert f"pedopt: the search is complete ({n} evaluations); writing the outputs" in r.err
    assert f"{n} designs evaluated" in r.out


def check_mine_run(p: dict[str, Path], r: Result) -> None:
    config = load_toml(p["mine-run"] / "config.toml")
    assert config["corridors"]["leg_mid_span"] == "digitized"
    assert Path(config["corridor_dir"]) == p["mine"]


def check_unreachable(p: dict[str, Path], r: Result) -> None:
    assert r.err.startswith("pedopt: error: cannot reach the Dask scheduler at tcp://127.0.0.1:1")
    assert len(r.err.strip().splitlines()) == 1
    assert not p["unreachable"].exists()


def check_injury(p: dict[str, Path], r: Result) -> None:
    table = pd.read_csv(p["quick"] / "injury.csv")
    assert set(table["configuration"]) == {"leg_proximal_third", "leg_mid_span", "leg_distal_third"}
    assert f"wrote {p['quick'] / 'injury.csv'}" in r.out


def check_injury_all(p: dict[str, Path], r: Result) -> None:
    table = pd.read_csv(p["quick"] / "injury.csv")
    assert set(table["eval"]) >= set(front(p["quick"])["eval"])


def check_export_json(p: dict[str, Path], r: Result) -> None:
    path = Path(r.out.split("wrote ")[1].strip())
    data = json.loads(path.read_text())
    selected = json.loads((p["quick"] / "selected.json").read_text())
    assert path.parent == p["quick"] and f"eval{selected['eval']}" in path.name
    assert data and path.suffix == ".json"


def check_export_madymo(p: dict[str, Path], r: Result) -> None:
    root = ET.parse(p["tmp"] / "design.xml").getroot()
    names = [e.get("NAME") for e in root.iter() if e.get("NAME")]
    assert "leg_mid_restraint_load" in names


def check_report(p: dict[str, Path], r: Result) -> None:
    html = (p["tmp"] / "r.html").read_text()
    assert html.lstrip().lower().startswith("<!doctype html") and "data:image/png;base64" in html


def check_help(p: dict[str, Path], r: Result) -> None:
    assert r.out.startswith("usage: pedopt")


def check_bench_help(p: dict[str, Path], r: Result) -> None:
    assert "--all" in r.out and "--no-optimisation" in r.out and "--uncertainty" in r.out


def usage_error(command: str, fragment: str) -> Callable[[dict[str, Path], Result], None]:
    """argparse's refusal, as one line that points at --help."""

    def check(p: dict[str, Path], r: Result) -> None:
        assert r.err == f"pedopt {command}: error: {fragment} (see pedopt {command} --help)\n"

    return check


def refused(*fragments: str) -> Callable[[dict[str, Path], Result], None]:
    def check(p: dict[str, Path], r: Result) -> None:
        lines = r.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("pedopt: error: "), r.err
        for fragment in fragments:
            assert fragment.format_map(values(p)) in lines[0], lines[0]

    return check


def _uncertainty_tables(run: Path) -> dict[str, pd.DataFrame]:
    from pedopt.uncertainty import files

    folder = run / files.FOLDER
    missing = [n for n in files.OUTPUTS if not (folder / n).is_file()]
    assert not missing, missing
    return {n: pd.read_csv(folder / n) for n in files.TABLES}


def check_uncertainty(p: dict[str, Path], r: Result) -> None:
    tables = _uncertainty_tables(p["quick"])
    config = json.loads((p["quick"] / "uncertainty" / "config.json").read_text())["settings"]
    assert (config["seeds"], config["seed"], config["delta_f1"]) == (2, 3, 0.01)
    assert (config["corridor_scatter"], config["risk_spread"]) == ("none", "se")
    seeds = tables["seeds.csv"]
    assert len(seeds) == 2 and 11 in set(seeds["seed"])
    ident = tables["identifiability.csv"]
    assert ident["truth_unit"].notna().all()  # --truth: the selected design itself
    assert "leg injury moments" in r.out
    # --corridor-scatter none: the nominal corridors only, the selected design's own moment
    assert len(re.findall(r"corridors (\d+)-\1,", r.out)) == 3, r.out
    assert (p["quick"] / "report.html").read_text().count("Uncertainty of the injury") == 1


def check_uncertainty_resumed(p: dict[str, Path], r: Result) -> None:
    assert "wrote " in r.out
    assert len(_uncertainty_tables(p["quick"])["seeds.csv"]) == 2  # its own settings kept


def check_uncertainty_reuse(p: dict[str, Path], r: Result) -> None:
    tables = _uncertainty_tables(p["tiny"])
    assert 8 in set(tables["seeds.csv"]["seed"])  # the --reuse run, not calibrated again
    sobol = tables["sobol.csv"]
    assert set(sobol["method"]) == {"surrogate"} and sobol["q2"].notna().all()
    assert len(tables["corridor_scatter.csv"]) > 0


def check_impact_table4(p: dict[str, Path], r: Result) -> None:
    targets = pd.read_csv(p["tmp"] / "impact-t4" / "targets.csv")
    assert set(targets["label"]) == {"table4"} and "report.html" in r.out


def check_impact_ridge(p: dict[str, Path], r: Result) -> None:
    page = (p["tmp"] / "impact-ridge" / "report.html").read_text()
    assert "sharp lower ridge" in page and "lower stiffener" not in page


def check_impact_front(p: dict[str, Path], r: Result) -> None:
    targets = pd.read_csv(p["tmp"] / "impact-front" / "targets.csv")
    # one batch: every front member of the leg run against the thigh's Table 4 design
    evals = sorted({int(label.rsplit(" ", 1)[1]) for label in targets["label"]})
    assert evals == sorted(front(p["quick"])["eval"].astype(int)), evals
    assert all(label.startswith("thigh table4 / leg ") for label in targets["label"])


TINY = "--config {tiny_toml} --profile quick"
CASES: dict[str, Case] = {
    # -- inspection
    "model show": Case("model show leg", check_model_text),
    "model show --json": Case("model show leg --json", check_model_json),
    "corridors check": Case("corridors check --dir {shipped}", check_corridor_check),
    "corridors show": Case("corridors show", check_show_all),
    "corridors show NAME": Case("corridors show leg_mid_span --dir {shipped}", check_show_one),
    "corridors import": Case(
        "corridors import --configuration leg_mid_span --average {tmp}/avg.csv "
        "--upper {tmp}/up.csv --lower {tmp}/low.csv --risk50 291 --bottoming-out-mm 24 "
        "--citation 'test: resampled from the shipped corridor' --out-dir {mine}",
        check_import,
    ),
    "corridors import --curves": Case(
        "corridors import --configuration leg_mid_span --curves {tmp}/all.csv --datasets "
        "Mean,Upper,Lower --risk50 291 --bottoming-out-mm 24 --citation 'test: resampled "
        "from the shipped corridor' --out-dir {tmp}/wide",
        check_import_curves,
    ),
    "corridors check imported": Case("corridors check --dir {mine}", check_mine),
    "corridors build own configuration": Case(
        "corridors build --specimens {femur_specimens} --configuration femur_pivot_pad "
        "--segment femur --location mid_span --ram-position 0.5 --quantity force "
        "--abscissa deflection --reference-length-mm 320 --method pointwise --failure-moment 450 "
        "--bottoming-out-mm 0 --ram-speed-m-s 1.0 --synthetic --citation 'example curves' "
        "--out-dir {tmp}/femur_built",
        check_femur_built,
    ),
    "corridors build unscaled": Case(
        "corridors build --specimens {tmp}/specimens --configuration leg_mid_span "
        "--no-scaling --citation 'synthetic test curves' --out-dir {tmp}/unscaled",
        check_unscaled,
    ),
    "model scale": Case(
        "model scale {femur_model} --mass-kg 0.8 --subject-id SYN03 --out "
        "{tmp}/scaled/model.toml --rig {femur_rig} --rig-out {tmp}/scaled/rig.toml",
        check_scaled_femur,
    ),
    "model scale --length-mm": Case(
        "model scale {leg_model} --length-mm 390 --reference-length-mm 368.8 "
        "--out {tmp}/scaled/leg.toml",
        check_scaled_leg,
    ),
    "model show --study": Case(
        "model show --study {femur_study} --corridors {femur_corridors}", check_femur_model
    ),
    "simulate --study": Case(
        "simulate --study {femur_study} --corridors {femur_corridors} "
        "--configuration femur_pivot_pad --plot {tmp}/femur.png",
        check_png("femur.png"),
    ),
    "optimise --study": Case(
        "optimise --study {femur_study} --corridors {femur_corridors} --config {femur_tiny} "
        "--out {femur_run} --no-report --progress never",
        check_femur_run,
    ),
    "injury --study": Case("injury {femur_run} --study {femur_study}", check_femur_injury),
    "validate": Case("validate {femur_run}", check_validated("femur_pivot_pad", schreiber=False)),
    "validate every option": Case(
        "validate {quick} --design all --speed 0.02",
        check_validated("leg_mid_span", schreiber=True),
    ),
    "corridors build": Case(
        "corridors build --specimens {tmp}/specimens --configuration leg_mid_span "
        "--method arclength --reference-mass-kg 75 --reference-description 'test reference' "
        "--citation 'synthetic test curves' --out-dir {tmp}/built",
        check_built,
    ),
    "corridors plot": Case(
        "corridors plot --dir {shipped} --out {tmp}/corridors.png", check_png("corridors.png")
    ),
    # -- simulation
    "simulate": Case("simulate leg --location mid_span", check_simulate_default),
    "simulate every option": Case(
        "simulate leg --location mid_span --params {tmp}/designs.csv --dt 2e-5 --speed 1.2 "
        "--output-interval 2e-4 --out {tmp}/histories.csv --plot {tmp}/curve.png --cfc 180",
        check_simulate_all_options,
    ),
    "simulate selected.json": Case(
        "simulate leg --location mid_span --params {quick}/selected.json", check_simulate_selected
    ),
    # -- calibration: one quick run with everything after it, tiny runs for the options
    "optimise quick": Case(
        "optimise leg --profile quick --seed 11 --out {quick} --progress never", check_quick
    ),
    "optimise tiny": Case(
        f"optimise leg {TINY} --out {{tiny}} --no-report --progress always --progress-interval 0",
        check_tiny,
    ),
    "optimise --seed": Case(
        f"optimise leg {TINY} --seed 8 --out {{seed8}} --no-report --progress never", check_seed8
    ),
    "optimise interrupted": Case(
        f"optimise leg {TINY} --out {{stopped}} --no-report",
        check_interrupted,
        status=130,
        during=ctrl_c_after_first_checkpoint,
    ),
    "optimise --resume": Case(
        f"optimise leg --resume {{stopped}} {TINY} --no-report", check_resumed
    ),
    "optimise --resume other seed": Case(
        "optimise leg --resume {quick} --profile quick --seed 12", check_seed_refused, status=2
    ),
    "optimise --resume finished": Case(
        "optimise leg --resume {quick} --profile quick --seed 11", check_complete
    ),
    "optimise --resume --force": Case(
        f"optimise leg --resume {{tiny}} {TINY} --force --no-report", check_forced
    ),
    "optimise --jobs 2": Case(
        f"optimise leg {TINY} --jobs 2 --out {{jobs2}} --no-report", same_front_as_tiny("jobs2")
    ),
    "optimise --scheduler local:2": Case(
        f"optimise leg {TINY} --scheduler local:2 --out {{dask}} --no-report",
        same_front_as_tiny("dask"),
    ),
    "optimise --scheduler tcp": Case(
        "optimise leg --profile quick --scheduler tcp://127.0.0.1:1 --connect-timeout 1 "
        "--out {unreachable}",
        check_unreachable,
        status=2,
    ),
    "optimise --corridors": Case(
        f"optimise leg --corridors {{mine}} {TINY} --out {{mine-run}} --no-report", check_mine_run
    ),
    # -- after a run
    "injury": Case("injury {quick}", check_injury),
    "injury --design all": Case("injury {quick} --design all", check_injury_all),
    "export json": Case("export {quick} --format json", check_export_json),
    "export madymo": Case(
        "export {quick} --design {selected_eval} --format madymo --out {tmp}/design.xml",
        check_export_madymo,
    ),
    "report": Case("report {quick} --out {tmp}/r.html", check_report),
    # -- help
    "help": Case("--help", check_help),
    "bench --help": Case("bench --help", check_bench_help),
    # -- bad input: one line, exit status 2
    "params empty": Case(
        "simulate leg --location mid_span --params {tmp}/empty.csv",
        refused("--params {tmp}/empty.csv: the file is empty; expected a header"),
        status=2,
    ),
    "params header only": Case(
        "simulate leg --location mid_span --params {tmp}/header.csv",
        refused("the file has a header but no designs; expected one design per row"),
        status=2,
    ),
    "params nan": Case(
        "simulate leg --location mid_span --params {tmp}/nan.csv",
        refused("design 1, variable prox_moment_2 = nan; expected a finite value in ["),
        status=2,
    ),
    "bad --dt": Case(
        "simulate leg --location mid_span --dt 1e-3",
        refused("--dt 0.001: expected a time step in (0, 0.0001] s"),
        status=2,
    ),
    "bad --speed": Case(
        "simulate leg --location mid_span --speed 1e-9",
        refused("--speed 1e-09 m/s over 42 mm with --dt 1e-05 s needs 4.2e+12 time steps"),
        status=2,
    ),
    "bad --cfc": Case(
        "simulate leg --location mid_span --cfc 5000 --plot {tmp}/never.png",
        refused("--cfc 5000: expected an SAE J211 class (60, 180, 600, 1000) or 0 (raw)"),
        status=2,
    ),
    "optimise --out inside a file": Case(
        "optimise leg --profile quick --out {tmp}/empty.csv/run",
        refused("{tmp}/empty.csv is a file, so nothing can be written inside it"),
        status=2,
    ),
    "simulate --out inside a file": Case(
        "simulate leg --location mid_span --out {tmp}/empty.csv/h.csv",
        refused("--out {tmp}/empty.csv/h.csv: {tmp}/empty.csv is a file"),
        status=2,
    ),
    "export --out inside a file": Case(
        "export {quick} --format json --out {tmp}/empty.csv/x.json",
        refused("--out {tmp}/empty.csv/x.json: {tmp}/empty.csv is a file"),
        status=2,
    ),
    "report --out inside a file": Case(
        "report {quick} --out {tmp}/empty.csv/r.html",
        refused("--out {tmp}/empty.csv/r.html: {tmp}/empty.csv is a file"),
        status=2,
    ),
    "bad --seed": Case(
        "optimise leg --seed -3",
        usage_error(
            "optimise", "argument --seed: -3: expected an integer in [0, 9223372036854775807]"
        ),
        status=2,
    ),
    "bad --jobs": Case(
        "optimise leg --jobs 0",
        usage_error("optimise", "argument --jobs: 0: expected an integer >= 1"),
        status=2,
    ),
    "bad --travel-factor": Case(
        "injury {quick} --travel-factor nan",
        usage_error("injury", "argument --travel-factor: nan: expected a number > 0"),
        status=2,
    ),
    # -- impact: 2 ms strikes (a 35 ms one is the bench's; make impact is parsed only)
    "impact": Case("impact --duration 2 --no-plots --out {tmp}/impact-t4", check_impact_table4),
    "impact --sharp-lower-ridge": Case(
        "impact --sharp-lower-ridge --duration 2 --no-plots --out {tmp}/impact-ridge",
        check_impact_ridge,
    ),
    "impact --leg --design all": Case(
        "impact --leg {quick} --design all --duration 2 --no-plots --out {tmp}/impact-front",
        check_impact_front,
    ),
    # -- uncertainty: after the runs it reads (it adds uncertainty/ to them)
    "uncertainty": Case(
        "uncertainty {quick} --profile quick --seeds 2 --delta-f1 0.01 --seed 3 "
        "--corridor-scatter none --risk-spread se --jobs 2 --truth {quick}/selected.json",
        check_uncertainty,
    ),
    "uncertainty --resume": Case("uncertainty {quick} --resume", check_uncertainty_resumed),
    "uncertainty --reuse": Case(
        "uncertainty {tiny} --profile quick --seeds 2 --reuse {seed8} --corridor-scatter "
        "sampled --corridor-samples 1 --sobol-method surrogate --sobol-n-base 64 "
        "--scheduler local:2",
        check_uncertainty_reuse,
    ),
}
SHARED = (
    "corridors import",
    "optimise quick",
    "optimise tiny",
    "optimise --seed",
    "optimise interrupted",
    "optimise --study",
)
"""Run once by the module fixture (others read their output), then checked like the rest."""


# ------------------------------------------------------------------ module fixture
def _tiny_config(path: Path) -> None:
    """The quick profile cut to 8 DOE designs and 2 generations of 8 (24 evaluations)."""
    table = load_settings("quick").to_dict()
    table.pop("profile")
    table["doe"] |= {"n_initial": 8, "batch_size": 4, "budget": 8}
    table["nsga2"] |= {"pop_size": 8, "n_offsprings": 8}
    table["termination"] |= {"max_generations": 2, "max_evaluations": 40}
    path.write_text(tomli_w.dumps({"quick": table}))


def _digitised_curves(tmp: Path) -> None:
    """x,y files as WebPlotDigitizer writes them, from the shipped mid-span corridor."""
    c = pd.read_csv(repo_root() / "corridors" / "leg_mid_span.csv")
    picked = c.iloc[::3]  # fewer points, as a hand digitisation has
    for name, column in (("avg", "mean_Nm"), ("up", "upper_Nm"), ("low", "lower_Nm")):
        picked[["deflection_mm", column]].to_csv(tmp / f"{name}.csv", index=False, header=False)
    # the same three as WebPlotDigitizer's 'Export all' writes them: names over X,Y pairs
    rows = ["Mean,,Upper,,Lower,", "X,Y,X,Y,X,Y,"]
    for _, row in picked.iterrows():
        d = f"{row['deflection_mm']}"
        rows.append(f"{d},{row['mean_Nm']},{d},{row['upper_Nm']},{d},{row['lower_Nm']},")
    (tmp / "all.csv").write_text("\n".join(rows) + "\n")


def _design_files(tmp: Path) -> None:
    from pedopt.study import load_study

    space = load_study("leg").space
    X = np.vstack([space.table4(), space.midpoint(), space.midpoint()])
    X[2] = space.lower + 0.25 * (space.upper - space.lower)
    frame = pd.DataFrame(X, columns=space.names)
    frame.to_csv(tmp / "designs.csv", index=False)
    frame.iloc[:0].to_csv(tmp / "header.csv", index=False)
    (tmp / "empty.csv").write_text("")
    bad = frame.copy()
    bad.loc[1, "prox_moment_2"] = np.nan
    bad.to_csv(tmp / "nan.csv", index=False)


@pytest.fixture(scope="module")
def paths(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("documented")
    p = {name: tmp / name for name in ("quick", "tiny", "seed8", "stopped", "jobs2", "dask")}
    p |= {name: tmp / name for name in ("mine-run", "unreachable")}
    p |= {"tmp": tmp, "shipped": repo_root() / "corridors", "tiny_toml": tmp / "tiny.toml"}
    p["mine"] = tmp / "mine"
    shutil.copytree(p["shipped"], p["mine"])
    _tiny_config(p["tiny_toml"])
    _digitised_curves(tmp)
    _design_files(tmp)
    from synthetic_specimens import specimen_set, write_specimens

    curves, masses, _ = specimen_set(seed=5, y_cov=0.05)
    write_specimens(tmp / "specimens", curves, masses)
    femur = repo_root() / "examples" / "femur_pivot_pad"
    p["femur_study"] = femur / "study.toml"
    p["femur_model"], p["femur_rig"] = femur / "model.toml", femur / "rig.toml"
    p["leg_model"] = repo_root() / "configs" / "leg.toml"
    p["femur_corridors"] = femur / "corridors"
    p["femur_run"] = tmp / "femur-run"
    p["femur_tiny"] = tmp / "femur_tiny.toml"
    p["femur_specimens"] = tmp / "femur_specimens"
    shutil.copytree(femur / "specimens", p["femur_specimens"])
    meta = p["femur_specimens"] / "metadata.csv"  # add the lengths the length basis needs
    rows = meta.read_text().splitlines()
    meta.write_text("\n".join([rows[0]] + [r.replace(",,", ",320,", 1) for r in rows[1:]]) + "\n")
    _tiny_config(p["femur_tiny"])
    return p


@pytest.fixture(scope="module")
def shared(paths: dict[str, Path]) -> dict[str, Result]:
    return {name: _run(CASES[name], paths) for name in SHARED}


def _run(case: Case, paths: dict[str, Path]) -> Result:
    with case.during() if case.during else contextlib.nullcontext():
        return pedopt(case.words(values(paths)))


SLOW = ("uncertainty", "uncertainty --resume", "uncertainty --reuse")
"""Whole uncertainty analyses (a minute or more each): run by make test-all."""


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in CASES]
)
def test_documented_command(name: str, paths: dict[str, Path], shared: dict[str, Result]) -> None:
    case = CASES[name]
    result = shared[name] if name in shared else _run(case, paths)
    assert result.status == case.status, (result.status, result.err[-2000:])
    assert "Traceback" not in result.err
    if case.check is not None:
        case.check(paths, result)


# ------------------------------------------------------------------ the README is covered
def _fenced_blocks(text: str) -> list[str]:
    # an indented fence (inside a list item) counts too: its commands are shown all the same
    return re.findall(r"^[ \t]*```[^\n]*\n(.*?)^[ \t]*```", text, flags=re.M | re.S)


def command_lines(text: str) -> list[str]:
    """``pedopt ...`` lines of a text: comments dropped, continuation lines joined.

    A line continues the previous command when that ends in a backslash or when it
    is indented (the README's wrapped synopsis, a --help example's next line).
    """
    lines: list[str] = []
    open_line = False
    for raw in text.splitlines():
        line = re.sub(r"\s#\s.*$", "", raw).rstrip()
        words = line.split()
        if words and words[0] == "pedopt":
            lines.append(line.strip())
            open_line = True
        elif open_line and words and (lines[-1].endswith("\\") or raw[:1].isspace()):
            lines[-1] = lines[-1].rstrip("\\").rstrip() + " " + line.strip()
        else:
            open_line = False
    return [line.rstrip("\\").strip() for line in lines]


def usage(words: list[str]) -> set[tuple[str, str]]:
    """(command, option) pairs of one command line, as words after ``pedopt``.

    ``corridors check|show`` yields both actions; a command's bare use is the
    option ``""``.
    """
    if not words or words[0].startswith("-"):
        return {("", w.split("=")[0]) for w in words if OPTION.fullmatch(w.split("=")[0])}
    commands = [words[0]]
    if words[0] in WITH_ACTIONS and len(words) > 1:
        commands = [f"{words[0]} {action}" for action in words[1].split("|")]
    options = {m.group(0) for w in words for m in OPTION.finditer(w)}
    return {(c, o) for c in commands for o in options | {""}}


def _page_name(page: Path) -> str:
    return str(page.relative_to(repo_root()))


def documented() -> dict[str, set[tuple[str, str]]]:
    """Where each documented (command, option) pair is shown: a page or a --help text."""
    found: dict[str, set[tuple[str, str]]] = {}
    for page in DOC_PAGES:
        for block in _fenced_blocks(page.read_text()):
            for line in command_lines(block):
                found.setdefault(_page_name(page), set()).update(usage(line.split()[1:]))
    for text_name, text in _help_texts().items():
        for line in command_lines(text):
            found.setdefault(text_name, set()).update(usage(line.split()[1:]))
    return found


def _help_texts() -> dict[str, str]:
    texts = {"pedopt --help": pedopt(["--help"]).out}
    for name, _ in cli.COMMANDS:
        texts[f"pedopt {name} --help"] = pedopt([name, "--help"]).out
    for name, actions in (("model", ["show"]), ("corridors", ["check", "show", "import", "plot"])):
        for action in actions:
            texts[f"pedopt {name} {action} --help"] = pedopt([name, action, "--help"]).out
    return texts


HELP_ONLY = {"bench": "a measurement takes minutes (the paper's 20,412-simulation budget)"}
"""Commands whose documented options are checked against their --help, not run."""


def exercised(paths: dict[str, Path]) -> set[tuple[str, str]]:
    """What CASES run, and the README routes' commands (test_readme_route.py and
    test_population.py run those)."""
    from test_population import HEADING as POPULATION
    from test_readme_route import pedopt_lines

    runs: set[tuple[str, str]] = set()
    for case in CASES.values():
        runs |= usage(case.words(_AnyValue(values(paths))))
    for line in pedopt_lines() + pedopt_lines(POPULATION):
        runs |= usage(shlex.split(line)[1:])
    return runs


def test_every_documented_option_is_run(paths: dict[str, Path]) -> None:
    shown = documented()
    pages = [_page_name(page) for page in DOC_PAGES]
    assert sum(len(shown.get(page, ())) for page in pages) > 40, "too few command lines found"
    assert ("simulate", "--location") in shown["README.md"]
    assert ("optimise", "--seed") in shown["docs/optimisation.md"]
    assert ("corridors build", "--reference-mass-kg") in shown["docs/bring-your-own-data.md"]
    assert ("optimise", "--seed") in shown["pedopt optimise --help"]  # its examples
    runs = exercised(paths)
    missing = []
    for where, pairs in shown.items():
        for command, option in sorted(pairs - runs):
            if command in HELP_ONLY:
                help_text = pedopt([command, "--help"]).out
                if option in help_text.split() or option == "":
                    continue
            missing.append(f"{where}: pedopt {command} {option}".rstrip())
    assert not missing, "documented but not run by CASES:\n" + "\n".join(missing)


MAKE_ASSIGNMENT = re.compile(r"([A-Z][A-Z0-9_]*)=")


def make_lines(text: str) -> list[list[str]]:
    """``make ...`` lines of a text's fenced blocks, as words (comments dropped)."""
    lines = []
    for block in _fenced_blocks(text):
        for raw in block.splitlines():
            if raw.split()[:1] == ["make"]:
                lines.append(shlex.split(re.sub(r"\s#\s.*$", "", raw))[1:])
    return lines


def makefile_names() -> tuple[set[str], set[str]]:
    """The Makefile's targets and the variables it reads."""
    text = (repo_root() / "Makefile").read_text()
    targets = set(re.findall(r"^([a-z][a-z0-9-]*):", text, flags=re.M))
    variables = set(re.findall(r"\$\(([A-Z][A-Z0-9_]*)\)", text))
    return targets, variables


def make_problems(words: list[str], targets: set[str], variables: set[str]) -> list[str]:
    """What is wrong with one documented ``make`` line: unknown targets or variables."""
    problems = []
    for word in words:
        assignment = MAKE_ASSIGNMENT.match(word)
        if assignment:
            if assignment.group(1) not in variables:
                problems.append(f"variable {assignment.group(1)}")
        elif not word.startswith("-") and word not in targets:
            problems.append(f"target {word}")
    return problems


def test_every_documented_make_line_names_real_targets_and_variables() -> None:
    targets, variables = makefile_names()
    found, problems = 0, []
    for page in DOC_PAGES:
        for words in make_lines(page.read_text()):
            found += 1
            for problem in make_problems(words, targets, variables):
                problems.append(f"{_page_name(page)}: make {' '.join(words)}: no {problem}")
    assert found >= 5, "too few make lines found"
    assert not problems, "\n".join(problems)


def test_the_make_check_notices_a_target_or_variable_the_makefile_lacks() -> None:
    targets, variables = makefile_names()
    assert make_lines("```sh\nmake optimise-leg RUNARGS='--seed 5'   # a comment\n```\n") == [
        ["optimise-leg", "RUNARGS=--seed 5"]
    ]
    assert make_problems(["optimise-leg", "RUNARGS=--seed 5"], targets, variables) == []
    assert make_problems(["optimise-legs", "RUNARG=x"], targets, variables) == [
        "target optimise-legs",
        "variable RUNARG",
    ]


def test_the_coverage_check_notices_an_undocumented_test_gap(paths: dict[str, Path]) -> None:
    """The parser and the comparison catch a README line no case runs."""
    text = "```\npedopt optimise leg [--jobs N]\n        [--brand-new-option X]\n```\n"
    lines = [line for block in _fenced_blocks(text) for line in command_lines(block)]
    assert lines == ["pedopt optimise leg [--jobs N] [--brand-new-option X]"]
    pairs = usage(lines[0].split()[1:])
    assert ("optimise", "--brand-new-option") in pairs
    assert ("optimise", "--brand-new-option") not in exercised(paths)
    assert usage(["corridors", "check|show", "--dir", "D"]) >= {
        ("corridors check", "--dir"),
        ("corridors show", "--dir"),
    }


def test_readme_links_stay_inside_the_repository() -> None:
    text = README.read_text()
    links = re.findall(r"\]\(([^)#\s]+)\)", text)
    local = [link for link in links if not re.match(r"[a-z]+://", link)]
    assert "docs/literature-facts.md" in local and "docs/getting-started.md" in local
    for link in local:
        target = (README.parent / link).resolve()
        assert target.is_relative_to(repo_root().resolve()), link
        assert target.exists(), link
    assert "../shared" not in text


# ------------------------------------------------------------------ unwritable outputs
def _read_only_folder(tmp_path: Path) -> Path | None:
    """A folder this process cannot create files in, if there is one to be had."""
    if os.geteuid() != 0:
        folder = tmp_path / "read-only"
        folder.mkdir()
        folder.chmod(0o555)
        return folder
    for candidate in (Path("/sys"), Path("/proc")):  # root: chmod does not stop it
        try:
            fd, name = tempfile.mkstemp(dir=candidate)
        except OSError:
            return candidate
        os.close(fd)
        os.unlink(name)
    return None


def test_a_read_only_output_folder_is_refused_before_any_simulation(tmp_path, monkeypatch):
    folder = _read_only_folder(tmp_path)
    if folder is None:
        pytest.skip("no folder here refuses new files")
    monkeypatch.setattr("pedopt.sim.simulate.simulate", _no_simulation)
    for argv in (
        ["simulate", "leg", "--location", "mid_span", "--out", str(folder / "h.csv")],
        ["optimise", "leg", "--profile", "quick", "--out", str(folder / "run")],
    ):
        r = pedopt(argv)
        assert r.status == 2, r.err
        assert re.fullmatch(
            rf"pedopt: error: --out {re.escape(str(folder))}/\S+: cannot write in "
            rf"{re.escape(str(folder))} \(.+\); expected a writable folder with free space",
            r.err.strip(),
        ), r.err
    assert not (folder / "run").exists()


def _no_simulation(*args, **kwargs):
    raise AssertionError("simulated before the output was checked")


def test_a_full_disk_is_refused_before_any_simulation(tmp_path, monkeypatch):
    """The write probe meets a real ENOSPC: its file is /dev/full."""
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    real_mkstemp = tempfile.mkstemp

    def mkstemp_on_full_disk(*args, **kwargs):
        fd, name = real_mkstemp(*args, **kwargs)
        os.close(fd)
        return os.open("/dev/full", os.O_WRONLY), name

    monkeypatch.setattr("pedopt.sim.simulate.simulate", _no_simulation)
    monkeypatch.setattr(tempfile, "mkstemp", mkstemp_on_full_disk)
    r = pedopt(["optimise", "leg", "--profile", "quick", "--out", str(tmp_path / "run")])
    monkeypatch.undo()
    assert r.status == 2
    assert r.err.strip() == (
        f"pedopt: error: --out {tmp_path / 'run'}: cannot write in {tmp_path} (No space left "
        "on device); expected a writable folder with free space"
    )
    assert not (tmp_path / "run").exists() and not list(tmp_path.iterdir())


# ------------------------------------------------------------------ first-run notices
def test_compile_notice_appears_only_without_a_cached_kernel(tmp_path, monkeypatch):
    from pedopt.cli import common
    from pedopt.sim import compiled

    code = "from pedopt.sim.compiled import needs_compiling as n; print(n(), n('numpy'))"
    env = os.environ | {"NUMBA_CACHE_DIR": str(tmp_path / "empty-cache")}
    fresh = subprocess.run(
        [sys.executable, "-c", code], cwd=repo_root(), env=env, capture_output=True, text=True
    )
    assert fresh.stdout.split() == ["True", "False"], fresh.stderr
    pedopt(["simulate", "leg", "--location", "mid_span"])  # the kernel is in the cache now
    assert compiled.needs_compiling() is False
    monkeypatch.setattr(compiled, "needs_compiling", lambda engine="auto": True)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        common.announce_compile("auto")
    assert err.getvalue() == "pedopt: compiling the simulator (first run only, about a minute)…\n"


def test_make_says_it_is_installing(tmp_path):
    if shutil.which("make") is None:
        pytest.skip("no make")
    shutil.copy(repo_root() / "Makefile", tmp_path / "Makefile")
    (tmp_path / "pyproject.toml").write_text("")
    fake = tmp_path / "fake-python"
    # stands in for `python3 -m venv .venv`: makes a .venv/bin/python that accepts anything
    fake.write_text(
        "#!/bin/sh\nmkdir -p .venv/bin\nprintf '#!/bin/sh\\nexit 0\\n' > .venv/bin/python\n"
        "chmod +x .venv/bin/python\n"
    )
    fake.chmod(0o755)
    first = subprocess.run(
        ["make", "--no-print-directory", "venv", f"PYTHON={fake}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert first.returncode == 0, first.stderr
    assert (
        first.stdout.splitlines()[0] == "installing into .venv (first run only, about two minutes)…"
    )
    again = subprocess.run(
        ["make", "--no-print-directory", "venv"], cwd=tmp_path, capture_output=True, text=True
    )
    assert "installing" not in again.stdout  # installed: nothing to do
    os.utime(tmp_path / "pyproject.toml", (1e10, 1e10))
    changed = subprocess.run(
        ["make", "--no-print-directory", "venv"], cwd=tmp_path, capture_output=True, text=True
    )
    assert changed.stdout.splitlines()[0] == "reinstalling into .venv (pyproject.toml changed)…"
