"""``pedopt bench``: simulator throughput, the paper's budget and calibration timings."""

from __future__ import annotations

import argparse
from pathlib import Path

from pedopt.cli.common import positive_int


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--configuration", default="leg_mid_span")
    p.add_argument("--all", action="store_true", help="all five configurations")
    p.add_argument("--repeats", type=positive_int, default=5)
    p.add_argument("--engine", default="auto", choices=["auto", "numpy", "numba"])
    p.add_argument(
        "--out", default=str(Path(__file__).resolve().parents[2] / "benchmarks" / "results.json")
    )
    p.add_argument(
        "--optimisation-profile",
        default="default",
        help="profile timed for the calibration benchmark (default: default)",
    )
    p.add_argument(
        "--no-optimisation",
        action="store_true",
        help="skip the calibration timing (simulator figures only)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pedopt.bench import run_bench
    from pedopt.io import check_writable

    check_writable(args.out, option="--out")

    configs = (
        [
            "leg_proximal_third",
            "leg_mid_span",
            "leg_distal_third",
            "thigh_distal_third",
            "thigh_mid_span",
        ]
        if args.all
        else [args.configuration]
    )
    run_bench(
        Path(args.out),
        configs,
        args.repeats,
        args.engine,
        None if args.no_optimisation else args.optimisation_profile,
    )
    return 0
