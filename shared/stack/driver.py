"""Run trials on a running stack: a TrialSpec to every service, then the arm's TrialResult.

The driver is a tool, not a service (no liveliness token). It sends the spec as a query to the
sensor, predictor and controller (each resets for the trial and replies), then to the arm
(which builds the scenario and starts stepping), and waits for the result. With `record`, it
keeps every frame, prediction, command and arm state of the trial in `trace`: "bus" subscribes
to the four streams (an independent observer: equality and real-time tests), "controller"
asks the controller for its trace once the trial ended (one query instead of four
subscriptions: campaigns). With `contacts` it also keeps the arm's simulated contact states
(`contacts`: the simulator's truth, which a collection labels by). A collection trial
("collect") needs no model: its spec goes to the sensor, controller and arm only.
"""

from __future__ import annotations

import queue
import secrets
import threading
import time

import msgspec
import zenoh

from slipguard.bus.keys import Keys
from slipguard.config.stack import DEFAULT_FINGER
from slipguard.data.trace import Trace
from slipguard.errors import UserError
from slipguard.messages import (
    ArmState,
    BioTacFrame,
    ContactState,
    MessageError,
    SensorBaseline,
    SlipPrediction,
    TrialResult,
    TrialSpec,
    TrialTrace,
    VelocityCommand,
    decode,
    encode,
)

TRIAL_SERVICES = ("sensor", "predictor", "controller", "arm")  # reset order; the arm starts it
COLLECT_SERVICES = ("sensor", "controller", "arm")  # a collection trial follows no model
QUERY_TIMEOUT_S = 20.0  # the arm builds a pybullet world before it replies
PRESENT_S = 600.0  # a joined stack whose services are not all seen in 10 min is not there
SETTLE_S = 2.0  # at most, after the result, for the trial's last messages to arrive
RECORD = ("bus", "controller")  # where a recording driver takes the trace from


class TrialError(UserError, OSError):
    """A trial could not run: a service refused it, did not answer, or no result came."""


class StackDriver:
    """Sends trials to the services on `session` under `keys` and collects their results."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        finger: str = DEFAULT_FINGER,
        *,
        record: str | None = None,
        watch: bool = False,
        contacts: bool = False,
    ) -> None:
        """`watch`: a trial fails at once (TrialError) when one of its services leaves the bus
        (its liveliness token goes), instead of waiting out the timeout: a campaign hands the
        trial to another stack. `contacts`: keep the arm's contact states too (`contacts`)."""
        if record not in (None, *RECORD):
            raise ValueError(f"record must be one of {', '.join(RECORD)} or None, not {record!r}")
        self.session, self.keys, self.record = session, keys, record
        self.watch_contacts = contacts
        self._results: queue.Queue[TrialResult] = queue.Queue()
        self._lock = threading.Lock()
        self.trace = Trace()
        self.contacts: list[ContactState] = []  # of the last trial, with `contacts`
        self.spec: TrialSpec | None = None  # the last trial sent, with its attempt id
        streams: list[tuple[str, type, str]] = [(keys.trial_result(), TrialResult, "result")]
        if record == "bus":
            streams += [
                (keys.frame(finger), BioTacFrame, "frames"),
                (keys.slip(finger), SlipPrediction, "predictions"),
                (keys.cmd(finger), VelocityCommand, "commands"),
                (keys.arm_state(), ArmState, "arm"),
                (keys.baseline(finger), SensorBaseline, "baseline"),
            ]
        if contacts:
            streams.append((keys.arm_contact(), ContactState, "contacts"))
        self._subs = [session.declare_subscriber(k, self._callback(t, f)) for k, t, f in streams]
        self._left: queue.Queue[str] = queue.Queue()  # services whose token went (watch)
        self.watch = watch
        if watch:
            self._subs.append(session.liveliness().declare_subscriber(keys.alive(), self._on_token))

    def _missing(self, services: tuple[str, ...]) -> list[str]:
        """The trial services whose liveliness token is not there now."""
        replies = self.session.liveliness().get(self.keys.alive(), timeout=QUERY_TIMEOUT_S)
        here = {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}
        return [s for s in services if s not in here]

    def wait_present(self, services: tuple[str, ...] = TRIAL_SERVICES,
                     timeout_s: float = PRESENT_S) -> None:  # fmt: skip
        """Block until every service's liveliness token is seen from this session (a session
        that just joined a stack can see its tokens arrive late on a busy machine); TrialError
        naming the missing ones after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while gone := self._missing(services):
            if time.monotonic() > deadline:
                raise TrialError(f"no liveliness token from {', '.join(gone)} after "
                                 f"{timeout_s:g} s (under {self.keys.alive()})")  # fmt: skip
            time.sleep(0.2)

    def _on_token(self, sample: zenoh.Sample) -> None:
        service = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.DELETE and service in TRIAL_SERVICES:
            self._left.put(service)

    def _callback(self, kind: type, field: str):
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = decode(kind, sample.payload.to_bytes())
            except MessageError:
                return  # not ours to count: the services count what they reject
            if field == "result":
                self._results.put(msg)
                return
            with self._lock:
                if field == "baseline":
                    self.trace.baseline = msg
                elif field == "contacts":
                    self.contacts.append(msg)
                else:
                    getattr(self.trace, field).append(msg)

        return on_sample

    def run(self, spec: TrialSpec, timeout_s: float | None = None) -> TrialResult:
        """Run one trial and return how it ended (TrialError if it could not run). The spec
        goes out with a fresh attempt id (`run`): only the result echoing it ends the wait."""
        return self.wait(self.start(spec), timeout_s)

    def start(self, spec: TrialSpec) -> TrialSpec:
        """Start one trial on the services; the spec sent (with its fresh attempt id)."""
        if self.record == "controller" and spec.scenario == "continuous":
            raise TrialError("a continuous run keeps a window of its trace: record it off the "
                             "bus (record='bus') or not at all")  # fmt: skip
        spec = msgspec.structs.replace(spec, run=secrets.randbits(63))
        self.spec = spec
        with self._lock:
            self.trace, self.contacts = Trace(), []
        while not self._results.empty():
            self._results.get_nowait()
        while not self._left.empty():
            self._left.get_nowait()
        services = self._services(spec)
        if self.watch and (gone := self._missing(services)):  # left between two trials
            raise TrialError(f"trial {spec.trial}: the {gone[0]} is not on the bus (no token)")
        for service in services:
            self._start(service, spec)
        return spec

    def stop(self, run: int | None = None) -> str:
        """Ask the arm to end the running trial now ("stopped"), only if it is attempt `run`
        when given; its answer (NOT_RUNNING: it ran none)."""
        payload = None if run is None else str(run).encode()
        replies = list(self.session.get(self.keys.stop(), payload=payload,
                                        timeout=QUERY_TIMEOUT_S))  # fmt: skip
        if not replies:
            raise TrialError("the arm did not answer the stop (is it running?)")
        reply = replies[0]
        if reply.err is not None:
            raise TrialError(f"the arm refused the stop: {reply.err.payload.to_string()}")
        return reply.ok.payload.to_string()

    @staticmethod
    def _services(spec: TrialSpec) -> tuple[str, ...]:
        return COLLECT_SERVICES if spec.scenario == "collect" else TRIAL_SERVICES

    def wait(self, spec: TrialSpec, timeout_s: float | None = None) -> TrialResult:
        """Wait for the result of the trial `start` sent (and its trace, if recording)."""
        wait = timeout_s if timeout_s is not None else 30.0 + spec.max_frames * 0.05
        result = self.poll(spec, wait)
        if result is None:
            raise TrialError(f"trial {spec.trial}: no result from the arm in {wait:g} s")
        if self.record:  # the last frame's messages travel other links than the result
            settle = time.monotonic() + SETTLE_S
            while True:
                if self.record == "controller":
                    self._take(self.fetch_trace())
                if self._complete(result.frames, spec) or time.monotonic() > settle:
                    break
                time.sleep(0.005)
        with self._lock:
            self.trace.result = result
        return result

    def poll(self, spec: TrialSpec, seconds: float) -> TrialResult | None:
        """The trial's result if it comes within `seconds`, else None (TrialError if one of its
        services left the bus meanwhile)."""
        services, deadline = self._services(spec), time.monotonic() + seconds
        while True:
            if not self._left.empty() and (gone := self._left.get()) in services:
                raise TrialError(f"trial {spec.trial}: the {gone} left the bus (token gone)")
            try:
                result = self._results.get(timeout=min(max(deadline - time.monotonic(), 0.01),
                                                       0.5))  # fmt: skip
            except queue.Empty:
                if time.monotonic() < deadline:
                    continue
                return None
            if (result.trial, result.run) == (spec.trial, spec.run):
                return result

    def fetch_trace(self) -> Trace:
        """The controller's trace of the last trial `run` sent (checked by its run id)."""
        spec = self.spec
        if spec is None:
            raise TrialError("no trial was run: no trace to fetch")
        replies = list(self.session.get(self.keys.trace(), timeout=QUERY_TIMEOUT_S))
        if not replies:
            raise TrialError(f"trial {spec.trial}: the controller did not answer for its trace")
        reply = replies[0]
        if reply.err is not None:
            raise TrialError(f"trial {spec.trial}: {reply.err.payload.to_string()}")
        try:
            msg = decode(TrialTrace, reply.ok.payload.to_bytes())
        except MessageError as err:
            raise TrialError(f"trial {spec.trial}: the controller's trace: {err}") from None
        if (msg.trial, msg.run) != (spec.trial, spec.run):
            why = f"the controller's trace is of trial {msg.trial} (run {msg.run})"
            raise TrialError(f"trial {spec.trial}: {why}")
        return Trace.of(msg)

    def _take(self, trace: Trace) -> None:
        with self._lock:
            self.trace = trace

    def _complete(self, frames: int, spec: TrialSpec) -> bool:
        """Every frame's arm state, BioTac frame and command recorded (and contact state, if
        kept), and the followed model's prediction for the last frame if its command answered
        one."""
        model = spec.model
        with self._lock:
            t = self.trace
            if len(t.arm) < frames or len(t.frames) < frames or len(t.commands) < frames:
                return False
            if self.watch_contacts and self.contacts and len(self.contacts) < frames:
                return False
            last = next((c for c in t.commands if c.seq == frames - 1), None)  # the answer
            if last is None:
                return False
            if last.mode in ("idle", "safe") or spec.scenario == "collect":  # no prediction
                return True
            return any(p.seq == frames - 1 and (not model or p.model == model)
                       for p in reversed(t.predictions))  # fmt: skip

    def _start(self, service: str, spec: TrialSpec) -> None:
        key = self.keys.trial(service)
        replies = list(self.session.get(key, payload=encode(spec), timeout=QUERY_TIMEOUT_S))
        if not replies:
            raise TrialError(f"trial {spec.trial}: {service} did not answer (is it running?)")
        for reply in replies:
            if reply.err is not None:
                raise TrialError(f"trial {spec.trial}: {reply.err.payload.to_string()}")

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()
