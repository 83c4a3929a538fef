"""The errors pedopt raises for bad input: ground floor, imports nothing of pedopt.

The command line prints a :class:`UserError` as one line and exits with status 2.
Any other exception is a bug in pedopt: the command line shows its traceback and
exits with status 70. A ``ValueError`` that is not a ``UserError`` is a bug too (a
library function called wrongly by pedopt itself), never the user's typo.
``PEDOPT_TRACEBACK=1`` shows the traceback of a user error as well.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report Ctrl-C
EXIT_BUG = 70  # EX_SOFTWARE of sysexits.h: an internal error, not the user's input


class UserError(ValueError):
    """A problem with the user's input or environment: one clear line, exit status 2."""


class RunInterrupted(Exception):
    """A long run stopped by the user (Ctrl-C) after its last checkpoint was written."""

    def __init__(self, message: str, resume_command: str | None = None) -> None:
        super().__init__(message)
        self.resume_command = resume_command
