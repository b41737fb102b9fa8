"""What every console command shares: draccus parsing and one-line errors with a non-zero exit."""

from __future__ import annotations

import logging
import shlex
import sys
from collections.abc import Callable
from typing import TypeVar

import draccus

from viva_lerobot.errors import VivaError

T = TypeVar("T")
EXIT_USER_ERROR = 2
_command: list[str] | None = None


def command_line() -> str:
    """The command being run, as a user would type it (recorded in dataset cards and run folders)."""
    return " ".join(shlex.quote(a) for a in (_command if _command is not None else sys.argv))


def run(name: str, config_class: type[T], fn: Callable[[T], object], argv: list[str] | None = None) -> None:
    """Parse `config_class` from the command line (`--config_path=...` and `--a.b=c` overrides), run `fn`.

    A VivaError (bad input, a missing file) prints `name: error: ...` and exits with code 2;
    anything else is a bug and keeps its traceback.
    """
    global _command
    _command = [name, *(sys.argv[1:] if argv is None else argv)]
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    cfg = draccus.parse(config_class=config_class, args=argv)
    try:
        fn(cfg)
    except VivaError as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        sys.exit(EXIT_USER_ERROR)
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        sys.exit(130)
