"""One error base for the project, and the one place a command turns an error into an exit code.

`UserError` is what a user can fix (a wrong config key, a missing or corrupt file, a refused
model, a stack that did not come up): a command prints it as one line and exits 2. Every other
exception is a bug and keeps its traceback (exit 1), never a silent exit 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence


class SlipguardError(Exception):
    """Base of every error slipguard raises on purpose."""


class UserError(SlipguardError):
    """A problem the user can fix; its message is one line that names it."""


# A user-named path that is not there (or not readable) is the user's to fix as well.
USER_ERRORS = (UserError, FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError)


def run_cli(name: str, run: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """Run command `name`: its exit code; a user error as one line and 2; Ctrl-C as 130."""
    try:
        return run(args)
    except USER_ERRORS as err:
        print(f"slipguard {name}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"slipguard {name}: interrupted; run again to resume", file=sys.stderr)
        return 130


def single_command(
    add_subcommand: Callable[[argparse._SubParsersAction], None], argv: Sequence[str] | None
) -> int:
    """`python -m slipguard.<module> ...`: the one command `add_subcommand` defines, run the way
    `slipguard <command> ...` runs it."""
    parser = argparse.ArgumentParser(prog="slipguard")
    sub = parser.add_subparsers(dest="command", required=True)
    add_subcommand(sub)
    name = next(iter(sub.choices))
    args = parser.parse_args([name, *(sys.argv[1:] if argv is None else argv)])
    return run_cli(name, args.run, args)
