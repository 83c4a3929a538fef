"""Small helpers shared by the commands: paths as the user types them, first-run notices."""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def shown(path: str | os.PathLike) -> str:
    """A path as the user would type it: relative to the working folder when inside it."""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


@contextmanager
def sigterm_as_ctrl_c() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt inside the block, as Ctrl-C does.

    ``kill``, ``timeout``, a batch scheduler's time limit and ``docker stop`` send SIGTERM,
    which otherwise ends the process at once, without the resume line. Signals reach
    only the main thread, so elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _raise(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def announce_compile(engine: str) -> None:
    """Say so on stderr when the next simulation first compiles the kernel (~20 s)."""
    from pedopt.sim.compiled import COMPILE_NOTICE, needs_compiling

    if needs_compiling(engine):
        print(f"pedopt: {COMPILE_NOTICE}", file=sys.stderr, flush=True)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (named by argparse with its option)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text}: expected a number > 0")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text}: expected an integer >= 1")
    return value


def add_run_sources(parser: argparse.ArgumentParser) -> None:
    """``--corridors`` and ``--study``: where a run's corridors and study are, if moved."""
    parser.add_argument(
        "--corridors", default=None, help="corridor folder (default: the run's config.toml)"
    )
    parser.add_argument(
        "--study", default=None, help="study file (default: the one the run's config.toml names)"
    )


def scheduler_argument(text: str) -> str:
    """argparse type for ``--scheduler``: parsed early so a typo fails before any work."""
    from pedopt.parallel import import_distributed, parse_scheduler

    try:
        parse_scheduler(text)
        import_distributed("--scheduler")
    except (ValueError, ImportError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc
    return text.strip()
