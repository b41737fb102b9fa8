"""The command being run, as a user would type it: what dataset cards, value cards, progress files and result
tables record. The command line (scripts/cli.py) sets it when a command starts; the library only reads it, so
nothing below scripts/ imports the command line."""

from __future__ import annotations

import shlex
import sys

_command: list[str] | None = None


def set_command(argv: list[str]) -> None:
    """Record the running command (its name and arguments); scripts/cli.py's `run` calls it."""
    global _command
    _command = list(argv)


def command_line() -> str:
    """The command being run, quoted as a shell would take it (sys.argv where no command set it)."""
    return " ".join(shlex.quote(a) for a in (_command if _command is not None else sys.argv))
