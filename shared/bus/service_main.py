"""What every service's command has in common: bus options, the stack config file, the loop.

`slipguard <service>` (and `python -m slipguard.<service>.service`) parse the bus options, read
the service's section of the stack config (flags win), open a ServiceShell, let the service
declare its subscriptions and queryables, and run until SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import gc
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec

from slipguard.bus.config import BusConfig, add_bus_arguments
from slipguard.bus.shell import ServiceShell
from slipguard.config.files import ConfigError
from slipguard.config.stack import CLOCKS, StackConfig, load_stack_config
from slipguard.errors import single_command

Build = Callable[[ServiceShell, StackConfig], Any]


def add_service_parser(
    sub: argparse._SubParsersAction, name: str, help: str, description: str
) -> argparse.ArgumentParser:
    """The subparser of a service with the options every service takes."""
    p = sub.add_parser(
        name,
        help=help,
        description=description,
        formatter_class=argparse.RawDescriptionHelpFormatter,  # keep the docstring's lists
    )
    p.add_argument("--config", type=Path, help="stack config file (TOML, one section a service)")
    p.add_argument("--clock", choices=CLOCKS, help="lockstep (default) or realtime (100 Hz)")
    p.add_argument("--finger", help="finger chunk of the stream keys (default index)")
    add_bus_arguments(p, name)
    return p


def stack_config(args: argparse.Namespace, section: str, **flags: Any) -> StackConfig:
    """The config file (or defaults) with this service's flags applied (flags given win)."""
    config = load_stack_config(args.config)
    changes = {k: v for k, v in {"finger": args.finger, **flags}.items() if v is not None}
    try:
        part = msgspec.structs.replace(getattr(config, section), **changes)
        # replace() does not check Meta constraints: round-trip through the strict decoder.
        part = msgspec.convert(msgspec.to_builtins(part), type=type(part))
    except (TypeError, ValueError, msgspec.ValidationError) as err:  # ValueError: __post_init__
        raise ConfigError(f"{section} options: {err}") from None
    clock = args.clock or config.clock
    return msgspec.structs.replace(config, clock=clock, **{section: part})


def run_service(args: argparse.Namespace, config: StackConfig, build: Build) -> int:
    """Open the shell, build the service on it, and run until asked to stop; exit code 0."""
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)
    bus = BusConfig.from_args(args)
    with ServiceShell(bus, announce=False) as shell:
        service = build(shell, config)
        gc.collect()
        gc.freeze()  # start-up's objects (modules, models) are never scanned again by the loop
        shell.announce()  # ready: every subscription and queryable is declared
        logging.getLogger(f"slipguard.{bus.name}").info(
            "%s up (%s, %s clock)", bus.name, bus.mode, config.clock
        )
        try:
            shell.run()
        finally:  # a service's last words (the arm's "aborted" result) even on a forced stop
            close = getattr(service, "close", None)
            if close is not None:
                close()
    return 0


def service_main(add_subcommand: Callable[[argparse._SubParsersAction], None]) -> int:
    """`python -m slipguard.<service>.service ...`: the same as `slipguard <service> ...`."""
    return single_command(add_subcommand, None)
