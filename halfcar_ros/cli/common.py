"""Shared plumbing of the command-line entry points: one-line errors and exit codes."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from typing import NoReturn

from halfcar_ros.core.params import ParamError

#: Exit code for bad input (parameters, files, arguments), as argparse uses.
EXIT_BAD_INPUT = 2


class UsageError(Exception):
    """Bad command-line input that is not a parameter: a one-line message, exit code 2."""


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``prog: error: ... (prog -h: usage)``), exit code 2."""

    def error(self, message: str) -> NoReturn:
        fail(f"{message} ({self.prog} -h: usage)")


def fail(message: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    """Print ``error: <message>`` on stderr (one line) and exit."""
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "halfcar_ros"
    print(f"{prog}: error: {' '.join(str(message).split())}", file=sys.stderr, flush=True)
    raise SystemExit(code)


def run_main(main: Callable[[list[str] | None], int], argv: list[str] | None = None) -> NoReturn:
    """Run ``main`` and turn ParamError / UsageError into one line on stderr and exit code 2."""
    try:
        code = main(argv)
    except (ParamError, UsageError) as exc:
        fail(str(exc))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        raise SystemExit(130) from None
    raise SystemExit(code)
