"""``pedopt report``: render a run's HTML report, computing missing injury moments first;
on a population run (``pedopt optimise --per-specimen``), its figure and population report."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from pedopt.cli.common import add_run_sources


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run_dir",
        metavar="RUN_DIR",
        help="a finished `pedopt optimise` run folder, or a population folder of "
        "`pedopt optimise --per-specimen` (writes its population.png and report.html)",
    )
    parser.add_argument("--out", default=None, help="output file (default RUN_DIR/report.html)")
    add_run_sources(parser)
    parser.set_defaults(func=run)


def write_with_injury(
    run_dir: str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    corridor_dir: str | os.PathLike | None = None,
    study_file: str | os.PathLike | None = None,
) -> Path:
    """Compute the selected design's injury moments if the run lacks them, then render."""
    from pedopt.injury import compute_injury, read_injury, write_injury
    from pedopt.report import write_report
    from pedopt.rundir import open_run

    run = open_run(run_dir, corridor_dir=corridor_dir, study_file=study_file)
    run.require_selected()
    if read_injury(run, run.selected_eval) is None:
        print(
            "pedopt: injury.csv lacks the selected design: computing its injury moments "
            "first (pedopt injury)",
            file=sys.stderr,
        )
        write_injury(run, compute_injury(run, "selected"))
    return write_report(run, out)


def write_population_outputs(
    run_dir: str | os.PathLike, out: str | os.PathLike | None = None
) -> Path:
    """Draw a population run's figure, then render its report (the members' own runs are
    read as they are: their reports are ``pedopt report RUN/specimens/ID``)."""
    from pedopt.population.plots import write_population_figure
    from pedopt.report import write_population_report

    print(f"wrote {write_population_figure(run_dir)}")
    return write_population_report(run_dir, out)


def run(args: argparse.Namespace) -> int:
    from pedopt.errors import UserError
    from pedopt.io import check_writable
    from pedopt.population.layout import is_population_dir

    if args.out is not None:
        check_writable(args.out, option="--out")
    if is_population_dir(args.run_dir):
        given = [o for o, v in (("--corridors", args.corridors), ("--study", args.study)) if v]
        if given:
            raise UserError(
                f"{given[0]} applies to one run; {args.run_dir} is a population run, whose "
                "members record their own corridors and study"
            )
        print(f"wrote {write_population_outputs(args.run_dir, args.out)}")
        return 0
    path = write_with_injury(
        args.run_dir, args.out, corridor_dir=args.corridors, study_file=args.study
    )
    print(f"wrote {path}")
    return 0
