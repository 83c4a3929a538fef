"""``pedopt bench``: simulator throughput, the paper's budget and calibration timings."""

from __future__ import annotations

import argparse
from pathlib import Path

from pedopt.cli.common import positive_int

REPO = Path(__file__).resolve().parents[2]


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Measure simulator and calibration speed (minutes) and write the record --out. "
        "With --readme, measure nothing and rewrite the generated block of "
        "docs/performance.md from that record instead."
    )
    p.add_argument("--configuration", default="leg_mid_span")
    p.add_argument(
        "--all",
        action="store_true",
        help="all five configurations and every configuration of the example studies, and "
        "the uncertainty timing (--uncertainty)",
    )
    p.add_argument("--repeats", type=positive_int, default=5)
    p.add_argument("--engine", default="auto", choices=["auto", "numpy", "numba"])
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results.json"))
    p.add_argument(
        "--optimisation-profile",
        default="default",
        help="profile timed for the calibration benchmark (default: default)",
    )
    p.add_argument(
        "--no-optimisation",
        action="store_true",
        help="skip the calibration timing, and the uncertainty timing that needs it",
    )
    p.add_argument(
        "--uncertainty",
        action="store_true",
        help="also time `pedopt uncertainty` (default profile, as make uncertainty-leg) on "
        "the first calibration, once (minutes more)",
    )
    p.add_argument(
        "--readme",
        action="store_true",
        help="measure nothing: rewrite the generated block of docs/performance.md (the "
        "performance page the README links to) from the record --out",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pedopt.bench import PERFORMANCE_PAGE, bench_cases, run_bench, write_performance_block
    from pedopt.io import check_writable

    if args.readme:
        import json

        from pedopt.errors import UserError

        out = Path(args.out)
        if not out.is_file():
            raise UserError(f"--out {out} does not exist; expected a results.json of pedopt bench")
        write_performance_block(REPO / PERFORMANCE_PAGE, json.loads(out.read_text()))
        print(f"{PERFORMANCE_PAGE}: the generated bench block written from {out}")
        return 0
    if args.uncertainty and args.no_optimisation:
        from pedopt.errors import UserError

        raise UserError("--uncertainty analyses the bench's calibration; drop --no-optimisation")
    check_writable(args.out, option="--out")
    from pedopt.report import write_report

    timed = (args.uncertainty or args.all) and not args.no_optimisation
    run_bench(
        Path(args.out),
        bench_cases(args.configuration, args.all),
        args.repeats,
        args.engine,
        None if args.no_optimisation else args.optimisation_profile,
        uncertainty=write_report if timed else None,
    )
    return 0
