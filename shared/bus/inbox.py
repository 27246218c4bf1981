"""The shell's inbox: one bounded FIFO lane per subscription, taken oldest-first across lanes.

Zenoh callbacks push (copy only, never block); the service's loop pops one item at a time, so a
core sees its messages in arrival order on one thread. A full lane evicts its oldest item (the
shell counts it `dropped`); a `latest` lane holds one item, a newer one replacing it
(`superseded`: real time, where only the newest matters).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

ORDER_COMPACT = 1 << 16  # arrival entries kept before those of evicted items are dropped


@dataclass
class Lane:
    """A bounded FIFO of items for one subscription (or the control events)."""

    key: str
    capacity: int | None  # None: unbounded (lockstep: every message matters)
    deliver: Callable[[Any], None]
    evict: Callable[[Any], None] | None = None
    items: deque = field(default_factory=deque)
    latest: bool = False  # keep only the newest item: an evicted one was superseded, not lost
    peak: int = 0  # the most items it held at once (health: lockstep's one-in-flight, measured)


class Inbox:
    """All lanes of a shell; the loop takes the oldest item across lanes."""

    def __init__(self, on_drop: Callable[[Lane, Any], None]) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._lanes: list[Lane] = []
        self._order: deque[tuple[int, Lane]] = deque()  # (arrival number, lane) of every push
        self._n = 0
        self._live = 0  # items waiting in the lanes
        self._on_drop = on_drop

    def lane(
        self,
        key: str,
        capacity: int | None,
        deliver: Callable,
        evict: Callable | None = None,
        *,
        latest: bool = False,
    ) -> Lane:
        if capacity is not None and capacity < 1:
            raise ValueError(f"inbox capacity {capacity} for {key}: must be >= 1 or None")
        lane = Lane(key, 1 if latest else capacity, deliver, evict, latest=latest)
        with self._cond:
            self._lanes.append(lane)
        return lane

    def push(self, lane: Lane, item: Any) -> None:
        evicted = None
        with self._cond:
            if lane.capacity is not None and len(lane.items) >= lane.capacity:
                evicted = lane.items.popleft()[1]
            self._n += 1
            self._live += evicted is None
            lane.items.append((self._n, item))
            self._order.append((self._n, lane))
            if len(self._order) > max(ORDER_COMPACT, 2 * self._live):  # mostly stale entries
                entries = ((n, la) for la in self._lanes for n, _ in la.items)
                self._order = deque(sorted(entries, key=lambda e: e[0]))
            lane.peak = max(lane.peak, len(lane.items))
            self._cond.notify()
        if evicted is not None:
            self._on_drop(lane, evicted)
            if lane.evict is not None:
                lane.evict(evicted)

    def pop(self, timeout: float) -> tuple[Lane, Any] | None:
        """The oldest item across lanes, waiting up to `timeout` s for one (None: none came).
        The arrival order is kept beside the lanes, so a pop costs O(1) however many lanes
        (a hand of 50 fingers); an entry whose item was evicted or taken is skipped."""
        with self._cond:
            if not self._order:
                self._cond.wait(timeout)
            while self._order:
                n, lane = self._order.popleft()
                if lane.items and lane.items[0][0] == n:
                    self._live -= 1
                    return lane, lane.items.popleft()[1]
            return None

    def take_heads(self, lanes: list[Lane]) -> list[tuple[Lane, Any]]:
        """The oldest item of each of `lanes` that is older than everything waiting on the
        other lanes, in arrival order: what a handler may answer in one batch with the item in
        hand without handling anything out of order (a query that came first stops it)."""
        with self._cond:
            chosen = set(map(id, lanes))
            others = [la.items[0][0] for la in self._lanes if la.items and id(la) not in chosen]
            limit = min(others, default=self._n + 1)
            heads = sorted((la.items[0][0], i) for i, la in enumerate(lanes)
                           if la.items and la.items[0][0] < limit)  # fmt: skip
            self._live -= len(heads)
            return [(lanes[i], lanes[i].items.popleft()[1]) for _, i in heads]

    def queued(self, lane: Lane | None = None) -> int:
        """Items waiting in `lane` (None: in every lane) now: is newer input already there?"""
        with self._cond:
            lanes = self._lanes if lane is None else [lane]
            return sum(len(la.items) for la in lanes)

    def peaks(self) -> dict[str, int]:
        """The most items each lane held at once so far, by lane key."""
        with self._cond:
            return {lane.key: lane.peak for lane in self._lanes}

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()
