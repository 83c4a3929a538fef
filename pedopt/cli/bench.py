"""``pedopt bench``: simulator throughput, the paper's budget and calibration timings."""

from __future__ import annotations

import argparse
from pathlib import Path

from pedopt.cli.common import positive_int

REPO = Path(__file__).resolve().parents[2]


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--configuration", default="leg_mid_span")
    p.add_argument(
        "--all",
        action="store_true",
        help="all five configurations and every configuration of the example studies",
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
        help="skip the calibration timing (simulator figures only)",
    )
    p.add_argument(
        "--readme",
        action="store_true",
        help="measure nothing: rewrite the README's performance section from --out",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pedopt.bench import bench_cases, run_bench, write_readme_section
    from pedopt.io import check_writable

    if args.readme:
        import json

        from pedopt.errors import UserError

        out = Path(args.out)
        if not out.is_file():
            raise UserError(f"--out {out} does not exist; expected a results.json of pedopt bench")
        write_readme_section(REPO / "README.md", json.loads(out.read_text()))
        print(f"README.md performance section written from {out}")
        return 0
    check_writable(args.out, option="--out")
    run_bench(
        Path(args.out),
        bench_cases(args.configuration, args.all),
        args.repeats,
        args.engine,
        None if args.no_optimisation else args.optimisation_profile,
    )
    return 0
