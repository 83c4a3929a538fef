"""``pedopt injury``: restraint moments at the 50 %-risk segment moment of a run's designs."""

from __future__ import annotations

import argparse
import sys

from pedopt.cli.common import add_run_sources, positive_float


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Simulate a calibrated design until the segment moment reaches the 50%-risk "
        "fracture moment of each configuration, and report the moment in the Cardan "
        "restraint closest to the impact (the seed paper's injury criteria)."
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a finished `pedopt optimise` run folder")
    p.add_argument(
        "--design",
        default="selected",
        help="'selected' (default), 'all' (every Pareto design) or an eval id",
    )
    p.add_argument(
        "--travel-factor",
        type=positive_float,
        default=1.5,
        help="ram travel as a multiple of the corridor's last deflection (default 1.5)",
    )
    p.add_argument(
        "--risk-curves",
        default=None,
        help="risk-curve TOML (default: risk_curves.toml beside the run's corridors)",
    )
    add_run_sources(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pedopt.injury import (
        CRITERION,
        INJURY_CSV,
        PAPER_SOURCE,
        REACHED,
        compute_injury,
        format_table,
        write_injury,
    )
    from pedopt.report import refresh_report
    from pedopt.rundir import open_run

    run = open_run(args.run_dir, corridor_dir=args.corridors, study_file=args.study)
    result = compute_injury(
        run,
        args.design,
        travel_factor=args.travel_factor,
        risk_curves=args.risk_curves,
    )
    write_injury(run, result)
    print(f"{run.segment} injury criteria (* = the selected design)")
    print(f"criterion: {CRITERION}")
    print(format_table(result.frame))
    print(f"risk curves: {result.curve_source}")
    for name, curve in result.curves.items():
        print(f"  {name}: {curve.describe()}")
    # the paper's values exist for its own configurations only (leg and thigh)
    paper = bool(result.frame["paper_injury_moment_Nm"].notna().any())
    if paper:
        print(f"paper: {PAPER_SOURCE}")
    odd = [c for c in run.study.corridors.values() if c.provenance != "digitized"]
    if odd and paper:
        print(
            "WARNING: corridors "
            + ", ".join(f"{c.name} ({c.provenance})" for c in odd)
            + " are not the published Ivarsson et al. corridors, so the comparison with the "
            "paper's values is indicative only",
            file=sys.stderr,
        )
    n_missing = int((result.frame["status"] != REACHED).sum())
    if n_missing:
        print(
            f"{n_missing} row(s) did not reach the 50%-risk moment within "
            f"{args.travel_factor:g} x the corridor's last deflection (NaN moments)"
        )
    wrote = run.dir / INJURY_CSV
    extra = " and the injury block of selected.json" if run.selected_eval in result.evals else ""
    print(f"wrote {wrote}{extra}")
    refreshed = refresh_report(run.dir, corridor_dir=args.corridors, study_file=args.study)
    if refreshed:
        print(refreshed)
    return 0
