"""Run `add_subcommand` functions as a stand-alone `python -m` entry point (same error rules as
slipguard.cli: a user error is one line on stderr and exit code 2)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

USER_ERRORS = (ValueError, OSError)


def standalone(
    adders: Sequence[Callable[[argparse._SubParsersAction], None]], argv: list[str] | None = None
) -> int:
    """Parse `argv` with the given subcommands and run the chosen one."""
    parser = argparse.ArgumentParser(prog="slipguard")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in adders:
        add(sub)
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except USER_ERRORS as err:
        print(f"slipguard {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
