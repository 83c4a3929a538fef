"""The benchmark's arithmetic, checked against a stubbed clock and simulator with known timings."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from pedopt import bench
from pedopt.bench import profile_generation, simulator_throughput
from pedopt.config import repo_root
from pedopt.errors import UserError
from pedopt.sim.simulate import simulate
from pedopt.sim.types import SimOptions
from pedopt.study import load_study

# a batch of n designs "takes" 4 ms + 1 ms per design, times a factor per repeat
FACTORS = (1.0, 3.0, 1.2)  # the median repeat is the third: 1.2 x


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def perf_counter(self) -> float:
        return self.now


@pytest.fixture
def stubbed(monkeypatch):
    clock = FakeClock()
    calls: list[int] = []
    status = {"value": 0}

    def fake_simulate(rig, chars, options):
        n = chars.n_designs
        calls.append(n)
        timed = [c for c in calls if c == n]
        repeat = len(timed) - 1 - (n == calls[0])  # the first call of all is the warm-up
        factor = FACTORS[repeat] if repeat >= 0 else 50.0  # warm-up: untimed
        clock.now += (0.004 + 0.001 * n) * factor
        return SimpleNamespace(status=np.full(n, status["value"], dtype=np.int8))

    monkeypatch.setattr(bench, "simulate", fake_simulate)
    monkeypatch.setattr(bench, "time", SimpleNamespace(perf_counter=clock.perf_counter))
    return calls, status


def test_throughput_figures_from_known_timings(stubbed):
    calls, _ = stubbed
    r = simulator_throughput("thigh_mid_span", batch_sizes=(1, 4, 16), repeats=3)
    # warm-up once, then the batch sizes interleaved in every round
    assert calls == [1, 1, 4, 16, 1, 4, 16, 1, 4, 16]
    rows = {row["batch"]: row for row in r["results"]}
    # batch 1: 5 ms x (1, 3, 1.2) = 5, 15, 6 ms -> median 6 ms -> 166.7 designs/s
    # batch 4: 8 ms x ... -> median 9.6 ms -> 416.7 /s;  batch 16: 20 ms -> 24 ms -> 666.7 /s
    np.testing.assert_allclose(rows[1]["all_s"], [0.005, 0.015, 0.006], rtol=1e-9)
    expected = {
        1: (0.006, 1000 / 6, 1.0),
        4: (0.0096, 4000 / 9.6, 2.5),
        16: (0.024, 16000 / 24, 4.0),
    }
    for n, (median, rate, speedup) in expected.items():
        assert rows[n]["median_s"] == pytest.approx(median, rel=1e-9)
        assert rows[n]["designs_per_s"] == pytest.approx(rate, rel=1e-9)
        assert rows[n]["speedup_vs_batch1"] == pytest.approx(speedup, rel=1e-9)


def test_steps_follow_the_corridor_travel_and_ram_speed(stubbed):
    r = simulator_throughput("thigh_mid_span", batch_sizes=(1,), repeats=1, dt=1e-5)
    # from the corridor files themselves: last deflection + the 2 mm margin, at the ram speed
    folder = repo_root() / "corridors"
    last_mm = float(pd.read_csv(folder / "thigh_mid_span.csv")["deflection_mm"].iloc[-1])
    speed = tomllib.loads((folder / "thigh_mid_span.toml").read_text())["ram_speed_m_s"]
    travel = (last_mm + 2.0) / 1e3
    assert r["travel_m"] == pytest.approx(travel)
    # the steps integrated: enough to cover the travel, rounded up to whole 0.1 ms samples
    every = 10
    assert r["steps"] == math.ceil(math.ceil(travel / speed / 1e-5 - 1e-9) / every) * every


def test_failed_benchmark_designs_are_an_error(stubbed):
    _, status = stubbed
    status["value"] = 1
    with pytest.raises(RuntimeError, match="benchmark designs failed"):
        simulator_throughput("thigh_mid_span", batch_sizes=(1, 2), repeats=1)


def test_real_throughput_run_is_well_formed():
    r = simulator_throughput("thigh_mid_span", batch_sizes=(1, 4), repeats=2)
    for row in r["results"]:
        assert len(row["all_s"]) == 2 and all(t > 0 for t in row["all_s"])
        assert row["median_s"] == pytest.approx(sum(row["all_s"]) / 2)


def test_profile_names_the_simulator():
    rows = profile_generation(n_designs=4)
    assert any("simulate" in row["function"] for row in rows)


@pytest.fixture
def stubbed_both(monkeypatch):
    """The current kernel takes 4 ms + 1 ms per design, the previous one three times that;
    the previous kernel's moment is the current one's less 1 Nm on a 0-100 Nm curve."""
    clock = FakeClock()
    calls: list[tuple[str, int]] = []

    def fake(kind: str, factor: float):
        def run(rig, chars, options):
            n = chars.n_designs
            calls.append((kind, n))
            clock.now += (0.004 + 0.001 * n) * factor
            moment = np.tile([0.0, 50.0, 100.0], (n, 1)) + (1.0 if kind == "new" else 0.0)
            return SimpleNamespace(
                status=np.zeros(n, dtype=np.int8),
                time=np.array([0.0, 1e-4, 2e-4]),
                deflection=np.tile([0.0, 1e-4, 2e-4], (n, 1)),
                moment=moment,
            )

        return run

    monkeypatch.setattr(bench, "simulate", fake("new", 1.0))
    monkeypatch.setattr(bench, "simulate_previous", fake("old", 3.0))
    monkeypatch.setattr(bench, "prepare", lambda rig, chars, options: SimpleNamespace(n_steps=10))
    monkeypatch.setattr(bench, "time", SimpleNamespace(perf_counter=clock.perf_counter))
    return calls


def test_previous_kernel_is_timed_right_after_the_current_one(stubbed_both):
    calls = stubbed_both
    r = simulator_throughput("thigh_mid_span", batch_sizes=(1, 8), repeats=2, previous=True)
    # warm-up of each, then every batch: current, previous; then both on the largest batch
    assert calls == [
        ("new", 1),
        ("old", 1),
        ("new", 1),
        ("old", 1),
        ("new", 8),
        ("old", 8),
        ("new", 1),
        ("old", 1),
        ("new", 8),
        ("old", 8),
        ("new", 8),
        ("old", 8),
    ]
    rows = {row["batch"]: row for row in r["results"]}
    for n in (1, 8):
        assert rows[n]["median_s"] == pytest.approx(0.004 + 0.001 * n, rel=1e-9)
        assert rows[n]["previous_median_s"] == pytest.approx(3 * (0.004 + 0.001 * n), rel=1e-9)
        assert rows[n]["speedup_vs_previous"] == pytest.approx(3.0, rel=1e-9)
        assert rows[n]["previous_designs_per_s"] == pytest.approx(n / (3 * (0.004 + 0.001 * n)))
    # the moment curves compared: 1 Nm everywhere on the previous kernel's 100 Nm peak
    assert r["moment_rms_difference_pct_vs_previous"] == pytest.approx(1.0)
    assert r["previous_dt_s"] == bench.PREVIOUS_DT_S


def test_without_the_previous_kernel_the_current_one_is_timed_alone(
    stubbed_both, monkeypatch, tmp_path, capsys
):
    """An installed package has no benchmarks/: the bench says so and quotes no ratio."""
    monkeypatch.setattr(bench, "PREVIOUS_KERNEL_DIR", tmp_path / "kernel_v2")
    r = simulator_throughput("thigh_mid_span", batch_sizes=(1, 8), repeats=1, previous=True)
    assert [kind for kind, _ in stubbed_both] == ["new"] * 3
    assert not any("previous" in key for row in r["results"] for key in row)
    assert "previous_kernel" not in r
    assert "no previous kernel at" in capsys.readouterr().out


def test_previous_kernel_lives_in_the_checkout_not_the_package():
    import importlib.util

    assert importlib.util.find_spec("pedopt.sim.kernel_v2") is None
    assert bench.PREVIOUS_KERNEL_DIR == repo_root() / "benchmarks" / "kernel_v2"
    assert bench.has_previous_kernel()
    project = tomllib.loads((repo_root() / "pyproject.toml").read_text())
    include = project["tool"]["setuptools"]["packages"]["find"]["include"]
    assert include == ["pedopt*"], "benchmarks/ must stay out of the shipped packages"
    # loading it compiles nothing; it is the frozen engine, a package of its own
    module = bench._previous_kernel()
    assert Path(module.__file__) == bench.PREVIOUS_KERNEL_DIR / "kernel.py"
    assert module.__package__ == "pedopt_benchmarks_kernel_v2"
    assert Path(module.kernel_contact.__file__).parent == bench.PREVIOUS_KERNEL_DIR
    assert callable(module.run) and module.available()


def test_previous_options_are_its_own_step_at_whole_samples():
    options = SimOptions(travel=0.04, dt=2.5e-5, output_interval=7.5e-5, engine="numba")
    before = bench.previous_options(options)
    assert before.dt == bench.PREVIOUS_DT_S == 1e-5
    assert before.output_interval == pytest.approx(7e-5)  # 7.5 of its steps, rounded down
    assert dataclasses.replace(before, dt=2.5e-5, output_interval=7.5e-5) == options
    same = bench.previous_options(dataclasses.replace(options, output_interval=1e-4))
    assert same.output_interval == pytest.approx(1e-4)


@pytest.mark.slow  # compiles the frozen kernel (35-45 s); make bench runs it anyway
def test_previous_kernel_runs_a_problem_at_its_own_step():
    study = load_study("thigh")
    rig = study.rigs["thigh_mid_span"]
    chars = study.space.decode(study.space.table4())
    # options of another step and sampling: the previous kernel keeps its own step
    options = study.sim_options("thigh_mid_span", dt=2e-5, output_interval=6e-5, engine="numba")
    old = bench.simulate_previous(rig, chars, options)
    assert old.status.tolist() == [0] and old.force_channel == rig.spec.force_channel
    np.testing.assert_allclose(np.diff(old.time), 6e-5)  # six of its 1e-5 s steps
    assert old.deflection[0, -1] >= options.travel
    new = simulate(rig, chars, study.sim_options("thigh_mid_span", engine="numba"))
    # the same physics: the two agree to about the steps' own errors (hundredths of a %)
    assert np.nanmax(np.abs(old.moment)) > 40.0
    assert bench.moment_rms_difference_pct(new, old)[0] < 0.5


def _curve(d_mm, moment) -> SimpleNamespace:
    """A one-design result sampled at deflections ``d_mm`` (one sample per 0.1 ms)."""
    d = np.atleast_2d(np.asarray(d_mm, float)) * 1e-3
    return SimpleNamespace(
        time=np.arange(d.shape[1]) * 1e-4, deflection=d, moment=np.atleast_2d(moment)
    )


def test_moment_difference_is_rms_in_percent_of_the_previous_peak():
    d = np.arange(5.0)
    old = _curve(d, [0.0, 50.0, 100.0, 50.0, 0.0])
    # a constant offset of 2 Nm on a 100 Nm peak: 2 %
    assert bench.moment_rms_difference_pct(_curve(d, old.moment + 2.0), old) == pytest.approx([2])
    # RMS, not the largest difference: one sample 4 Nm off among four is 2 Nm RMS
    old4 = _curve(d[:4], [0.0, 50.0, 100.0, 50.0])
    off = _curve(d[:4], [0.0, 50.0, 104.0, 50.0])
    assert bench.moment_rms_difference_pct(off, old4) == pytest.approx([2.0])
    # the previous kernel's peak is the scale: the current one at twice the moment is off
    # by the previous curve's own RMS, sqrt(15000 / 5) = 54.8 Nm on 100 Nm
    doubled = _curve(d, 2 * old.moment)
    assert bench.moment_rms_difference_pct(doubled, old) == pytest.approx([np.sqrt(3000)])


def test_moment_difference_interpolates_to_the_previous_deflections():
    # previous: 1 mm apart, 10 Nm/mm to 100 Nm; current: 0.5 mm apart, to 8 mm, 3 Nm higher
    old = _curve(np.arange(11.0), 10 * np.arange(11.0))
    half = np.arange(0.0, 8.01, 0.5)
    new = _curve(half, 10 * half + 3.0)
    # the line is interpolated exactly; 9 and 10 mm lie beyond the current curve, left out
    assert bench.moment_rms_difference_pct(new, old) == pytest.approx([3.0])
    # per design; a NaN tail (a design that stopped) is left out too
    two = SimpleNamespace(
        time=new.time,
        deflection=np.vstack([new.deflection, new.deflection]),
        moment=np.vstack([new.moment, 10 * half + 6.0]),
    )
    two.moment[1, -4:] = np.nan
    olds = SimpleNamespace(
        time=old.time,
        deflection=np.vstack([old.deflection] * 2),
        moment=np.vstack([old.moment] * 2),
    )
    assert bench.moment_rms_difference_pct(two, olds) == pytest.approx([3.0, 6.0])
    # no deflection in common: not comparable
    far = _curve(np.arange(20.0, 25.0), np.ones(5))
    assert bench.moment_rms_difference_pct(far, _curve([0.0, 1.0], [0.0, 1.0]))[0] == math.inf


def _record() -> dict:
    rows = [
        {
            "batch": b,
            "median_s": b / r,
            "designs_per_s": r,
            "previous_designs_per_s": r / 3,
            "speedup_vs_previous": 3.0,
            "speedup_vs_batch1": r / 500.0,
        }
        for b, r in ((1, 500.0), (1024, 3100.0))
    ]
    sim = {
        "study": "leg",
        "configuration": "leg_mid_span",
        "bodies": 4,
        "dt_s": 2.5e-5,
        "steps": 1120,
        "repeats": 5,
        "results": rows,
        "previous_kernel": "the frozen one",
        "previous_dt_s": 1e-5,
        "moment_rms_difference_pct_vs_previous": 0.0712,
    }
    return {
        "started": "2026-12-15T03:00:00",
        "numerics_version": 3,
        "machine": {
            "cpus": 2,
            "load_average_at_start": [1.25, 1, 1],
            "load_average_at_end": [1.5, 1, 1],
        },
        "simulator": [sim, dict(sim, study="examples/x/study.toml", configuration="tibia")],
        "paper_budget": {
            "designs": 6804,
            "configurations": 3,
            "simulations": 20412,
            "batch": 1024,
            "wall_s": 8.75,
            "simulations_per_s": 2333.0,
            "previous_wall_s": 17.5,
            "speedup_vs_previous": 2.0,
        },
    }


def test_performance_block_is_written_from_the_record(tmp_path):
    text = bench.performance_section(_record())
    prose = " ".join(text.split())
    assert text.startswith(bench.SECTION_HEADING + "\n")
    assert "wrote on 2026-12-15T03:00:00 under numerics version 3" in prose
    assert "load average 1.2 at the start and 1.5 at the end" in prose
    ran = "The previous kernel, the frozen one, ran each batch right after the current one"
    assert f"{ran}, at its own step of 1e-05 s," in prose
    assert (
        "| leg_mid_span | 4 | 2.5e-05 s | 1120 | 500 | 3100 | 1033 | 3.00x | 3.00x | 0.071 % |"
        in text
    )
    assert "tibia (example)" in text
    # issue 24's targets, with the same-run ratio: 3100 /s meets 3000 /s; 2.0 ms alone
    # misses 1.5 ms; the paper's budget, 8.75 s, misses 7 s by 1.25x
    assert "| >= 3000 /s | yes | 3.00x, same run |" in text
    assert "| 2.00 ms | <= 1.5 ms | **no**: 1.33x the target | 3.00x, same run |" in text
    assert "| 8.8 s (2333 /s;" in text
    assert "| <= 7 s | **no**: 1.25x the target | 2.00x, same run: 17.5 s |" in text
    page = tmp_path / "performance.md"
    before = f"# Performance\n\nkept\n\n{bench.BLOCK_BEGIN}\n"
    after = f"{bench.BLOCK_END}\n\n## After\nkept too\n"
    page.write_text(before + "## The latest bench\nold table\n" + after)
    bench.write_performance_block(page, _record())
    out = page.read_text()
    assert "old table" not in out and out.count(bench.SECTION_HEADING) == 1
    assert out == before + text + after
    bench.write_performance_block(page, _record())  # a second run changes nothing
    assert page.read_text() == out


def test_a_record_without_the_previous_kernel_shows_dashes():
    rec = _record()
    for sim in rec["simulator"]:
        for key in ("previous_kernel", "previous_dt_s", "moment_rms_difference_pct_vs_previous"):
            del sim[key]
        sim["results"] = [
            {k: v for k, v in row.items() if "previous" not in k} for row in sim["results"]
        ]
    for key in ("previous_wall_s", "speedup_vs_previous"):
        del rec["paper_budget"][key]
    text = bench.performance_section(rec)
    assert "| leg_mid_span | 4 | 2.5e-05 s | 1120 | 500 | 3100 | - | - | - | - |" in text
    assert (
        "| >= 3000 /s | yes | - |" in text and "| <= 7 s | **no**: 1.25x the target | - |" in text
    )
    # the intro names the previous kernel's step only when it ran
    assert "at its own step of" not in text and "under numerics version" in text


def test_performance_block_needs_both_markers(tmp_path):
    page = tmp_path / "performance.md"
    for text in ("# Performance\n", f"{bench.BLOCK_END}\n{bench.BLOCK_BEGIN}\n"):
        page.write_text(text)
        with pytest.raises(UserError, match="generated bench block"):
            bench.write_performance_block(page, _record())
        assert page.read_text() == text


def test_the_shipped_performance_page_is_the_record_s():
    """docs/performance.md holds what ``pedopt bench --readme`` writes from the shipped record."""
    record = json.loads((repo_root() / "benchmarks" / "results.json").read_text())
    page = (repo_root() / bench.PERFORMANCE_PAGE).read_text()
    assert page.count(bench.BLOCK_BEGIN) == 1 and page.count(bench.BLOCK_END) == 1
    block = page.split(bench.BLOCK_BEGIN + "\n")[1].split(bench.BLOCK_END)[0]
    assert block == bench.performance_section(record)


def _calibrated(record: dict) -> dict:
    median = {
        "wall_s": 38.0,
        "doe_s": 6.0,
        "nsga2_s": 30.0,
        "io_s": 2.0,
        "simulator_s": 20.0,
        "objectives_s": 5.0,
        "evaluations": 3600.0,
        "validate_front_s": 75.0,
        "front_size": 40.0,
    }
    return record | {
        "optimisation": {"profile": "default", "repeats": 1, "jobs": {"1": {"median": median}}}
    }


def test_performance_block_states_the_calibration_and_validation_targets():
    text = bench.performance_section(_calibrated(_record()))
    assert "| <= 30 s | **no**: 1.27x the target | - |" in text  # no previous record
    assert "Kriging, pymoo and bookkeeping 11.0 s" in text
    prose = " ".join(text.split())
    assert "(40 front members" in prose
    assert "75.0 s (an earlier target, under a minute: **no**: 1.25x the target)" in prose
    assert "set-up, final tables and plots 0.0 s" in text


def test_targets_quote_the_previous_record_where_no_same_run_ratio_exists():
    rec = _calibrated(_record()) | {
        "uncertainty": {
            "wall_s": 270.0,
            "analysis_s": 262.0,
            "report_s": 8.0,
            "seeds": 5,
            "stages_s": {"seeds_s": 200.0, "sobol_s": 62.0},
        },
        "impact": {
            "duration_ms": 35.0,
            "targets_s": {"single": 2.0, "front": 60.0},
            "single": {
                "designs": 1,
                "repeats": 3,
                "median_s": 2.5,
                "standing_s": 0.5,
                "strike_s": 2.0,
            },
            "front": {
                "designs": 150,
                "repeats": 1,
                "median_s": 18.0,
                "standing_s": 3.0,
                "strike_s": 15.0,
            },
        },
        "previous_record": {
            "started": "2026-12-01T10:00:00",
            "calibration_s": 58.2,
            "uncertainty_s": 600.0,
            "impact_single_s": 2.1,
        },
    }
    text = bench.performance_section(rec)
    old = "previous record, another run (2026-12-01T10:00:00)"
    assert f"| <= 30 s | **no**: 1.27x the target | {old}: 58.2 s |" in text
    # 270 s is 4.5 minutes: within 5; the previous record's 600 s shown in minutes too
    assert "| 4.5 min (270 s: seeds 200 s, sobol 62 s; report 8 s) | <= 5 min | yes |" in text
    assert f"| <= 5 min | yes | {old}: 10.0 min |" in text
    assert "5 seeds" in text
    assert f"| <= 2 s | **no**: 1.25x the target | {old}: 2.1 s |" in text
    # the previous record held no front timing
    assert "| 18.00 s (standing 3.00 s + strike 15.00 s) | <= 60 s | yes | - |" in text


def test_previous_record_is_read_before_it_is_replaced(tmp_path):
    assert bench.previous_record(tmp_path / "none.json") is None
    (tmp_path / "bad.json").write_text("{not json")
    assert bench.previous_record(tmp_path / "bad.json") is None
    rec = _calibrated(_record()) | {
        "impact": {"single": {"median_s": 2.1}, "front": {"median_s": 18.4}},
        "uncertainty": {"wall_s": 280.0},
    }
    path = tmp_path / "results.json"
    path.write_text(json.dumps(rec))
    assert bench.previous_record(path) == {
        "path": str(path),
        "started": "2026-12-15T03:00:00",
        "numerics_version": 3,
        "calibration_s": 38.0,
        "uncertainty_s": 280.0,
        "impact_single_s": 2.1,
        "impact_front_s": 18.4,
    }


def test_uncertainty_timing_times_the_analysis_then_the_report(monkeypatch, tmp_path):
    from pedopt import injury as injury_module
    from pedopt.uncertainty import pipeline

    clock = FakeClock()
    seen = []

    def analyse(run_dir, **kwargs):
        seen.append((run_dir, kwargs["profile"], kwargs["jobs"]))
        clock.now += 250.0
        manifest = {"seeds": {"seeds": [1, 2, 3, 4, 5]}, "timings_s": {"seeds_s": 240.0}}
        return SimpleNamespace(manifest=manifest)

    def render(run_dir):
        clock.now += 7.0

    def injury(run_dir, design):
        seen.append(("injury", run_dir, design))
        clock.now += 3.0  # untimed: pedopt optimise's run has them already

    monkeypatch.setattr(injury_module, "injury_moments", injury)
    monkeypatch.setattr(pipeline, "run_uncertainty", analyse)
    monkeypatch.setattr(bench, "time", SimpleNamespace(perf_counter=clock.perf_counter))
    r = bench.uncertainty_timing(tmp_path, render)
    # make uncertainty-leg's analysis: default profile, --jobs 1, on a run with injury moments
    assert seen == [("injury", tmp_path, "selected"), (tmp_path, "default", 1)]
    assert (r["wall_s"], r["analysis_s"], r["report_s"]) == (257.0, 250.0, 7.0)
    assert r["seeds"] == 5 and r["stages_s"] == {"seeds_s": 240.0}


@pytest.mark.parametrize(
    ("words", "profile", "uncertainty"),
    [
        ([], "default", False),
        (["--uncertainty"], "default", True),
        (["--all"], "default", True),
        (["--all", "--no-optimisation"], None, False),
    ],
)
def test_bench_options_choose_the_calibration_and_uncertainty(
    monkeypatch, tmp_path, words, profile, uncertainty
):
    from pedopt import cli
    from pedopt.report import write_report

    got = {}

    def fake_run(out, cases, repeats, engine, optimisation, *, uncertainty):
        got.update(optimisation=optimisation, uncertainty=uncertainty)

    monkeypatch.setattr(bench, "run_bench", fake_run)
    assert cli.main(["bench", "--out", str(tmp_path / "r.json"), *words]) == 0
    # the command passes its report renderer down when the analysis is timed
    expected = write_report if uncertainty else None
    assert got == {"optimisation": profile, "uncertainty": expected}


def test_uncertainty_without_the_calibration_is_refused(monkeypatch, tmp_path, capsys):
    from pedopt import cli

    monkeypatch.setattr(bench, "run_bench", lambda *a, **k: pytest.fail("ran"))
    argv = ["bench", "--out", str(tmp_path / "r.json"), "--uncertainty", "--no-optimisation"]
    assert cli.main(argv) == 2
    assert "drop --no-optimisation" in capsys.readouterr().err


def test_every_benched_study_loads_with_its_own_corridors():
    # `make bench` once stopped at the examples: their corridors live beside the study
    cases = bench.bench_cases("leg_mid_span", every=True)
    studies = {study for study, _ in cases}
    assert len(cases) >= 7 and any(s.endswith("study.toml") for s in studies)
    for study, configuration in cases:
        assert configuration in bench._bench_study(study).rigs
