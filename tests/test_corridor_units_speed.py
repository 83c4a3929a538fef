"""Time corridors judged by their test speed, --trust-units, and a study's own configurations.

Every curve here is synthetic, made in the test: a four-point tibia impact whose force rises
to about 3 kN over a stated duration. Each test starts from the command line a user types
and the files they would have; the messages are read as the user reads them.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from pedopt import cli
from pedopt import corridors as pc
from pedopt.corridors.units import PLAUSIBLE_TRAVEL_MM, plausibility_problem
from pedopt.errors import UserError

EXAMPLE_STUDY = Path(__file__).resolve().parents[1] / "examples" / "tibia_four_point" / "study.toml"
OWN = ["--segment", "tibia", "--location", "four_point", "--ram-position", "0.5"]


def _force(t: np.ndarray, duration: float, scale: float = 1.0) -> np.ndarray:
    """A synthetic impact: force (N) rising to 3 kN x ``scale`` at ``duration``."""
    return 3000.0 * scale * (t / duration) ** 1.5


def _specimens(folder: Path, duration_ms: float, n: int = 4, *, header: str = "") -> Path:
    """n force-time curves over 0..duration_ms (ms, as the file says) and metadata.csv."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(22)
    meta = ["specimen,mass_kg,sex,age,exclude"]
    for i in range(n):
        t = np.linspace(0.0, duration_ms * (1 + 0.03 * i), 60)
        f = _force(t, duration_ms, 1 + 0.05 * rng.normal())
        rows = [header] if header else []
        if header.count(",") == 2:  # a rig export: time, force, displacement
            rows += [f"{a:.8g},{b:.6g},{6.0 * a:.6g}" for a, b in zip(t, f, strict=True)]
        else:
            rows += [f"{a:.8g},{b:.6g}" for a, b in zip(t, f, strict=True)]
        (folder / f"T{i}.csv").write_text("\n".join(rows) + "\n")
        meta.append(f"T{i},0.45,M,{50 + i},no")
    (folder / "metadata.csv").write_text("\n".join(meta) + "\n")
    return folder


def _build(folder: Path, out: Path, *extra: str, name: str = "tibia_4pt") -> list[str]:
    return [
        "corridors",
        "build",
        "--specimens",
        str(folder),
        "--configuration",
        name,
        *OWN,
        "--quantity",
        "force",
        "--abscissa",
        "time",
        "--no-scaling",
        "--failure-moment",
        "250",
        "--bottoming-out-mm",
        "0",
        "--synthetic",
        "--citation",
        "synthetic curves made in the test",
        "--out-dir",
        str(out),
        *extra,
    ]


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("pedopt: error: ")]
    assert len(lines) == 1, err
    return lines[0]


def _advised_x_scale(message: str) -> float | None:
    found = re.findall(r"use --x-scale (\S+?)(?=[ ;,)]|$)", message)
    assert len(found) <= 1, message
    return float(found[0]) if found else None


# ------------------------------------------------------------------ the rule


@pytest.mark.parametrize("speed", [1.5, 6.0])
def test_time_window_is_the_plausible_travel_at_the_test_speed(speed: float) -> None:
    lo, hi = PLAUSIBLE_TRAVEL_MM
    y = np.array([0.0, 1000.0, 3000.0])

    def problem(span_ms: float) -> str | None:
        x = np.array([0.0, span_ms / 2, span_ms])
        return plausibility_problem("c.csv", x, y, "force", "time", ram_speed_m_s=speed)

    # the window's ends, in ms, follow from the speed (m/s == mm/ms)
    assert problem(lo / speed * 1.001) is None
    assert problem(hi / speed * 0.999) is None
    assert "mm of ram travel" in (problem(lo / speed * 0.99) or "")
    assert "mm of ram travel" in (problem(hi / speed * 1.01) or "")


def test_another_speed_is_offered_only_where_it_is_a_plausible_test_speed() -> None:
    y = np.array([0.0, 1000.0, 3000.0])
    # 0.58 ms written in seconds at 6 m/s: the curve as it is would need > 1.7 km/s
    x = np.array([0.0, 0.00029, 0.00058])
    message = plausibility_problem("c.csv", x, y, "force", "time", ram_speed_m_s=6.0)
    assert message is not None and "looks like seconds; use --x-scale 1000" in message
    assert "--ram-speed-m-s" not in message
    # 580 ms at 6 m/s: microseconds, or a slow test (0.0017-0.34 m/s) is possible too
    message = plausibility_problem("c.csv", x * 1e6, y, "force", "time", ram_speed_m_s=6.0)
    assert message is not None and "looks like microseconds; use --x-scale 0.001" in message
    assert "if the test ran at 0.00172-0.345 m/s instead" in message


# ------------------------------------------------------------------ build


def test_sub_millisecond_impact_at_6_m_s_builds_and_checks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _specimens(tmp_path / "spec", 0.58, header="time_ms,force_N")
    out = tmp_path / "out"
    assert cli.main(_build(folder, out, "--ram-speed-m-s", "6")) == 0
    c = pc.load_corridor(out / "tibia_4pt.csv")
    assert c.abscissa == "time" and c.ram_speed_m_s == 6.0
    assert 0.55 < c.max_x < 0.6  # ms, the duration of the curves (shared extent)
    capsys.readouterr()
    assert cli.main(["corridors", "check", "--dir", str(out)]) == 0
    assert "units not checked" not in capsys.readouterr().out


@pytest.mark.parametrize(
    ("duration", "x_scale"),
    [(0.58, "1000"), (580.0, "1")],  # the old advice followed, or a file of 580 in ms
)
def test_580_ms_at_6_m_s_is_refused_and_the_advice_is_consistent(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], duration: float, x_scale: str
) -> None:
    folder = _specimens(tmp_path / "spec", duration)
    out = tmp_path / "out"
    argv = _build(folder, out, "--ram-speed-m-s", "6", "--x-scale", x_scale)
    assert cli.main(argv) == 2
    message = _error(capsys)
    assert "580 ms" in message and "6 m/s" in message and "3.48e+03 mm of ram travel" in message
    assert "--ram-speed-m-s" in message
    advised = _advised_x_scale(message)
    assert advised is not None and advised != 1000.0
    # following the advice gives a corridor consistent with its own speed
    argv[argv.index("--x-scale") + 1] = f"{advised:g}"
    assert cli.main(argv) == 0
    c = pc.load_corridor(out / "tibia_4pt.csv")
    lo, hi = PLAUSIBLE_TRAVEL_MM
    assert lo <= c.max_x * c.ram_speed_m_s <= hi
    assert c.max_x == pytest.approx(0.58, rel=0.01)


def test_the_default_speed_on_a_6_m_s_test_names_the_speed_not_a_scale(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _specimens(tmp_path / "spec", 0.58)
    assert cli.main(_build(folder, tmp_path / "out")) == 2
    message = _error(capsys)
    assert "--ram-speed-m-s" in message and "the default of --ram-speed-m-s" in message
    assert "1.5 m/s" in message and "0.87 mm of ram travel" in message
    # no unit of time makes a 0.58 ms curve a 1.5 m/s test: no scale is advised
    assert _advised_x_scale(message) is None
    low, high = map(float, re.search(r"ram speed of ([\d.]+)-([\d.e+]+) m/s", message).groups())
    assert low < 6.0 < high


def test_seconds_at_the_default_speed_offer_both_consistent_fixes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a 26 ms test at 1.5 m/s written in seconds: the scale fits the default speed, but
    # the default may not be the test's, so both are named
    folder = _specimens(tmp_path / "spec", 0.026)
    argv = _build(folder, tmp_path / "out")
    assert cli.main(argv) == 2
    message = _error(capsys)
    assert "--ram-speed-m-s" in message and "looks like seconds" in message
    assert _advised_x_scale(message) == 1000.0
    assert cli.main([*argv, "--x-scale", "1000"]) == 0


# ------------------------------------------------------------------ stored corridors


def test_check_refuses_a_stored_corridor_inconsistent_with_its_speed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _specimens(tmp_path / "spec", 0.58)
    out = tmp_path / "out"
    assert cli.main(_build(folder, out, "--ram-speed-m-s", "6")) == 0
    toml = out / "tibia_4pt.toml"
    good = toml.read_text()
    # the same points stated at the Ivarsson speed: 0.87 mm of travel
    toml.write_text(good.replace("ram_speed_m_s = 6.0", "ram_speed_m_s = 1.5"))
    capsys.readouterr()
    assert cli.main(["corridors", "check", "--dir", str(out)]) == 2
    message = _error(capsys)
    assert "tibia_4pt.csv" in message and "correct ram_speed_m_s in the sidecar" in message
    # the corridor the old advice made: 580 ms at 6 m/s, which the fixed window passed
    toml.write_text(good)
    csv = out / "tibia_4pt.csv"
    lines = csv.read_text().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    csv.write_text(
        "\n".join([lines[0], *(",".join([f"{float(r[0]) * 1000:.10g}", *r[1:]]) for r in rows)])
        + "\n"
    )
    assert cli.main(["corridors", "check", "--dir", str(out)]) == 2
    message = _error(capsys)
    assert "3.48e+03 mm of ram travel" in message
    assert "multiply that column by 0.001" in message


# ------------------------------------------------------------------ --trust-units


def test_trust_units_warns_records_and_the_corridor_then_loads(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _specimens(tmp_path / "spec", 0.58)
    out = tmp_path / "out"
    assert cli.main(_build(folder, out)) == 2
    refusal = _error(capsys).removeprefix("pedopt: error: ")
    assert cli.main(_build(folder, out, "--trust-units")) == 0
    err = capsys.readouterr().err
    assert f"pedopt: warning: units not checked (--trust-units): {refusal}" in err
    side = tomllib.loads((out / "tibia_4pt.toml").read_text())
    assert side["trust_units"] is True
    assert f"units not checked (--trust-units): {refusal}." in side["notes"]
    assert cli.main(["corridors", "check", "--dir", str(out)]) == 0
    assert "tibia_4pt  provenance=synthetic  units not checked" in capsys.readouterr().out
    assert cli.main(["corridors", "show", "tibia_4pt", "--dir", str(out)]) == 0
    # it is the sidecar key that lets it load
    del side["trust_units"]
    (out / "tibia_4pt.toml").write_text(tomli_w.dumps(side))
    with pytest.raises(UserError, match="mm of ram travel"):
        pc.load_corridor(out / "tibia_4pt.csv")
    side["trust_units"] = "yes"
    (out / "tibia_4pt.toml").write_text(tomli_w.dumps(side))
    with pytest.raises(UserError, match=r"key trust_units: 'yes'; expected true or false"):
        pc.load_corridor(out / "tibia_4pt.csv")


def test_trust_units_on_plausible_curves_marks_nothing(tmp_path: Path) -> None:
    folder = _specimens(tmp_path / "spec", 0.58)
    out = tmp_path / "out"
    assert cli.main(_build(folder, out, "--ram-speed-m-s", "6", "--trust-units")) == 0
    side = tomllib.loads((out / "tibia_4pt.toml").read_text())
    assert "trust_units" not in side and "units not checked" not in side["notes"]


# ------------------------------------------------------------------ import


def _digitised(folder: Path, duration_ms: float) -> list[str]:
    folder.mkdir(parents=True)
    files = []
    for label, k in (("average", 1.0), ("upper", 1.15), ("lower", 0.85)):
        t = np.linspace(0.0, duration_ms, 50)
        (folder / f"{label}.csv").write_text(
            "".join(f"{a:.6g},{b:.6g}\n" for a, b in zip(t, _force(t, duration_ms, k), strict=True))
        )
        files += [f"--{label}", str(folder / f"{label}.csv")]
    return files


def _import(files: list[str], out: Path, name: str, *extra: str) -> list[str]:
    return [
        "corridors",
        "import",
        *files,
        "--configuration",
        name,
        "--quantity",
        "force",
        "--abscissa",
        "time",
        "--grid-step",
        "0.05",
        "--failure-moment",
        "250",
        "--bottoming-out-mm",
        "0",
        "--provenance",
        "synthetic",
        "--citation",
        "synthetic curves made in the test",
        "--out-dir",
        str(out),
        *extra,
    ]


def test_import_takes_a_configuration_of_ones_own(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = _digitised(tmp_path / "in", 5.0)
    out = tmp_path / "out"
    assert cli.main(_import(files, out, "femur_ap")) == 2
    message = _error(capsys)
    assert "--segment, --location and --ram-position" in message and "--study" in message
    argv = _import(files, out, "femur_ap", "--segment", "femur", "--location", "mid_span")
    argv += ["--ram-position", "0.5", "--ram-speed-m-s", "6"]
    assert cli.main(argv) == 0
    c = pc.load_corridor(out / "femur_ap.csv")
    assert (c.segment, c.location, c.ram_position, c.ram_speed_m_s) == (
        "femur",
        "mid_span",
        0.5,
        6.0,
    )
    # judged at its stated speed: 5 ms is 30 mm at 6 m/s, but 300 mm at 60 m/s
    argv[argv.index("6")] = "60"
    assert cli.main(argv) == 2
    assert "mm of ram travel" in _error(capsys)


def test_import_with_a_study_takes_its_rig(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pedopt.study import load_study

    files = _digitised(tmp_path / "in", 5.0)
    out = tmp_path / "out"
    study = ["--study", str(EXAMPLE_STUDY)]
    assert cli.main(_import(files, out, "tibia_four_pt", *study)) == 2
    assert "no configuration 'tibia_four_pt'; the study has tibia_four_point" in _error(capsys)
    assert cli.main(_import(files, out, "tibia_four_point", *study)) == 0
    c = pc.load_corridor(out / "tibia_four_point.csv")
    # the example's model is a tibia; its rig loads four-point at mid-span, at 2 m/s
    assert (c.segment, c.location, c.ram_position, c.ram_speed_m_s) == (
        "tibia",
        "four_point",
        0.5,
        2.0,
    )
    # and the study accepts the corridor for that configuration
    loaded = load_study(EXAMPLE_STUDY, corridor_dir=out)
    assert loaded.configurations == ["tibia_four_point"]
    # an explicit option wins over the study
    argv = _import(files, out, "tibia_four_point", *study, "--ram-speed-m-s", "3")
    assert cli.main(argv) == 0
    assert pc.load_corridor(out / "tibia_four_point.csv").ram_speed_m_s == 3.0


def test_import_trust_units_is_recorded(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = _digitised(tmp_path / "in", 0.58)
    out = tmp_path / "out"
    argv = _import(files, out, "tibia_4pt", *OWN, "--grid-step", "0.01")
    assert cli.main(argv) == 2
    assert "the default of --ram-speed-m-s" in _error(capsys)
    assert cli.main([*argv, "--trust-units"]) == 0
    assert "pedopt: warning: units not checked (--trust-units)" in capsys.readouterr().err
    side = tomllib.loads((out / "tibia_4pt.toml").read_text())
    assert side["trust_units"] is True and "units not checked (--trust-units)" in side["notes"]
    assert cli.main(["corridors", "check", "--dir", str(out)]) == 0


# ------------------------------------------------------------------ show


def test_show_takes_a_folders_own_name_and_lists_it_when_missing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _specimens(tmp_path / "spec", 0.58)
    out = tmp_path / "out"
    assert cli.main(_build(folder, out, "--ram-speed-m-s", "6")) == 0
    assert cli.main(_build(folder, out, "--ram-speed-m-s", "6", name="tibia_b")) == 0
    capsys.readouterr()
    assert cli.main(["corridors", "show", "tibia_4pt", "--dir", str(out)]) == 0
    table = capsys.readouterr().out
    assert re.search(r"^tibia_4pt\s+tibia\s+four_point\s", table, re.M)
    assert "tibia_b" not in table
    assert cli.main(["corridors", "show", "leg_mid_span", "--dir", str(out)]) == 2
    assert _error(capsys) == (
        f"pedopt: error: no corridor 'leg_mid_span' in {out}; it holds tibia_4pt, tibia_b"
    )


# ------------------------------------------------------------------ wide files


def test_a_three_column_file_without_columns_names_columns(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _specimens(tmp_path / "spec", 0.58, header="time_ms,force_N,displacement_mm")
    out = tmp_path / "out"
    argv = _build(folder, out, "--ram-speed-m-s", "6")
    assert cli.main(argv) == 2
    message = _error(capsys)
    assert "--columns X,Y" in message and "time_ms, force_N, displacement_mm" in message
    assert "--decimal" not in message
    assert cli.main([*argv, "--columns", "time_ms,force_N"]) == 0
    # import has no --columns: its message does not name one
    files = ["--average", str(folder / "T0.csv"), "--upper", str(folder / "T1.csv")]
    files += ["--lower", str(folder / "T2.csv")]
    assert cli.main(_import(files, out, "tibia_4pt", *OWN, "--ram-speed-m-s", "6")) == 2
    message = _error(capsys)
    assert "time_ms, force_N, displacement_mm" in message
    assert "--columns" not in message and "--decimal" not in message
