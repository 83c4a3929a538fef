"""`corridors build` from raw test channels: contact, signs, failure, extent, groups, motion.

Every specimen file here is made by the test (nothing is measured): a force-displacement
channel that starts before contact with a known offset and noise, rises from a known
onset, fractures at a known point and runs on after it. Each option is driven from the
command line text a user writes.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from raw_channels import (
    FAIL_U_MM,
    NOISE_N,
    STEP_MM,
    THRESHOLD_N,
    raw_channel,
    shape,
    write_folder,
)

from pedopt import cli
from pedopt.corridors import load_corridor
from pedopt.corridors.prepare import Curve, align_contact, cut_at_failure, sanitise


def base_argv(folder: Path, out: Path, *extra: str) -> list[str]:
    argv = ["corridors", "build", "--specimens", str(folder), "--configuration", "femur_ap"]
    argv += ["--segment", "femur", "--location", "mid_span", "--ram-position", "0.5"]
    argv += ["--quantity", "force", "--no-scaling", "--out-dir", str(out), "--synthetic"]
    argv += ["--citation", "synthetic raw channels made by the test (not data)"]
    argv += ["--bottoming-out-mm", "0", "--ram-speed-m-s", "1.5"]
    return argv + list(extra)


def sidecar(out: Path, name: str) -> dict:
    return tomllib.loads((out / f"{name}.toml").read_text())


@pytest.fixture
def series(tmp_path: Path) -> tuple[Path, dict[str, tuple[float, float, float]]]:
    """Five raw channels with known (onset mm, offset N, peak N); offsets of 130-250 N."""
    rng = np.random.default_rng(22)
    known = {}
    channels = {}
    for i in range(5):
        onset = float(rng.uniform(2.0, 6.0))
        offset = float(rng.uniform(130.0, 250.0))
        peak = float(rng.uniform(3500.0, 4500.0))
        known[f"S{i + 1}"] = (onset, offset, peak)
        channels[f"S{i + 1}"] = raw_channel(rng, onset, offset, peak, spike=i == 2)
    return write_folder(tmp_path / "raw", channels), known


def onset_tolerance(peak: float) -> float:
    """3 noise SDs over the loading slope at contact, plus 8 samples (the stated rule: the
    noise stays above the baseline 8 samples in a row with probability 1/256)."""
    slope = 0.5 * peak / FAIL_U_MM
    return 3.0 * NOISE_N / slope + 8.0 * STEP_MM


def test_contact_alignment_recovers_onset_and_offset(
    series, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder, known = series
    out = tmp_path / "out"
    argv = base_argv(folder, out, "--contact-threshold", "100", "--failure-moment", "400")
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    side = sidecar(out, "femur_ap")
    assert side["build"]["contact"]["baseline"] == "pre"
    assert side["build"]["contact"]["threshold"] == 100.0
    for rec in side["build"]["specimens"]:
        onset, offset, peak = known[rec["id"]]
        assert abs(rec["contact_shift_mm"] - onset) <= onset_tolerance(peak), rec
        # the median of ~40-120 pre-contact samples of SD 5 N
        assert abs(rec["baseline_offset_N"] - offset) < 2.5, rec
        n_tol = onset_tolerance(peak) / STEP_MM + 1  # the onset tolerance in samples
        assert rec["pre_contact_samples"] == pytest.approx(onset / STEP_MM, abs=n_tol)
        assert f"{rec['id']}: lambda" in text and "contact at x" in text
    c = load_corridor(out / "femur_ap.csv")
    assert c.x[0] == 0.0
    # aligned and offset-free, the mean follows the known curve times the mean peak
    mean_peak = np.mean([p for _, _, p in known.values()])
    u = np.array([2.0, 6.0, 10.0])
    np.testing.assert_allclose(c.mean_at(u), mean_peak * shape(u), atol=0.02 * mean_peak)
    assert "Aligned at first contact (--contact-threshold 100 N" in c.notes
    assert (out / "build" / "femur_ap" / "specimens.png").read_bytes()[:4] == b"\x89PNG"


def test_without_alignment_the_offset_stays_in_the_corridor(series, tmp_path: Path) -> None:
    # the failure mode of the issue: built as given, the corridor starts at the artefact
    folder, known = series
    out = tmp_path / "out"
    assert cli.main(base_argv(folder, out, "--failure-moment", "400")) == 0
    c = load_corridor(out / "femur_ap.csv")
    assert c.mean[0] > 100.0 and np.mean([o for _, o, _ in known.values()]) > 100.0


def test_contact_baselines_first_and_none(series, tmp_path: Path, capsys) -> None:
    folder, _ = series
    out = tmp_path / "out"
    argv = base_argv(folder, out, "--contact-threshold", "100", "--contact-baseline", "first")
    assert cli.main([*argv, "--failure-moment", "400"]) == 0
    side = sidecar(out, "femur_ap")
    for rec in side["build"]["specimens"]:
        first = float((folder / f"{rec['id']}.csv").read_text().splitlines()[1].split(",")[1])
        assert rec["baseline_offset_N"] == pytest.approx(first, abs=1e-6)
    # no baseline removed: the 130-250 N offset is above 100 N from the first sample
    argv = base_argv(folder, out, "--contact-threshold", "100", "--contact-baseline", "none")
    assert cli.main([*argv, "--failure-moment", "400"]) == 2
    err = capsys.readouterr().err
    assert "S1.csv" in err and "no pre-contact part" in err


def test_onset_rule_on_noisy_curves_many_seeds() -> None:
    worst = 0.0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        onset, offset, peak = rng.uniform(1, 8), rng.uniform(0, 300), rng.uniform(2000, 5000)
        x, y = raw_channel(rng, onset, offset, peak, spike=seed % 3 == 0)
        aligned, contact = align_contact(Curve(x, y), THRESHOLD_N, "pre")
        err = abs(contact.x_shift - onset)
        assert err <= onset_tolerance(peak), (seed, err)
        # the median of n pre-contact samples: SE 1.2533 sigma / sqrt(n); 4 SE allowed
        se = 1.2533 * NOISE_N / np.sqrt(contact.onset_index)
        assert abs(contact.baseline - offset) <= 4.0 * se, (seed, contact.baseline - offset)
        assert aligned.x[0] == 0.0 and np.all(np.diff(aligned.x) > 0)
        worst = max(worst, err / onset_tolerance(peak))
    assert worst > 0  # the noise moved some onsets: the tolerance is exercised


def test_flipped_sign_refused_then_flipped(series, tmp_path: Path, capsys) -> None:
    folder, _ = series
    s3 = folder / "S3.csv"
    lines = s3.read_text().splitlines()
    flipped = [lines[0]] + [f"{a},{-float(b):.6f}" for a, b in (r.split(",") for r in lines[1:])]
    s3.write_text("\n".join(flipped) + "\n")
    out = tmp_path / "out"
    argv = base_argv(folder, out, "--contact-threshold", "100", "--failure-moment", "400")
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "S3.csv (S3)" in err and "--flip-y S3" in err and "4 other(s) are positive" in err
    assert cli.main([*argv, "--flip-y", "S3"]) == 0
    text = capsys.readouterr().out
    assert "S3: lambda" in text and "y flipped" in text
    side = sidecar(out, "femur_ap")
    assert side["build"]["flipped"] == ["S3"]
    assert [r.get("flipped", False) for r in side["build"]["specimens"]].count(True) == 1
    assert "y flipped (--flip-y) for S3." in side["notes"]
    assert cli.main([*argv, "--flip-y", "S9"]) == 2
    assert "--flip-y names S9" in capsys.readouterr().err


def test_cut_at_failure_points_and_moment_arm(series, tmp_path: Path, capsys) -> None:
    folder, known = series
    out = tmp_path / "out"
    argv = base_argv(folder, out, "--contact-threshold", "100", "--cut-at-failure", "drop:30")
    assert cli.main(argv) == 2  # a force corridor needs the arm
    assert "--moment-arm-mm" in capsys.readouterr().err
    assert cli.main([*argv, "--moment-arm-mm", "75"]) == 0
    text = capsys.readouterr().out
    side = sidecar(out, "femur_ap")
    f = side["build"]["failure"]
    keys = {"method", "moment_method", "n", "moment_mean_Nm", "moment_sd_Nm", "points", "option"}
    assert set(f) == keys
    assert f["option"] == "drop:30"  # as given: a per-specimen fit re-applies it
    assert f["method"].startswith("drop:30") and "75 mm" in f["moment_method"]
    assert f["n"] == 5 and len(f["points"]) == 5
    for p in f["points"]:
        onset, offset, peak = known[p["specimen"]]
        assert p["x"] == pytest.approx(FAIL_U_MM, abs=onset_tolerance(peak) + 3 * STEP_MM)
        assert p["y"] == pytest.approx(peak, abs=4 * NOISE_N + 3.0)
        assert p["moment_Nm"] == pytest.approx(p["y"] * 75.0 / 1000.0)
        assert f"{p['specimen']}: failure at" in text
    moments = np.array([p["moment_Nm"] for p in f["points"]])
    assert f["moment_mean_Nm"] == pytest.approx(moments.mean())
    assert f["moment_sd_Nm"] == pytest.approx(moments.std(ddof=1))
    c = load_corridor(out / "femur_ap.csv")
    assert c.failure_moment_Nm == pytest.approx(moments.mean())
    assert c.risk50_moment_Nm == pytest.approx(float(np.median(moments)))
    assert "median of the failure points' moments" in c.notes
    # the cut curves end at failure: the corridor does not run into the post-fracture fall
    assert c.max_x <= FAIL_U_MM + 0.5 and np.all(np.diff(c.mean[-20:]) > 0)


@pytest.mark.parametrize(
    ("loading", "arm_mm"),
    [
        ('kind = "three_point"\nposition = 0.5\nnose_radius_mm = 20.0', 75.0),  # 150 x 150 / 300
        (
            'kind = "four_point"\nposition = 0.5\nnose_spacing_mm = 100.0\nnose_radius_mm = 10.0',
            50.0,  # support to inner load a = 100 mm, M = F a / 2
        ),
    ],
)
def test_moment_arm_from_rig_file(series, tmp_path: Path, loading: str, arm_mm: float) -> None:
    folder, _ = series
    rig = tmp_path / "rig.toml"
    rig.write_text(
        'name = "bench"\n[supports]\nkind = "rollers"\nspan_mm = 300.0\ndrop_mm = 0.0\n'
        "cup_mass_kg = 0.3\ncup_inertia_kgm2 = 2.0e-4\n"
        f'[loading]\n{loading}\n[motion]\nspeed_m_s = 1.2\n[measurement]\nquantity = "force"\n'
    )
    out = tmp_path / "out"
    argv = base_argv(folder, out, "--contact-threshold", "100", "--cut-at-failure", "peak")
    assert cli.main([*argv, "--rig", str(rig)]) == 0
    f = sidecar(out, "femur_ap")["build"]["failure"]
    assert f["method"].startswith("peak")
    for p in f["points"]:
        assert p["moment_Nm"] == pytest.approx(p["y"] * arm_mm / 1000.0)


def test_cut_at_failure_rules_directly() -> None:
    u = np.linspace(0, 30, 301)
    # a first fracture at 10 mm (falls 700 N, 34 % of the curve's peak), then the
    # fragments carry more load, up to 2040 N at 30 mm
    y = np.where(u <= 10, 100 * u, np.where(u <= 12, 300.0, 300 + 97.0 * (u - 12)))
    part, fail = cut_at_failure(Curve(u, y), ("drop", 30.0))
    assert fail is not None and fail.x == pytest.approx(10.0) and part.x[-1] == fail.x
    part, fail = cut_at_failure(Curve(u, y), ("peak", 0.0))
    assert fail is not None and fail.x == pytest.approx(30.0)
    assert cut_at_failure(Curve(u, y), ("drop", 40.0))[1] is None  # 700 N < 40 % of 2046 N
    assert cut_at_failure(Curve(u, 100 * u), ("drop", 30.0))[1] is None


def test_extent_reported_and_all_marks_curve_ends(tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(5)
    ends = {"A": 20.0, "B": 5.7, "C": 12.0}
    channels = {}
    for sid, end in ends.items():
        x = np.arange(0.0, end + 1e-9, 0.1)
        channels[sid] = (x, 3000 * shape(x) + rng.normal(size=x.size))
    folder = write_folder(tmp_path / "spec", channels)
    out = tmp_path / "out"
    assert cli.main(base_argv(folder, out, "--failure-moment", "400")) == 0
    text = capsys.readouterr().out
    assert "A: 5.7 of 20 mm used (72 % dropped by --extent shared)" in text
    assert "B: 5.7 of 5.7 mm used (0 % dropped" in text
    rec = {r["id"]: r for r in sidecar(out, "femur_ap")["build"]["specimens"]}
    assert rec["A"]["used_mm"] == pytest.approx([0.0, 5.7]) and rec["A"]["curve_mm"][1] == 20.0
    assert cli.main([*base_argv(folder, out, "--failure-moment", "400"), "--extent", "all"]) == 0
    points = pd.read_csv(out / "build" / "femur_ap" / "corridor_points.csv")
    # B ends at 5.7 mm (3 -> 2 curves); C at 12 mm leaves fewer than --min-curves 2
    steps = points.loc[points["curves_ended"] > 0, "deflection_mm"].to_numpy()
    assert len(steps) == 1 and 5.7 < steps[0] <= 5.7 + 12.0 / 199
    assert points["n_curves"].iloc[-1] == 2
    c = load_corridor(out / "femur_ap.csv")
    assert "curve(s) end inside the corridor" in c.notes and "not smoothed" in c.notes


def test_group_by_builds_one_corridor_per_value(tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(8)
    channels, extra = {}, {"__header__": "direction,test_date"}
    for i in range(6):
        peak = 3000.0 if i % 2 else 4500.0
        x = np.arange(0.0, FAIL_U_MM, 0.1)
        channels[f"P{i}"] = (x, peak * shape(x) + rng.normal(size=x.size))
        extra[f"P{i}"] = ("A-P" if i % 2 else "P-A") + f",2020-01-0{i + 1}"
    folder = write_folder(tmp_path / "spec", channels, meta_extra=extra)
    out = tmp_path / "out"
    assert (
        cli.main([*base_argv(folder, out, "--failure-moment", "400"), "--group-by", "direction"])
        == 0
    )
    text = capsys.readouterr().out
    assert "2 group(s): femur_ap_p_a (P-A), femur_ap_a_p (A-P)" in text
    ap, pa = load_corridor(out / "femur_ap_a_p.csv"), load_corridor(out / "femur_ap_p_a.csv")
    assert ap.mean[-1] == pytest.approx(3000 * shape(ap.x[-1]), rel=0.01)
    assert pa.mean[-1] == pytest.approx(4500 * shape(pa.x[-1]), rel=0.01)
    side = sidecar(out, "femur_ap_a_p")
    assert side["build"]["group"] == {"column": "direction", "value": "A-P"}
    assert sorted(r["id"] for r in side["build"]["specimens"]) == ["P1", "P3", "P5"]
    assert (out / "build" / "femur_ap_p_a" / "specimens.png").is_file()
    assert "Ignored metadata columns: test_date." in side["notes"]
    assert cli.main(["corridors", "check", "--dir", str(out)]) == 0
    assert cli.main([*base_argv(folder, out), "--group-by", "site"]) == 2
    assert "--group-by site: no such column" in capsys.readouterr().err
    assert sanitise(" 6 m/s ") == "6_m_s"


def test_metadata_elsewhere_and_aliases(tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(9)
    channels = {}
    for i in range(3):
        x = np.arange(0.0, FAIL_U_MM, 0.1)
        channels[f"Q{i}"] = (x, 4000 * shape(x) + rng.normal(size=x.size))
    folder = write_folder(tmp_path / "spec", channels)
    # the table the user means lies elsewhere and uses aliases; the folder keeps its own
    other = tmp_path / "tables" / "specimens.csv"
    other.parent.mkdir()
    other.write_text("specimen_id,mass,age_yr\nQ0,70,50\nQ1,80,61\nQ2,75,72\n")
    out = tmp_path / "out"
    argv = base_argv(folder, out, "--failure-moment", "400", "--metadata", str(other))
    argv[argv.index("--no-scaling")] = "--reference-mass-kg"
    argv.insert(argv.index("--reference-mass-kg") + 1, "75")
    assert cli.main(argv) == 0, capsys.readouterr().err
    side = sidecar(out, "femur_ap")
    assert sorted(r["id"] for r in side["build"]["specimens"]) == ["Q0", "Q1", "Q2"]
    assert [r["age"] for r in side["build"]["specimens"]] == [50, 61, 72]
    assert "metadata column 'mass' read as mass_kg (kg assumed" in side["notes"]
    # a unit-less mass in grams is refused, naming the column expected
    other.write_text("specimen_id,mass\nQ0,70000\nQ1,80000\nQ2,75000\n")
    assert cli.main(argv) == 2
    assert "expected a column 'mass_kg' in kg" in capsys.readouterr().err


def test_motion_table_from_a_decelerating_impactor(tmp_path: Path, capsys) -> None:
    """The impactor slows from 1.7 to 1.2 m/s over its travel: the table follows it."""
    v0, v1, travel = 1.7, 1.2, 30.0  # m/s (= mm/ms), mm
    decel = (v1**2 - v0**2) / (2 * travel)  # mm/ms^2, constant
    rng = np.random.default_rng(12)
    channels, onsets = {}, {}
    t = np.arange(0.0, (v1 - v0) / decel, 0.005)  # ms
    x = v0 * t + 0.5 * decel * t**2
    for i in range(4):
        onset = float(rng.uniform(1.0, 3.0))
        onsets[f"T{i}"] = onset
        y = 150.0 + 4000 * shape(x - onset) * (1 + 0.05 * i) + NOISE_N * rng.normal(size=t.size)
        channels[f"T{i}"] = (t, x, y)
    folder = write_folder(tmp_path / "spec", channels, header="time_ms,displacement_mm,force_N")
    out = tmp_path / "out"
    argv = base_argv(folder, out, "--contact-threshold", "100", "--failure-moment", "400")
    argv += ["--columns", "displacement_mm,force_N", "--time-column", "time_ms"]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    path = out / "build" / "femur_ap" / "motion_table.csv"
    assert f'[motion] table_ms_mm = "{path.resolve()}"' in text
    table = pd.read_csv(path)
    assert list(table.columns) == ["time_ms", "displacement_mm"]
    assert (table.iloc[0, 0], table.iloc[0, 1]) == (0.0, 0.0)
    tm, dm = table["time_ms"].to_numpy(), table["displacement_mm"].to_numpy()
    # expected: the mean over specimens of the travel since each one's true contact
    expected = []
    for onset in onsets.values():
        tc = float(np.interp(onset, x, t))
        vc = v0 + decel * tc
        expected.append(vc * tm + 0.5 * decel * tm**2)
    np.testing.assert_allclose(dm, np.mean(expected, axis=0), atol=0.03)
    v = np.gradient(dm, tm)
    assert v[1] == pytest.approx(1.66, abs=0.03) and v[-2] == pytest.approx(1.2, abs=0.05)
    rec = sidecar(out, "femur_ap")["build"]
    assert rec["motion_table"] == "build/femur_ap/motion_table.csv"
    assert all("contact_time_ms" in r for r in rec["specimens"])
    # the time column needs --columns and a deflection abscissa
    bad = base_argv(folder, out, "--failure-moment", "400", "--time-column", "time_ms")
    assert cli.main(bad) == 2
    assert "--time-column time_ms needs --columns" in capsys.readouterr().err


def test_moment_time_corridor_failure_from_its_own_moments(tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(31)
    channels, peaks = {}, {}
    for i in range(4):
        peak = float(rng.uniform(250.0, 350.0))
        t = np.arange(-2.0, 22.0, 0.02)  # ms, the recording starts 2 ms before the trigger
        onset = float(rng.uniform(0.5, 2.0))
        channels[f"M{i}"] = (t, 12.0 + peak * shape(t - onset) + 0.3 * rng.normal(size=t.size))
        peaks[f"M{i}"] = peak
    folder = write_folder(tmp_path / "spec", channels, header="time_ms,moment_Nm")
    out = tmp_path / "out"
    argv = ["corridors", "build", "--specimens", str(folder), "--configuration", "leg_mid_span"]
    argv += ["--abscissa", "time", "--no-scaling", "--out-dir", str(out), "--synthetic"]
    argv += ["--citation", "synthetic (test)", "--contact-threshold", "5", "--cut-at-failure"]
    argv += ["peak"]
    assert cli.main([*argv, "--moment-arm-mm", "75"]) == 2
    assert "a moment corridor's y is the moment already" in capsys.readouterr().err
    assert cli.main(argv) == 0
    f = sidecar(out, "leg_mid_span")["build"]["failure"]
    assert f["moment_method"].startswith("the moment at failure")
    for p in f["points"]:
        assert p["time_ms"] == p["x"] and p["moment_Nm"] == p["y"]
        assert p["y"] == pytest.approx(peaks[p["specimen"]], abs=1.5)
        assert p["x"] == pytest.approx(FAIL_U_MM, abs=0.3)
    c = load_corridor(out / "leg_mid_span.csv")
    assert c.failure_moment_Nm == pytest.approx(f["moment_mean_Nm"])
    assert c.x[0] == 0.0 and c.mean[0] == pytest.approx(0.0, abs=1.0)


def test_specimens_plot_shows_every_curve_in_full(series, tmp_path: Path) -> None:
    from pedopt import plotting
    from pedopt.corridors import Reference, build_corridor
    from pedopt.corridors.build import Preparation

    folder, _ = series
    built = build_corridor(
        folder,
        configuration="femur_ap",
        segment="femur",
        location="mid_span",
        ram_position=0.5,
        out_dir=tmp_path / "out",
        reference=Reference("none"),
        citation="synthetic (test)",
        quantity="force",
        bottoming_out_mm=0.0,
        provenance="synthetic",
        preparation=Preparation(
            contact_threshold=THRESHOLD_N, cut_at_failure="drop:30", moment_arm_mm=75.0
        ),
    )
    fig = plotting.plot_specimens(
        built.scaled, built.corridor, prepared=built.prepared, failure=built.failure
    )
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    full = [r.full.x for r in built.prepared.values()]
    # the pre-contact samples (negative x) and the post-fracture part are on the axes
    assert lo <= min(x.min() for x in full) < 0 and hi >= max(x.max() for x in full)
    assert hi > built.corridor.max_x + 5.0
    grey = [ln for ln in ax.lines if ln.get_color() == "0.72"]
    assert len(grey) == len(built.prepared)
    (ellipse,) = ax.patches[-1:]
    fx = np.array([p["x"] for p in built.failure["points"]])
    fy = np.array([p["y"] for p in built.failure["points"]])
    vals = np.linalg.eigvalsh(np.cov(fx, fy, ddof=1))
    assert sorted([ellipse.width, ellipse.height]) == pytest.approx(sorted(2 * np.sqrt(vals)))
    assert ellipse.center == pytest.approx((fx.mean(), fy.mean()))


def test_metadata_alias_beside_its_column_and_two_aliases(tmp_path: Path) -> None:
    from pedopt.corridors import CorridorError
    from pedopt.corridors.specimens import read_metadata

    path = tmp_path / "m.csv"
    path.write_text("specimen,id,mass_kg\nA,17,70\n")
    rows, ignored, renamed = read_metadata(path)
    assert ignored == ["id"] and renamed == [] and rows["A"]["mass_kg"] == 70.0
    path.write_text("specimen,body_mass_kg,weight_kg\nA,70,71\n")
    with pytest.raises(CorridorError, match="'body_mass_kg' and 'weight_kg' both give mass_kg"):
        read_metadata(path)


def test_raw_looking_curves_name_the_option_that_prepares_them(
    series, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Built as given, raw channels (offset before contact, record past fracture) get a
    hint naming --contact-threshold and --cut-at-failure; prepared, they get none."""
    folder, _ = series
    assert cli.main(base_argv(folder, tmp_path / "as_given", "--failure-moment", "400")) == 0
    text = capsys.readouterr().out
    assert "5 of 5 curve(s) start at" in text and "--contact-threshold N aligns" in text
    assert "5 of 5 curve(s) end under 50% of their peak" in text and "fractures?" in text
    notes = sidecar(tmp_path / "as_given", "femur_ap")["notes"]
    assert "--contact-threshold" in notes and "--cut-at-failure" in notes
    argv = base_argv(
        folder, tmp_path / "prepared", "--contact-threshold", "100", "--cut-at-failure", "peak"
    )
    assert cli.main([*argv, "--moment-arm-mm", "67.5"]) == 0
    text = capsys.readouterr().out
    assert "start at" not in text and "fractures?" not in text
