"""`slipguard hz KEY`: the rate of every stream under a key expression, its jitter and gaps.

Like `ros2 topic hz`: one line a second per concrete key over the last `--window` seconds of
arrivals here, and a summary at the end. A gap is an arrival more than 1.5 median
periods after the one before; a message that carries a `seq` also counts the sequence numbers
that never came (lost or dropped upstream) and those that came out of order.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from dataclasses import dataclass

import msgspec
import numpy as np
import zenoh

from slipguard.bus.keys import message_type
from slipguard.errors import UserError
from slipguard.tools.bus import absolute_key, add_tool_bus, tool_prefix, tool_session

GAP_FACTOR = 1.5  # an inter-arrival this many median periods long is a gap


class _Seq(msgspec.Struct):
    """Only the sequence number of a message (every other field ignored)."""

    seq: int


@dataclass(frozen=True)
class Rate:
    """What the arrivals of one stream say (times in seconds, this machine's clock)."""

    count: int
    hz: float  # messages per second over the span of the arrivals
    period_ms: float  # median inter-arrival
    jitter_ms: float  # standard deviation of the inter-arrivals
    max_gap_ms: float  # the longest inter-arrival
    gaps: int  # inter-arrivals longer than GAP_FACTOR median periods
    missing: int | None  # seq numbers that never arrived (None: the message has no seq)
    reordered: int | None  # arrivals whose seq is not above the last one's

    def line(self, key: str) -> str:
        seq = (
            ""
            if self.missing is None
            else f", seq missing {self.missing}, reordered {self.reordered}"
        )
        return (f"{key}: {self.hz:.2f} Hz ({self.count} msgs), period {self.period_ms:.2f} ms, "
                f"jitter {self.jitter_ms:.2f} ms, max gap {self.max_gap_ms:.2f} ms, gaps "
                f"{self.gaps}{seq}")  # fmt: skip


def rate(times: np.ndarray, seqs: np.ndarray | None = None) -> Rate | None:
    """The Rate of arrivals at `times` (s, increasing) with their `seqs`; None under two."""
    times = np.asarray(times, float)
    if len(times) < 2:
        return None
    dt = np.diff(times)
    period = float(np.median(dt))
    missing = reordered = None
    if seqs is not None:
        s = np.asarray(seqs, np.int64)
        reordered = int(np.sum(np.diff(s) <= 0))
        missing = int(s.max() - s.min() + 1 - np.unique(s).size)  # never seen in the span
    return Rate(
        count=len(times),
        hz=(len(times) - 1) / float(times[-1] - times[0]) if times[-1] > times[0] else float("inf"),
        period_ms=period * 1e3,
        jitter_ms=float(np.std(dt)) * 1e3,
        max_gap_ms=float(dt.max()) * 1e3,
        gaps=int(np.sum(dt > GAP_FACTOR * period)),
        missing=missing,
        reordered=reordered,
    )


class Arrivals:
    """Arrival times and seqs of every concrete key, filled from the subscriber's thread."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self._lock = threading.Lock()
        self.times: dict[str, list[float]] = {}
        self.seqs: dict[str, list[int] | None] = {}

    def on_sample(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        key = str(sample.key_expr)
        with self._lock:
            if key not in self.times:
                self.times[key] = []
                self.seqs[key] = [] if _has_seq(message_type(key, self.prefix)) else None
            self.times[key].append(now)
            seqs = self.seqs[key]
            if seqs is not None:
                try:
                    seqs.append(msgspec.msgpack.decode(sample.payload.to_bytes(), type=_Seq).seq)
                except msgspec.DecodeError:
                    self.times[key].pop()  # not a message of the key's type: not counted

    def rates(self, since: float = float("-inf")) -> dict[str, Rate]:
        """Each key's Rate over the arrivals after `since` (monotonic s)."""
        out = {}
        with self._lock:
            for key, times in sorted(self.times.items()):
                t = np.asarray(times)
                keep = t > since
                seqs = self.seqs[key]
                r = rate(t[keep], None if seqs is None else np.asarray(seqs)[keep])
                if r is not None:
                    out[key] = r
        return out


def _has_seq(kind: type | None) -> bool:
    return kind is not None and "seq" in getattr(kind, "__struct_fields__", ())


def _run_hz(args: argparse.Namespace) -> int:
    if args.window <= 0 or (args.seconds is not None and args.seconds <= 0):
        raise UserError("--window and --seconds must be > 0")
    prefix = tool_prefix(args)
    key = absolute_key(args.key, prefix)
    seen = Arrivals(prefix)
    start = time.monotonic()
    end = None if args.seconds is None else start + args.seconds
    with tool_session(args) as session:
        session.declare_subscriber(key, seen.on_sample)
        try:
            while end is None or time.monotonic() < end:
                time.sleep(1.0 if end is None else max(0.0, min(1.0, end - time.monotonic())))
                for k, r in seen.rates(time.monotonic() - args.window).items():
                    print(r.line(k), flush=True)
        except (KeyboardInterrupt, BrokenPipeError):
            pass
    total = seen.rates()
    print(f"hz: {len(total)} stream(s) on {key} over {time.monotonic() - start:.1f} s")
    for k, r in total.items():
        print("  " + r.line(k))
    if not total:
        print(f"hz: no stream with two messages on {key}", file=sys.stderr)
        return 1
    return 0


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard hz`."""
    p = sub.add_parser(
        "hz",
        help="rate, jitter and gaps of the streams on a key expression",
        description=" ".join(__doc__.split("\n\n", 1)[1].split()),
    )
    p.add_argument("key", help="key expression, e.g. sensor/*/frame or predictor/**")
    add_tool_bus(p)
    p.add_argument("--window", type=float, default=10.0, help="seconds a line covers (10)")
    p.add_argument("--seconds", type=float, help="stop after this many seconds (default: Ctrl-C)")
    p.set_defaults(run=_run_hz)
