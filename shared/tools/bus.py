"""What every operator tool shares: its bus options and a session that is not a service.

A tool opens a plain zenoh session (client mode by default, explicit endpoints, multicast off)
and declares no liveliness token, so it never shows up as a service itself.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import zenoh

from slipguard.bus.config import ROUTER_PORT, endpoint, zenoh_config
from slipguard.bus.keys import KeyExprError, prefix_for
from slipguard.bus.running import running_stack
from slipguard.bus.shell import BusConnectError

TOOL_CONNECT_TIMEOUT_MS = 3000


def add_tool_bus(p: argparse.ArgumentParser) -> None:
    """The bus options of a tool: where to connect, the mode and the prefix."""
    g = p.add_argument_group("zenoh bus")
    default = endpoint(ROUTER_PORT)
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"router or service endpoint, repeatable (default: the stack `slipguard up` runs "
        f"on this machine for the prefix, else {default})",
    )
    g.add_argument("--mode", choices=("client", "peer"), default="client", help="zenoh mode")
    g.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        help="zenoh JSON5 file to start from, e.g. an identity of `slipguard secure init` "
        "(operator.json5 for `models`, monitor.json5 for `status` and `echo`)",
    )
    g.add_argument("--rig", default="sim", help="rig name; the prefix is slipguard/<rig>")
    g.add_argument("--prefix", help="key prefix (default slipguard/<rig>)")


@contextmanager
def tool_session(args: argparse.Namespace) -> Iterator[zenoh.Session]:
    """A session for a tool: no listening, explicit connect endpoints, multicast off."""
    connect = tool_endpoints(args)
    conf = zenoh_config(args.mode, [], connect, file=getattr(args, "zenoh_config", None),
                        connect_timeout_ms=TOOL_CONNECT_TIMEOUT_MS)  # fmt: skip
    try:
        session = zenoh.open(conf)
    except zenoh.ZError:
        where = ", ".join(connect)
        raise BusConnectError(
            f"cannot connect to {where}: is the stack running (see `slipguard up`)?"
        ) from None
    with session:
        yield session


def tool_endpoints(args: argparse.Namespace) -> list[str]:
    """`--connect`, else the running `slipguard up` of the prefix, else the router port."""
    if args.connect:
        return args.connect
    return [running_stack(tool_prefix(args)) or endpoint(ROUTER_PORT)]


def tool_prefix(args: argparse.Namespace) -> str:
    """The key prefix a tool's options name."""
    return args.prefix or prefix_for(args.rig)


def absolute_key(expr: str, prefix: str) -> str:
    """`expr` as given if it starts at the root (same first chunk as the prefix, or a wildcard),
    else relative to the prefix; raises KeyExprError if zenoh rejects it."""
    first = expr.split("/", 1)[0]
    if first not in (prefix.split("/", 1)[0], "*", "**") and not first.startswith("@"):
        expr = f"{prefix}/{expr}"
    try:
        return str(zenoh.KeyExpr(expr))
    except zenoh.ZError as err:
        raise KeyExprError(f"key expression {expr!r}: {err}") from None
