"""The ``pedopt`` command line: one command table, each command's module imported on use.

Every command lives in a module of this package with ``register(subparsers)``
and ``run(args)``. Registering needs only argparse, so ``pedopt --help`` and
every ``--help`` stay fast; a command imports the domain modules it needs when
it runs. No domain module touches argparse.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import sys
import traceback
from collections.abc import Sequence
from typing import NoReturn

from pedopt import __version__
from pedopt.errors import (
    EXIT_BUG,
    EXIT_INTERRUPTED,
    EXIT_USER_ERROR,
    RunInterrupted,
    UserError,
)

COMMANDS: tuple[tuple[str, str], ...] = (
    ("model", "inspect segment models and their rigs; scale a model to a subject"),
    ("corridors", "check, show, import, build and plot response corridors"),
    ("simulate", "simulate bending tests of one or more designs"),
    ("optimise", "calibrate a segment (Kriging DOE + NSGA-II)"),
    ("injury", "restraint moments at 50% fracture risk of a run's design(s)"),
    ("uncertainty", "spread, Sobol' indices and identifiability of a run's injury moments"),
    ("validate", "a run's design(s) at test speed and quasi-statically, against f2's target ratio"),
    ("export", "export a design's characteristics (JSON or MADYMO XML)"),
    ("impact", "strike the calibrated leg and thigh with a vehicle front (planar, lateral)"),
    ("report", "write a self-contained HTML report of a run"),
    ("bench", "measure simulator and calibration speed"),
)
"""(command, one-line help, plain text); the module ``pedopt.cli.<command>`` implements it."""


class Parser(argparse.ArgumentParser):
    """argparse, with a usage error as one line (and exit status 2) instead of the usage."""

    def error(self, message: str) -> NoReturn:
        self.exit(
            EXIT_USER_ERROR,
            f"{self.prog}: error: {message} (see {self.prog} --help)\n",
        )


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every command registered."""
    parser = Parser(
        prog="pedopt",
        description="Calibrate multi-body pedestrian leg and thigh models against "
        "dynamic bending corridors (after Kerrigan et al.).",
        epilog="Exit status: 0 ok, 2 bad input, 70 internal error (a bug: please report it "
        "with its traceback), 130 interrupted (Ctrl-C or SIGTERM). PEDOPT_TRACEBACK=1 shows "
        "the traceback of a bad-input error too.",
    )
    parser.add_argument("--version", action="version", version=f"pedopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, help_text in COMMANDS:
        module = importlib.import_module(f"pedopt.cli.{name}")
        # help= is %-formatted by argparse and description= is not: escape the one only
        module.register(
            sub.add_parser(name, help=help_text.replace("%", "%%"), description=help_text)
        )
    return parser


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or exc.__class__.__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except RunInterrupted as exc:
        print(f"pedopt: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print("pedopt: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader went away (``pedopt ... | head``): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (UserError, FileNotFoundError, FileExistsError, NotADirectoryError) as exc:
        return _user_error(exc)
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM):
            return _user_error(exc)
        return _bug(exc)
    except Exception as exc:  # noqa: BLE001 - anything else is pedopt's fault, shown as such
        return _bug(exc)


def _user_error(exc: BaseException) -> int:
    if os.environ.get("PEDOPT_TRACEBACK", "") not in ("", "0"):
        traceback.print_exception(exc, file=sys.stderr)
    print(f"pedopt: error: {_one_line(exc)}", file=sys.stderr)
    return EXIT_USER_ERROR


def _bug(exc: BaseException) -> int:
    traceback.print_exception(exc, file=sys.stderr)
    print(
        f"pedopt: internal error (a bug in pedopt {__version__}, not your input): "
        f"{exc.__class__.__name__}: {_one_line(exc)}; please report it with the traceback above",
        file=sys.stderr,
    )
    return EXIT_BUG


if __name__ == "__main__":
    sys.exit(main())


def add_study_arguments(parser: argparse.ArgumentParser) -> None:
    """``SEGMENT`` (a shipped study: leg, thigh) or ``--study FILE``, exactly one."""
    parser.add_argument(
        "segment", nargs="?", metavar="SEGMENT", help="leg or thigh: the shipped study"
    )
    parser.add_argument("--study", metavar="FILE", help="a study file instead of SEGMENT")


def study_target(args: argparse.Namespace) -> str:
    """The study a command runs on: the shipped segment's, or the ``--study`` file."""
    from pedopt.vocab import SEGMENTS

    if (args.segment is None) == (args.study is None):
        raise UserError("give a segment (leg or thigh) or --study FILE, not both or neither")
    if args.study is not None:
        return args.study
    if args.segment not in SEGMENTS:
        raise UserError(
            f"unknown segment {args.segment!r}; expected one of {', '.join(SEGMENTS)} "
            "(or --study FILE)"
        )
    return args.segment
