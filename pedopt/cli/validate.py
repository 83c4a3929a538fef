"""``pedopt validate``: a run's designs at test speed and quasi-statically, against f2's target."""

from __future__ import annotations

import argparse
import sys
import time

from pedopt.cli.common import add_run_sources, positive_float


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run_dir", metavar="RUN_DIR", help="a finished `pedopt optimise` run folder"
    )
    parser.add_argument(
        "--design",
        default="selected",
        help="'selected' (default), 'all' (every Pareto design) or an eval id",
    )
    parser.add_argument(
        "--speed",
        type=positive_float,
        default=0.01,
        help="quasi-static ram speed in m/s (default 0.01)",
    )
    add_run_sources(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pedopt.cli.common import announce_compile
    from pedopt.report import refresh_report
    from pedopt.rundir import open_run
    from pedopt.validate import (
        VALIDATION_CSV,
        VALIDATION_PNG,
        summary_lines,
        validate,
        write_validation,
    )

    run_ = open_run(args.run_dir, corridor_dir=args.corridors, study_file=args.study)
    announce_compile(run_.settings.simulation.engine)
    started = time.monotonic()

    def progress(what: str) -> None:
        print(
            f"pedopt: validating {what}, elapsed {time.monotonic() - started:.0f} s",
            file=sys.stderr,
            flush=True,
        )

    result = validate(run_, args.design, speed_m_s=args.speed, progress=progress)
    write_validation(run_, result)
    objectives = run_.settings.objectives
    for line in summary_lines(result.frame, run_.study.ratio_label(objectives)):
        print(line)
    print(f"target: {run_.study.ratio_text(objectives)}")
    print(f"wrote {run_.dir / VALIDATION_CSV} and {run_.dir / VALIDATION_PNG}")
    refreshed = refresh_report(run_.dir, corridor_dir=args.corridors, study_file=args.study)
    if refreshed:
        print(refreshed)
    return 0
