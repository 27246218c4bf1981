"""`slipguard top`: every service of a running stack, refreshed live from its health queryable.

One row per service (as `slipguard status`), every `--every` seconds: CPU use (share of one
core since the last refresh, from the CPU time its health reply carries), resident memory,
messages received and published per second, what was dropped, superseded or rejected since
the last refresh, and the handler latency p50/p99. The rates need two replies from the same
process: a service that restarted (new pid) starts over.
"""

from __future__ import annotations

import argparse
import sys
import time

from slipguard.bus.health import Health
from slipguard.bus.keys import Keys
from slipguard.errors import UserError
from slipguard.tools.bus import add_tool_bus, tool_prefix, tool_session
from slipguard.tools.status import health_rows

COLUMNS = ("service", "pid", "cpu", "rss_mb", "in/s", "out/s", "drop", "sup", "rej", "err",
           "p50_ms", "p99_ms")  # fmt: skip


def rows(now: list[tuple[str, object]], before: dict[tuple[str, int], Health]) -> list[list[str]]:
    """The table rows of this refresh (`before`: the last refresh's replies by service, pid)."""
    out = []
    for name, h in now:
        if not isinstance(h, Health):
            out.append([name, "-", str(h)] + [""] * (len(COLUMNS) - 3))
            continue
        b = before.get((name, h.pid))
        if b is None or h.stamp_ns <= b.stamp_ns:
            rate = ["-"] * 7
        else:
            s = (h.stamp_ns - b.stamp_ns) / 1e9
            rate = [f"{(h.cpu_s - b.cpu_s) / s:.0%}", f"{h.rss_mb:.0f}",
                    f"{(h.received - b.received) / s:.0f}",
                    f"{(h.published - b.published) / s:.0f}",
                    str(h.dropped - b.dropped), str(h.superseded - b.superseded),
                    str(h.rejected - b.rejected)]  # fmt: skip
        out.append([name, str(h.pid), *rate[:7], str(h.errors), f"{h.latency_p50_ms:.2f}",
                    f"{h.latency_p99_ms:.2f}"])  # fmt: skip
    return out


def format_top(table: list[list[str]]) -> str:
    lines = [list(COLUMNS), *table]
    widths = [max(len(r[i]) for r in lines) for i in range(len(COLUMNS))]
    return "\n".join("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w)
                               in enumerate(zip(r, widths, strict=True))).rstrip()
                     for r in lines)  # fmt: skip


def _run_top(args: argparse.Namespace) -> int:
    if args.every <= 0 or (args.count is not None and args.count < 1):
        raise UserError("--every must be > 0 and --count >= 1")
    keys = Keys(tool_prefix(args))
    before: dict[tuple[str, int], Health] = {}
    shown = 0
    with tool_session(args) as session:
        try:
            while args.count is None or shown < args.count:
                now = health_rows(session, keys, args.timeout)
                if not now:
                    print(f"no service alive under {keys.prefix}", file=sys.stderr)
                    return 1
                if before:  # the first replies only start the rates
                    clear = "\x1b[H\x1b[J" if sys.stdout.isatty() else ""
                    print(f"{clear}{keys.prefix}  every {args.every:g} s\n"
                          f"{format_top(rows(now, before))}\n", flush=True)  # fmt: skip
                    shown += 1
                before = {(n, h.pid): h for n, h in now if isinstance(h, Health)}
                time.sleep(args.every)
        except (KeyboardInterrupt, BrokenPipeError):
            pass
    return 0


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard top`."""
    p = sub.add_parser(
        "top",
        help="the services of a running stack live: CPU, memory, message rates, drops, latency",
        description=" ".join(__doc__.split("\n\n", 1)[1].split()),
    )
    add_tool_bus(p)
    p.add_argument("--every", type=float, default=1.0, help="seconds between refreshes (1)")
    p.add_argument("--count", type=int, help="stop after this many refreshes (default: Ctrl-C)")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for replies")
    p.set_defaults(run=_run_top)
