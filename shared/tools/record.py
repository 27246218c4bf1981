"""`slipguard record`: every sample on chosen keys of a running stack into an MCAP file.

Foxglove Studio opens the file as it is (the format: `slipguard.data.mcap`). Payloads are
decoded strictly first: rejected payloads and keys with no known message type are counted and
skipped, never written. A recorder killed with SIGKILL leaves a file whose every complete
record is readable; SIGINT/SIGTERM finish it properly.
"""

from __future__ import annotations

import argparse
import queue
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import zenoh

from slipguard.bus.keys import check_prefix, prefix_for
from slipguard.data.mcap import (
    McapSink,
    RecordError,
    RecordStats,
    check_out,
    merge_mcap,
    recover_mcap,
    stream_keys,
)
from slipguard.errors import UserError, single_command
from slipguard.tools.bus import absolute_key, add_tool_bus, tool_prefix, tool_session

_POLL_S = 0.2  # how often the CLI loop looks at its stop flag


class Recorder:
    """Subscribe to key expressions and write every sample to an MCAP file (see McapSink).

    Give either an open `session` (the CLI's tool session) or a zenoh `config` (the recorder
    opens and closes its own session). Zenoh callbacks only enqueue; one thread writes.
    """

    def __init__(
        self,
        out: Path | str,
        prefix: str | None = None,
        keys: Iterable[str] | None = None,
        *,
        session: zenoh.Session | None = None,
        config: zenoh.Config | None = None,
        force: bool = False,
    ) -> None:
        if (session is None) == (config is None):
            raise RecordError("Recorder needs exactly one of session= or config=")
        self.out = Path(out)
        self.prefix = check_prefix(prefix or prefix_for())
        self.keys = [absolute_key(k, self.prefix) for k in keys] if keys else []
        self.keys = self.keys or stream_keys(self.prefix)
        self._session, self._config, self._force = session, config, force
        self._own_session: zenoh.Session | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._cond = threading.Condition()
        self._subs: list[Any] = []
        self._first: dict[tuple[int, str], bool] = {}
        self._sink: McapSink | None = None
        self._thread: threading.Thread | None = None
        self._error: str = ""
        self.started_ns = 0
        self.stopped_ns = 0

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> Recorder:
        """Create the file, open the session if needed, declare one subscriber per key."""
        if self._sink is not None:
            raise RecordError("recorder already started")
        meta = {"prefix": self.prefix, "keys": " ".join(self.keys)}
        self._sink = McapSink(self.out, self.prefix, force=self._force, metadata=meta)
        session = self._session
        if session is None:
            try:
                session = self._own_session = zenoh.open(self._config)
            except zenoh.ZError as err:
                self._sink.close()
                raise RecordError(f"cannot open a zenoh session: {err}") from None
        self.started_ns = time.time_ns()
        self._thread = threading.Thread(target=self._drain, name="slipguard-record", daemon=True)
        self._thread.start()
        for i, key in enumerate(self.keys):
            self._subs.append(session.declare_subscriber(key, self._callback(i)))
        return self

    def _callback(self, index: int):
        put = self._queue.put

        def on_sample(s: zenoh.Sample) -> None:
            put((index, str(s.key_expr), s.payload.to_bytes(), str(s.encoding), time.time_ns()))

        return on_sample

    def _is_first(self, index: int, key: str) -> bool:
        """Is subscription `index` the first whose key expression covers `key`? (dedupe)"""
        first = self._first.get((index, key))
        if first is None:
            concrete = zenoh.KeyExpr(key)
            covers = [zenoh.KeyExpr(k).includes(concrete) for k in self.keys[:index]]
            first = self._first[(index, key)] = not any(covers)
        return first

    def _drain(self) -> None:
        assert self._sink is not None
        while (item := self._queue.get()) is not None:
            index, key, payload, encoding, log_time = item
            with self._cond:
                if self._error:
                    continue
                if not self._is_first(index, key):
                    self._sink.stats.duplicates += 1
                    continue
                try:
                    self._sink.write(key, payload, log_time, encoding)
                except (OSError, ValueError) as err:
                    self._error = f"writing {self.out}: {err}"
                self._cond.notify_all()

    def stats(self) -> RecordStats:
        """A snapshot of the counts so far."""
        with self._cond:
            return self._sink.stats.copy() if self._sink else RecordStats()

    def wait_for(self, total: int, timeout: float) -> bool:
        """Block until `total` messages are written (True) or `timeout` seconds pass (False)."""
        with self._cond:
            return self._cond.wait_for(
                lambda: self._sink is not None and self._sink.stats.total >= total, timeout
            )

    def stop(self) -> RecordStats:
        """Undeclare, write what is queued, finish the file (footer); idempotent."""
        if self._sink is None or self._sink.closed:
            return self.stats()
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join()
        self.stopped_ns = time.time_ns()
        try:
            self._sink.close()
        finally:
            if self._own_session is not None:
                self._own_session.close()
                self._own_session = None
        if self._error:
            raise RecordError(self._error)
        return self.stats()


def summary_line(stats: RecordStats, out: Path, seconds: float, prefix: str) -> str:
    """One line: messages per key (relative to the prefix), then what was skipped."""
    head = f"{prefix}/"

    def short(counts: Counter) -> str:
        return ", ".join(f"{k.removeprefix(head)} {n}" for k, n in sorted(counts.items()))

    line = f"recorded {stats.total} messages in {seconds:.1f} s to {out}"
    line += f": {short(stats.written)}" if stats.written else ""
    skipped = [
        f"rejected {sum(stats.rejected.values())} ({short(stats.rejected)})" if stats.rejected
        else "",
        f"unknown type {sum(stats.unknown.values())} ({short(stats.unknown)})" if stats.unknown
        else "",
        f"duplicates {stats.duplicates}" if stats.duplicates else "",
    ]  # fmt: skip
    return "; ".join([line, *(s for s in skipped if s)])


# -- command line ----------------------------------------------------------------------------
def _run_recover(args: argparse.Namespace) -> int:
    src = args.recover
    out = args.out or src.with_name(f"{src.stem}.recovered.mcap")
    n = recover_mcap(src, out, force=args.force)
    print(f"recovered {n} messages of {src} into {out}", flush=True)
    return 0


def _run_merge(args: argparse.Namespace) -> int:
    if args.out is None:
        raise UserError("--merge needs --out FILE.mcap (the merged file)")
    n = merge_mcap(args.merge, args.out, force=args.force)
    print(f"merged {n} messages of {len(args.merge)} recordings into {args.out}", flush=True)
    return 0


def _run_record(args: argparse.Namespace) -> int:
    if args.recover is not None and args.merge:
        raise UserError("--recover and --merge exclude each other (--merge also recovers)")
    if args.recover is not None:
        return _run_recover(args)
    if args.merge:
        return _run_merge(args)
    if args.out is None:
        raise UserError("--out FILE.mcap is needed (or --recover FILE)")
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration {args.duration}: must be > 0 seconds")
    prefix = tool_prefix(args)
    keys = [absolute_key(k, prefix) for k in args.key or []]  # KeyExprError is a ValueError
    check_out(args.out, args.force)  # before connecting: fail fast
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with tool_session(args) as session:
            rec = Recorder(args.out, prefix, keys, session=session, force=args.force).start()
            shown = ", ".join(rec.keys) if keys else f"every stream under {prefix}"
            print(f"recording {shown} to {args.out}", file=sys.stderr, flush=True)
            end = None if args.duration is None else time.monotonic() + args.duration
            try:
                while not stop.is_set() and (end is None or time.monotonic() < end):
                    stop.wait(_POLL_S if end is None else min(_POLL_S, end - time.monotonic()))
            finally:
                stats = rec.stop()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    seconds = (rec.stopped_ns - rec.started_ns) / 1e9
    print(summary_line(stats, args.out, seconds, prefix), flush=True)
    return 0


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard record`."""
    p = sub.add_parser(
        "record",
        help="record streams of a running stack into an MCAP file (opens in Foxglove Studio)",
        description=(
            "Subscribes to key expressions (default: every stream of docs/design.md §4 under the "
            "prefix) and writes every sample to an MCAP file: one channel per concrete key, "
            "messages as JSON with a JSON Schema per message type. Payloads that fail strict "
            "decoding, and keys with no known message type, are counted and skipped. The file "
            "is flushed after every message, so a killed recorder loses at most the message "
            "being written: slipguard reads such a file, and --recover makes it whole for "
            "mcap's own readers and Foxglove; "
            "Ctrl-C / SIGTERM (or --duration) finish it properly. Prints a one-line summary."
        ),
    )
    p.add_argument("--out", type=Path, metavar="FILE.mcap", help="file to write")
    p.add_argument("--recover", type=Path, metavar="FILE.mcap",
                   help="rewrite a killed recorder's FILE (every complete message) as a whole "
                   "file any MCAP reader opens: --out, default FILE.recovered.mcap")  # fmt: skip
    p.add_argument("--merge", type=Path, nargs="+", metavar="FILE.mcap",
                   help="merge recordings (several machines, by wall-clock log time; a message "
                   "recorded twice is kept once) into --out")  # fmt: skip
    p.add_argument(
        "--key",
        action="append",
        metavar="KEYEXPR",
        help="key expression, relative to the prefix (sensor/*/frame) or absolute; repeatable",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    add_tool_bus(p)
    p.set_defaults(run=_run_record)


def main(argv: list[str] | None = None) -> int:
    """`python -m slipguard.tools.record ...` (same options as `slipguard record`)."""
    return single_command(add_subcommand, argv)


if __name__ == "__main__":
    sys.exit(main())
