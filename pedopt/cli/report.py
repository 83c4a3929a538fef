"""``pedopt report``: render a run's HTML report, computing missing injury moments first."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from pedopt.cli.common import add_run_sources


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run_dir", metavar="RUN_DIR", help="a finished `pedopt optimise` run folder"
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


def run(args: argparse.Namespace) -> int:
    from pedopt.io import check_writable

    if args.out is not None:
        check_writable(args.out, option="--out")
    path = write_with_injury(
        args.run_dir, args.out, corridor_dir=args.corridors, study_file=args.study
    )
    print(f"wrote {path}")
    return 0
