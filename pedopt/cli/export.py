"""``pedopt export``: one design's characteristics as JSON or a MADYMO include."""

from __future__ import annotations

import argparse

from pedopt.cli.common import add_run_sources, positive_int


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Export the restraint loading and damping functions, the skin contact "
        "characteristic and the injury thresholds of one calibrated design."
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a finished `pedopt optimise` run folder")
    p.add_argument("--design", default="selected", help="'selected' (default) or an eval id")
    p.add_argument("--format", choices=("json", "madymo"), default="json", help="output format")
    p.add_argument(
        "--out",
        default=None,
        help="output file (default RUN_DIR/<segment>_eval<ID>_characteristics.json|.xml)",
    )
    p.add_argument("--segment", help="refuse a run of another segment (e.g. leg, thigh)")
    p.add_argument(
        "--id-start", type=positive_int, default=1, help="first MADYMO function ID (default 1)"
    )
    add_run_sources(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pedopt.export import export_design
    from pedopt.io import check_writable

    if args.out is not None:
        check_writable(args.out, option="--out")

    path = export_design(
        args.run_dir,
        design=args.design,
        fmt=args.format,
        out=args.out,
        segment=args.segment,
        corridor_dir=args.corridors,
        study_file=args.study,
        id_start=args.id_start,
    )
    print(f"wrote {path}")
    return 0
