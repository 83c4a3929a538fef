"""The README's "Bring your own data" route runs as written: raw records to a calibrated run.

The command lines are read from the README's section (its ``sh`` block), so the README
cannot drift from what works. They run one by one in a fresh folder holding the
repository's ``examples/`` (``cd`` moves the folder the next lines run in). The checks
then hold each step to what the README says it does, against the truth the synthetic
records were made from: offsets removed, contact found, fracture cut, the motion table
followed, and the known design's curves fitted.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_examples import run  # the same python/pedopt runner as the examples

from pedopt.config import repo_root
from pedopt.corridors import load_corridor
from pedopt.sim.rig import load_rig_spec

HEADING = "## Bring your own data"


def route_lines(heading: str = HEADING) -> list[str]:
    """The command lines of a README section's sh block: continuations joined, comments
    dropped."""
    text = (repo_root() / "README.md").read_text()
    section = text.split(heading, 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block, "the README's route has no sh block"
    lines: list[str] = []
    for raw in block.group(1).splitlines():
        line = re.sub(r"\s#\s.*$", "", raw).rstrip()
        if lines and lines[-1].endswith("\\"):
            lines[-1] = lines[-1][:-1].rstrip() + " " + line.strip()
        elif line.strip():
            lines.append(line.strip())
    return lines


def pedopt_lines(heading: str = HEADING) -> list[str]:
    """The route's ``pedopt`` commands (what test_documented_commands counts as run here)."""
    return [
        part.strip()
        for line in route_lines(heading)
        for part in line.split("&&")
        if part.strip().startswith("pedopt ")
    ]


def run_route(root: Path, heading: str = HEADING) -> dict[str, object]:
    """Run a README section's lines in ``root`` (which gets a link to ``examples/``)."""
    (root / "examples").symlink_to(repo_root() / "examples")
    cwd, outputs = root, {}
    for line in route_lines(heading):
        for part in line.split("&&"):
            words = shlex.split(part)
            if words[0] == "cd":
                cwd = cwd / words[1]
                continue
            out = run(words, cwd)
            assert out.returncode == 0, f"{part}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
            assert "Traceback" not in out.stderr
            outputs[" ".join(words[:3])] = out.stdout
    return {"work": cwd, "outputs": outputs}


@pytest.fixture(scope="module")
def route(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    return run_route(tmp_path_factory.mktemp("route"))


def test_route_is_the_whole_way(route: dict[str, object]) -> None:
    lines = route_lines()
    assert lines[0].startswith("cp -r examples/"), "the route starts from a copy of an example"
    assert any("make_raw_channels.py" in line for line in lines)
    build = next(line for line in lines if line.startswith("pedopt corridors build"))
    for option in ("--contact-threshold", "--cut-at-failure", "--time-column", "--columns"):
        assert option in build
    assert any(line.startswith("pedopt optimise --study") for line in lines)


def test_route_records_are_raw(route: dict[str, object]) -> None:
    """What the route starts from: records with an offset before contact and a fracture."""
    work = route["work"]
    assert isinstance(work, Path)
    for path in sorted((work / "raw").glob("RAW*.csv")):
        rec = pd.read_csv(path)
        assert list(rec.columns) == ["time_ms", "displacement_mm", "force_N"]
        assert 100 < rec["force_N"].iloc[:20].median() < 300  # the pre-contact offset
        peak = int(rec["force_N"].idxmax())
        assert rec["force_N"].iloc[-1] < 0.2 * rec["force_N"].iloc[peak]  # broken after it


def test_route_corridor_is_aligned_and_cut(route: dict[str, object]) -> None:
    work = route["work"]
    assert isinstance(work, Path)
    corridor = load_corridor(work / "built" / "femur_pivot_pad.csv")
    assert corridor.provenance == "synthetic"
    specimens = corridor.build["specimens"]
    assert len(specimens) == 8
    raw_end = max(pd.read_csv(p)["displacement_mm"].max() for p in (work / "raw").glob("R*.csv"))
    # aligned (the 3-7 mm of approach before contact gone) and cut at fracture (no tail)
    assert corridor.x[0] == 0 and corridor.max_x < raw_end - 6.0
    assert corridor.mean[0] < 0.02 * corridor.peak_mean  # the offset removed: starts at ~0
    for rec in specimens:
        assert 130 <= rec["baseline_offset_N"] <= 250  # the generator's offset range
        assert rec["contact_shift_mm"] > 0
    failure = corridor.build["failure"]
    assert failure["n"] == 8 and len(failure["points"]) == 8
    moments = np.array([p["moment_Nm"] for p in failure["points"]])
    forces = np.array([p["y"] for p in failure["points"]])
    np.testing.assert_allclose(moments, forces * 67.5 / 1000, rtol=1e-9)
    assert corridor.failure_moment_Nm == pytest.approx(moments.mean(), rel=1e-9)


def test_route_rig_follows_the_motion_table(route: dict[str, object]) -> None:
    work = route["work"]
    assert isinstance(work, Path)
    table = pd.read_csv(work / "motion_table.csv")
    built = pd.read_csv(work / "built" / "build" / "femur_pivot_pad" / "motion_table.csv")
    pd.testing.assert_frame_equal(table, built)
    speed = np.diff(table["displacement_mm"]) / np.diff(table["time_ms"])
    assert speed[:5].mean() > 1.5 and speed[-5:].mean() < 1.45  # it slows down
    spec = load_rig_spec(work / "rig_raw.toml")
    assert spec.speed_m_s is None and spec.motion_table is not None


def test_route_calibration_fits(route: dict[str, object]) -> None:
    work = route["work"]
    assert isinstance(work, Path)
    selected = json.loads((work / "runs" / "raw" / "selected.json").read_text())
    assert selected["f1"] <= FIT_F1, selected["f1"]


FIT_F1 = 0.04
"""Largest f1 of the route's quick calibration (measured: 0.033)."""


def test_route_run_is_tied_to_its_motion_table(route: dict[str, object]) -> None:
    """The run's rig digest covers the CSV its rig names: a changed table is refused."""
    from pedopt.errors import UserError
    from pedopt.rundir import open_run

    work = route["work"]
    assert isinstance(work, Path)
    open_run(work / "runs" / "raw")
    table = work / "motion_table.csv"
    text = table.read_text()
    frame = pd.read_csv(table)
    frame["displacement_mm"] *= 1.01
    frame.to_csv(table, index=False)
    try:
        with pytest.raises(UserError, match="motion table it names"):
            open_run(work / "runs" / "raw")
    finally:
        table.write_text(text)
    open_run(work / "runs" / "raw")


def test_a_run_of_other_numerics_is_read_and_resimulated_with_a_note(
    route: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    """Reading commands work on a run made with other numerics; re-simulation says so once."""
    import tomllib

    import tomli_w

    from pedopt import cli
    from pedopt.numerics import NUMERICS_VERSION
    from pedopt.rundir import open_run

    work = route["work"]
    assert isinstance(work, Path)
    run_dir = work / "runs" / "raw"
    config_path = run_dir / "config.toml"
    text = config_path.read_text()
    assert tomllib.loads(text)["numerics"] == NUMERICS_VERSION
    old = tomllib.loads(text)
    old.pop("numerics")  # as a run made before the version was recorded
    config_path.write_text(tomli_w.dumps(old))
    try:
        run = open_run(run_dir)
        assert run.numerics == 1
        capsys.readouterr()
        run.sim_options("femur_pivot_pad")
        run.sim_options("femur_pivot_pad")
        err = capsys.readouterr().err
        assert err.count("made with numerics version 1") == 1
        assert f"use version {NUMERICS_VERSION}" in err
        assert cli.main(["export", str(run_dir), "--out", str(work / "old.json")]) == 0
    finally:
        config_path.write_text(text)
