"""The ``pedopt`` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from pedopt import __version__


class UserError(Exception):
    """A problem with the user's input: printed as one clear line, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    """Assemble the parser; each job's module registers its own subcommand."""
    from pedopt import corridors

    parser = argparse.ArgumentParser(
        prog="pedopt",
        description="Calibrate multi-body pedestrian leg and thigh models against "
        "dynamic three-point-bending corridors (after Kerrigan et al.).",
    )
    parser.add_argument("--version", action="version", version=f"pedopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    corridors.register_cli(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UserError, ValueError, FileNotFoundError) as exc:
        print(f"pedopt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
