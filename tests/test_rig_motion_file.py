"""A rig's ``[motion] table_ms_mm`` naming a ``time_ms,displacement_mm`` CSV beside it.

``corridors build`` writes a specimen folder's mean displacement-time table as
``build/<configuration>/motion_table.csv``; a rig file names it (relative to itself), and
the impactor then moves as the test did, here a femur impactor slowing from 1.7 to
1.2 m/s. The file is checked by the inline table's rules, each error naming file and row.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from simcases import shipped
from test_rig_files import leg, leg_chars, write_study

from pedopt import cli
from pedopt.fields import ModelFileError
from pedopt.sim.rig import build_rig, load_rig_spec
from pedopt.sim.simulate import simulate
from pedopt.sim.types import SimOptions

V0, V1, T_MS = 1.7, 1.2, 4.0  # m/s at contact and at the table's end, over 4 ms


def decelerating_csv(step_ms: float = 0.25) -> str:
    """Uniform deceleration from V0 to V1 over T_MS: d = V0 t - (V0 - V1) t^2 / (2 T)."""
    t = np.arange(0.0, T_MS + 1e-9, step_ms)
    d = V0 * t - (V0 - V1) * t**2 / (2 * T_MS)  # m/s x ms = mm
    rows = "".join(f"{a:.6g},{b:.9g}\n" for a, b in zip(t, d, strict=True))
    return "time_ms,displacement_mm\n" + rows


def motion_rig(tmp_path: Path, csv_text: str, name: str = "motion_table.csv") -> Path:
    """The shipped leg rig's text with its speed replaced by a table file, written beside it."""
    folder = tmp_path / "rigs"
    (folder / "build").mkdir(parents=True, exist_ok=True)
    (folder / "build" / name).write_text(csv_text)
    text = leg(("motion", "speed_m_s", None), ("motion", "table_ms_mm", f'"build/{name}"'))
    path = folder / "rig.toml"
    path.write_text(text)
    return path


def refused(tmp_path: Path, csv_text: str) -> str:
    path = motion_rig(tmp_path, csv_text)
    with pytest.raises(ModelFileError) as info:
        load_rig_spec(path)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_the_impactor_follows_a_decelerating_table_file(tmp_path):
    path = motion_rig(tmp_path, decelerating_csv())
    rig = build_rig(shipped("leg")[0], load_rig_spec(path), location="mid_span")
    res = simulate(rig, leg_chars(), SimOptions(travel=0.006, engine="numpy"))
    ok = np.isfinite(res.deflection[0])
    table = pd.read_csv(path.parent / "build" / "motion_table.csv")
    expected = np.interp(res.time[ok], table["time_ms"] * 1e-3, table["displacement_mm"] * 1e-3)
    assert res.status[0] == 0
    np.testing.assert_allclose(res.deflection[0, ok], expected, rtol=1e-9, atol=1e-12)
    # the table ends (4 ms, 5.8 mm) before the 6 mm of travel asked for: the run ends there
    assert res.time[ok][-1] == pytest.approx(T_MS * 1e-3, abs=1e-9)
    # and the impactor really slowed: 1.7 m/s over the first samples, 1.2 m/s at the end
    speed = np.diff(res.deflection[0, ok]) / np.diff(res.time[ok])
    assert speed[0] == pytest.approx(V0, abs=0.02) and speed[-1] == pytest.approx(V1, abs=0.02)


def test_a_table_file_and_the_same_rows_inline_are_one_motion(tmp_path):
    text = decelerating_csv(step_ms=1.0)
    from_file = load_rig_spec(motion_rig(tmp_path, text))
    rows = [line.split(",") for line in text.splitlines()[1:]]
    inline = ", ".join(f"[{a}, {b}]" for a, b in rows)
    inline_path = tmp_path / "inline.toml"
    inline_path.write_text(
        leg(("motion", "speed_m_s", None), ("motion", "table_ms_mm", f"[{inline}]"))
    )
    assert from_file.motion_table == load_rig_spec(inline_path).motion_table
    assert from_file.speed_m_s is None


@pytest.mark.parametrize(
    ("csv_text", "where", "rule"),
    [
        ("time_s,displacement_mm\n0,0\n1,1.5\n", "header", "expected exactly the columns"),
        ("time_ms,displacement_mm,force_N\n0,0,0\n", "header", "time_ms,displacement_mm"),
        ("time_ms,displacement_mm\n", "", "at least two rows"),
        ("time_ms,displacement_mm\n0,0\n1,abc\n", "row 2", "displacement_mm 'abc' is not a"),
        ("time_ms,displacement_mm\n0,0\n1,1.5,3\n", "row 2", "3 values; expected 2"),
        ("time_ms,displacement_mm\n0.5,0\n1,1.5\n", "row 1", "expected (0 ms, 0 mm)"),
        ("time_ms,displacement_mm\n0,0\n2,3\n2,3.5\n", "row 3", "not after 2 ms"),
        ("time_ms,displacement_mm\n0,0\n2,3\n3,2.5\n", "row 3", "must not move back"),
        # displacements written in metres: 0.03 "mm" of travel
        ("time_ms,displacement_mm\n0,0\n20,0.03\n", "row 2", "looks like metres"),
        # times written in seconds: 30 mm in 0.02 "ms" is 1500 m/s
        ("time_ms,displacement_mm\n0,0\n0.01,15\n0.02,30\n", "row 2", "look like seconds"),
    ],
)
def test_a_bad_table_file_names_its_file_and_row(tmp_path, csv_text, where, rule):
    message = refused(tmp_path, csv_text)
    csv = tmp_path / "rigs" / "build" / "motion_table.csv"
    prefix = f"{csv}: {where}: " if where else f"{csv}: "
    assert message.startswith(prefix), message
    assert rule in message, message
    assert f"the motion table of {tmp_path / 'rigs' / 'rig.toml'}" in message


def test_the_inline_table_is_checked_by_the_same_rules(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(
        leg(("motion", "speed_m_s", None), ("motion", "table_ms_mm", "[[0, 0], [0.01, 15]]"))
    )
    with pytest.raises(ModelFileError) as info:
        load_rig_spec(path)
    assert str(info.value).startswith(f"{path}: motion.table_ms_mm: row 2: 1500 m/s")
    assert "look like seconds" in str(info.value)


def test_a_missing_table_file_is_named_relative_to_the_rig(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(leg(("motion", "speed_m_s", None), ("motion", "table_ms_mm", '"none.csv"')))
    with pytest.raises(ModelFileError) as info:
        load_rig_spec(path)
    assert str(info.value) == (
        f"{path}: motion.table_ms_mm: {tmp_path / 'none.csv'} does not exist (a path relative "
        "to the rig)"
    )


def test_pedopt_simulate_study_moves_the_ram_as_the_table_file_says(tmp_path, capsys):
    (tmp_path / "build").mkdir()
    (tmp_path / "build" / "motion_table.csv").write_text(decelerating_csv())
    text = leg(("motion", "speed_m_s", None), ("motion", "table_ms_mm", '"build/motion_table.csv"'))
    study = write_study(tmp_path, text)
    out = tmp_path / "h.csv"
    argv = ["simulate", "--study", str(study), "--configuration", "leg_mid_span", "--cfc", "0"]
    assert cli.main([*argv, "--out", str(out), "--dt", "2e-5"]) == 0
    h = pd.read_csv(out)
    table = pd.read_csv(tmp_path / "build" / "motion_table.csv")
    np.testing.assert_allclose(
        h["deflection_mm"], np.interp(h["time_s"] * 1e3, table["time_ms"], table["displacement_mm"])
    )
    # a bad file in a study: one line, exit 2
    (tmp_path / "build" / "motion_table.csv").write_text("time_ms,displacement_mm\n0,0\n1,x\n")
    capsys.readouterr()
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "motion_table.csv: row 2:" in err, err
