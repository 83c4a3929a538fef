"""Tests of pedopt.corridors: format rules, import, reconstruction, CLI and plots."""

from __future__ import annotations

import importlib.util
import math
import shutil
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

from pedopt import cli, plotting
from pedopt import corridors as pc
from pedopt.corridors.readers import read_datasets
from pedopt.errors import UserError

REPO = Path(__file__).resolve().parent.parent
SHIPPED = REPO / "corridors"

GOOD_ROWS = [
    ("0", "0", "0", "0"),
    ("1", "10", "8", "12"),
    ("2", "25", "20", "30"),
    ("3", "50", "40", "60"),
]


def sidecar(name: str = "leg_mid_span", **overrides: Any) -> dict[str, Any]:
    segment, location = pc.KNOWN_CONFIGURATIONS[name]
    data: dict[str, Any] = {
        "configuration": name,
        "segment": segment,
        "location": location,
        "ram_speed_m_s": 1.5,
        "ram_position": pc.RAM_POSITION[location],
        "failure_moment_Nm": 50.0,
        "risk50_moment_Nm": 45.0,
        "bottoming_out_mm": 1.0,
        "citation": "test data",
        "provenance": "synthetic",
    }
    data.update(overrides)
    return {k: v for k, v in data.items() if v is not None}


def write_pair(
    directory: Path,
    name: str = "leg_mid_span",
    rows: list[tuple[str, ...]] | None = None,
    header: str = "deflection_mm,mean_Nm,lower_Nm,upper_Nm",
    meta: dict[str, Any] | None = None,
) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    rows = GOOD_ROWS if rows is None else rows
    text = header + "\n" + "".join(",".join(r) + "\n" for r in rows)
    path = directory / f"{name}.csv"
    path.write_text(text, encoding="utf-8")
    (directory / f"{name}.toml").write_text(
        tomli_w.dumps(sidecar(name) if meta is None else meta), encoding="utf-8"
    )
    return path


def expect_error(path: Path, *parts: str) -> pc.CorridorError:
    with pytest.raises(pc.CorridorError) as info:
        pc.load_corridor(path)
    msg = str(info.value)
    for part in parts:
        assert part in msg, f"{part!r} not in {msg!r}"
    return info.value


def load_build_script():
    spec = importlib.util.spec_from_file_location(
        "build_reconstructed", SHIPPED / "build_reconstructed.py"
    )
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ----------------------------------------------------------------- valid file, basics


def test_valid_pair_loads_with_properties(tmp_path: Path) -> None:
    c = pc.load_corridor(write_pair(tmp_path))
    assert c.name == "leg_mid_span" and (c.segment, c.location) == ("leg", "mid_span")
    np.testing.assert_allclose(c.deflection_mm, [0, 1, 2, 3])
    np.testing.assert_allclose(c.deflection_m, [0, 0.001, 0.002, 0.003])
    assert c.max_deflection_m == pytest.approx(0.003)
    assert c.peak_mean_Nm == 50.0
    assert c.provenance == "synthetic" and not c.is_reconstructed()
    assert "SYNTHETIC" in c.provenance_label
    assert c.source_path == tmp_path / "leg_mid_span.csv"
    with pytest.raises(ValueError):
        c.mean_Nm[0] = 1.0  # read-only arrays


# ----------------------------------------------------------------- one test per rule


def test_rule_missing_column(tmp_path: Path) -> None:
    rows = [r[:2] + r[3:] for r in GOOD_ROWS]
    path = write_pair(tmp_path, rows=rows, header="deflection_mm,mean_Nm,upper_Nm")
    expect_error(path, "leg_mid_span.csv", "header", "column lower_Nm", "missing column")


def test_rule_non_numeric(tmp_path: Path) -> None:
    rows = list(GOOD_ROWS)
    rows[2] = ("2", "abc", "20", "30")
    path = write_pair(tmp_path, rows=rows)
    expect_error(path, "leg_mid_span.csv", "row 3", "column mean_Nm", "'abc' is not a number")


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_rule_not_finite(tmp_path: Path, bad: str) -> None:
    rows = list(GOOD_ROWS)
    rows[1] = ("1", "10", "8", bad)
    path = write_pair(tmp_path, rows=rows)
    expect_error(path, "leg_mid_span.csv", "row 2", "column upper_Nm", "not finite")


def test_rule_deflection_strictly_increasing(tmp_path: Path) -> None:
    rows = list(GOOD_ROWS)
    rows[3] = ("2", "50", "40", "60")
    path = write_pair(tmp_path, rows=rows)
    expect_error(
        path, "leg_mid_span.csv", "row 4", "column deflection_mm", "expected strictly increasing"
    )


def test_rule_negative_deflection(tmp_path: Path) -> None:
    rows = [("-0.5", "0", "0", "0"), *GOOD_ROWS[1:]]
    path = write_pair(tmp_path, rows=rows)
    expect_error(path, "leg_mid_span.csv", "row 1", "column deflection_mm", "negative deflection")


def test_rule_lower_above_mean(tmp_path: Path) -> None:
    rows = list(GOOD_ROWS)
    rows[2] = ("2", "25", "26.5", "30")
    path = write_pair(tmp_path, rows=rows)
    err = expect_error(
        path,
        "leg_mid_span.csv, row 3, column lower_Nm",
        "lower_Nm (26.5) > mean_Nm (25)",
        "expected lower_Nm <= mean_Nm <= upper_Nm",
    )
    assert (err.row, err.column) == (3, "lower_Nm")


def test_rule_mean_above_upper(tmp_path: Path) -> None:
    rows = list(GOOD_ROWS)
    rows[1] = ("1", "13", "8", "12")
    path = write_pair(tmp_path, rows=rows)
    expect_error(path, "leg_mid_span.csv, row 2, column upper_Nm", "mean_Nm (13) > upper_Nm (12)")


def test_rule_too_few_rows(tmp_path: Path) -> None:
    path = write_pair(tmp_path, rows=GOOD_ROWS[:2], meta=sidecar(bottoming_out_mm=0.5))
    expect_error(path, "leg_mid_span.csv", "row 2", "column deflection_mm", "at least 3")


def test_rule_missing_sidecar_key(tmp_path: Path) -> None:
    path = write_pair(tmp_path, meta=sidecar(bottoming_out_mm=None))
    expect_error(path, "leg_mid_span.toml", "key bottoming_out_mm", "missing required key")


def test_rule_missing_sidecar_file(tmp_path: Path) -> None:
    path = write_pair(tmp_path)
    path.with_suffix(".toml").unlink()
    expect_error(path, "leg_mid_span.toml", "missing sidecar")


def test_rule_configuration_names_its_file(tmp_path: Path) -> None:
    meta = sidecar()
    meta["configuration"] = "leg_quarter_span"
    path = write_pair(tmp_path, meta=meta)
    expect_error(path, "leg_mid_span.toml", "key configuration", "differs from the file name")
    meta["configuration"] = "leg mid/span"
    path = write_pair(tmp_path, meta=meta)
    expect_error(path, "leg_mid_span.toml", "key configuration", "not a file-name-safe")


def test_a_study_may_name_its_own_configurations(tmp_path: Path) -> None:
    """Names outside the paper's five carry their own location and span fraction."""
    meta = sidecar(configuration="tibia_4pt", segment="tibia", location="four_point")
    meta["ram_position"] = 0.5
    path = write_pair(tmp_path / "a", name="tibia_4pt", meta=meta)
    c = pc.load_corridor(path)
    assert (c.name, c.segment, c.location) == ("tibia_4pt", "tibia", "four_point")
    meta["ram_position"] = 1.2
    path.with_suffix(".toml").write_text(tomli_w.dumps(meta), encoding="utf-8")
    expect_error(path, "tibia_4pt.toml", "key ram_position", "fraction of the span in (0, 1)")
    # a paper location still fixes the fraction, whatever the name
    meta.update(location="mid_span", ram_position=0.4)
    path.with_suffix(".toml").write_text(tomli_w.dumps(meta), encoding="utf-8")
    expect_error(path, "tibia_4pt.toml", "key ram_position", "does not match location")


def test_rule_bad_provenance(tmp_path: Path) -> None:
    path = write_pair(tmp_path, meta=sidecar(provenance="published"))
    expect_error(path, "leg_mid_span.toml", "key provenance", "bad provenance 'published'")


def test_rule_segment_mismatch(tmp_path: Path) -> None:
    path = write_pair(tmp_path, meta=sidecar(segment="thigh"))
    expect_error(path, "leg_mid_span.toml", "key segment", "does not match configuration")


def test_rule_location_mismatch(tmp_path: Path) -> None:
    path = write_pair(tmp_path, meta=sidecar(location="distal_third"))
    expect_error(path, "leg_mid_span.toml", "key location", "does not match configuration")


def test_rule_ram_position_mismatch(tmp_path: Path) -> None:
    path = write_pair(tmp_path, meta=sidecar(ram_position=1 / 3))
    expect_error(path, "leg_mid_span.toml", "key ram_position", "does not match location")


def test_rule_bottoming_out_outside_corridor(tmp_path: Path) -> None:
    path = write_pair(tmp_path, meta=sidecar(bottoming_out_mm=7.0))
    expect_error(path, "leg_mid_span.toml", "key bottoming_out_mm", "outside")


def test_check_corridors_unknown_name_and_orphans(tmp_path: Path) -> None:
    write_pair(tmp_path / "a")
    (tmp_path / "a" / "leg_quarter.csv").write_text("x\n", encoding="utf-8")
    with pytest.raises(pc.CorridorError, match="leg_quarter.csv: CSV without sidecar"):
        pc.check_corridors(tmp_path / "a")

    write_pair(tmp_path / "b")
    (tmp_path / "b" / "leg_mid_span.toml").unlink()
    with pytest.raises(pc.CorridorError, match="CSV without sidecar"):
        pc.check_corridors(tmp_path / "b")

    write_pair(tmp_path / "c")
    (tmp_path / "c" / "thigh_mid_span.toml").write_text(
        tomli_w.dumps(sidecar("thigh_mid_span")), encoding="utf-8"
    )
    with pytest.raises(pc.CorridorError, match="thigh_mid_span.toml: sidecar without CSV"):
        pc.check_corridors(tmp_path / "c")

    # a non-sidecar TOML (e.g. the reconstruction inputs) is ignored
    write_pair(tmp_path / "d")
    (tmp_path / "d" / "other_inputs.toml").write_text('title = "x"\n', encoding="utf-8")
    assert [c.name for c in pc.check_corridors(tmp_path / "d")] == ["leg_mid_span"]


def test_load_corridors_segment_filter_and_missing(tmp_path: Path) -> None:
    for name in ("leg_mid_span", "thigh_mid_span", "thigh_distal_third"):
        write_pair(tmp_path, name=name)
    thigh = pc.load_corridors(tmp_path, segment="thigh")
    assert list(thigh) == ["thigh_distal_third", "thigh_mid_span"]
    assert list(pc.load_corridors(tmp_path)) == sorted(
        ["leg_mid_span", "thigh_mid_span", "thigh_distal_third"]
    )
    # any non-empty subset of a segment's configurations loads
    assert list(pc.load_corridors(tmp_path, segment="leg")) == ["leg_mid_span"]
    with pytest.raises(pc.CorridorError, match="corridor directory not found"):
        pc.load_corridors(tmp_path / "missing", segment="leg")
    (tmp_path / "none").mkdir()
    with pytest.raises(pc.CorridorError, match=r"none: no leg corridors.*leg_mid_span\.csv"):
        pc.load_corridors(tmp_path / "none", segment="leg")
    (tmp_path / "leg_distal_third.toml").write_text(
        tomli_w.dumps(sidecar("leg_distal_third")), encoding="utf-8"
    )
    with pytest.raises(pc.CorridorError, match="leg_distal_third.toml: sidecar without CSV"):
        pc.load_corridors(tmp_path, segment="leg")


def test_default_corridor_dir_and_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("PEDOPT_CORRIDORS", raising=False)
    assert pc.default_corridor_dir() == SHIPPED
    monkeypatch.setenv("PEDOPT_CORRIDORS", str(tmp_path))
    assert pc.default_corridor_dir() == tmp_path


def test_write_corridor_round_trip_and_no_partial_write(tmp_path: Path) -> None:
    c = pc.load_corridor(write_pair(tmp_path / "src"))
    out = pc.write_corridor(c, tmp_path / "out")
    np.testing.assert_array_equal(out.mean_Nm, c.mean_Nm)
    assert out.sidecar_dict() == c.sidecar_dict()
    with pytest.raises(pc.CorridorError):
        pc.Corridor(**{**_fields(c), "lower": c.mean + 1.0})
    assert not list((tmp_path / "out").glob(".*.tmp"))


def _fields(c: pc.Corridor) -> dict[str, Any]:
    return {k: getattr(c, k) for k in c.__dataclass_fields__}


def test_synthetic_corridor(tmp_path: Path) -> None:
    template = pc.load_corridor(SHIPPED / "leg_distal_third.csv")
    d = np.linspace(0.0, 30.0, 31)
    s = pc.synthetic_corridor("leg_distal_third", d, 5.0 * d, band_fraction=0.2, template=template)
    assert s.provenance == "synthetic" and "SYNTHETIC" in s.provenance_label
    np.testing.assert_allclose(s.upper_Nm, 6.0 * d)
    np.testing.assert_allclose(s.lower_Nm, 4.0 * d)
    assert s.bottoming_out_mm == template.bottoming_out_mm
    assert s.failure_moment_Nm == template.failure_moment_Nm
    assert s.ram_position == template.ram_position
    assert pc.write_corridor(s, tmp_path).provenance == "synthetic"
    with pytest.raises(ValueError):
        pc.synthetic_corridor("leg_mid_span", d, d, template=template)


# ----------------------------------------------------------------- import


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_import_messy_digitised_curves(tmp_path: Path) -> None:
    # average: piecewise linear through (0,0), (4,10), (10,70); unsorted, duplicate x=4
    # (9 and 11 -> 10), WebPlotDigitizer-style header
    avg = _write(tmp_path / "avg.csv", "X,Y\n10,70\n4,9\n0,0\n4,11\n7,40\n")
    # upper: no header, different spacing, ends first (at 9.3 mm)
    up = _write(tmp_path / "up.csv", "9.3,92.4\n0,0\n2,7.5\n")
    # lower: header, comma-and-space separated, runs past the others (to 12 mm)
    lo = _write(tmp_path / "lo.csv", "x, y\n0, 0\n4, 5\n12, 45\n")
    out = tmp_path / "out"
    c = pc.import_digitized(
        avg,
        up,
        lo,
        configuration="thigh_mid_span",
        out_dir=out,
        citation="digitised test",
        risk50_moment_Nm=50.0,
        bottoming_out_mm=4.0,
    ).corridor
    # common range 0 .. 9.3 (last x common to all three), 0.5 mm grid plus the end
    assert c.deflection_mm[0] == 0.0 and c.deflection_mm[-1] == pytest.approx(9.3)
    np.testing.assert_allclose(np.diff(c.deflection_mm[:-1]), 0.5)
    assert c.n_rows == 20
    at = {round(float(d), 3): i for i, d in enumerate(c.deflection_mm)}
    assert c.mean_Nm[at[2.0]] == pytest.approx(5.0)  # halfway to the averaged (4, 10)
    assert c.mean_Nm[at[4.0]] == pytest.approx(10.0)
    assert c.mean_Nm[at[7.0]] == pytest.approx(40.0)
    assert c.mean_Nm[at[8.5]] == pytest.approx(55.0)
    assert c.upper_Nm[at[1.0]] == pytest.approx(3.75)
    assert c.upper_Nm[at[5.0]] == pytest.approx(7.5 + 3 * (92.4 - 7.5) / 7.3)
    assert c.lower_Nm[at[8.0]] == pytest.approx(5 + 4 * 40 / 8)
    assert c.failure_moment_Nm == pytest.approx(c.peak_mean_Nm)  # default: peak of average
    assert c.provenance == "digitized"
    # written and valid on disk
    reloaded = pc.load_corridor(out / "thigh_mid_span.csv")
    np.testing.assert_allclose(reloaded.mean_Nm, c.mean_Nm)
    assert reloaded.risk50_moment_Nm == 50.0 and reloaded.bottoming_out_mm == 4.0


def test_import_starts_at_first_common_x_and_rejects_crossing(tmp_path: Path) -> None:
    avg = _write(tmp_path / "avg.csv", "1,10\n3,30\n5,50\n")
    up = _write(tmp_path / "up.csv", "0,0\n5,70\n")
    lo = _write(tmp_path / "lo.csv", "0.2,0\n5,40\n")
    c = pc.import_digitized(
        avg,
        up,
        lo,
        configuration="leg_mid_span",
        out_dir=tmp_path / "o",
        citation="t",
        risk50_moment_Nm=40.0,
        bottoming_out_mm=3.0,
        grid_step=1.0,
    ).corridor
    np.testing.assert_allclose(c.deflection_mm, [1, 2, 3, 4, 5])

    bad_lo = _write(tmp_path / "bad_lo.csv", "1,0\n3,35\n5,40\n")  # above average at 3 mm
    with pytest.raises(pc.CorridorError, match=r"at 3 mm: lower 35 Nm.*crosses the average by 5"):
        pc.import_digitized(
            avg,
            up,
            bad_lo,
            configuration="leg_mid_span",
            out_dir=tmp_path / "o2",
            citation="t",
            risk50_moment_Nm=40.0,
            bottoming_out_mm=3.0,
            grid_step=1.0,
        )
    assert not (tmp_path / "o2" / "leg_mid_span.csv").exists()


def test_import_rejects_non_numeric_line(tmp_path: Path) -> None:
    avg = _write(tmp_path / "avg.csv", "x,y\n0,0\n1,oops\n2,3\n")
    up = _write(tmp_path / "up.csv", "0,0\n2,5\n")
    with pytest.raises(pc.CorridorError, match=r"avg.csv, line 3, column y"):
        pc.import_digitized(
            avg,
            up,
            up,
            configuration="leg_mid_span",
            out_dir=tmp_path,
            citation="t",
            risk50_moment_Nm=1.0,
            bottoming_out_mm=1.0,
        )


# ----------------------------------------------------------------- imports as digitisers export


def _shape(d: np.ndarray) -> np.ndarray:
    """A leg-like moment-deflection average (Nm): flesh phase, kink at 24 mm, bone phase."""
    t = np.clip((d - 24.0) / 16.0, 0.0, 1.0)
    return 291.0 * np.where(d < 24.0, 0.2 * (d / 24.0) ** 2, 0.2 + 0.8 * (1 - (1 - t) ** 1.5))


def _digitised(folder: Path, seed: int, noise: float = 0.003, **fmt: Any) -> dict[str, Path]:
    """Average, upper and lower digitised one by one: own x points (40-160), y noise of
    ``noise`` x the peak, written in the dialect ``fmt`` (sep, dec, scale_x, scale_y)."""
    rng = np.random.default_rng(seed)
    sep, dec = fmt.get("sep", ","), fmt.get("dec", ".")
    sx, sy = fmt.get("scale_x", 1.0), fmt.get("scale_y", 1.0)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for label, factor in (("average", 1.0), ("upper", 1.24), ("lower", 0.76)):
        n = int(rng.integers(40, 161))
        d = np.sort(rng.uniform(0.0, 40.0, n))
        d[0], d[-1] = 0.0, 40.0
        y = _shape(d) * factor + rng.normal(0.0, noise * 291.0, n)
        lines = [f"{a * sx:.7g}{sep}{b * sy:.7g}" for a, b in zip(d, y, strict=True)]
        text = "\n".join(line.replace(".", dec) if dec != "." else line for line in lines)
        paths[label] = _write(folder / f"{label}.csv", fmt.get("header", "") + text + "\n")
    return paths


def _import(paths: dict[str, Path], out: Path, **kw: Any) -> pc.Imported:
    return pc.import_digitized(
        paths["average"],
        paths["upper"],
        paths["lower"],
        configuration="leg_mid_span",
        out_dir=out,
        citation="synthetic digitisation (test)",
        risk50_moment_Nm=280.0,
        bottoming_out_mm=24.0,
        **kw,
    )


def test_import_per_curve_grids_with_digitising_noise(tmp_path: Path) -> None:
    for seed in range(6):
        paths = _digitised(tmp_path / f"in{seed}", seed, noise=0.004)
        result = _import(paths, tmp_path / f"out{seed}")
        r = result.repairs
        assert r.tolerance == pytest.approx(pc.DEFAULT_ORDER_TOLERANCE * result.corridor.peak_mean)
        # every repair is reported, lies within the tolerance and made the band valid
        assert all(0 < x.amount <= r.tolerance for x in r.repairs)
        assert r.summary() in result.corridor.notes
        c = pc.load_corridor(tmp_path / f"out{seed}" / "leg_mid_span.csv")
        assert np.all(c.lower <= c.mean) and np.all(c.mean <= c.upper)
        for x in r.repairs:
            i = int(np.argmin(np.abs(c.x - x.x)))
            bound = c.lower if x.side == "lower" else c.upper
            assert bound[i] == pytest.approx(c.mean[i]) == pytest.approx(x.after)
        # the average follows the digitised line (noise 0.4 %), except where random
        # digitised points cut the corner of the kink at 24 mm
        away = np.abs(c.x - 24.0) > 2.0
        np.testing.assert_allclose(c.mean[away], _shape(c.x[away]), atol=0.02 * 291)
    # the crossings sit where the band is narrower than the noise: near the origin
    assert r.count > 0 and max(x.x for x in r.repairs) < 10.0
    # strict ordering (tolerance 0) refuses, naming the file and the option
    with pytest.raises(pc.CorridorError, match=r"(upper|lower).csv.*raise --order-tolerance"):
        _import(paths, tmp_path / "strict", order_tolerance=0.0)


def test_import_refuses_a_real_crossing_even_with_tolerance(tmp_path: Path) -> None:
    paths = _digitised(tmp_path / "in", 1, noise=0.0)
    paths["upper"], paths["lower"] = paths["lower"], paths["upper"]  # swapped files
    with pytest.raises(pc.CorridorError, match=r"more than the order tolerance 5.82 Nm"):
        _import(paths, tmp_path / "out")


@pytest.mark.parametrize(
    ("sep", "dec", "header"),
    [
        (";", ",", "X;Y\n"),
        ("\t", ",", ""),
        (" ", ",", "x y\n"),
        ("\t", ".", ""),
        (", ", ".", "x, y\n"),
    ],
)
def test_import_detects_separator_and_decimal(
    tmp_path: Path, sep: str, dec: str, header: str
) -> None:
    plain = _import(_digitised(tmp_path / "plain", 2), tmp_path / "o1").corridor
    paths = _digitised(tmp_path / "dialect", 2, sep=sep, dec=dec, header=header)
    result = _import(paths, tmp_path / "o2")
    np.testing.assert_array_equal(result.corridor.mean, plain.mean)
    np.testing.assert_array_equal(result.corridor.upper, plain.upper)
    expected = {";": "semicolon", "\t": "tab", " ": "whitespace", ", ": "comma"}[sep]
    assert result.dialects["average"].describe().startswith(expected)
    assert result.dialects["average"].decimal == dec


def test_import_dialect_ambiguities_are_refused_with_the_fix(tmp_path: Path) -> None:
    both = _write(tmp_path / "both.csv", "12,5,103,2\n13,0,110,4\n")
    with pytest.raises(pc.CorridorError, match=r"both.csv, line 1: 4 values per row.*--decimal ,"):
        _read(both)
    with pytest.raises(pc.CorridorError, match="comma as both separator and decimal mark"):
        _read(both, decimal=",")
    mixed = _write(tmp_path / "mixed.csv", "1.234,5;7\n2,0;8\n")
    with pytest.raises(pc.CorridorError, match=r"mixed.csv, line 1: '1.234,5' mixes"):
        _read(mixed)
    # stated explicitly, a whitespace file with decimal commas reads
    x, y, dialect = _read(_write(tmp_path / "ws.csv", "12,5 103,2\n13 110,4\n"), decimal=",")
    assert list(x) == [12.5, 13.0] and list(y) == [103.2, 110.4] and dialect.separator == " "


def _read(path: Path, **kw: Any) -> Any:
    from pedopt.corridors.readers import read_xy

    return read_xy(path, label="average curve", **kw)


@pytest.mark.parametrize(
    ("scale", "match", "fix"),
    [
        (
            {"scale_x": 0.001},
            r"x spans 0-0.04 .*looks like metres; use --x-scale 1000",
            {"x_scale": 1000.0},
        ),
        (
            {"scale_y": 1000.0},
            r"peak \|y\| is .* Nm.*looks like Nmm; use --y-scale 0.001",
            {"y_scale": 0.001},
        ),
        ({"scale_x": 10.0}, r"x spans 0-400 .*use --x-scale 0.1", {"x_scale": 0.1}),
    ],
)
def test_import_refuses_implausible_units_naming_file_and_fix(
    tmp_path: Path, scale: dict[str, float], match: str, fix: dict[str, float]
) -> None:
    paths = _digitised(tmp_path / "in", 3, **scale)
    with pytest.raises(UserError, match=match) as info:
        _import(paths, tmp_path / "out")
    assert str(paths["average"]) in str(info.value)  # the real file, no placeholder
    c = _import(paths, tmp_path / "out", **fix).corridor
    assert c.max_x == pytest.approx(40.0) and c.peak_mean == pytest.approx(291, rel=0.02)
    assert "multiplied by" in c.notes


def test_import_never_writes_the_shipped_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    paths = _digitised(tmp_path / "in", 4)
    before = {p.name: p.read_bytes() for p in SHIPPED.iterdir() if p.is_file()}
    for out in (SHIPPED, SHIPPED / "nested", Path(str(SHIPPED) + "/.")):
        with pytest.raises(UserError, match="is the shipped corridors/ folder"):
            _import(paths, out)
    argv = ["corridors", "import", "--configuration", "leg_mid_span", "--citation", "t"]
    argv += [f"--{k}={v}" for k, v in paths.items()]
    assert cli.main([*argv, "--out-dir", str(SHIPPED)]) == 2
    assert "shipped corridors/ folder" in capsys.readouterr().err
    # without --out-dir the import goes to ./my_corridors
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("PEDOPT_CORRIDORS", raising=False)
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "my_corridors" / "leg_mid_span.csv").is_file()
    assert "next: pedopt corridors check --dir my_corridors" in out
    assert out.count("read ") == 3 and "(comma-separated, decimal point)" in out
    assert "repaired " in out or "no ordering repairs" in out
    assert {p.name: p.read_bytes() for p in SHIPPED.iterdir() if p.is_file()} == before


def test_cli_import_reports_every_repair(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paths = _digitised(tmp_path / "in", 0, noise=0.004)
    argv = ["corridors", "import", "--configuration", "leg_mid_span", "--citation", "t"]
    argv += [f"--{k}={v}" for k, v in paths.items()]
    assert cli.main([*argv, "--out-dir", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    summary = next(line for line in out.splitlines() if line.startswith("repaired "))
    n = int(summary.split()[1])
    assert n > 0 and sum(line.startswith("  repaired ") for line in out.splitlines()) == n
    assert "order tolerance" in summary and "2 % of the peak average" in summary
    c = pc.load_corridor(tmp_path / "o" / "leg_mid_span.csv")
    assert summary in c.notes
    assert cli.main([*argv, "--out-dir", str(tmp_path / "o2"), "--order-tolerance", "0"]) == 2


def test_cli_tolerance_default_matches_the_library() -> None:
    parser = cli.build_parser()
    args = parser.parse_args(
        ["corridors", "import", "--average", "a", "--upper", "u", "--lower", "l"]
        + ["--configuration", "leg_mid_span"]
    )
    assert args.order_tolerance == pc.DEFAULT_ORDER_TOLERANCE
    assert args.out_dir == "my_corridors"
    # the command line names the kinds without importing the library (fast --help)
    sub = next(a for a in parser._actions if a.dest == "command").choices["corridors"]
    imp = next(a for a in sub._actions if a.dest == "corridors_command").choices["import"]
    choices = {a.dest: a.choices for a in imp._actions if a.dest in ("quantity", "abscissa")}
    assert choices == {"quantity": list(pc.QUANTITIES), "abscissa": list(pc.ABSCISSAE)}


def test_force_time_corridor_import_and_format(tmp_path: Path) -> None:
    # ram force (kN by mistake, then fixed) against time (ms): 1.5 m/s, 40 mm in 26.7 ms
    rng = np.random.default_rng(9)
    folder = tmp_path / "in"
    folder.mkdir()
    paths = {}
    for label, factor in (("average", 1.0), ("upper", 1.2), ("lower", 0.8)):
        t = np.sort(rng.uniform(0, 26.0, 60))
        t[0], t[-1] = 0.0, 26.0
        f = 3.5 * factor * (t / 26.0) ** 2  # kN
        paths[label] = _write(
            folder / f"{label}.csv",
            "".join(f"{a:.5f};{b:.5f}\n".replace(".", ",") for a, b in zip(t, f, strict=True)),
        )
    kw = {"quantity": "force", "abscissa": "time", "grid_step": 0.25}
    with pytest.raises(UserError, match="needs the failure moment"):
        _import(paths, tmp_path / "out", **kw)
    with pytest.raises(
        UserError, match=r"average.csv: peak \|y\| is 3.5 N.*looks like kN; use --y-scale 1000"
    ):
        _import(paths, tmp_path / "out", failure_moment_Nm=300.0, **kw)
    c = _import(paths, tmp_path / "out", failure_moment_Nm=300.0, y_scale=1000.0, **kw).corridor
    assert c.columns == ("time_ms", "mean_N", "lower_N", "upper_N")
    assert (c.quantity, c.abscissa, c.unit, c.x_unit) == ("force", "time", "N", "ms")
    assert c.max_deflection_mm == pytest.approx(39.0)
    text = (tmp_path / "out" / "leg_mid_span.csv").read_text()
    assert text.startswith("time_ms,mean_N,lower_N,upper_N\n")
    side = tomllib.loads((tmp_path / "out" / "leg_mid_span.toml").read_text())
    assert (side["quantity"], side["abscissa"]) == ("force", "time")
    again = pc.load_corridor(tmp_path / "out" / "leg_mid_span.csv")
    np.testing.assert_array_equal(again.mean, c.mean)
    # a header that disagrees with the sidecar is refused, naming both
    (tmp_path / "out" / "leg_mid_span.csv").write_text(text.replace("time_ms", "deflection_mm", 1))
    expect_error(
        tmp_path / "out" / "leg_mid_span.csv",
        "missing column 'time_ms'",
        "the sidecar says force vs time",
    )
    # bottoming out is checked against the ram travel of a time corridor
    side["bottoming_out_mm"] = 45.0
    (tmp_path / "out" / "leg_mid_span.toml").write_text(tomli_w.dumps(side))
    (tmp_path / "out" / "leg_mid_span.csv").write_text(text)
    expect_error(tmp_path / "out" / "leg_mid_span.csv", "ram travel", "[0, 39] mm")


def test_sidecar_quantity_values_are_checked(tmp_path: Path) -> None:
    path = write_pair(tmp_path, meta=sidecar(quantity="torque"))
    expect_error(path, "key quantity", "'torque'; expected one of moment, force")
    path = write_pair(tmp_path, meta=sidecar(provenance="built"))
    expect_error(path, "key build", "a built corridor needs a [build] table")


def test_estimate_bottoming_out_near_kink() -> None:
    d = np.linspace(0, 40, 81)
    m = np.where(d < 24, 2.0 * d, 48 + 20 * (d - 24))
    assert pc.estimate_bottoming_out_mm(d, m) == pytest.approx(24.0)


# ----------------------------------------------------------------- reconstruction


def test_shipped_corridors_equal_fresh_build(tmp_path: Path) -> None:
    script = load_build_script()
    assert script.main(["--out-dir", str(tmp_path)]) == 0
    for name in pc.KNOWN_CONFIGURATIONS:
        for suffix in (".csv", ".toml"):
            fresh = (tmp_path / f"{name}{suffix}").read_bytes()
            shipped = (SHIPPED / f"{name}{suffix}").read_bytes()
            assert fresh == shipped, (
                f"{name}{suffix} differs: rerun corridors/build_reconstructed.py"
            )


def test_reconstruction_properties() -> None:
    script = load_build_script()
    inputs = script.load_inputs()
    built = script.build_corridors(inputs)
    shipped = pc.load_corridors(SHIPPED)
    assert set(built) == set(pc.KNOWN_CONFIGURATIONS) == set(shipped)
    frac = inputs["common"]["bottoming_moment_fraction"]["value"]
    for name, c in shipped.items():
        seg = inputs["segments"][c.segment]
        m_f = seg["failure_moment_Nm"]["value"]
        assert c.is_reconstructed() and "RECONSTRUCTED" in c.provenance_label
        assert "Ivarsson" in c.citation and "build_reconstructed.py" in c.citation
        assert "NOT the published" in c.notes
        assert c.peak_mean_Nm == pytest.approx(m_f)
        assert c.failure_moment_Nm == pytest.approx(m_f) == c.risk50_moment_Nm
        assert c.mean_Nm[-1] == pytest.approx(m_f)  # the peak is at failure
        assert np.all(np.diff(c.mean_Nm) > 0), name  # monotone
        assert c.deflection_mm[0] == 0 and np.all(c.mean_Nm[0] == 0)
        assert c.bottoming_out_mm == seg["bottoming_out_mm"]["value"]
        i_b = int(np.flatnonzero(np.isclose(c.deflection_mm, c.bottoming_out_mm))[0])
        assert c.mean_Nm[i_b] == pytest.approx(frac * m_f)
        # slope jumps at bottoming out (the kink)
        left = (c.mean_Nm[i_b] - c.mean_Nm[i_b - 1]) / 0.5
        right = (c.mean_Nm[i_b + 1] - c.mean_Nm[i_b]) / 0.5
        assert right > 3 * left
        cov = seg["failure_moment_sd_Nm"]["value"] / m_f
        np.testing.assert_allclose(c.upper_Nm, c.mean_Nm * (1 + cov), rtol=1e-8, atol=1e-8)
        assert c.ram_speed_m_s == 1.5
    for seg, mid in (("leg", "leg_mid_span"), ("thigh", "thigh_mid_span")):
        d_b = inputs["segments"][seg]["bottoming_out_mm"]["value"]
        bone = inputs["segments"][seg]["mid_span_bone_phase_mm"]["value"]
        assert shipped[mid].max_deflection_mm == pytest.approx(d_b + bone)
        for third in ("proximal_third", "distal_third"):
            name = f"{seg}_{third}"
            if name in shipped:
                assert shipped[name].max_deflection_mm < shipped[mid].max_deflection_mm
                assert shipped[name].max_deflection_mm == pytest.approx(d_b + bone * 8 / 9)


def test_every_reconstruction_input_has_source_or_assumption() -> None:
    data = tomllib.loads((SHIPPED / "reconstruction_inputs.toml").read_text(encoding="utf-8"))
    cited = ("literature-facts.md", "Table 4", "Experiments section")
    found: list[str] = []

    def walk(node: Any, where: str) -> None:
        if isinstance(node, dict):
            if any(_is_number(v) for v in node.values()):
                assert set(node) == {"value", "source"}, f"{where}: number without source"
                src = node["source"]
                assert isinstance(src, str) and src.strip(), where
                if src.startswith("assumption"):
                    assert src.startswith("assumption: ") and len(src) > 30, where
                else:
                    assert any(c in src for c in cited), f"{where}: source cites nothing"
                found.append(where)
                return
            for k, v in node.items():
                walk(v, f"{where}.{k}" if where else k)
        elif isinstance(node, list):
            assert not any(_is_number(v) for v in node), f"{where}: bare numbers in a list"

    walk(data, "")
    assert len(found) == 13, found  # 5 common/shape + 4 per segment
    for key in ("failure_location", "risk50"):
        for seg in ("leg", "thigh"):
            assert data["segments"][seg][key].startswith("assumption: ")
    assert "8/9" in data["beam_theory"]["derivation"]


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def test_check_shipped_dir_passes() -> None:
    checked = pc.check_corridors(SHIPPED)
    assert [c.name for c in checked] == sorted(pc.KNOWN_CONFIGURATIONS)
    assert all(math.isclose(c.ram_position, pc.RAM_POSITION[c.location]) for c in checked)


# ----------------------------------------------------------------- CLI and plots


def test_cli_check_ok_and_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["corridors", "check", "--dir", str(SHIPPED)]) == 0
    out = capsys.readouterr().out
    assert out.count("OK  ") == 5 and "provenance=reconstructed" in out
    assert "WARNING" in out and "RECONSTRUCTED" in out

    rows = list(GOOD_ROWS)
    rows[2] = ("2", "25", "26", "30")
    write_pair(tmp_path, rows=rows)
    assert cli.main(["corridors", "check", "--dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pedopt: error: ") and "row 3, column lower_Nm" in err
    assert len(err.strip().splitlines()) == 1


def test_cli_show(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["corridors", "show", "--dir", str(SHIPPED)]) == 0
    out = capsys.readouterr().out
    assert "WARNING" in out and "RECONSTRUCTED" in out
    assert "max_defl_mm" in out and "bottoming_mm" in out
    line = next(x for x in out.splitlines() if x.startswith("leg_mid_span "))
    assert line.split() == [
        "leg_mid_span",
        "leg",
        "mid_span",
        "81",
        "40.00",
        "291.0",
        "291.0",
        "291.0",
        "24.00",
        "reconstructed",
        "moment(Nm)/deflection(mm)",
    ]
    assert cli.main(["corridors", "show", "thigh_mid_span", "--dir", str(SHIPPED)]) == 0
    out = capsys.readouterr().out
    assert "thigh_mid_span" in out and "leg_mid_span" not in out
    write_pair(tmp_path, meta=sidecar(provenance="digitized"))
    assert cli.main(["corridors", "show", "--dir", str(tmp_path)]) == 0
    assert "WARNING" not in capsys.readouterr().out
    assert cli.main(["corridors", "show", "knee", "--dir", str(SHIPPED)]) == 2


def test_cli_import(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    avg = _write(tmp_path / "a.csv", "0,0\n10,40\n20,200\n")
    up = _write(tmp_path / "u.csv", "0,0\n10,50\n20,260\n")
    lo = _write(tmp_path / "l.csv", "0,0\n10,30\n20,150\n")
    out = tmp_path / "out"
    argv = ["corridors", "import", "--average", str(avg), "--upper", str(up), "--lower", str(lo)]
    argv += ["--configuration", "leg_distal_third", "--out-dir", str(out)]
    argv += ["--grid-step-mm", "1", "--citation", "Ivarsson 2004 Fig. X (digitised)"]
    argv += ["--risk50", "180", "--bottoming-out-mm", "10"]
    assert cli.main(argv) == 0
    assert "leg_distal_third" in capsys.readouterr().out
    c = pc.load_corridor(out / "leg_distal_third.csv")
    assert c.n_rows == 21 and c.provenance == "digitized"
    assert c.failure_moment_Nm == pytest.approx(200.0) and c.risk50_moment_Nm == 180.0
    assert c.mean_Nm[15] == pytest.approx(120.0)
    # defaults recorded in the notes when risk50 and bottoming out are not given
    argv2 = argv[:-4]
    assert cli.main(argv2 + ["--failure-moment", "210"]) == 0
    c2 = pc.load_corridor(out / "leg_distal_third.csv")
    assert c2.failure_moment_Nm == 210.0 == c2.risk50_moment_Nm
    assert c2.bottoming_out_mm == pytest.approx(10.0)
    assert "estimated" in c2.notes and "assumption" in c2.notes
    assert "replaced the existing digitized corridor" in capsys.readouterr().out


def _side_by_side(paths: dict[str, Path], names: tuple[str, str, str], out: Path) -> Path:
    """The three digitised curves as WebPlotDigitizer's 'Export all' writes them."""
    curves = [np.loadtxt(paths[k], delimiter=",") for k in ("average", "upper", "lower")]
    rows = [",".join(f"{n}," for n in names), "X,Y," * 3]
    for i in range(max(len(c) for c in curves)):
        cells = [f"{c[i, 0]:.7g},{c[i, 1]:.7g}" if i < len(c) else "," for c in curves]
        rows.append(",".join(cells) + ",")  # WebPlotDigitizer ends each row with a comma
    return _write(out, "\n".join(rows) + "\n")


def test_cli_import_of_curves_side_by_side(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """One 'Export all' file (curves of different lengths) imports as the three files do."""
    paths = _digitised(tmp_path / "in", seed=3)
    three = _import(paths, tmp_path / "three").corridor
    wide = _side_by_side(paths, ("Mean", "Upper", "Lower"), tmp_path / "all.csv")
    argv = ["corridors", "import", "--curves", str(wide), "--datasets", "mean,upper,lower"]
    argv += ["--configuration", "leg_mid_span", "--out-dir", str(tmp_path / "one")]
    argv += ["--citation", "synthetic digitisation (test)", "--risk50", "280"]
    argv += ["--bottoming-out-mm", "24"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert f"read upper: {wide} (dataset 'upper')" in out
    one = pc.load_corridor(tmp_path / "one" / "leg_mid_span.csv")
    for field in ("x", "mean", "lower", "upper"):
        np.testing.assert_array_equal(getattr(one, field), getattr(three, field))
    # the wide file given as one curve says how to read it
    argv3 = ["corridors", "import", "--average", str(wide), "--upper", str(wide)]
    argv3 += ["--lower", str(wide), "--configuration", "leg_mid_span"]
    argv3 += ["--out-dir", str(tmp_path / "x")]
    assert cli.main(argv3) == 2
    assert "are read by `pedopt corridors import --curves FILE`" in capsys.readouterr().err
    # the default names are not in this file: the error lists the ones that are
    assert cli.main(argv[:4] + argv[6:]) == 2
    err = capsys.readouterr().err
    assert "no dataset named 'average' for the average curve; the file has 'Mean', 'Upper'" in err
    assert cli.main([*argv, "--average", str(wide)]) == 2
    assert "give --curves FILE or --average/--upper/--lower, not both" in capsys.readouterr().err


def test_side_by_side_curves_refuse_a_half_filled_pair(tmp_path: Path) -> None:
    f = _write(tmp_path / "all.csv", "a,,b,\nX,Y,X,Y\n0,0,0,0\n1,2,1,\n2,3,,\n")
    with pytest.raises(pc.CorridorError, match=r"line 4.*dataset 'b' has an x without its y"):
        read_datasets(f, label="curves")
    f2 = _write(tmp_path / "nonames.csv", "X,Y,X,Y\n0,0,0,0\n1,2,1,3\n")
    with pytest.raises(pc.CorridorError, match="expected a row of dataset names"):
        read_datasets(f2, label="curves")
    f3 = _write(tmp_path / "ok.csv", "a;;b;\nX;Y;X;Y\n0;0,5;0;0\n1;2;1;3\n2;2,5;;\n")
    curves, dialect = read_datasets(f3, label="curves")
    assert list(curves) == ["a", "b"] and dialect.decimal == ","
    np.testing.assert_array_equal(curves["a"][1], [0.5, 2.0, 2.5])
    np.testing.assert_array_equal(curves["b"][0], [0.0, 1.0])


def test_cli_plot_and_plot_corridors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fig" / "c.png"
    assert cli.main(["corridors", "plot", "--dir", str(SHIPPED), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "RECONSTRUCTED" in capsys.readouterr().out

    from matplotlib.figure import Figure

    corridors = pc.load_corridors(SHIPPED, segment="thigh")
    path = plotting.save(plotting.plot_corridors(corridors), tmp_path / "thigh.png")
    assert path.stat().st_size > 10_000
    fig = Figure()
    ax = fig.subplots()
    plotting.draw_corridor(ax, corridors["thigh_mid_span"])
    texts = [t.get_text() for t in ax.texts]
    assert any("RECONSTRUCTED" in t and "Ivarsson" in t for t in texts)
    assert "reconstructed" in ax.get_title()
    assert "(mm)" in ax.get_xlabel() and "(Nm)" in ax.get_ylabel()


def test_shipped_dir_copy_detects_tampering(tmp_path: Path) -> None:
    copy = tmp_path / "c"
    shutil.copytree(SHIPPED, copy, ignore=shutil.ignore_patterns("__pycache__"))
    text = (copy / "thigh_mid_span.csv").read_text(encoding="utf-8").splitlines()
    d, m, lo, up = text[10].split(",")
    text[10] = ",".join([d, m, str(float(m) + 1), up])
    (copy / "thigh_mid_span.csv").write_text("\n".join(text) + "\n", encoding="utf-8")
    with pytest.raises(pc.CorridorError, match=r"thigh_mid_span.csv, row 10, column lower_Nm"):
        pc.check_corridors(copy)
