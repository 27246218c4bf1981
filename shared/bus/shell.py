"""The Zenoh shell around a pure service core (docs/design.md §3): session, liveliness, health.

Threading: zenoh callbacks run on zenoh-owned threads and must not block, so they only copy the
payload into a bounded per-key inbox lane (oldest evicted and counted `dropped` when full; a
`latest` lane keeps only the newest message and counts the ones it replaced `superseded`). The
thread calling `run()`/`spin()` (the service's main thread) decodes strictly, calls handlers,
liveliness and query callbacks one at a time in arrival order, so a core needs no locks.
The health queryable is answered on the zenoh thread from lock-protected counters.
"""

from __future__ import annotations

import atexit
import logging
import os
import signal
import threading
import time
import weakref
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import msgspec
import zenoh

from slipguard.bus.config import BusConfig
from slipguard.bus.health import Counters, Health, percentiles_ms, rss_mb
from slipguard.bus.inbox import Inbox, Lane
from slipguard.errors import UserError
from slipguard.messages import decode, encode

POLL_S = 0.05  # longest the loop sleeps before it looks at the stop flag and the timers
LOG_EVERY_S = 1.0  # one log line per key and kind of failure at most this often
CONTROL_CAPACITY = 1024  # queued liveliness changes and queries
MSGPACK = "application/msgpack"


class BusConnectError(UserError, OSError):
    """The zenoh session could not be opened (no router/peer at the connect endpoints)."""


@dataclass(frozen=True)
class QueryRequest:
    """A query as a handler sees it: concrete or wildcard key, selector parameters, payload."""

    key: str
    params: dict[str, str]
    payload: bytes | None


@dataclass(frozen=True)
class Deferred:
    """A query handler's answer that needs slow work the loop must not wait for: `work()`
    runs in a thread of its own, then `finish(result)` in the loop, and what `finish` returns
    is the reply (an exception in either: reply_err). `work` must not touch loop state."""

    work: Callable[[], Any]
    finish: Callable[[Any], Any]


@dataclass(frozen=True)
class QueryReply:
    """One reply to `ServiceShell.query`: the payload, or the error text of a reply_err."""

    key: str
    payload: bytes | None
    error: str | None = None

    @property
    def ok(self) -> bool:
        """True for a normal reply."""
        return self.error is None


def payload_bytes(value: Any) -> bytes:
    """Wire bytes of a reply or publication: msgspec Struct (MessagePack), bytes or str."""
    if isinstance(value, msgspec.Struct):
        return encode(value)
    if isinstance(value, bytes | bytearray | memoryview):
        return bytes(value)
    if isinstance(value, str):
        return value.encode()
    raise TypeError(f"cannot send a {type(value).__name__}: give a message, bytes or str")


def _is_wild(key: str) -> bool:
    return "*" in key or "$" in key


class _RateLimitedLog:
    """One warning line per (key, kind) at most every LOG_EVERY_S, with a suppressed count."""

    def __init__(self, log: logging.Logger) -> None:
        self._log = log
        self._last: dict[tuple[str, str], tuple[float, int]] = {}
        self._lock = threading.Lock()

    def warn(self, key: str, kind: str, text: str) -> None:
        now = time.monotonic()
        with self._lock:
            last, suppressed = self._last.get((key, kind), (-1e9, 0))
            if now - last < LOG_EVERY_S:
                self._last[(key, kind)] = (last, suppressed + 1)
                return
            self._last[(key, kind)] = (now, 0)
        more = f" (+{suppressed} more)" if suppressed else ""
        self._log.warning("%s%s", text, more)


@dataclass
class _Timer:
    period_s: float
    fn: Callable[[], None]
    name: str
    due: float = 0.0


class ServiceShell:
    """Session, liveliness token, strict subscriptions, publishers, health and clean shutdown.

    Use as `with ServiceShell(bus) as shell: shell.subscribe(...); shell.run()`. With
    `announce=False` the liveliness token waits for `announce()` (after set-up). From open()
    to close(), SIGINT and SIGTERM (main thread) only ask the loop to stop: `run()` returns,
    the `with` block closes the session, and the process can exit 0 (a second signal forces).
    `handle_signals=False` leaves the process's handlers alone (shells inside tests, tools).
    """

    def __init__(
        self,
        bus: BusConfig,
        *,
        log: logging.Logger | None = None,
        handle_signals: bool = True,
        announce: bool = True,
    ) -> None:
        self.bus = bus
        self._announce = announce
        self._token: Any = None
        self._handle_signals = handle_signals
        self.name = bus.name
        self.keys = bus.keys
        self.counters = Counters()
        self._log = log or logging.getLogger(f"slipguard.bus.{bus.name}")
        self._warn = _RateLimitedLog(self._log).warn
        self._inbox = Inbox(self._count_drop)
        self._ordered: dict[str, dict] = {}  # subscribe_ordered: pattern -> routes
        self._lanes: dict[str, Lane] = {}  # subscribe_ordered: pattern -> its lane
        self._control = self._inbox.lane("control", CONTROL_CAPACITY, self._run_control)
        self._control.evict = self._evict_control
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._pub_lock = threading.Lock()
        self._timers: list[_Timer] = []
        self._stopping = False  # a plain flag: safe to set from a signal handler
        self._restore_signals: Callable[[], None] = _nothing
        self._started = time.monotonic()
        self.state: dict[str, str] = {}  # what the service wants `status` to show (mode, trial)
        self.received_ns = 0  # perf_counter_ns receipt time of the message being handled

    # -- session ---------------------------------------------------------------------------
    def open(self) -> ServiceShell:
        """Open the session, declare `<prefix>/alive/<name>` and the health queryable."""
        bus = self.bus
        if self._session is not None:
            raise RuntimeError(f"{self.name}: the shell is already open")
        try:
            self._session = zenoh.open(bus.zenoh())
        except zenoh.ZError as err:
            where = ", ".join(bus.connect) or "no connect endpoint"
            raise BusConnectError(
                f"{self.name}: cannot open a zenoh {bus.mode} session ({where}): {err}"
            ) from None
        self._started = time.monotonic()
        _OPEN.add(self)
        self._restore_signals = self._install_signals()
        health_key = self.keys.health(self.name)
        self.queryable(health_key, lambda _req: self.health(), inline=True)
        if self._announce:
            self.announce()
        return self

    def announce(self) -> None:
        """Declare `<prefix>/alive/<name>`: the service is ready (once its subscriptions and
        queryables exist, so that whoever waits for the token can use them at once)."""
        if self._token is None:
            self._token = self.session.liveliness().declare_token(self.keys.alive(self.name))
            self._entities.append(self._token)

    def close(self) -> None:
        """Close the session (undeclares the token: watchers see this service go)."""
        self._stopping = True
        _OPEN.discard(self)
        session, self._session = self._session, None
        if session is not None:
            self._entities.clear()
            self._token = None
            self._publishers.clear()
            session.close()
        self._restore_signals()
        self._restore_signals = _nothing

    def __enter__(self) -> ServiceShell:
        return self if self._session is not None else self.open()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session:
        """The open zenoh session (raises if the shell is not open)."""
        if self._session is None:
            raise RuntimeError(f"{self.name}: the shell is not open (use `with ServiceShell(...)`)")
        return self._session

    # -- streams -----------------------------------------------------------------------------
    def subscribe(
        self,
        key: str,
        kind: type,
        handler: Callable[..., None],
        *,
        capacity: int | None = 64,
        deadline_s: float | None = None,
        pass_key: bool = False,
        latest: bool = False,
    ) -> None:
        """Decode messages of type `kind` on `key` strictly and call `handler(msg)` in the loop.

        Bad payloads are counted `rejected` and logged (rate-limited); a full lane evicts its
        oldest item (`dropped`; `capacity=None` never drops: no service uses it, see
        config.stack.inbox_capacity); handling later
        than `deadline_s` after receipt counts `late`. With `latest` (real time, where only the
        newest message matters) the lane holds one message: a newer one replaces it, and the
        replaced one is counted `superseded` (not decoded, never handled).
        With `pass_key`, the handler is called as `handler(concrete_key, msg)`.
        """
        deadline_ns = None if deadline_s is None else int(deadline_s * 1e9)

        def deliver(item: tuple[int, str, bytes]) -> None:
            self._deliver(key, kind, handler, deadline_ns, pass_key, item)

        self._listen(key, self._inbox.lane(key, capacity, deliver, latest=latest))

    def subscribe_ordered(
        self,
        pattern: str,
        routes: dict[str, tuple[type, Callable[..., None]]],
        *,
        capacity: int | None = 64,
    ) -> None:
        """Several keys of one publisher through ONE zenoh subscriber on `pattern`, so that
        their messages are handled in the order they were published (zenoh-python calls each
        subscriber on its own thread, so two subscribers race). `routes` maps each concrete key
        to (message type, handler); a sample on any other key is counted rejected.
        """

        def deliver(item: tuple[int, str, bytes]) -> None:
            route = routes.get(item[1])
            if route is None:
                self.counters.add(pattern, "rejected")
                self._warn(pattern, "route", f"no handler for {item[1]} under {pattern}")
                return
            self._deliver(item[1], route[0], route[1], None, False, item)

        self._ordered[pattern] = routes
        self._lanes[pattern] = lane = self._inbox.lane(pattern, capacity, deliver)
        self._listen(pattern, lane)

    def queued(self, key: str | None = None) -> int:
        """Messages waiting (not yet handled) on the ordered subscription `key` (None: on every
        subscription and control lane): in real time a handler can tell that newer input is
        already there and skip, or put off, stale work."""
        return self._inbox.queued(None if key is None else self._lanes[key])

    def deliver_queued(self, keys: Iterable[str]) -> int:
        """Handle now, through its usual route, the oldest waiting message of each ordered
        subscription in `keys` that came before anything waiting elsewhere (a handler batching
        what has already arrived on the other streams: one inference for every finger of a
        hand; the arrival order stays as the loop would keep it); how many were handled. Their
        health latency ends when their handler returns, before the batch is answered."""
        taken = self._inbox.take_heads([self._lanes[key] for key in keys])
        for lane, item in taken:
            lane.deliver(item)
        return len(taken)

    def _count_drop(self, lane: Lane, item: Any) -> None:
        """A full lane evicted `item`: count it where its receipt would have been counted (an
        ordered lane's samples under their concrete key); a `latest` lane's was superseded."""
        routes = self._ordered.get(lane.key, {})
        key = item[1] if isinstance(item, tuple) and item[1] in routes else lane.key
        self.counters.add(key, "superseded" if lane.latest else "dropped")

    def subscribe_raw(
        self,
        key: str,
        handler: Callable[[str, bytes, bytes | None], None],
        *,
        capacity: int | None = 64,
        latest: bool = False,
    ) -> None:
        """Samples of a foreign format on `key` (ROS 2's CDR), undecoded: `handler(concrete,
        payload, attachment)` in the loop. The handler decodes; a ValueError it raises is the
        payload's refusal (counted `rejected`), anything else counts `errors`."""

        def deliver(item: tuple[int, str, bytes, bytes | None]) -> None:
            received_ns, concrete, payload, attachment = item
            try:
                handler(concrete, payload, attachment)
            except ValueError as err:
                self.counters.add(key, "rejected")
                self.counters.last_error = f"{concrete}: {err}"
                self._warn(key, "rejected", f"rejected payload on {concrete}: {err}")
                return
            except Exception as err:
                self.counters.add(key, "errors")
                self.counters.last_error = f"{key}: {type(err).__name__}: {err}"
                self._warn(key, "error", f"handler for {key} raised {type(err).__name__}: {err}")
                return
            self.counters.add(key, "received")
            self.counters.latency(time.perf_counter_ns() - received_ns)

        lane = self._inbox.lane(key, capacity, deliver, latest=latest)
        self._listen(key, lane, attachments=True)

    def feed(
        self, key: str, handler: Callable[[Any], None], *, capacity: int = 64
    ) -> Callable[[Any], None]:
        """A lane a thread of the service pushes into (a hardware driver's blocking reader):
        the returned `push(item)` never blocks, `handler(item)` runs in the loop, counted under
        `key` like a subscription's messages (a full lane evicts its oldest: `dropped`)."""

        def deliver(item: tuple[int, Any]) -> None:
            self.counters.add(key, "received")
            self._call(key, handler, item[1])
            self.counters.latency(time.perf_counter_ns() - item[0])

        lane, push = self._inbox.lane(key, capacity, deliver), self._inbox.push
        return lambda item: push(lane, (time.perf_counter_ns(), item))

    def publish_raw(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        """Put bytes of a foreign format (ROS 2's CDR) on `key`, with a zenoh attachment."""
        pub = self._publishers.get(key)
        if pub is None:
            with self._pub_lock:
                pub = self._publishers.get(key)
                if pub is None:
                    pub = self.session.declare_publisher(
                        key, express=True, congestion_control=zenoh.CongestionControl.BLOCK
                    )
                    self._publishers[key] = pub
        pub.put(payload, attachment=attachment)
        self.counters.add(key, "published")

    def declare_token(self, key: str) -> None:
        """Hold a liveliness token on `key` until the shell closes (a ROS 2 graph entity)."""
        self._entities.append(self.session.liveliness().declare_token(key))

    def _listen(self, key_expr: str, lane: Lane, *, attachments: bool = False) -> None:
        """One zenoh subscriber whose callback only copies into `lane`. It runs on zenoh's
        network thread itself (indirect=False): zenoh-python's default hands every sample to a
        Python helper thread first, one more thread wake-up per message."""
        push = self._inbox.push

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            item = (time.perf_counter_ns(), str(sample.key_expr), sample.payload.to_bytes())
            if attachments:
                att = sample.attachment
                item += (None if att is None else att.to_bytes(),)
            push(lane, item)

        handler = zenoh.handlers.Callback(on_sample, indirect=False)
        self._entities.append(self.session.declare_subscriber(key_expr, handler))

    def _deliver(
        self,
        key: str,
        kind: type,
        handler: Callable[..., None],
        deadline_ns: int | None,
        pass_key: bool,
        item: tuple[int, str, bytes],
    ) -> None:
        received_ns, concrete, payload = item
        try:
            message = decode(kind, payload)
        except Exception as err:  # MessageError, or anything a broken payload provokes
            self.counters.add(key, "rejected")
            self.counters.last_error = f"{concrete}: {err}"
            self._warn(key, "rejected", f"rejected payload on {concrete}: {err}")
            return
        self.counters.add(key, "received")
        self.received_ns = received_ns
        self._call(key, handler, *((concrete, message) if pass_key else (message,)))
        latency = time.perf_counter_ns() - received_ns
        self.counters.latency(latency)
        if deadline_ns is not None and latency > deadline_ns:
            self.counters.add(key, "late")

    def _call(self, key: str, fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except Exception as err:
            self.counters.add(key, "errors")
            text = f"{type(err).__name__}: {err}"
            self.counters.last_error = f"{key}: {text}"
            self._warn(key, "error", f"handler for {key} raised {text}")
            return None

    def publish(self, key: str, message: msgspec.Struct, *, express: bool = False) -> None:
        """Encode and put `message` on `key` (publisher declared once per key).

        Not express: zenoh sends a message at once when its link is idle and only batches what
        queues behind it, so the predictions of one frame share a write. Measured here
        (issue 16): a put costs ~3 us of the process's CPU against ~30 us express, at the same
        round-trip latency (p50 0.29-0.37 ms either way); a hand of 20 fingers took 58% of a
        core instead of 81%. Congestion control is BLOCK: zenoh's default (DROP) silently
        drops a sample when the link's small data queue is full, which four predictions put
        out at once can do; a 100 Hz loop of small messages never blocks for long, and no
        frame may go missing.
        """
        pub = self._publishers.get(key)
        if pub is None:
            with self._pub_lock:
                pub = self._publishers.get(key)
                if pub is None:
                    enc = zenoh.Encoding(MSGPACK).with_schema(type(message).__name__)
                    pub = self.session.declare_publisher(
                        key,
                        encoding=enc,
                        express=express,
                        congestion_control=zenoh.CongestionControl.BLOCK,
                    )
                    self._publishers[key] = pub
        pub.put(encode(message))
        self.counters.add(key, "published")

    def reject(self, key: str, text: str) -> None:
        """Count a message a handler refused (`rejected` on `key`) and log it, rate-limited."""
        self.counters.add(key, "rejected")
        self.counters.last_error = text
        self._warn(key, "rejected", text)

    def count_late(self, key: str, n: int = 1) -> None:
        """Flag `n` messages on `key` as late (a service's own deadline logic)."""
        self.counters.add(key, "late", n)

    # -- queries and liveliness --------------------------------------------------------------
    def queryable(
        self, key: str, handler: Callable[[QueryRequest], Any], *, inline: bool = False
    ) -> None:
        """Answer queries on `key` with `handler(request)`; an exception becomes reply_err.

        The handler returns None (no reply), a message/bytes/str replied on the queryable's key
        (or the query's own key when the queryable is a wildcard), or (key, payload) pairs.
        It runs in the loop, or on the zenoh thread when `inline` (it must then be quick and
        thread-safe).
        """

        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else None
            req = QueryRequest(str(query.key_expr), dict(query.parameters), payload)
            if inline:
                self._answer(key, handler, query, req)
            else:
                self._inbox.push(self._control, ("query", key, handler, query, req))

        self._entities.append(self.session.declare_queryable(key, on_query))

    def _answer(
        self,
        key: str,
        handler: Callable[[QueryRequest], Any],
        query: zenoh.Query,
        req: QueryRequest,
    ) -> None:
        try:
            result = handler(req)
            if isinstance(result, Deferred):
                self._defer(key, result, query, req)
                query = None  # replied to later, from the loop
                return
            for reply_key, value in self._replies(key, req, result):
                query.reply(reply_key, payload_bytes(value))
        except Exception as err:
            self._reply_err(key, query, req, err)
        finally:
            if query is not None:
                query.drop()

    def _reply_err(self, key: str, query: zenoh.Query, req: QueryRequest, err: Exception) -> None:
        self.counters.add(key, "errors")
        self._warn(key, "query", f"query {req.key} failed: {err}")
        query.reply_err(f"{self.name}: {type(err).__name__}: {err}")

    def _defer(self, key: str, deferred: Deferred, query: zenoh.Query, req: QueryRequest) -> None:
        """Run `deferred.work` off the loop; its outcome comes back through the control lane."""

        def background() -> None:
            try:
                outcome: tuple[bool, Any] = (True, deferred.work())
            except Exception as err:
                outcome = (False, err)
            self._inbox.push(self._control, ("finish", key, deferred, outcome, query, req))

        threading.Thread(target=background, daemon=True, name=f"deferred {key}").start()

    def _finish(self, key: str, deferred: Deferred, outcome: tuple[bool, Any],
                query: zenoh.Query, req: QueryRequest) -> None:  # fmt: skip
        ok, value = outcome
        try:
            if not ok:
                raise value
            for reply_key, reply in self._replies(key, req, deferred.finish(value)):
                query.reply(reply_key, payload_bytes(reply))
        except Exception as err:
            self._reply_err(key, query, req, err)
        finally:
            query.drop()

    @staticmethod
    def _replies(key: str, req: QueryRequest, result: Any) -> Iterable[tuple[str, Any]]:
        if result is None:
            return []
        if isinstance(result, msgspec.Struct | bytes | bytearray | memoryview | str):
            if not _is_wild(key):
                return [(key, result)]
            if _is_wild(req.key):
                raise ValueError(f"query a concrete key under {key}, not {req.key}")
            return [(req.key, result)]
        return list(result)

    def query(
        self, selector: str, payload: Any = None, *, timeout: float = 2.0
    ) -> list[QueryReply]:
        """Query `selector` and collect every reply (errors included) within `timeout`."""
        body = None if payload is None else payload_bytes(payload)
        replies = self.session.get(
            selector, payload=body, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE
        )
        return [_reply(r) for r in replies]

    def watch_liveliness(
        self, service: str | None, on_change: Callable[[str, bool], None], *, history: bool = True
    ) -> None:
        """Call `on_change(service, alive)` in the loop when a service's token appears or goes.

        `service=None` watches every service under the prefix; with `history`, tokens already
        present are reported as appearing.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            alive = sample.kind == zenoh.SampleKind.PUT
            self._inbox.push(self._control, ("alive", str(sample.key_expr), alive, on_change))

        key = self.keys.alive(service)
        sub = self.session.liveliness().declare_subscriber(key, on_sample, history=history)
        self._entities.append(sub)

    def alive_services(self, timeout: float = 2.0) -> set[str]:
        """Names of the services whose liveliness token is present now."""
        replies = self.session.liveliness().get(self.keys.alive(), timeout=timeout)
        return {self.keys.service_of_alive(str(r.ok.key_expr)) for r in replies if r.ok}

    def _run_control(self, item: tuple) -> None:
        if item[0] == "query":
            _, key, handler, query, req = item
            self._answer(key, handler, query, req)
        elif item[0] == "finish":
            self._finish(*item[1:])
        else:
            _, key, alive, on_change = item
            self._call(key, on_change, self.keys.service_of_alive(key), alive)

    @staticmethod
    def _evict_control(item: tuple) -> None:
        if item[0] in ("query", "finish"):  # finalise: the querier sees no reply, no hang
            item[3 if item[0] == "query" else 4].drop()

    # -- health --------------------------------------------------------------------------------
    def health(self) -> Health:
        """The health message: counters summed over keys, per-key counters, latency."""
        keys, totals, lat = self.counters.snapshot()
        p50, p90, p99 = percentiles_ms(lat)
        return Health(
            service=self.name,
            pid=os.getpid(),
            zid=str(self.session.zid()),
            mode=self.bus.mode,
            stamp_ns=time.time_ns(),
            uptime_s=time.monotonic() - self._started,
            latency_n=int(lat.size),
            latency_p50_ms=p50,
            latency_p90_ms=p90,
            latency_p99_ms=p99,
            keys=keys,
            last_error=self.counters.last_error[:300],
            state=dict(self.state),
            queued_peak=self._inbox.peaks(),
            cpu_s=time.process_time(),
            rss_mb=rss_mb(),
            **totals,
        )

    # -- the loop ------------------------------------------------------------------------------
    def every(self, period_s: float, fn: Callable[[], None], name: str = "timer") -> _Timer:
        """Call `fn()` in the loop every `period_s` (missed periods are skipped, counted late).

        Returns the timer: setting its `due` (time.monotonic() seconds) moves its phase.
        """
        if period_s <= 0:
            raise ValueError(f"timer period {period_s} s: must be > 0")
        timer = _Timer(period_s, fn, name, time.monotonic() + period_s)
        self._timers.append(timer)
        return timer

    def _run_timers(self) -> float:
        now = time.monotonic()
        wait = POLL_S
        for t in self._timers:
            if now >= t.due:
                t.due += t.period_s
                if t.due <= now:
                    missed = int((now - t.due) // t.period_s) + 1
                    self.counters.add(t.name, "late", missed)
                    t.due += missed * t.period_s
                self._call(t.name, t.fn)
            wait = min(wait, t.due - now)
        return max(wait, 0.0)

    def spin(self, duration_s: float = 0.0) -> int:
        """Handle queued items and due timers for up to `duration_s`; returns items handled."""
        end = time.monotonic() + duration_s
        handled = 0
        while not self._stopping:
            got = self._inbox.pop(min(self._run_timers(), max(end - time.monotonic(), 0.0)))
            if got is not None:
                lane, item = got
                lane.deliver(item)
                handled += 1
            elif time.monotonic() >= end:
                break
        return handled

    def run(self, until: Callable[[], bool] | None = None) -> None:
        """Handle messages until SIGINT/SIGTERM, `stop()`, or `until()` turns true."""
        while not self._stopping and not (until is not None and until()):
            self.spin(POLL_S)

    def stop(self) -> None:
        """Ask the loop to return (thread-safe)."""
        self._stopping = True
        self._inbox.wake()

    @property
    def stopping(self) -> bool:
        """True once a stop was asked for."""
        return self._stopping

    def _install_signals(self) -> Callable[[], None]:
        """From open() to close(), SIGINT/SIGTERM set the stop flag (main thread only); a
        second signal restores the previous handler and re-sends itself (force quit)."""
        if not self._handle_signals or threading.current_thread() is not threading.main_thread():
            return _nothing
        previous: dict[int, Any] = {}

        def on_signal(signum: int, _frame: object) -> None:
            if not self._stopping:
                self._stopping = True  # the loop notices within POLL_S; no locks in a handler
                return
            signal.signal(signum, previous[signum])
            os.kill(os.getpid(), signum)

        previous.update({s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)})

        def restore() -> None:
            for s, h in previous.items():
                signal.signal(s, h)

        return restore


def _nothing() -> None:
    return None


_OPEN: weakref.WeakSet[ServiceShell] = weakref.WeakSet()


def _close_open_shells() -> None:
    """Close shells left open at exit: an open session can hang the exit (docs/design.md §4)."""
    for shell in list(_OPEN):
        shell.close()


# zenoh-python runs Python callbacks on its own non-daemon threads, which live until their
# subscriber is undeclared; the interpreter joins such threads *before* atexit handlers run, so
# a shell left open would hang the exit. threading._register_atexit runs before that join (it is
# what concurrent.futures uses); plain atexit is the fallback.
getattr(threading, "_register_atexit", atexit.register)(_close_open_shells)


def _reply(reply: zenoh.Reply) -> QueryReply:
    if reply.ok is not None:
        return QueryReply(str(reply.ok.key_expr), reply.ok.payload.to_bytes())
    err = reply.err
    return QueryReply("", None, err.payload.to_string() if err is not None else "unknown error")
