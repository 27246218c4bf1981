"""A zenoh router process: a Python session in "router" mode (no zenohd; docs/design.md §4).

It is a real zenoh router for the local launcher (`slipguard up --router`) and for tests; it
also declares `<prefix>/alive/router` and answers `<prefix>/router/health` like any service.
"""

from __future__ import annotations

import argparse
import logging
import sys

from slipguard.bus.config import BusConfig, add_bus_arguments
from slipguard.bus.shell import ServiceShell


def build_parser() -> argparse.ArgumentParser:
    """The bus options, with mode router by default."""
    p = argparse.ArgumentParser(
        prog="python -m slipguard.bus.router",
        description="Run a zenoh router (listens on tcp/127.0.0.1:7447 unless --listen is given).",
    )
    add_bus_arguments(p, "router", mode="router")
    return p


def main(argv: list[str] | None = None) -> int:
    """Route until SIGINT/SIGTERM; exit code 0."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)
    bus = BusConfig.from_args(args)
    with ServiceShell(bus) as shell:
        shell.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
