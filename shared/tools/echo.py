"""`slipguard echo <key-expr>`: any stream of a running stack, decoded with the message type of
its key (docs/design.md §4)."""

from __future__ import annotations

import argparse
import queue
import sys
import time

import msgspec
import zenoh

from slipguard.bus.keys import message_type, resolve_type
from slipguard.errors import UserError
from slipguard.messages import MessageError, decode
from slipguard.tools.bus import absolute_key, add_tool_bus, tool_prefix, tool_session

HEX_BYTES = 48  # unknown payloads: bytes shown before truncation (unless --full)


def describe(key: str, payload: bytes, encoding: str, prefix: str, *, full: bool = False) -> str:
    """One line for one sample: decoded message as JSON, a rejection, or raw hex."""
    kind = message_type(key, prefix)
    if kind is None and ";" in encoding:  # publisher-declared schema, e.g. application/msgpack;X
        kind = resolve_type(encoding.split(";", 1)[1])
    if kind is None:
        shown = payload if full else payload[:HEX_BYTES]
        more = "" if len(shown) == len(payload) else "…"
        return f"{key} raw {len(payload)} B {shown.hex()}{more}"
    try:
        message = decode(kind, payload)
    except MessageError as err:
        return f"{key} REJECTED {err}"
    return f"{key} {kind.__name__} {msgspec.json.encode(message).decode()}"


def _run_echo(args: argparse.Namespace) -> int:
    if args.count is not None and args.count < 1:
        raise UserError(f"--count {args.count}: must be >= 1")
    prefix = tool_prefix(args)
    key = absolute_key(args.key, prefix)
    samples: queue.Queue[tuple[str, bytes, str]] = queue.Queue()

    def on_sample(s: zenoh.Sample) -> None:
        samples.put((str(s.key_expr), s.payload.to_bytes(), str(s.encoding)))

    shown = 0
    with tool_session(args) as session:
        session.declare_subscriber(key, on_sample)
        end = None if args.timeout is None else time.monotonic() + args.timeout
        try:
            while args.count is None or shown < args.count:
                if end is not None and time.monotonic() >= end:
                    break
                try:
                    k, payload, enc = samples.get(timeout=0.1)
                except queue.Empty:
                    continue
                line = describe(k, payload, enc, prefix, full=args.full)
                print(line if args.full else line[: args.width], flush=True)
                shown += 1
        except (KeyboardInterrupt, BrokenPipeError):
            return 0
    if args.count is not None and shown < args.count:
        print(f"echo: {shown} of {args.count} messages on {key}", file=sys.stderr)
        return 1
    return 0


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard echo`."""
    p = sub.add_parser(
        "echo",
        help="print the messages on a key expression, decoded by the key's message type",
        description=(
            "Subscribes to KEY (absolute, or relative to the prefix: 'sensor/*/frame') and "
            "prints one line per message: the key, the message type and the message as JSON; "
            "'REJECTED <reason>' for a payload that fails strict decoding; raw hex for keys "
            "with no known message type."
        ),
    )
    p.add_argument("key", help="key expression, e.g. sensor/*/frame or slipguard/sim/**")
    add_tool_bus(p)
    p.add_argument("--count", type=int, help="stop after this many messages")
    p.add_argument(
        "--timeout", type=float, help="stop after this many seconds (exit 1 if --count is unmet)"
    )
    p.add_argument("--full", action="store_true", help="do not truncate lines")
    p.add_argument("--width", type=int, default=200, help="truncate lines to this many characters")
    p.set_defaults(run=_run_echo)
