"""``--resume`` refuses a run whose corridors or model changed, and says what changed.

A run is interrupted after its first checkpoint; its corridors (a copy) or its
model file (a copy via ``PEDOPT_CONFIGS``) are then edited by one value.
Resuming would mix designs scored against two different targets, so it must be
refused; with nothing changed, it must be accepted.
"""

from __future__ import annotations

import shutil

import pandas as pd
import pytest

from pedopt.config import repo_root
from pedopt.optimise.driver import Progress, Run, execute, start_run
from pedopt.optimise.settings import load_settings


class Interrupted(Exception):
    """Stands in for a kill right after the first checkpoint."""


@pytest.fixture
def interrupted_run(tmp_path, monkeypatch):
    corridors = tmp_path / "corridors"
    shutil.copytree(repo_root() / "corridors", corridors)
    configs = tmp_path / "configs"
    shutil.copytree(repo_root() / "configs", configs)
    monkeypatch.setenv("PEDOPT_CONFIGS", str(configs))
    settings = load_settings("quick")
    original = Run.save_checkpoint

    def checkpoint_then_die(self):
        original(self)
        raise Interrupted

    monkeypatch.setattr(Run, "save_checkpoint", checkpoint_then_die)
    out = tmp_path / "run"
    with pytest.raises(Interrupted):
        execute(start_run("thigh", settings, out_dir=out, corridor_dir=corridors))
    monkeypatch.setattr(Run, "save_checkpoint", original)
    assert (out / "checkpoint" / "state.json").is_file()
    return out, corridors, configs, settings


def _resume(run_dir, corridors, settings):
    return start_run(
        "thigh", settings, resume=run_dir, corridor_dir=corridors, progress=Progress(False)
    )


def test_unchanged_inputs_resume(interrupted_run):
    out, corridors, configs, settings = interrupted_run
    # rewritten through the same code path as the edits below, but with the same values
    for name in ("thigh_mid_span.csv", "thigh_distal_third.csv"):
        pd.read_csv(corridors / name).to_csv(corridors / name, index=False)
    (configs / "thigh.toml").write_text((configs / "thigh.toml").read_text())
    run = _resume(out, corridors, settings)
    assert run.stage == "doe" and run.evaluator.n_evaluated > 0


def test_changed_corridor_value_is_refused(interrupted_run):
    out, corridors, _, settings = interrupted_run
    path = corridors / "thigh_mid_span.csv"
    table = pd.read_csv(path)
    row = len(table) // 2
    table.loc[row, "mean_Nm"] *= 1.01  # one point of the average, 1 % up, still in the band
    table.to_csv(path, index=False)
    with pytest.raises(ValueError, match="corridor_digest") as refused:
        _resume(out, corridors, settings)
    assert "model_digest" not in str(refused.value)


def test_changed_corridor_band_is_refused(interrupted_run):
    out, corridors, _, settings = interrupted_run
    path = corridors / "thigh_distal_third.csv"
    table = pd.read_csv(path)
    table.loc[len(table) - 1, "upper_Nm"] *= 1.02
    table.to_csv(path, index=False)
    with pytest.raises(ValueError, match="corridor_digest") as refused:
        _resume(out, corridors, settings)
    assert "model_digest" not in str(refused.value)


def test_changed_model_file_is_refused(interrupted_run):
    out, corridors, configs, settings = interrupted_run
    model = configs / "thigh.toml"
    text = model.read_text()
    assert text.count("mass_kg = 2.865") == 1
    model.write_text(text.replace("mass_kg = 2.865", "mass_kg = 2.900"))  # section T2
    with pytest.raises(ValueError, match="model_digest") as refused:
        _resume(out, corridors, settings)
    assert "corridor_digest" not in str(refused.value)


def _set_numerics(run_dir, value):
    import tomllib

    import tomli_w

    config = tomllib.loads((run_dir / "config.toml").read_text())
    if value is None:
        config.pop("numerics")
    else:
        config["numerics"] = value
    (run_dir / "config.toml").write_text(tomli_w.dumps(config))


def test_run_records_its_numerics_version(interrupted_run):
    import tomllib

    from pedopt.numerics import NUMERICS_VERSION

    out, _, _, _ = interrupted_run
    assert tomllib.loads((out / "config.toml").read_text())["numerics"] == NUMERICS_VERSION


@pytest.mark.parametrize("recorded", [None, 1])  # a run made before the version was recorded
def test_resume_across_numerics_is_refused(interrupted_run, recorded):
    from pedopt.errors import UserError

    out, corridors, _, settings = interrupted_run
    _set_numerics(out, recorded)
    with pytest.raises(UserError, match="made with numerics version 1") as refused:
        _resume(out, corridors, settings)
    text = str(refused.value)
    assert "\n" not in text and "--out" in text and "would not compare" in text
