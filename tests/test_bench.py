"""The benchmark's arithmetic, checked against a stubbed clock and simulator with known timings."""

from __future__ import annotations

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
    """The current kernel takes 4 ms + 1 ms per design, the previous one three times that."""
    clock = FakeClock()
    calls: list[tuple[str, int]] = []

    def fake(kind: str, factor: float):
        def run(rig, chars, options):
            n = chars.n_designs
            calls.append((kind, n))
            clock.now += (0.004 + 0.001 * n) * factor
            return SimpleNamespace(
                status=np.zeros(n, dtype=np.int8),
                **{
                    f: np.full((n, 3), 1.0 if kind == "new" else 1.0 + 1e-12)
                    for f in ("moment", "ram_force", "elastic", "damping", "energy")
                },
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
    # the outputs compared: 1 against 1 + 1e-12, relative to the previous kernel's values
    assert r["max_relative_difference_vs_previous"] == pytest.approx(1e-12 / (1 + 1e-12))


def test_without_the_previous_kernel_the_current_one_is_timed_alone(
    stubbed_both, monkeypatch, tmp_path, capsys
):
    """An installed package has no benchmarks/: the bench says so and quotes no ratio."""
    monkeypatch.setattr(bench, "PREVIOUS_KERNEL_FILE", tmp_path / "kernel_v1.py")
    r = simulator_throughput("thigh_mid_span", batch_sizes=(1, 8), repeats=1, previous=True)
    assert [kind for kind, _ in stubbed_both] == ["new"] * 3
    assert not any("previous" in key for row in r["results"] for key in row)
    assert "previous_kernel" not in r
    assert "no previous kernel at" in capsys.readouterr().out


def test_previous_kernel_lives_in_the_checkout_not_the_package():
    import importlib.util

    assert importlib.util.find_spec("pedopt.sim.kernel_v1") is None
    assert bench.PREVIOUS_KERNEL_FILE == repo_root() / "benchmarks" / "kernel_v1.py"
    assert bench.has_previous_kernel()
    project = tomllib.loads((repo_root() / "pyproject.toml").read_text())
    include = project["tool"]["setuptools"]["packages"]["find"]["include"]
    assert include == ["pedopt*"], "benchmarks/ must stay out of the shipped packages"
    # loading it compiles nothing; it is the frozen engine with its own entry point
    module = bench._previous_kernel()
    assert Path(module.__file__) == bench.PREVIOUS_KERNEL_FILE
    assert callable(module.run) and module.available()


def test_max_relative_difference_sees_nans_and_scale():
    a = np.array([[1.0, np.nan], [4.0, -2.0]])
    assert bench.max_relative_difference(a, a.copy()) == 0.0
    assert bench.max_relative_difference(a, a + 0.4) == pytest.approx(0.1)
    b = a.copy()
    b[0, 0] = np.nan
    assert bench.max_relative_difference(a, b) == math.inf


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
        "steps": 2800,
        "repeats": 5,
        "results": rows,
        "max_relative_difference_vs_previous": 0.0,
    }
    return {
        "started": "2026-12-15T03:00:00",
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
            "wall_s": 12.5,
            "simulations_per_s": 1633.0,
        },
    }


def test_performance_block_is_written_from_the_record(tmp_path):
    text = bench.performance_section(_record())
    assert text.startswith(bench.SECTION_HEADING + "\n")
    assert "load average\n1.2 at the start and 1.5 at the end" in text
    assert "| leg_mid_span | 4 | 2800 | 500 | 3100 | 1033 | 3.00x | 3.00x | 0e+00 |" in text
    assert "tibia (example)" in text
    # targets: 3100 /s meets 3000 /s; 2.0 ms alone misses 1.5 ms; 12.5 s misses 10 s
    assert "| >= 3000 /s | yes |" in text
    assert "| <= 1.5 ms | **no**: 1.33x the target |" in text
    assert "| <= 10 s | **no**: 1.25x the target |" in text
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


def test_performance_block_states_the_calibration_and_validation_targets():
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
    rec = _record() | {
        "optimisation": {"profile": "default", "repeats": 1, "jobs": {"1": {"median": median}}}
    }
    text = bench.performance_section(rec)
    assert "| <= 40 s | yes |" in text
    assert "Kriging, pymoo and bookkeeping 11.0 s" in text
    assert "(40 front members" in text and "| 75.0 s | < 60 s | **no**: 1.25x the target |" in text
    assert "set-up, final tables and plots 0.0 s" in text


def test_every_benched_study_loads_with_its_own_corridors():
    # `make bench` once stopped at the examples: their corridors live beside the study
    cases = bench.bench_cases("leg_mid_span", every=True)
    studies = {study for study, _ in cases}
    assert len(cases) >= 7 and any(s.endswith("study.toml") for s in studies)
    for study, configuration in cases:
        assert configuration in bench._bench_study(study).rigs
