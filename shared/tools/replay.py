"""`slipguard replay FILE.mcap`: every recorded stream back onto the bus, as it was recorded.

Each complete message of the recording (a killed recorder's file too) is decoded strictly by
its schema, re-encoded as the bus's msgpack and put on its key, in file order, at the recorded
pace (log times; `--speed 2` twice as fast, `--speed 0` as fast as possible) or one message
per Enter (`--step`). `--to-prefix` moves every key to another prefix, so a trial can be
re-watched in Foxglove (`slipguard view --prefix ...`) or re-run through a new model without
touching the live rig; `--key` keeps only some streams (`--key sensor/*/frame` feeds a
predictor just the frames). A recorded command never moves an arm of another trial: the arm
takes only the commands of the trial it runs (docs/security.md).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

import zenoh

from slipguard.bus.keys import check_prefix
from slipguard.data.mcap import McapFileError, RawMessage, decode_raw, iter_mcap, mcap_info
from slipguard.errors import UserError
from slipguard.messages import encode
from slipguard.tools.bus import absolute_key, add_tool_bus, tool_prefix, tool_session

MATCH_S = 5.0  # a key's first message waits this long for a known subscriber (see replay)


def plan(path: Path, prefix: str, to_prefix: str | None, keys: list[str]
         ) -> Iterator[tuple[RawMessage, str, bytes]]:  # fmt: skip
    """(record, key to put it on, msgpack payload) for every message replayed, in file order."""
    wanted = [zenoh.KeyExpr(k) for k in keys]
    for raw in iter_mcap(path):
        key = raw.topic.removeprefix("/")  # a Foxglove-style topic (`slipguard view`'s)
        try:
            expr = zenoh.KeyExpr(key)
        except zenoh.ZError:
            raise McapFileError(f"{path}: topic {raw.topic!r} is not a zenoh key") from None
        if wanted and not any(w.intersects(expr) for w in wanted):
            continue
        if to_prefix is not None:
            if not key.startswith(prefix + "/"):
                continue  # not a stream of the recorded prefix: nothing to move it to
            key = to_prefix + key[len(prefix) :]
        yield raw, key, encode(decode_raw(path, raw))


def replay(session: zenoh.Session, path: Path, prefix: str, *, to_prefix: str | None = None,
           keys: list[str] = (), speed: float = 1.0, step: Callable[[], None] | None = None,
           match_s: float = MATCH_S) -> Counter[str]:  # fmt: skip
    """Put the recording's messages on the bus; how many went out on each key. A key's first
    message waits (up to `match_s`) until a subscriber on it is known here, so a listener
    that is there from the start misses nothing; with none, it goes out to nobody."""
    sent: Counter[str] = Counter()
    publishers: dict[str, zenoh.Publisher] = {}
    first_log = start = None
    for raw, key, payload in plan(path, prefix, to_prefix, list(keys)):
        pub = publishers.get(key)
        if pub is None:
            pub = publishers[key] = session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
            waited = time.monotonic()
            while not pub.matching_status.matching and time.monotonic() < waited + match_s:
                time.sleep(0.01)
            if start is not None:  # the pace goes on from here, not in a burst to catch up
                start += time.monotonic() - waited
        if step is not None:
            step()
        elif speed > 0:
            if first_log is None:
                first_log, start = raw.log_time, time.monotonic()
            due = start + (raw.log_time - first_log) / 1e9 / speed
            if (wait := due - time.monotonic()) > 0:
                time.sleep(wait)
        pub.put(payload)
        sent[key] += 1
    return sent


def _run_replay(args: argparse.Namespace) -> int:
    if args.speed < 0:
        raise UserError(f"--speed {args.speed}: must be >= 0 (0: as fast as possible)")
    prefix = tool_prefix(args)
    to_prefix = check_prefix(args.to_prefix) if args.to_prefix else None
    keys = [absolute_key(k, prefix) for k in args.key or []]
    step = (lambda: input("Enter: next message ")) if args.step else None
    mcap_info(args.file)  # a missing or corrupt file says so before anything connects
    with tool_session(args) as session:
        try:
            sent = replay(session, args.file, prefix, to_prefix=to_prefix, keys=keys,
                          speed=args.speed, step=step, match_s=args.wait)  # fmt: skip
        except (KeyboardInterrupt, EOFError):
            print("replay: stopped", file=sys.stderr)
            return 130
    shown = ", ".join(f"{k} {n}" for k, n in sorted(sent.items()))
    print(f"replayed {sum(sent.values())} messages of {args.file}: {shown or 'none'}")
    return 0


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard replay`."""
    p = sub.add_parser(
        "replay",
        help="play a recording's streams back onto the bus (recorded pace, faster, or stepped)",
        description=" ".join(__doc__.split("\n\n", 1)[1].split()),
    )
    p.add_argument("file", type=Path, metavar="FILE.mcap", help="a `slipguard record` file")
    add_tool_bus(p)
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="pace: 1 as recorded (default), 2 twice as fast, 0 as fast as possible",
    )
    p.add_argument("--step", action="store_true", help="one message per Enter")
    p.add_argument("--to-prefix", help="put every key under this prefix instead of --prefix's")
    p.add_argument(
        "--key",
        action="append",
        metavar="KEYEXPR",
        help="replay only these streams (relative to the prefix); repeatable",
    )
    p.add_argument("--wait", type=float, default=MATCH_S,
                   help=f"seconds a key's first message waits for a subscriber to be known "
                   f"(default {MATCH_S:g}; none by then: it goes out to nobody)")  # fmt: skip
    p.set_defaults(run=_run_replay)
