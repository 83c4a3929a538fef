"""``optimise --per-specimen`` from the command line: bad metadata and options, and the rigs.

Every refusal is one line with exit status 2 that names the specimen and the field, given
before anything is calibrated. A small synthetic population (three specimens of the femur
example) and the example's own corridor (its reference subject 0.68 kg) serve as inputs; the
runs that calibrate use a profile cut to seconds.
"""

from __future__ import annotations

import contextlib
import io
import shutil
from pathlib import Path

import pytest
import tomli_w

from pedopt import cli
from pedopt.config import load_toml, repo_root
from pedopt.optimise.settings import load_settings
from pedopt.rundir import rig_digest
from pedopt.sim.rig import load_rig_spec
from pedopt.synthetic import Population, write_population

EXAMPLE = repo_root() / "examples" / "femur_pivot_pad"


def _pedopt(*argv: object) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main([str(a) for a in argv])
        except SystemExit as exc:  # argparse's own usage errors
            rc = int(exc.code)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("inputs")
    for name in ("model.toml", "rig.toml", "rig_fast.toml", "study_population.toml"):
        shutil.copy(EXAMPLE / name, tmp / name)
    table = load_settings("population", EXAMPLE / "optimise.toml").to_dict()
    table.pop("profile")
    table["doe"] |= {"n_initial": 16, "batch_size": 8, "budget": 16}
    table["nsga2"] |= {"pop_size": 8, "n_offsprings": 8}
    table["termination"] |= {"max_generations": 2, "max_evaluations": 40}
    (tmp / "optimise.toml").write_text(tomli_w.dumps({"population": table}))
    write_population(
        tmp / "specimens",
        tmp / "model.toml",
        {"femur_pivot_pad": tmp / "rig.toml"},
        EXAMPLE / "known_design.toml",
        Population(n=3, seed=1, points=40),
        travel_m=0.022,
        quantity="force",
    )
    return tmp


def _copy(folder: Path, tmp_path: Path) -> Path:
    specimens = tmp_path / "specimens"
    shutil.copytree(folder / "specimens", specimens)
    return specimens


def _set(specimens: Path, sid: str, column: str, value: str) -> None:
    lines = (specimens / "metadata.csv").read_text().splitlines()
    header = lines[0].split(",")
    if column not in header:
        header.append(column)
        lines = [",".join(header)] + [line + "," for line in lines[1:]]
    k = header.index(column)
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        if cells[0] == sid:
            cells[k] = value
        out.append(",".join(cells))
    (specimens / "metadata.csv").write_text("\n".join(out) + "\n")


def _optimise(folder: Path, specimens: Path, out: Path, *extra: object) -> tuple[int, str, str]:
    return _pedopt(
        "optimise",
        "--study",
        folder / "study_population.toml",
        "--corridors",
        EXAMPLE / "corridors",
        "--per-specimen",
        specimens,
        "--out",
        out,
        "--no-report",
        "--progress",
        "never",
        *extra,
    )


def _one_line_error(rc: int, err: str) -> str:
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_a_missing_mass_names_the_specimen_and_the_column(folder, tmp_path):
    specimens = _copy(folder, tmp_path)
    _set(specimens, "SYNP02", "mass_kg", "")
    line = _one_line_error(
        *_optimise(folder, specimens, tmp_path / "run", "--measurement-uncertainty", "0.05")[::2]
    )
    assert "SYNP02" in line and "mass_kg" in line
    assert not (tmp_path / "run" / "inputs").exists()


def test_a_mass_in_grams_is_refused_before_anything_is_written(folder, tmp_path):
    specimens = _copy(folder, tmp_path)
    _set(specimens, "SYNP03", "mass_kg", "690")
    line = _one_line_error(
        *_optimise(folder, specimens, tmp_path / "run", "--measurement-uncertainty", "5%")[::2]
    )
    assert "SYNP03" in line and "mass_kg 690" in line and "grams" in line
    assert not (tmp_path / "run" / "inputs").exists()


def test_a_length_in_metres_is_refused(folder, tmp_path):
    specimens = _copy(folder, tmp_path)
    for sid, value in (("SYNP01", "0.32"), ("SYNP02", "320"), ("SYNP03", "330")):
        _set(specimens, sid, "length_mm", value)
    line = _one_line_error(
        *_optimise(
            folder,
            specimens,
            tmp_path / "run",
            "--measurement-uncertainty",
            "0.05",
            "--scale-by",
            "length",
        )[::2]
    )
    assert "SYNP01" in line and "length_mm 0.32" in line and "metres" in line


def test_a_specimen_without_a_curve_is_named(folder, tmp_path):
    specimens = _copy(folder, tmp_path)
    text = (specimens / "metadata.csv").read_text()
    (specimens / "metadata.csv").write_text(text + "SYNP09,0.7,,M,60,no\n")
    line = _one_line_error(
        *_optimise(folder, specimens, tmp_path / "run", "--measurement-uncertainty", "0.05")[::2]
    )
    assert "SYNP09" in line


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ((), "--measurement-uncertainty"),
        (("--measurement-uncertainty", "0"), "fraction"),
        (("--measurement-uncertainty", "five"), "not a number"),
        (("--measurement-uncertainty", "0.05", "--reference-length-mm", "300"), "--scale-by"),
    ],
)
def test_bad_per_specimen_options_are_one_line(folder, tmp_path, extra, needle):
    rc, _, err = _optimise(folder, folder / "specimens", tmp_path / "run", *extra)
    assert rc == 2, err
    assert needle in err


def test_population_options_need_per_specimen(tmp_path):
    rc, _, err = _pedopt(
        "optimise", "--study", EXAMPLE / "study.toml", "--measurement-uncertainty", "0.05"
    )
    assert rc == 2 and "--per-specimen" in err


def test_a_study_of_two_configurations_needs_a_folder_for_each(folder, tmp_path):
    shutil.copy(EXAMPLE / "study_two_speeds.toml", folder / "study_two_speeds.toml")
    corridors = tmp_path / "corridors"
    corridors.mkdir()
    for name, speed in (("femur_pivot_pad", "1.0"), ("femur_pivot_pad_fast", "4.0")):
        shutil.copy(EXAMPLE / "corridors" / "femur_pivot_pad.csv", corridors / f"{name}.csv")
        text = (EXAMPLE / "corridors" / "femur_pivot_pad.toml").read_text()
        text = text.replace('configuration = "femur_pivot_pad"', f'configuration = "{name}"')
        text = text.replace("ram_speed_m_s = 1.0", f"ram_speed_m_s = {speed}")
        (corridors / f"{name}.toml").write_text(text)
    rc, _, err = _pedopt(
        "optimise",
        "--study",
        folder / "study_two_speeds.toml",
        "--corridors",
        corridors,
        "--per-specimen",
        folder / "specimens",
        "--measurement-uncertainty",
        "0.05",
        "--out",
        tmp_path / "run",
    )
    line = _one_line_error(rc, err)
    assert "one subfolder per configuration" in line and "femur_pivot_pad_fast" in line


def test_a_non_empty_out_and_a_resume_of_another_folder_are_refused(folder, tmp_path):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "file").write_text("x")
    rc, _, err = _optimise(
        folder, folder / "specimens", tmp_path / "busy", "--measurement-uncertainty", "0.05"
    )
    assert rc == 2 and "not empty" in err
    rc, _, err = _pedopt(
        "optimise",
        "--study",
        folder / "study_population.toml",
        "--corridors",
        EXAMPLE / "corridors",
        "--per-specimen",
        folder / "specimens",
        "--measurement-uncertainty",
        "0.05",
        "--resume",
        tmp_path / "busy",
    )
    assert rc == 2 and "not a population run" in err


def test_rigs_scaled_or_named_per_specimen_reach_each_study(folder, tmp_path):
    specimens = _copy(folder, tmp_path)
    shutil.copy(folder / "rig_fast.toml", specimens / "own_rig.toml")
    own = load_toml(specimens / "own_rig.toml")
    own["motion"]["speed_m_s"] = 1.0  # the corridor's speed: a rig of the same test
    (specimens / "own_rig.toml").write_text(tomli_w.dumps(own))
    _set(specimens, "SYNP02", "rig", "own_rig.toml")
    run = tmp_path / "run"
    rc, out, err = _optimise(
        folder, specimens, run, "--measurement-uncertainty", "0.05", "--scale-rig"
    )
    assert rc == 0, err
    study = load_toml(run / "inputs" / "SYNP01" / "study.toml")
    rig = study["configurations"][0]["rig"]
    assert rig == "rig_femur_pivot_pad.toml"
    scaled = load_toml(run / "inputs" / "SYNP01" / rig)
    assert scaled["scaled_from"]["subject"] == pytest.approx(
        float((specimens / "metadata.csv").read_text().splitlines()[1].split(",")[1])
    )
    own_rig = load_toml(run / "inputs" / "SYNP02" / "study.toml")["configurations"][0]["rig"]
    assert Path(own_rig) == (specimens / "own_rig.toml").resolve()
    digests = {
        sid: load_toml(run / "specimens" / sid / "config.toml")["rig_digests"]["femur_pivot_pad"]
        for sid in ("SYNP01", "SYNP02", "SYNP03")
    }
    own_digest = rig_digest(load_rig_spec(specimens / "own_rig.toml"))
    assert digests["SYNP02"] == own_digest != digests["SYNP01"] != digests["SYNP03"]
    assert "3 of 3 specimens calibrated" in out
