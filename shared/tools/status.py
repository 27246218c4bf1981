"""Operator tools on a running stack: `slipguard status` (who is alive, their health) and
`slipguard echo <key-expr>` (decode any stream with the message type of its key, docs/design.md §4).

Both open a plain zenoh session (client mode by default) and declare no liveliness token, so
they never show up as services themselves.
"""

from __future__ import annotations

import argparse
import queue
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

import msgspec
import zenoh

from slipguard.bus.config import ROUTER_PORT, endpoint, zenoh_config
from slipguard.bus.health import Health
from slipguard.bus.keys import KeyExprError, Keys, message_type, prefix_for, resolve_type
from slipguard.bus.shell import BusConnectError
from slipguard.errors import UserError
from slipguard.messages import MessageError, decode

TOOL_CONNECT_TIMEOUT_MS = 3000
HEX_BYTES = 48  # unknown payloads: bytes shown before truncation (unless --full)


def _add_tool_bus(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh bus")
    default = endpoint(ROUTER_PORT)
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"router or service endpoint, repeatable (default {default}; `slipguard up` "
        "prints the one to use)",
    )
    g.add_argument("--mode", choices=("client", "peer"), default="client", help="zenoh mode")
    g.add_argument("--rig", default="sim", help="rig name; the prefix is slipguard/<rig>")
    g.add_argument("--prefix", help="key prefix (default slipguard/<rig>)")


@contextmanager
def tool_session(args: argparse.Namespace) -> Iterator[zenoh.Session]:
    """A session for a tool: no listening, explicit connect endpoints, multicast off."""
    connect = args.connect or [endpoint(ROUTER_PORT)]
    conf = zenoh_config(args.mode, [], connect, connect_timeout_ms=TOOL_CONNECT_TIMEOUT_MS)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError:
        where = ", ".join(connect)
        raise BusConnectError(
            f"cannot connect to {where}: is the stack running (see `slipguard up`)?"
        ) from None
    with session:
        yield session


def _prefix(args: argparse.Namespace) -> str:
    return args.prefix or prefix_for(args.rig)


# -- status ----------------------------------------------------------------------------------
def health_rows(session: zenoh.Session, keys: Keys, timeout: float) -> list[tuple[str, object]]:
    """(service, Health or error text) for every live token and every health reply."""
    alive = {
        keys.service_of_alive(str(r.ok.key_expr))
        for r in session.liveliness().get(keys.alive(), timeout=timeout)
        if r.ok is not None
    }
    found: dict[str, object] = {}
    replies = session.get(
        keys.health(), timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE
    )
    for r in replies:
        if r.ok is None:
            continue  # a reply_err carries no key; the service shows as "no health reply"
        name = keys.service_of_health(str(r.ok.key_expr))
        try:
            found[name] = decode(Health, r.ok.payload.to_bytes())
        except MessageError as err:
            found[name] = f"bad health reply: {err}"
    rows = [(n, found.get(n, "no health reply")) for n in sorted(alive)]
    rows += [(n, h) for n, h in sorted(found.items()) if n not in alive]  # token gone, still up
    return rows


COLUMNS = ("service", "pid", "mode", "up_s", "recv", "rej", "pub", "late", "drop", "sup", "err")
COLUMNS += ("p50_ms", "p99_ms")


def format_status(rows: list[tuple[str, object]], *, per_key: bool = False) -> str:
    """A plain-text table: one row per service, optionally its per-key counters beneath."""
    table = [COLUMNS]
    notes = []
    for name, h in rows:
        if isinstance(h, Health):
            table.append((
                name, str(h.pid), h.mode, f"{h.uptime_s:.0f}", str(h.received), str(h.rejected),
                str(h.published), str(h.late), str(h.dropped), str(h.superseded), str(h.errors),
                f"{h.latency_p50_ms:.2f}", f"{h.latency_p99_ms:.2f}",
            ))  # fmt: skip
            if per_key:
                for key, c in sorted(h.keys.items()):
                    notes.append(
                        f"  {name} {key}: recv {c.received} rej {c.rejected} pub {c.published} "
                        f"late {c.late} drop {c.dropped} sup {c.superseded} err {c.errors}"
                    )
            if h.state:
                notes.append(f"  {name}: " + ", ".join(f"{k} {v}" for k, v in h.state.items()))
            if h.last_error:
                notes.append(f"  {name} last error: {h.last_error}")
        else:
            table.append((name, *["-"] * (len(COLUMNS) - 1)))
            notes.append(f"  {name}: {h}")
    widths = [max(len(r[i]) for r in table) for i in range(len(COLUMNS))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in table]
    return "\n".join(lines + notes)


def _run_status(args: argparse.Namespace) -> int:
    keys = Keys(_prefix(args))
    with tool_session(args) as session:
        rows = health_rows(session, keys, args.timeout)
    if not rows:
        where = ", ".join(args.connect or [endpoint(ROUTER_PORT)])
        print(f"no service alive under {keys.prefix} (connected to {where})")
        return 1
    print(format_status(rows, per_key=args.keys))
    expected = [e.strip() for e in (args.expect or "").split(",") if e.strip()]
    if missing := [e for e in expected if e not in {n for n, _ in rows}]:
        print(f"missing: {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0


# -- echo ------------------------------------------------------------------------------------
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
    prefix = _prefix(args)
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
    """`slipguard status` and `slipguard echo`."""
    p = sub.add_parser(
        "status",
        help="list the live services and their health counters",
        description=(
            "Queries the liveliness tokens <prefix>/alive/* and the health queryables "
            "<prefix>/*/health and prints one row per service: pid, mode, uptime, received, "
            "rejected, published, late, dropped, superseded (real time: skipped for a newer one), "
            "handler errors, latency p50/p99. Exit code 1 when no service is alive or an "
            "--expect-ed one is missing."
        ),
    )
    _add_tool_bus(p)
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for replies")
    p.add_argument("--keys", action="store_true", help="also print the counters per key")
    p.add_argument("--expect", help="comma-separated services that must be alive")
    p.set_defaults(run=_run_status)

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
    _add_tool_bus(p)
    p.add_argument("--count", type=int, help="stop after this many messages")
    p.add_argument(
        "--timeout", type=float, help="stop after this many seconds (exit 1 if --count is unmet)"
    )
    p.add_argument("--full", action="store_true", help="do not truncate lines")
    p.add_argument("--width", type=int, default=200, help="truncate lines to this many characters")
    p.set_defaults(run=_run_echo)
