"""A calibration run's progress on stderr: a live line on a terminal, plain lines in a log."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO

from pedopt.errors import UserError

PROGRESS_MODES = ("auto", "always", "never")
PROGRESS_INTERVAL_S = 10.0


@dataclass(frozen=True)
class Status:
    """Where a run stands, after a DOE batch or a generation."""

    stage: str  # "DOE" or "NSGA-II"
    step: str  # "batch 2" or "generation 37 of at most 150"
    evaluations: int
    best_f1: float
    best_f2: float
    elapsed_s: float  # this session
    left_s: float | None  # an estimate from the rates so far, to the generation cap (the
    # stopping rules may end the run sooner; a slower machine later may make it later)
    detail: str  # the terminal's live line


def _clock(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


class Progress:
    """A run's progress on stderr.

    ``mode`` is ``auto`` (a live line rewritten in place when the stream is a
    terminal, otherwise one plain line at most every ``interval_s`` seconds),
    ``always`` (plain lines every ``interval_s``, even on a terminal: for recorded
    sessions, where a rewritten line garbles the log) or ``never``. ``False`` means
    ``never``. Plain lines are written when a DOE batch or a generation ends, the
    first one at once. ``label`` names what the lines are about after ``pedopt:`` (one
    member of a population run, say), so several runs can share one stream.
    """

    def __init__(
        self,
        mode: str | bool = "auto",
        interval_s: float = PROGRESS_INTERVAL_S,
        stream: IO[str] | None = None,
        clock: Callable[[], float] = time.monotonic,
        label: str = "",
    ) -> None:
        if mode is False:
            mode = "never"
        if mode not in PROGRESS_MODES:
            raise UserError(f"progress = {mode!r}; expected one of {', '.join(PROGRESS_MODES)}")
        if not (math.isfinite(interval_s) and interval_s >= 0):
            raise UserError(f"progress interval = {interval_s:g} s; expected a number >= 0")
        self.mode = mode
        self.interval_s = float(interval_s)
        self._stream = stream
        self._clock = clock
        self._last: float | None = None
        self._live_open = False
        self._prefix = f"pedopt: {label}: " if label else "pedopt: "

    @property
    def stream(self) -> IO[str]:
        return self._stream if self._stream is not None else sys.stderr

    @property
    def style(self) -> str:
        """``live``, ``plain`` or ``off``: the mode resolved against the stream."""
        if self.mode == "never":
            return "off"
        if self.mode == "auto" and self.stream.isatty():
            return "live"
        return "plain"

    def update(self, status: Status) -> None:
        style = self.style
        if style == "live":
            self.stream.write(f"\r\x1b[K{status.detail}")
            self.stream.flush()
            self._live_open = True
        elif style == "plain":
            now = self._clock()
            if self._last is None or now - self._last >= self.interval_s:
                self._last = now
                line = plain_line(status).removeprefix("pedopt: ")
                print(f"{self._prefix}{line}", file=self.stream, flush=True)

    def note(self, text: str) -> None:
        """One line saying what a long step without progress of its own is doing."""
        if self.style == "off":
            return
        self.close()
        print(f"{self._prefix}{text}", file=self.stream, flush=True)

    def close(self) -> None:
        """End the live line, so that what follows starts on a line of its own."""
        if self._live_open:
            self.stream.write("\n")
            self.stream.flush()
            self._live_open = False


def plain_line(status: Status) -> str:
    """One self-contained progress line for a log file."""
    left = "" if status.left_s is None else f", about {_clock(status.left_s)} left (estimate)"
    return (
        f"pedopt: {status.stage} {status.step}, {status.evaluations} evaluations, "
        f"best f1 {status.best_f1:.4f}, best f2 {status.best_f2:.4f}, "
        f"elapsed {_clock(status.elapsed_s)}{left}"
    )


__all__ = ["PROGRESS_INTERVAL_S", "PROGRESS_MODES", "Progress", "Status", "plain_line"]
