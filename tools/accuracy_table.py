"""The simulator's error at its default step, per shipped configuration and ram speed.

Prints a Markdown table of the RMS and peak error (% of peak) of every shipped
configuration and verification rig at 0.01, 1.5 and 5 m/s against the converged
Richardson reference of ``tests/accuracy.py``, then the reference's margin and the
error's halving with the step. ``--write-baseline`` also stores the errors in
``tests/data/accuracy_baseline.csv``, which ``tests/test_accuracy.py`` holds the
simulator to (do it only after a change of the numerics is accepted under that rule).

    python tools/accuracy_table.py                   # print the tables (a few minutes)
    python tools/accuracy_table.py --write-baseline  # and rewrite the baseline

Each case runs at five steps (dt, dt/2, dt/8, dt/16, dt/32); the 0.01 m/s cases are the
slow ones, 10-30 s each.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
for path in (REPO, REPO / "tests"):  # run as a script from anywhere: the package and helpers
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from accuracy import (  # noqa: E402
    BASELINE,
    CASES,
    REPLACED,
    SPEEDS,
    VERIFICATION,
    Accuracy,
    measure,
    read_baseline,
    write_baseline,
)


def pct(value: float, signed: bool = False) -> str:
    """A percentage with four decimals, or two significant figures when smaller."""
    sign = "+" if signed else ""
    return f"{value:{sign}.4f} %" if abs(value) >= 1e-3 or value == 0 else f"{value:{sign}.1e} %"


def table(results: dict[tuple[str, float], Accuracy]) -> str:
    """Rows: cases; columns: RMS and peak error at each speed (% of peak), and the RMS
    error of the kernel numerics version 3 replaced (semi-implicit Euler at 1e-5 s)."""
    replaced = read_baseline(REPLACED)
    heads = []
    for speed in SPEEDS:
        steps = {results[(case, speed)].dt for case in CASES}
        step = f"{steps.pop():.3g} s" if len(steps) == 1 else "per case"
        heads.append(f"{speed:g} m/s (dt {step}) RMS | peak | version 2 RMS")
    lines = [
        f"| configuration | {' | '.join(heads)} |",
        "|---|" + "---|---|---|" * len(SPEEDS),
    ]
    for case in CASES:
        name = f"{case} (verification rig)" if case in VERIFICATION else case
        cells = []
        for speed in SPEEDS:
            r = results[(case, speed)]
            old = replaced[(case, speed)]["rms_error_pct_of_peak"]
            cells += [pct(r.rms_pct), pct(r.peak_pct, signed=True), pct(old)]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary(results: dict[tuple[str, float], Accuracy]) -> str:
    """The reference's smallest margin, the halving with the step, and the worst cases."""
    values = list(results.values())
    low = min(values, key=lambda r: r.margin)
    halving = [r.halving for r in values]
    worst = max(values, key=lambda r: r.rms_pct)
    peak = max(values, key=lambda r: abs(r.peak_pct))
    return "\n".join(
        [
            f"- reference margin (default-step error over the reference's): smallest "
            f"{low.margin:.0f}x ({low.case} at {low.speed:g} m/s), median "
            f"{sorted(r.margin for r in values)[len(values) // 2]:.0f}x",
            f"- error at dt over error at dt/2: {min(halving):.2f} to {max(halving):.2f} "
            f"(4 for a second-order step in its asymptotic range), median "
            f"{sorted(halving)[len(halving) // 2]:.2f}",
            f"- largest RMS error: {worst.rms_pct:.4f} % of peak ({worst.case} at "
            f"{worst.speed:g} m/s; {worst.half_rms_pct:.4f} % at dt/2)",
            f"- largest peak error: {peak.peak_pct:+.4f} % ({peak.case} at {peak.speed:g} m/s, "
            f"peak {peak.peak:.0f} {peak.unit})",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--write-baseline", action="store_true", help=f"also rewrite {BASELINE.relative_to(REPO)}"
    )
    args = parser.parse_args(argv)
    start = time.perf_counter()
    results = {(case, speed): measure(case, speed) for speed in SPEEDS for case in CASES}
    print(table(results))
    print()
    print(summary(results))
    print(f"\n({len(results)} cases in {time.perf_counter() - start:.0f} s)")
    if args.write_baseline:
        made = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
        write_baseline([results[(c, s)] for s in SPEEDS for c in CASES], made)
        print(f"wrote {BASELINE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
