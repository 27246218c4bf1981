"""A stand-in for ServiceShell, in memory, to test a service class without a bus (as dora-rs
tests a node with a mock node).

It records what the service declares (subscriptions, queryables, timers, liveliness watches)
and what it publishes; a test delivers messages (encoded and strictly decoded, as the real
shell does), asks queries, runs the timers and reads the published messages back. `waiting`
is what `queued()` answers: how many newer messages the real inbox would hold.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgspec
import zenoh

from slipguard.bus.health import Counters
from slipguard.bus.keys import Keys
from slipguard.bus.shell import Deferred, QueryRequest, payload_bytes
from slipguard.messages import decode, encode


@dataclass
class FakeTimer:
    period_s: float
    fn: Callable[[], None]
    name: str
    due: float = 0.0


class FakeShell:
    """The part of ServiceShell a service uses (see the module docstring)."""

    def __init__(self, prefix: str = "slipguard/test", name: str = "service") -> None:
        self.name, self.keys = name, Keys(prefix)
        self.counters = Counters()
        self.state: dict[str, str] = {}
        self.received_ns = 0
        self.waiting = 0
        self.published: list[tuple[str, msgspec.Struct]] = []
        self.routes: dict[str, tuple[type, Callable[..., None]]] = {}
        self.queryables: dict[str, Callable[[QueryRequest], Any]] = {}
        self.timers: list[FakeTimer] = []
        self.watchers: list[Callable[[str, bool], None]] = []
        self.latest: set[str] = set()  # keys subscribed with latest=True
        self.capacity: dict[str, int | None] = {}  # each subscription's inbox bound

    # --- what a service calls ---------------------------------------------------------------
    def subscribe(self, key: str, kind: type, handler: Callable[..., None], *,
                  capacity: int | None = 64, deadline_s: float | None = None,
                  pass_key: bool = False, latest: bool = False) -> None:  # fmt: skip
        self.routes[key] = (kind, handler)
        self.capacity[key] = capacity
        if latest:
            self.latest.add(key)

    def subscribe_ordered(self, pattern: str, routes: dict, *, capacity: int | None = 64) -> None:
        self.routes.update(routes)
        self.capacity.update(dict.fromkeys(routes, capacity))

    def queryable(self, key: str, handler: Callable[[QueryRequest], Any], *, inline=False) -> None:
        self.queryables[key] = handler

    def every(self, period_s: float, fn: Callable[[], None], name: str = "timer") -> FakeTimer:
        timer = FakeTimer(period_s, fn, name)
        self.timers.append(timer)
        return timer

    def watch_liveliness(self, service: str | None, on_change: Callable[[str, bool], None], *,
                         history: bool = True) -> None:  # fmt: skip
        self.watchers.append(on_change)

    def publish(self, key: str, message: msgspec.Struct, *, express: bool = True) -> None:
        self.published.append((key, message))
        self.counters.add(key, "published")

    def count_late(self, key: str, n: int = 1) -> None:
        self.counters.add(key, "late", n)

    def queued(self, key: str | None = None) -> int:
        return self.waiting

    def query(self, selector: str, payload: Any = None, *, timeout: float = 2.0) -> list:
        return []  # nobody else on this bus

    # --- what a test calls ------------------------------------------------------------------
    def deliver(self, key: str, message: msgspec.Struct) -> None:
        """`message` arrives on `key`: through the wire encoding, strictly decoded, handled."""
        routes = [r for expr, r in self.routes.items() if zenoh.KeyExpr(expr).includes(key)]
        if not routes:
            raise KeyError(f"no subscription matches {key}")
        kind, handler = routes[0]
        self.counters.add(key, "received")
        handler(decode(kind, encode(message)))

    def ask(self, key: str, payload: msgspec.Struct | None = None) -> Any:
        """A query on `key` (the handler's return value; its exception propagates)."""
        body = None if payload is None else payload_bytes(payload)
        result = self.queryables[key](QueryRequest(key, {}, body))
        if isinstance(result, Deferred):  # the work, then the loop's part, here in order
            return result.finish(result.work())
        return result

    def ask_bytes(self, key: str, payload: bytes) -> Any:
        """A query on `key` with raw payload bytes (the handler's return value)."""
        return self.queryables[key](QueryRequest(key, {}, payload))

    def tick(self) -> None:
        """Every timer fires once."""
        for timer in self.timers:
            timer.fn()

    def sent(self, key: str) -> list[msgspec.Struct]:
        """The messages published on `key`, in order."""
        return [m for k, m in self.published if k == key]
