"""The benchmark code runs and reports consistent figures (no timing assertions)."""

from __future__ import annotations

from pedopt.bench import profile_generation, simulator_throughput


def test_throughput_record_is_consistent():
    r = simulator_throughput("thigh_mid_span", batch_sizes=(1, 4), repeats=1)
    rows = {row["batch"]: row for row in r["results"]}
    assert rows[1]["speedup_vs_batch1"] == 1.0
    for row in rows.values():
        assert row["designs_per_s"] == row["batch"] / row["median_s"]
    assert r["steps"] > 1000


def test_profile_names_the_simulator():
    rows = profile_generation(n_designs=4)
    assert any("simulate" in row["function"] for row in rows)
