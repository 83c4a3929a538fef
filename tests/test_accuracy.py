"""The accuracy rule (issue 24): the default step's error against a converged reference.

Each case (a configuration or verification rig at one ram speed; tests/accuracy.py) is
run at the default step and refined; its RMS error against the Richardson reference may
exceed the stored baseline (tests/data/accuracy_baseline.csv, the previous kernel's) by at
most 0.01 % of peak, and the reference must be at least ten times more accurate than the
default step.

Where the cases run: ``make test`` (``-m "not slow"``) runs leg_mid_span at 1.5 and 5 m/s,
four_point at 5 m/s (the case where the reference's margin is smallest) and pivot_pad at
0.01 m/s, about 15 s; the other 17 cases (every shipped configuration and both
verification rigs at all three speeds) are marked ``slow`` and run in ``make test-all``.
After an accepted change of the numerics, regenerate the baseline with
``tools/accuracy_table.py --write-baseline``.
"""

from __future__ import annotations

import pytest
from accuracy import CASES, MARGIN, RULE_PCT, SPEEDS, measure, read_baseline

FAST = {("leg_mid_span", 1.5), ("leg_mid_span", 5.0), ("four_point", 5.0), ("pivot_pad", 0.01)}
"""The cases make test runs: the paper's speed and the fastest on a shipped configuration,
the smallest reference margin, and one quasi-static case (the cheapest at 0.01 m/s)."""
ALL = [
    pytest.param(case, speed, marks=() if (case, speed) in FAST else pytest.mark.slow)
    for speed in SPEEDS
    for case in CASES
]


def test_baseline_holds_every_case():
    """The stored baseline has one row per case and speed, and nothing else."""
    stored = read_baseline()
    assert set(stored) == {(case, speed) for case in CASES for speed in SPEEDS}
    assert all(row["rms_error_pct_of_peak"] >= 0 for row in stored.values())


@pytest.mark.parametrize(("case", "speed"), ALL)
def test_default_step_error_within_baseline(case, speed):
    """RMS error of the default step <= the previous kernel's + 0.01 % of peak."""
    result = measure(case, speed)
    stored = read_baseline()[(case, speed)]
    assert result.dt == stored["dt_s"]
    assert result.rms_pct <= stored["rms_error_pct_of_peak"] + RULE_PCT, result


@pytest.mark.parametrize(("case", "speed"), ALL)
def test_reference_is_ten_times_more_accurate(case, speed):
    """The reference's own error estimate is at most a tenth of the default step's error."""
    result = measure(case, speed)
    assert result.reference_rms_pct * MARGIN <= result.rms_pct, result
