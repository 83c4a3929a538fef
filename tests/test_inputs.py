"""Every input a user writes is checked before work starts, from the text of the file.

Each case writes the file a user would (a rig, a model, a settings profile, a params
CSV), runs the command line on it, and expects exit status 2 with one line that names
the file, the field and what was expected. A bug inside pedopt is not a user error: it
shows a traceback and exits with status 70.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pedopt import cli
from pedopt.config import config_dir, repo_root
from pedopt.errors import EXIT_BUG, EXIT_USER_ERROR
from pedopt.fields import ModelFileError
from pedopt.model.segment import load_segment
from pedopt.parallel import LokyBackend, usable_cores
from pedopt.sim.rig import load_rig_spec

RIG_TEXT = (config_dir() / "rigs" / "ivarsson_leg.toml").read_text()
LEG_TEXT = (config_dir() / "leg.toml").read_text()
SETTINGS_TEXT = (config_dir() / "optimise.toml").read_text()


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("pedopt: error: "), lines[0]
    return lines[0]


def _replace(text: str, pattern: str, new: str) -> str:
    out, n = re.subn(pattern, new, text, count=1, flags=re.M)
    assert n == 1, pattern
    return out


# ---------------------------------------------------------------- rig files in metres
RIG_LENGTHS = [
    ("supports.inset_mm", r"^inset_mm = \[35.0, 35.0\]", "inset_mm = [0.035, 0.035]"),
    ("supports.roller_radius_mm", r"^roller_radius_mm = 10.0", "roller_radius_mm = 0.01"),
    ("loading.nose_radius_mm", r"^nose_radius_mm = 40.0", "nose_radius_mm = 0.04"),
]


@pytest.mark.parametrize(("field", "pattern", "new"), RIG_LENGTHS, ids=[c[0] for c in RIG_LENGTHS])
def test_a_rig_length_in_metres_is_refused_and_called_metres(tmp_path, field, pattern, new):
    path = tmp_path / "rig.toml"
    path.write_text(_replace(RIG_TEXT, pattern, new))
    with pytest.raises(ModelFileError, match="looks like metres") as info:
        load_rig_spec(path)
    assert info.value.where.startswith(field), info.value


@pytest.mark.parametrize(
    ("section", "line", "field"),
    [
        ("supports", "span_mm = 0.3", "supports.span_mm"),
        ("axial_stop", "gap_mm = 0.002", "axial_stop.gap_mm"),
        ("pad", "thickness_mm = 0.008", "pad.thickness_mm"),
        ("loading", "nose_spacing_mm = 0.1", "loading.nose_spacing_mm"),
    ],
)
def test_optional_rig_lengths_in_metres_are_refused(tmp_path, section, line, field):
    text = RIG_TEXT
    if section == "supports":
        text = _replace(text, r"^inset_mm = .*$", line)
    elif section == "axial_stop":
        text += '\n[axial_stop]\nsupport = "distal"\nstiffness_N_m = 1.0e6\n' + line + "\n"
    elif section == "pad":
        text += (
            "\n[pad]\n" + line + "\npenetration_mm = [0.001, 0.002]\nstress_Pa = [1.0e5, 1.0e6]\n"
        )
    else:
        text = _replace(text, r'^kind = "three_point"', 'kind = "four_point"\n' + line)
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(ModelFileError, match="metres") as info:
        load_rig_spec(path)
    assert info.value.where.startswith(field), info.value


def test_a_speed_in_mm_per_s_is_refused(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(_replace(RIG_TEXT, r"^speed_m_s = 1.5", "speed_m_s = 1500.0"))
    with pytest.raises(ModelFileError, match=r"mm/s"):
        load_rig_spec(path)


def test_the_shipped_rigs_and_models_pass_the_plausibility_ranges():
    for rig in sorted((config_dir() / "rigs").glob("*.toml")):
        load_rig_spec(rig)
    for name in ("leg", "thigh"):
        load_segment(name)


# ---------------------------------------------------------------- model files
def _model(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "leg.toml"
    path.write_text(text)
    return path


def test_a_cg_in_metres_is_refused_by_its_section(tmp_path):
    path = _model(
        tmp_path,
        LEG_TEXT.replace("cg_mm = [8.0, -21.5, 460.4]", "cg_mm = [0.008, -0.0215, 0.4604]"),
    )
    with pytest.raises(ModelFileError, match=r"sections\[0\]\.cg_mm.*outside section L1.*metres"):
        load_segment("leg", path)


def test_a_cg_far_off_the_bone_line_is_refused(tmp_path):
    path = _model(
        tmp_path, LEG_TEXT.replace("cg_mm = [8.0, -21.5, 460.4]", "cg_mm = [8.0, -221.5, 460.4]")
    )
    with pytest.raises(ModelFileError, match=r"sections\[0\]\.cg_mm.*from the bone line"):
        load_segment("leg", path)


def test_facet_sizes_and_offsets_in_metres_are_refused(tmp_path):
    text = re.sub(r"^facet_length_mm = .*$", "facet_length_mm = 0.002", LEG_TEXT, flags=re.M)
    with pytest.raises(ModelFileError, match=r"surface.facet_length_mm.*metres"):
        load_segment("leg", _model(tmp_path, text))
    text = re.sub(
        r"^offset_mm = \[.*\]$",
        "offset_mm = [0.0475, 0.0425, 0.0375, 0.0325, 0.0275]",
        LEG_TEXT,
        flags=re.M,
    )
    with pytest.raises(ModelFileError, match=r"surface.offset_mm\[0\].*metres"):
        load_segment("leg", _model(tmp_path, text))


def test_a_section_mass_in_grams_is_refused(tmp_path):
    path = _model(tmp_path, LEG_TEXT.replace("mass_kg = 1.231", "mass_kg = 1231.0"))
    with pytest.raises(ModelFileError, match=r"sections\[0\]\.mass_kg.*grams"):
        load_segment("leg", path)


def test_bending_plane_is_required(tmp_path):
    text = _replace(LEG_TEXT, r'^bending_plane = "latero-medial".*$', "")
    with pytest.raises(ModelFileError, match=r"missing field\(s\) bending_plane"):
        load_segment("leg", _model(tmp_path, text))


def test_an_unknown_field_gets_a_did_you_mean(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(_replace(RIG_TEXT, r"^roller = ", "rolller = "))
    with pytest.raises(ModelFileError, match=r"rolller \(did you mean 'roller'\?\)"):
        load_rig_spec(path)


# ---------------------------------------------------------------- settings
SETTINGS_CASES = [
    ("eliminate_duplicates = true", 'eliminate_duplicates = "yes"', "expected true or false"),
    ("pop_size = 120", 'pop_size = "lots"', "expected an integer"),
    ("max_generations = 150", "max_generations = 2.5", "expected an integer"),
    ("crossover_eta = 15.0", "crossover_eta = true", "expected a number"),
    ('rule = "asf"', "rule = 1", "expected a text value"),
    ("weights = [0.9, 0.1]", 'weights = [0.9, "x"]', "expected a list of two numbers"),
    ("moment_filter_cfc = 180", "moment_filter_cfc = 7", "SAE J211 class"),
    ('dt_s = "auto"', 'dt_s = "fast"', 'expected a number (s) or "auto"'),
    ('dt_s = "auto"', "dt_s = true", 'expected a number (s) or "auto"'),
    ('dt_s = "auto"', "dt_s = 2.0e-4", 'a time step in (0, 1e-4] s, or "auto"'),
]


@pytest.mark.parametrize(
    ("old", "new", "expected"), SETTINGS_CASES, ids=[c[1] for c in SETTINGS_CASES]
)
def test_a_setting_of_the_wrong_type_is_refused_before_any_run_directory(
    tmp_path, capsys, old, new, expected
):
    config = tmp_path / "optimise.toml"
    assert old in SETTINGS_TEXT
    config.write_text(SETTINGS_TEXT.replace(old, new, 1))
    out = tmp_path / "run"
    argv = ["optimise", "leg", "--config", str(config), "--out", str(out), "--no-report"]
    assert cli.main(argv) == EXIT_USER_ERROR
    line = _one_error_line(capsys.readouterr().err)
    assert str(config) in line and new.split(" =")[0] in line and expected in line, line
    assert not out.exists()


# ---------------------------------------------------------------- command-line options
def test_more_jobs_than_cores_is_refused_in_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["optimise", "leg", "--profile", "quick", "--jobs", "1000", "--out", str(out)]
    assert cli.main(argv) == EXIT_USER_ERROR
    line = _one_error_line(capsys.readouterr().err)
    assert f"{usable_cores()} core(s)" in line and "jobs = 1000" in line
    assert not out.exists()


def test_a_closed_loky_backend_leaves_no_worker_process():
    backend = LokyBackend(2)
    pids = set(backend.map(os.getpid, [()] * 8))
    assert pids and os.getpid() not in pids
    backend.close()
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_cfc_outside_the_j211_classes_is_refused(capsys):
    assert cli.main(["simulate", "leg", "--location", "mid_span", "--cfc", "7"]) == 2
    assert "SAE J211 class (60, 180, 600, 1000)" in _one_error_line(capsys.readouterr().err)


def test_a_text_value_in_a_params_csv_names_its_column_and_row(tmp_path, capsys):
    from pedopt.study import load_study

    space = load_study("leg").space
    row = dict(zip(space.names, space.midpoint().ravel(), strict=True))
    params = tmp_path / "designs.csv"
    names = list(row)
    values = [repr(float(v)) for v in row.values()]
    values[3] = "abc"
    params.write_text(",".join(names) + "\n" + ",".join(values) + "\n")
    argv = ["simulate", "leg", "--location", "mid_span", "--params", str(params)]
    assert cli.main(argv) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert f"column {names[3]!r}, row 1 holds 'abc'; expected a number" in line, line


# ---------------------------------------------------------------- bugs are not typos
def test_a_bug_shows_its_traceback_and_exit_status_70(monkeypatch, capsys):
    import pedopt.cli.model as model_cli

    def broken(args):
        raise ValueError("operands could not be broadcast together")  # numpy's words

    monkeypatch.setattr(model_cli, "run", broken)  # registered when the parser is built
    assert cli.main(["model", "show", "leg"]) == EXIT_BUG
    err = capsys.readouterr().err
    assert "Traceback" in err and "internal error (a bug in pedopt" in err
    assert "ValueError: operands could not be broadcast together" in err


def test_pedopt_traceback_shows_a_user_errors_traceback(monkeypatch, capsys):
    argv = ["simulate", "leg", "--location", "mid_span", "--cfc", "7"]
    assert cli.main(argv) == 2
    assert "Traceback" not in capsys.readouterr().err
    monkeypatch.setenv("PEDOPT_TRACEBACK", "1")
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1].startswith("pedopt: error: ")


def test_the_package_raises_no_bare_valueerror_in_its_file_readers():
    """The readers of user files raise UserError (exit 2), never a bare ValueError (a bug)."""
    readers = [
        "pedopt/fields.py",
        "pedopt/model/segment.py",
        "pedopt/sim/rig.py",
        "pedopt/study.py",
        "pedopt/config.py",
        "pedopt/optimise/settings.py",
        "pedopt/uncertainty/settings.py",
        "pedopt/corridors/format.py",
        "pedopt/corridors/readers.py",
        "pedopt/injury.py",
    ]
    offenders = [
        f"{name}:{i}"
        for name in readers
        for i, line in enumerate((repo_root() / name).read_text().splitlines(), 1)
        if "raise ValueError(" in line
    ]
    assert not offenders, offenders


# ---------------------------------------------------------------- damaged checkpoints
@pytest.fixture(scope="module")
def checkpointed_run(tmp_path_factory):
    """A quick leg run stopped right after its first checkpoint (the DOE's first batch)."""
    from pedopt.optimise.driver import Run, execute, start_run
    from pedopt.optimise.settings import load_settings

    class Stop(Exception):
        pass

    original = Run.save_checkpoint

    def save_then_stop(self):
        original(self)
        raise Stop

    out = tmp_path_factory.mktemp("ckpt") / "run"
    Run.save_checkpoint = save_then_stop
    try:
        with pytest.raises(Stop):
            execute(start_run("leg", load_settings("quick"), out_dir=out))
    finally:
        Run.save_checkpoint = original
    return out


def _copy(run: Path, tmp_path: Path) -> Path:
    import shutil

    dest = tmp_path / "run"
    shutil.copytree(run, dest)
    return dest


def _resume(run: Path) -> list[str]:
    return ["optimise", "leg", "--profile", "quick", "--resume", str(run), "--no-report"]


def _chunk(run: Path) -> Path:
    state = json.loads((run / "checkpoint" / "state.json").read_text())
    return run / "checkpoint" / state["evaluation_files"][0][0]


DAMAGES = {
    "empty algorithm.pkl": lambda run: (run / "checkpoint" / "algorithm.pkl").write_bytes(b""),
    "truncated chunk": lambda run: _chunk(run).write_bytes(_chunk(run).read_bytes()[:100]),
    "deleted chunk": lambda run: _chunk(run).unlink(),
    "truncated state.json": lambda run: (run / "checkpoint" / "state.json").write_text('{"sta'),
    "truncated doe_state.json": lambda run: (run / "checkpoint" / "doe_state.json").write_text("{"),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_damaged_checkpoint_file_is_one_line_naming_it(
    checkpointed_run, tmp_path, capsys, damage
):
    run = _copy(checkpointed_run, tmp_path)
    target = {
        "empty algorithm.pkl": run / "checkpoint" / "algorithm.pkl",
        "truncated chunk": _chunk(run),
        "deleted chunk": _chunk(run),
        "truncated state.json": run / "checkpoint" / "state.json",
        "truncated doe_state.json": run / "checkpoint" / "doe_state.json",
    }[damage]
    DAMAGES[damage](run)
    assert cli.main(_resume(run)) == EXIT_USER_ERROR
    line = _one_error_line(capsys.readouterr().err)
    assert str(target) in line and "damaged or missing" in line and "--force" in line, line


@pytest.mark.parametrize("what", ["state.json", "checkpoint folder"])
def test_a_deleted_checkpoint_is_refused_and_names_force(checkpointed_run, tmp_path, capsys, what):
    import shutil

    run = _copy(checkpointed_run, tmp_path)
    if what == "state.json":
        (run / "checkpoint" / "state.json").unlink()
    else:
        shutil.rmtree(run / "checkpoint")
    assert cli.main(_resume(run)) == EXIT_USER_ERROR
    line = _one_error_line(capsys.readouterr().err)
    assert f"cannot resume {run}" in line and "--force" in line, line


def test_a_run_killed_before_its_first_checkpoint_resumes_from_the_start(tmp_path):
    """An empty checkpoint folder and no outputs: nothing was lost, so nothing is refused."""
    from pedopt.optimise.driver import _missing_checkpoint

    run = tmp_path / "run"
    (run / "checkpoint").mkdir(parents=True)
    assert _missing_checkpoint(run) is None
    (run / "evaluations.csv").write_text("eval\n")
    assert "outputs" in _missing_checkpoint(run)


# ---------------------------------------------------------------- interruptions
def _group_members(pgid: int) -> list[int]:
    members = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            members.append(int(stat.parent.name))
    return members


@pytest.mark.skipif(usable_cores() < 2 or not Path("/proc").is_dir(), reason="needs 2 cores")
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_an_interrupted_parallel_run_leaves_no_worker_behind(tmp_path, signum):
    out = tmp_path / "run"
    argv = ["optimise", "leg", "--profile", "quick", "--jobs", "2", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "pedopt", *argv, "--no-report", "--progress", "never"],
        cwd=repo_root(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: its workers are found by it
    )
    try:
        # a hang guard, not a speed check: only a run that never checkpoints meets it
        for _ in range(60_000):
            if (out / "checkpoint" / "state.json").exists() or proc.poll() is not None:
                break
            time.sleep(0.01)
        assert proc.poll() is None, proc.communicate()
        assert len(_group_members(proc.pid)) >= 2, "no worker process was started"
        proc.send_signal(signum)
        proc.send_signal(signum)  # a second one: stop at once
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    for _ in range(500):  # workers told to stop may take a moment to exit
        left = _group_members(proc.pid)
        if not left:
            break
        time.sleep(0.01)
    assert not left, f"worker processes left behind: {left}"


# ---------------------------------------------------------------- wrong types everywhere
def _leaves(table, prefix=()):
    """(path, value) of every leaf of a parsed TOML document (list items included)."""
    if isinstance(table, dict):
        for key, value in table.items():
            yield from _leaves(value, (*prefix, key))
    elif isinstance(table, list) and table and isinstance(table[0], dict):
        for i, item in enumerate(table):
            yield from _leaves(item, (*prefix, i))
    else:
        yield prefix, table


def _with(table, path, value):
    import copy

    out = copy.deepcopy(table)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


def _wrong(value):
    """A value of another TOML type than ``value``."""
    if isinstance(value, str):
        return 1.5
    if isinstance(value, bool):
        return "yes"
    return "x"  # numbers and lists of numbers


def _shipped(kind: str, root: Path) -> list[Path]:
    """The shipped files of ``kind`` in ``root``, a copy of configs/ (never the repository's)."""
    if kind == "rig":
        return sorted((root / "rigs").glob("*.toml"))
    if kind == "model":
        return [root / f"{s}.toml" for s in ("leg", "thigh")]
    if kind == "study":  # beside the copied model and rig, so its relative paths hold
        return [root / "studies" / "leg.toml"]
    return [root / "optimise.toml"]


def _load(kind: str, path: Path, profile: str) -> None:
    from pedopt.model.space import ParameterSpace
    from pedopt.optimise.settings import load_settings
    from pedopt.study import load_study

    if kind == "rig":
        load_rig_spec(path)
    elif kind == "study":
        load_study(path)
    elif kind == "model":  # the bounds are read when the decision variables are laid out
        ParameterSpace(load_segment(path), bottoming_out_m=0.05)
    else:
        load_settings(profile, path)


@pytest.mark.parametrize("kind", ["rig", "model", "study", "settings"])
def test_every_field_of_the_wrong_type_is_a_user_error_never_a_crash(tmp_path, kind):
    """Each leaf of each shipped file, one at a time, replaced by a value of another type."""
    import shutil
    import tomllib

    import tomli_w

    from pedopt.errors import UserError

    crashes, checked = [], 0
    shutil.copytree(config_dir(), tmp_path / "configs")
    for source in _shipped(kind, tmp_path / "configs"):
        table = tomllib.loads(source.read_text())
        free_text = {"description", "source", "name", "citation", "sources", "notes"}
        for path, value in _leaves(table):
            if isinstance(path[-1], str) and (path[-1] in free_text or "source" in path):
                continue  # free text: any text is fine, and a number is refused below
            target = source.parent / f"_wrong_{source.name}"
            target.write_text(tomli_w.dumps(_with(table, path, _wrong(value))))
            checked += 1
            try:
                _load(kind, target, str(path[0]))
            except UserError:
                continue
            except Exception as exc:  # noqa: BLE001 - any other exception is the finding
                crashes.append(f"{source.name}: {'.'.join(map(str, path))}: {exc!r}")
                continue
            if kind != "model" or path[0] != "table4":
                crashes.append(
                    f"{source.name}: {'.'.join(map(str, path))}: accepted {_wrong(value)!r}"
                )
    assert checked > 3
    assert not crashes, crashes


def test_the_interruption_message_counts_what_the_checkpoint_holds(checkpointed_run, tmp_path):
    """A second Ctrl-C stops mid-generation: evaluations since the checkpoint are not in it."""
    from pedopt.optimise.driver import start_run
    from pedopt.optimise.settings import load_settings

    run_dir = _copy(checkpointed_run, tmp_path)
    run = start_run("leg", load_settings("quick"), resume=run_dir)
    try:
        state = json.loads((run_dir / "checkpoint" / "state.json").read_text())
        saved = state["evaluation_files"][-1][2]
        assert run.where() == f"DOE batch 0 ({saved} evaluations)"
        run.evaluator.evaluate(run.study.space.lower[None, :] + 1e-6)  # not checkpointed
        assert run.evaluator.n_evaluated == saved + 1
        assert run.where() == f"DOE batch 0 ({saved} evaluations)"
    finally:
        run.evaluator.close()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "ctrl-c"])
def test_a_signal_right_after_the_resuming_line_gets_pedopts_message(
    checkpointed_run, tmp_path, signum
):
    run_dir = _copy(checkpointed_run, tmp_path)
    proc = subprocess.Popen(
        [sys.executable, "-m", "pedopt", *_resume(run_dir), "--progress", "never"],
        cwd=repo_root(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        lines = []
        for line in proc.stderr:
            lines.append(line)
            if "resuming the DOE" in line:
                proc.send_signal(signum)
                break
        _, rest = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    err = "".join(lines) + rest
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "resume with: pedopt optimise leg --resume" in err.strip().splitlines()[-1], err
