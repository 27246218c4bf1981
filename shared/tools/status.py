"""`slipguard status`: who is alive on a running stack, and their health counters."""

from __future__ import annotations

import argparse
import sys

import zenoh

from slipguard.bus.health import Health
from slipguard.bus.keys import Keys
from slipguard.messages import MessageError, decode
from slipguard.tools.bus import add_tool_bus, tool_endpoints, tool_prefix, tool_session


def health_rows(session: zenoh.Session, keys: Keys, timeout: float) -> list[tuple[str, object]]:
    """(service, Health or error text) for every live token and every health reply."""
    alive = {
        keys.service_of_alive(str(r.ok.key_expr))
        for r in session.liveliness().get(keys.alive(), timeout=timeout)
        if r.ok is not None
    }
    found: dict[str, list[object]] = {}  # a name answered twice is two processes: both shown
    replies = session.get(
        keys.health(), timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE
    )
    for r in replies:
        if r.ok is None:
            continue  # a reply_err carries no key; the service shows as "no health reply"
        name = keys.service_of_health(str(r.ok.key_expr))
        try:
            found.setdefault(name, []).append(decode(Health, r.ok.payload.to_bytes()))
        except MessageError as err:
            found.setdefault(name, []).append(f"bad health reply: {err}")
    rows = [(n, h) for n in sorted(alive) for h in found.get(n, ["no health reply"])]
    rows += [(n, h) for n, hs in sorted(found.items()) if n not in alive for h in hs]  # no token
    return rows


def service_health(session: zenoh.Session, keys: Keys, name: str, timeout: float = 5.0
                   ) -> Health | None:  # fmt: skip
    """One service's Health (None if it did not answer or answered garbage)."""
    for r in session.get(keys.health(name), timeout=timeout):
        if r.ok is not None:
            try:
                return decode(Health, r.ok.payload.to_bytes())
            except MessageError:
                return None
    return None


def duplicated(rows: list[tuple[str, object]]) -> dict[str, list[int]]:
    """Service names answered by more than one process (their pids): two stacks, or a service
    started twice, on one prefix."""
    pids: dict[str, list[int]] = {}
    for name, h in rows:
        if isinstance(h, Health):
            pids.setdefault(name, []).append(h.pid)
    return {n: sorted(p) for n, p in pids.items() if len(p) > 1}


COLUMNS = ("service", "pid", "mode", "up_s", "recv", "rej", "pub", "late", "drop", "sup", "err")
COLUMNS += ("peak", "p50_ms", "p99_ms")  # peak: the deepest inbox lane so far (messages)


def format_status(rows: list[tuple[str, object]], *, per_key: bool = False) -> str:
    """A plain-text table: one row per service, optionally its per-key counters beneath."""
    table = [COLUMNS]
    notes = []
    for name, h in rows:
        if isinstance(h, Health):
            table.append((
                name, str(h.pid), h.mode, f"{h.uptime_s:.0f}", str(h.received), str(h.rejected),
                str(h.published), str(h.late), str(h.dropped), str(h.superseded), str(h.errors),
                str(max(h.queued_peak.values(), default=0)),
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
    keys = Keys(tool_prefix(args))
    with tool_session(args) as session:
        rows = health_rows(session, keys, args.timeout)
    if not rows:
        where = ", ".join(tool_endpoints(args))
        print(f"no service alive under {keys.prefix} (connected to {where})")
        return 1
    print(format_status(rows, per_key=args.keys))
    if twice := duplicated(rows):
        for name, pids in twice.items():
            print(f"duplicated: {len(pids)} processes answer as {name} on {keys.prefix} (pids "
                  f"{', '.join(map(str, pids))}): stop one, or give it another --rig",
                  file=sys.stderr)  # fmt: skip
        return 1
    expected = [e.strip() for e in (args.expect or "").split(",") if e.strip()]
    if missing := [e for e in expected if e not in {n for n, _ in rows}]:
        print(f"missing: {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard status`."""
    p = sub.add_parser(
        "status",
        help="list the live services and their health counters",
        description=(
            "Queries the liveliness tokens <prefix>/alive/* and the health queryables "
            "<prefix>/*/health and prints one row per service: pid, mode, uptime, received, "
            "rejected, published, late, dropped, superseded (real time: skipped for a newer one), "
            "handler errors, inbox peak, latency p50/p99. A name answered by two processes "
            "(two stacks or a service started twice on one prefix) shows one row each. Exit "
            "code 1 when no service is alive, a name is duplicated or an --expect-ed one is "
            "missing."
        ),
    )
    add_tool_bus(p)
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for replies")
    p.add_argument("--keys", action="store_true", help="also print the counters per key")
    p.add_argument("--expect", help="comma-separated services that must be alive")
    p.set_defaults(run=_run_status)
