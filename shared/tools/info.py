"""`slipguard info FILE.mcap`: the channels of a recording, their message counts and rates,
its duration and time range, and whether it is whole (a killed recorder's file is read up to
its last complete message; `slipguard record --recover FILE` makes it whole for other readers).
"""

from __future__ import annotations

import argparse
from datetime import UTC, datetime
from pathlib import Path

from slipguard.data.mcap import McapInfo, mcap_info
from slipguard.markdown import md_table

EPOCH_2000_NS = 946_684_800 * 10**9  # log times after this are wall clock (epoch), else relative


def _when(ns: int) -> str:
    if ns >= EPOCH_2000_NS:
        return datetime.fromtimestamp(ns / 1e9, UTC).isoformat(timespec="milliseconds")
    return f"{ns / 1e9:.3f} s"


def format_info(info: McapInfo) -> str:
    """The summary lines and the per-channel table."""
    state = "complete" if info.complete else (
        "not finished (a killed recorder?): read up to its last complete message; "
        f"`slipguard record --recover {info.path}` writes a whole copy")  # fmt: skip
    lines = [f"{info.path}: {info.size / 1e6:.2f} MB, {info.messages} messages on "
             f"{len(info.topics)} channels, {state}"]  # fmt: skip
    span = info.span_ns
    if span is not None:
        lines.append(f"time: {_when(span[0])} .. {_when(span[1])} "
                     f"({(span[1] - span[0]) / 1e9:.3f} s)")  # fmt: skip
    rows = []
    for topic, t in sorted(info.topics.items()):
        s = (t.last_ns - t.first_ns) / 1e9
        hz = f"{(t.count - 1) / s:.1f}" if t.count > 1 and s > 0 else "-"
        rows.append([topic, t.type_name or "-", str(t.count), hz, f"{s:.3f}"])
    if rows:
        lines += ["", md_table(["channel", "type", "messages", "Hz", "span s"], rows)]
    return "\n".join(lines)


def _run_info(args: argparse.Namespace) -> int:
    print(format_info(mcap_info(args.file)))
    return 0


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard info`."""
    p = sub.add_parser(
        "info",
        help="channels, message counts, duration and time range of an MCAP recording",
        description=" ".join(__doc__.split(":", 1)[1].split()),
    )
    p.add_argument("file", type=Path, metavar="FILE.mcap", help="recording to describe")
    p.set_defaults(run=_run_info)
