"""The accuracy rule (issue 24): the default step's error against a converged reference.

Each case (a configuration or verification rig at one ram speed; tests/accuracy.py) is
run at the default step and refined; its RMS error against the Richardson reference may
exceed the stored baseline (tests/data/accuracy_baseline.csv, the current kernel's when it
was accepted) by at most 0.01 % of peak, and so may it exceed that of the kernel it
replaced (tests/data/accuracy_numerics2.csv, semi-implicit Euler at 1e-5 s, at its own
step); the reference must be at least ten times more accurate than the default step.

Where the cases run: ``make test`` (``-m "not slow"``) runs every case at 1.5 and 5 m/s
(0.1-0.4 s each) and pivot_pad at 0.01 m/s (about 10 s), about 20 s in all; the other six
cases at 0.01 m/s are marked ``slow`` and run in ``make test-all``.
A change of the numerics passes these tests against the old baseline first; once it is
accepted, ``tools/accuracy_table.py --write-baseline`` makes its errors the new baseline.
"""

from __future__ import annotations

import pytest
from accuracy import (
    CASES,
    MARGIN,
    REPLACED,
    RULE_PCT,
    SPEEDS,
    Accuracy,
    measure,
    read_baseline,
    write_baseline,
)

from pedopt.numerics import NUMERICS_VERSION

QUASI_STATIC_FAST = {"pivot_pad"}
"""The 0.01 m/s case make test runs: a skinless verification rig that bends within the
quasi-static cases' 10 mm of travel (the shipped limbs' skin is still indenting there, and
leg_mid_span took 57 s in a clean-clone run, so it is in the slow tier); at 0.01 m/s a case
takes 10 s or more, the other speeds' under half a second."""


def is_fast(case: str, speed: float) -> bool:
    return speed != SPEEDS[0] or case in QUASI_STATIC_FAST


ALL = [
    pytest.param(case, speed, marks=() if is_fast(case, speed) else pytest.mark.slow)
    for speed in SPEEDS
    for case in CASES
]


@pytest.mark.parametrize("path", [None, REPLACED], ids=["baseline", "replaced"])
def test_baseline_holds_every_case(path):
    """Each stored baseline has one row per case and speed, and nothing else."""
    stored = read_baseline() if path is None else read_baseline(path)
    assert set(stored) == {(case, speed) for case in CASES for speed in SPEEDS}
    assert all(row["rms_error_pct_of_peak"] >= 0 for row in stored.values())


def test_baseline_round_trips(tmp_path):
    """What --write-baseline writes reads back to the same errors, with its header line."""
    rows = [
        Accuracy("leg_mid_span", 1.5, 1e-5, 0.0315227, -0.0123456, 0.0158, 1e-6, 440.0, "Nm"),
        Accuracy("pivot_pad", 0.01, 1e-5, 1.8e-6, 5.1e-8, 9e-7, 1e-10, 1364.0, "N"),
    ]
    path = tmp_path / "baseline.csv"
    write_baseline(rows, "today", path)
    header = path.read_text().splitlines()[0]
    assert header.startswith("# made today") and f"numerics version {NUMERICS_VERSION}" in header
    stored = read_baseline(path)
    assert list(stored) == [("leg_mid_span", 1.5), ("pivot_pad", 0.01)]
    for r in rows:
        row = stored[(r.case, r.speed)]
        assert row["dt_s"] == r.dt
        assert row["rms_error_pct_of_peak"] == pytest.approx(r.rms_pct, rel=1e-5)
        assert row["peak_error_pct"] == pytest.approx(r.peak_pct, rel=1e-5)


@pytest.mark.parametrize(("case", "speed"), ALL)
def test_default_step_error_within_baseline(case, speed):
    """RMS error of the default step <= the baseline's + 0.01 % of peak, and <= that of
    the kernel numerics version 3 replaced (at its own step) + 0.01 % of peak."""
    result = measure(case, speed)
    stored = read_baseline()[(case, speed)]
    assert result.dt == stored["dt_s"]
    assert result.rms_pct <= stored["rms_error_pct_of_peak"] + RULE_PCT, result
    replaced = read_baseline(REPLACED)[(case, speed)]
    assert result.rms_pct <= replaced["rms_error_pct_of_peak"] + RULE_PCT, (result, replaced)


@pytest.mark.parametrize(("case", "speed"), ALL)
def test_reference_is_ten_times_more_accurate(case, speed):
    """The reference's own error estimate is at most a tenth of the default step's error."""
    result = measure(case, speed)
    assert result.reference_rms_pct * MARGIN <= result.rms_pct, result
