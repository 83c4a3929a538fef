"""A study of one's own, end to end: determinism, resume after a kill, --jobs, and the
commands that read a run (injury, export, report, validate), on a non-default study.

The study is a five-section femoral shaft (bone only) on pivots, struck through a foam
pad, with a corridor built from synthetic specimen curves of a known design.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
import tomli_w

from pedopt import cli
from pedopt.config import repo_root
from pedopt.corridors import Reference, build_corridor
from pedopt.optimise.driver import Progress, Run, execute, start_run
from pedopt.optimise.settings import load_settings
from pedopt.rundir import open_run
from pedopt.synthetic import Scatter, known_curve, write_specimens

EXAMPLE = repo_root() / "examples" / "femur_pivot_pad"


class Killed(Exception):
    pass


def _tiny(path: Path) -> Path:
    table = load_settings("quick").to_dict()
    table.pop("profile")
    table["doe"] |= {"n_initial": 12, "batch_size": 4, "budget": 16}
    table["nsga2"] |= {"pop_size": 8, "n_offsprings": 8}
    table["termination"] |= {"max_generations": 3, "max_evaluations": 60}
    path.write_text(tomli_w.dumps({"tiny": table}))
    return path


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("study")
    for name in ("model.toml", "rig.toml", "study.toml", "known_design.toml"):
        shutil.copy(EXAMPLE / name, tmp / name)
    x, y = known_curve(
        tmp / "model.toml",
        tmp / "rig.toml",
        tmp / "known_design.toml",
        travel_m=0.02,
        quantity="force",
        abscissa="deflection",
        cfc=180.0,
    )
    write_specimens(tmp / "specimens", x, y, Scatter(n=6, reference_mass_kg=0.68), quantity="force")
    build_corridor(
        tmp / "specimens",
        configuration="femur_pivot_pad",
        segment="femur",
        location="mid_span",
        ram_position=0.5,
        out_dir=tmp / "corridors",
        reference=Reference("mass", 0.68, "synthetic reference"),
        citation="synthetic test curves",
        quantity="force",
        failure_moment_Nm=450.0,
        bottoming_out_mm=0.0,
        ram_speed_m_s=1.0,
        provenance="synthetic",
    )
    return {
        "study": tmp / "study.toml",
        "corridors": tmp / "corridors",
        "tiny": _tiny(tmp / "tiny.toml"),
        "tmp": tmp,
    }


def _start(study: dict[str, Path], out: Path, **kw) -> Run:
    settings = load_settings("tiny", study["tiny"])
    return start_run(
        study["study"],
        settings,
        out_dir=out,
        corridor_dir=study["corridors"],
        progress=Progress(False),
        **kw,
    )


def _front(run_dir: Path) -> pd.DataFrame:
    return pd.read_csv(run_dir / "pareto.csv")


@pytest.fixture(scope="module")
def reference(study) -> Path:
    return execute(_start(study, study["tmp"] / "reference")).run_dir


def test_same_seed_same_front_on_a_study(study, reference, tmp_path):
    again = execute(_start(study, tmp_path / "again")).run_dir
    pd.testing.assert_frame_equal(_front(again), _front(reference))
    config = (reference / "config.toml").read_text()
    assert str(study["study"]) in config and "rig_digests" in config


def test_killed_study_run_resumes_to_the_same_front(study, reference, tmp_path, monkeypatch):
    out = tmp_path / "killed"
    original = Run.save_checkpoint

    def dying(self):
        original(self)
        if len(self.history) == 1:
            raise Killed

    monkeypatch.setattr(Run, "save_checkpoint", dying)
    with pytest.raises(Killed):
        execute(_start(study, out))
    monkeypatch.setattr(Run, "save_checkpoint", original)
    resumed = execute(_start(study, None, resume=out)).run_dir
    pd.testing.assert_frame_equal(_front(resumed), _front(reference))


def test_jobs_give_the_same_front_on_a_study(study, reference, tmp_path):
    two = execute(_start(study, tmp_path / "jobs2", jobs=2)).run_dir
    pd.testing.assert_frame_equal(_front(two), _front(reference))


def test_resume_refuses_a_changed_rig(study, tmp_path):
    out = tmp_path / "changed"
    original = Run.save_checkpoint

    def dying(self):
        original(self)
        raise Killed

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Run, "save_checkpoint", dying)
        with pytest.raises(Killed):
            execute(_start(study, out))
    rig = study["tmp"] / "rig.toml"
    text = rig.read_text()
    try:
        rig.write_text(text.replace("speed_m_s = 1.0", "speed_m_s = 1.01"))
        with pytest.raises(ValueError, match="rig_digests"):
            _start(study, None, resume=out)
    finally:
        rig.write_text(text)


def test_commands_that_read_a_study_run(study, reference, capsys):
    run = str(reference)
    assert cli.main(["injury", run]) == 0
    injury = pd.read_csv(reference / "injury.csv")
    # the nearest joint to the mid-shaft nose carries the criterion
    assert set(injury["restraint"]) <= {"j2", "j3"} and injury["configuration"].tolist() == [
        "femur_pivot_pad"
    ]
    assert cli.main(["export", run, "--format", "json", "--out", str(reference / "c.json")]) == 0
    exported = json.loads((reference / "c.json").read_text())
    assert exported["segment"] == "femur" and exported["skin"] is None
    assert cli.main(["validate", run, "--study", str(study["study"])]) == 0
    assert cli.main(["report", run, "--study", str(study["study"])]) == 0
    assert "femur_pivot_pad" in (reference / "report.html").read_text()
    out = capsys.readouterr().out
    assert (
        cli.main(
            [
                "model",
                "show",
                "--study",
                str(study["study"]),
                "--corridors",
                str(study["corridors"]),
            ]
        )
        == 0
    )
    assert "femur: 5 bodies" in capsys.readouterr().out
    assert "femur_pivot_pad" in out
    assert (
        cli.main(
            [
                "simulate",
                "--study",
                str(study["study"]),
                "--corridors",
                str(study["corridors"]),
                "--configuration",
                "femur_pivot_pad",
            ]
        )
        == 0
    )


def test_a_run_made_with_relative_paths_reopens_from_anywhere(study, reference, monkeypatch):
    """--study, --corridors and --out given relative to the folder pedopt ran in."""
    monkeypatch.chdir(study["tmp"])
    argv = ["optimise", "--study", "study.toml", "--corridors", "corridors", "--out", "rel"]
    argv += ["--config", "tiny.toml", "--profile", "tiny", "--no-report", "--progress", "never"]
    assert cli.main(argv) == 0
    config = (study["tmp"] / "rel" / "config.toml").read_text()
    assert f'corridor_dir = "{study["tmp"] / "corridors"}"' in config
    assert f'study = "{study["tmp"] / "study.toml"}"' in config
    monkeypatch.chdir(repo_root())  # elsewhere: every command that reads the run still works
    run = str(study["tmp"] / "rel")
    assert cli.main(["injury", run]) == 0
    assert cli.main(["report", run]) == 0
    pd.testing.assert_frame_equal(_front(study["tmp"] / "rel"), _front(reference))
    # a run recorded with relative paths (before they were made absolute) still resumes
    # from the folder it was made in
    path = study["tmp"] / "rel" / "config.toml"
    path.write_text(config.replace(f"{study['tmp']}/", ""))
    monkeypatch.chdir(study["tmp"])
    resume = ["optimise", "--study", "study.toml", "--corridors", "corridors", "--resume", "rel"]
    assert cli.main([*resume, "--config", "tiny.toml", "--profile", "tiny"]) == 0
    # ... and reads back with absolute paths, as every command that compares configs needs
    config = open_run("rel").config
    assert config["study"] == str(study["tmp"] / "study.toml")
    assert config["corridor_dir"] == str(study["tmp"] / "corridors")
