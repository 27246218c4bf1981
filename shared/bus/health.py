"""Health of a service shell: counters per key, handler latency, the `Health` wire message.

`Health` is what `<prefix>/<service>/health` replies with (docs/design.md §4), on the messages.py
base (schema version + finiteness checks).
"""

from __future__ import annotations

import os
import threading
from collections import deque

import msgspec
import numpy as np

from slipguard.messages import _Message

LATENCY_WINDOW = 2048  # handler latencies kept for the percentiles


class KeyCounters(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Counts for one subscribed or published key expression."""

    received: int = 0  # decoded and handed to the handler
    rejected: int = 0  # payload failed strict decoding (MessageError)
    published: int = 0
    late: int = 0  # handled after its deadline (receipt -> handler done), or flagged late
    dropped: int = 0  # evicted from a full inbox before it was handled
    errors: int = 0  # handler raised
    superseded: int = 0  # real time: skipped because a newer message was already there
    refused: int = 0  # well-formed, not taken: another trial's, or outside the taker's window
    limited: int = 0  # taken, but cut by a safety limit (the arm's)


class Health(_Message, frozen=True, kw_only=True):
    """A service's health reply: identity, uptime, counters and handler latency (ms)."""

    service: str
    pid: int
    zid: str
    mode: str
    stamp_ns: int  # wall clock of the reply
    uptime_s: float
    received: int
    rejected: int
    published: int
    late: int
    dropped: int
    errors: int
    latency_n: int  # latencies in the window (0: the percentiles are 0)
    latency_p50_ms: float
    latency_p90_ms: float
    latency_p99_ms: float
    keys: dict[str, KeyCounters] = msgspec.field(default_factory=dict)
    last_error: str = ""
    state: dict[str, str] = msgspec.field(default_factory=dict)  # the service's own, e.g. mode
    superseded: int = 0  # real time: messages skipped for a newer one (only the newest matters)
    refused: int = 0  # well-formed messages not taken (the arm: another run's, outside its window)
    limited: int = 0  # commands cut by the arm's safety limits
    # per inbox lane (subscription key or "control"): the most messages it held at once, so a
    # lane near its bound (issue 14: lockstep keeps one frame in flight) shows before it drops
    queued_peak: dict[str, int] = msgspec.field(default_factory=dict)
    cpu_s: float = 0.0  # the process's CPU time so far (all threads; `slipguard top` rates it)
    rss_mb: float = 0.0  # its resident memory now (0 where /proc is not there)


_FIELDS = KeyCounters.__struct_fields__


class Counters:
    """Thread-safe per-key counters and a window of handler latencies."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._keys: dict[str, dict[str, int]] = {}
        self._latency_ns: deque[int] = deque(maxlen=LATENCY_WINDOW)
        self.last_error = ""

    def add(self, key: str, field: str, n: int = 1) -> None:
        """Add `n` to counter `field` of `key`."""
        if field not in _FIELDS:
            raise KeyError(f"no counter {field!r}; counters: {', '.join(_FIELDS)}")
        with self._lock:
            counts = self._keys.setdefault(key, dict.fromkeys(_FIELDS, 0))
            counts[field] += n

    def latency(self, ns: int) -> None:
        """Record one handler latency in nanoseconds."""
        with self._lock:
            self._latency_ns.append(ns)

    def get(self, key: str, field: str) -> int:
        """Current value of one counter (0 if never counted)."""
        with self._lock:
            return self._keys.get(key, {}).get(field, 0)

    def snapshot(self) -> tuple[dict[str, KeyCounters], dict[str, int], np.ndarray]:
        """Per-key counters, totals and the latency window (ms), taken under the lock."""
        with self._lock:
            keys = {k: KeyCounters(**v) for k, v in self._keys.items()}
            lat = np.asarray(self._latency_ns, dtype=np.float64) / 1e6
        totals = {f: sum(getattr(c, f) for c in keys.values()) for f in _FIELDS}
        return keys, totals, lat


def percentiles_ms(lat_ms: np.ndarray) -> tuple[float, float, float]:
    """p50, p90, p99 of a latency window; zeros when it is empty."""
    if lat_ms.size == 0:
        return 0.0, 0.0, 0.0
    p50, p90, p99 = np.percentile(lat_ms, [50, 90, 99])
    return float(p50), float(p90), float(p99)


def rss_mb() -> float:
    """This process's resident memory (MB), from /proc/self/statm; 0 where there is none."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return 0.0
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6
