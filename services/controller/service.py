"""`slipguard controller`: grip stabilization by eq. (11) as a service (issue 4, §3.6, §4.6).

For every frame k it joins the arm state, the BioTac frame and the prediction of the trial's
model for k, feeds them to the Stabilizer in the in-process runner's order (arm, frame,
prediction; a baseline right after the frame it followed) and publishes VelocityCommand(k) on
`<prefix>/controller/<finger>/cmd`. A frame that reached the controller before any baseline gets
an idle command at once (the predictor cannot answer it either). The watchdog: no prediction
for `stale_ms` (real time; `lockstep_stale_ms` in lockstep, where physics waits) while a frame
waits for one, or the predictor's liveliness token gone, puts it in the stated safe mode ("safe"
commands: hold still) and every frame is answered at once until predictions return. In real time
only the newest complete frame is answered, once the inputs already waiting are taken in: frames
before it are given up (counted superseded), so a controller that fell behind answers the
present, not a backlog. It keeps the trial's trace
(everything it received and sent) and answers it on `<prefix>/controller/trace`.
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import dataclass, field

import msgspec

from slipguard.bus.service_main import add_service_parser, run_service, service_main, stack_config
from slipguard.bus.shell import QueryRequest, ServiceShell
from slipguard.config.stack import StackConfig, inbox_capacity
from slipguard.controller.factory import controller_core
from slipguard.controller.procedures import CollectionCore
from slipguard.controller.stabilize import Stabilizer
from slipguard.data.trace import Trace
from slipguard.messages import (
    ArmState,
    BioTacFrame,
    SensorBaseline,
    SlipPrediction,
    TrialResult,
    TrialSpec,
    TrialTrace,
    VelocityCommand,
    decode,
)

log = logging.getLogger("slipguard.controller")
MAX_PUT_OFF = 64  # real time: inputs taken in at most before answering (a backlog's worth)
TRACE_WINDOW = 3000  # frames: a continuous run's trace keeps its last 30-60 s, not the day


@dataclass
class _Frame:
    frame: BioTacFrame
    had_baseline: bool  # did a baseline reach us before this frame (then a prediction follows)
    baselines: list[SensorBaseline] = field(default_factory=list)  # arrived right after it


@dataclass
class Join:
    """What has arrived for each frame of the running trial, by seq."""

    arm: dict[int, ArmState] = field(default_factory=dict)
    frames: dict[int, _Frame] = field(default_factory=dict)
    preds: dict[int, SlipPrediction] = field(default_factory=dict)
    started: set[str] = field(default_factory=set)  # stream keys whose frame 0 arrived
    baselines_seen: int = 0
    last_frame: int = -1
    next_seq: int = 0  # the lowest frame not answered yet


class ControllerService:
    """The controller's shell around the Stabilizer."""

    def __init__(self, shell: ServiceShell, config: StackConfig) -> None:
        c = config.controller
        self.shell, self.config = shell, c
        self.realtime = config.clock == "realtime"
        self.stale_ms = c.stale_ms if self.realtime else c.lockstep_stale_ms
        keys, finger = shell.keys, c.finger
        self.key_cmd = keys.cmd(finger)
        self.key_arm, self.key_frame = keys.arm_state(), keys.frame(finger)
        self.key_baseline, self.key_slip = keys.baseline(finger), keys.slip(finger)
        self.ctl: Stabilizer | CollectionCore | None = None
        self.spec: TrialSpec | None = None
        self.join = Join()
        self.trace = Trace()  # of the trial `spec`: what arrived and what was sent
        self.next_trim = TRACE_WINDOW  # a continuous run: the frame seq of the next trim
        self.predictor_alive = True  # until the liveliness watch says otherwise
        self.last_prediction_ns = 0
        self.put_off = 0  # real time: inputs taken in since the last answer (see _put_off)
        cap = inbox_capacity(config.clock)
        shell.subscribe(keys.arm_state(), ArmState, self.on_arm, capacity=cap)
        sensor = {
            keys.frame(finger): (BioTacFrame, self.on_frame),
            keys.baseline(finger): (SensorBaseline, self.on_baseline),
        }  # one subscription keeps the sensor's order: which frames precede the baseline
        shell.subscribe_ordered(keys.sensor(finger), sensor, capacity=cap)
        shell.subscribe(keys.slip(finger), SlipPrediction, self.on_prediction, capacity=cap)
        shell.queryable(keys.trial("controller"), self.on_trial)
        shell.queryable(keys.trace(), self.on_trace)
        shell.subscribe(keys.trial_result(), TrialResult, self.on_result)
        shell.watch_liveliness(c.predictor, self.on_predictor_alive)
        shell.every(c.tick_ms / 1e3, self.on_tick, name="controller/watchdog")
        shell.state.update(mode="-", trial="-")

    # --- trials -------------------------------------------------------------------------------
    def on_trial(self, req: QueryRequest) -> TrialSpec:
        if req.payload is None:
            raise ValueError("a trial query needs a TrialSpec payload")
        spec = decode(TrialSpec, req.payload)
        c = self.config
        self.ctl = controller_core(spec, max_speed=c.max_speed, stale_ms=self.stale_ms)
        self.ctl.on_predictor_alive(self.predictor_alive)
        self.spec, self.join, self.last_prediction_ns = spec, Join(), 0
        self.trace, self.next_trim = Trace(), TRACE_WINDOW
        self.shell.state.update(trial=str(spec.trial), mode=self.ctl.mode, model=spec.model,
                                stabilizations="0")  # fmt: skip
        return spec

    def on_trace(self, _req: QueryRequest) -> TrialTrace:
        if self.spec is None:
            raise ValueError("no trial has started: no trace yet")
        return self.trace.message(self.spec.trial, self.spec.run)

    def _keep(self, field: str, msg: ArmState | BioTacFrame | SlipPrediction) -> None:
        """Add a message of the trial to its trace (none beyond its last possible frame); a
        continuous run keeps the last TRACE_WINDOW frames or more, up to twice that."""
        spec = self.spec
        if spec is None or msg.seq >= spec.max_frames:
            return
        getattr(self.trace, field).append(msg)
        if spec.scenario == "continuous" and field == "frames" and msg.seq >= self.next_trim:
            self.trace.drop_before(msg.seq - TRACE_WINDOW)
            self.next_trim = msg.seq + TRACE_WINDOW  # a lost frame cannot skip a trim

    def on_result(self, result: TrialResult) -> None:
        """The arm ended the trial (max_frames, abort): stop following it (no watchdog)."""
        if self.ctl is None or self.spec is None:
            return
        if (result.trial, result.run) == (self.spec.trial, self.spec.run):  # not an old attempt
            log.info("trial %d ended by the arm (%s)", result.trial, result.end)
            unanswered = result.frames - self.join.next_seq  # real time: ended before answered
            if unanswered > 0:
                self.shell.counters.add(self.key_cmd, "superseded", unanswered)
            self.ctl = None
            self.shell.state["mode"] = "-"

    # --- inputs -------------------------------------------------------------------------------
    def _current(self, key: str, seq: int) -> bool:
        """Is this arm state or frame (stream `key`) of the running trial? Its stream starts at
        frame 0 and comes in order, so what precedes frame 0 is a previous attempt's (late)."""
        started = self.join.started
        if key not in started and seq != 0:
            self.shell.count_late(key)
            return False
        started.add(key)
        return True

    def on_arm(self, state: ArmState) -> None:
        if self.spec is None or not self._current(self.key_arm, state.seq):
            return
        self._keep("arm", state)
        if self.ctl is not None and state.seq >= self.join.next_seq:
            self.join.arm[state.seq] = state
            self.advance()

    def on_frame(self, frame: BioTacFrame) -> None:
        if self.spec is None or not self._current(self.key_frame, frame.seq):
            return
        self._keep("frames", frame)
        if self.ctl is not None:
            j = self.join
            if frame.seq < j.next_seq:
                return  # a frame already given up on (real time)
            j.frames[frame.seq] = _Frame(frame, had_baseline=j.baselines_seen > 0)
            j.last_frame = frame.seq
            if j.baselines_seen:
                self.ctl.expect_prediction(time.monotonic_ns())
            self.advance()

    def on_baseline(self, baseline: SensorBaseline) -> None:
        if self.spec is not None and baseline.run != self.spec.run:
            self.shell.count_late(self.key_baseline)  # a previous attempt's, still in flight
            return
        if self.spec is not None:
            self.trace.baseline = baseline
        if self.ctl is None:
            return
        j = self.join
        j.baselines_seen += 1
        after = j.frames.get(j.last_frame)
        if after is None:  # before any frame of the trial (or it was answered): apply now
            self.ctl.on_baseline(baseline)
        else:
            after.baselines.append(baseline)
        self.advance()

    def on_prediction(self, pred: SlipPrediction) -> None:
        if self.spec is not None and pred.run != self.spec.run:
            self.shell.count_late(self.key_slip)  # tared with a previous attempt's baseline
            return
        self._keep("predictions", pred)
        if self.ctl is None:
            return
        if pred.model != self.ctl.model:
            if self.realtime:
                self.advance()  # a frame put off behind this prediction is answered now
            return
        self.last_prediction_ns = time.monotonic_ns()
        if pred.seq < self.join.next_seq:  # answered already (in safe mode): only a sign of life
            self.ctl.on_alive(self.last_prediction_ns)
            return
        self.join.preds[pred.seq] = pred
        self.advance()

    def on_predictor_alive(self, _service: str, alive: bool) -> None:
        log.info("predictor %s", "is alive" if alive else "lost its liveliness token")
        self.predictor_alive = alive
        if self.ctl is not None:
            self.ctl.on_predictor_alive(alive)
            if not alive:
                self.on_tick()

    # --- the join -----------------------------------------------------------------------------
    def advance(self) -> None:
        """Answer every frame whose inputs are complete, in seq order. Real time: only the
        newest complete frame matters, so frames before it are given up (counted superseded)."""
        j = self.join
        while self.ctl is not None and not (self.realtime and self._put_off()):
            if self.realtime:
                self._skip_to_newest()
            seq = j.next_seq
            arm, item = j.arm.get(seq), j.frames.get(seq)
            if arm is None or item is None or not self._complete(seq):
                break
            self._answer(seq, arm, item, j.preds.get(seq))
        if self.ctl is not None and not any(self._awaits(s) for s in j.frames):
            self.ctl.nothing_awaited()  # every prediction due is in (or the trial's frames ended)

    def _put_off(self) -> bool:
        """Real time: take in what is already waiting before answering (it may complete a newer
        frame), but never put off more than MAX_PUT_OFF inputs in a row."""
        if self.shell.queued() and self.put_off < MAX_PUT_OFF:
            self.put_off += 1
            return True
        self.put_off = 0
        return False

    def _awaits(self, seq: int) -> bool:
        """Does frame `seq` (arrived, not answered) still wait for its prediction?"""
        item = self.join.frames[seq]
        return item.had_baseline and self.ctl.awaits_predictions and seq not in self.join.preds

    def _complete(self, seq: int) -> bool:
        """Has everything frame `seq` needs arrived (arm state, frame, prediction if due)?"""
        j = self.join
        return seq in j.arm and seq in j.frames and not self._awaits(seq)

    def _skip_to_newest(self) -> None:
        """Real time: jump to the newest complete frame; the ones before it are superseded."""
        j = self.join
        newest = max((s for s in j.frames if s > j.next_seq and self._complete(s)), default=None)
        if newest is None:
            return
        for seq in range(j.next_seq, newest):
            self._forget(seq)
        self.shell.counters.add(self.key_cmd, "superseded", newest - j.next_seq)
        j.next_seq = newest

    def _forget(self, seq: int) -> None:
        j = self.join
        j.arm.pop(seq, None)
        j.preds.pop(seq, None)
        item = j.frames.pop(seq, None)
        for b in item.baselines if item else ():
            self.ctl.on_baseline(b)

    def _answer(self, seq: int, arm: ArmState, item: _Frame, pred: SlipPrediction | None) -> None:
        ctl, frame = self.ctl, item.frame
        ctl.on_arm(arm)
        ctl.on_frame(frame)
        self._forget(seq)
        self.join.next_seq = seq + 1
        if pred is not None:
            cmd = ctl.on_prediction(pred, now_ns=time.monotonic_ns())
        else:
            cmd = ctl.unanswered(seq, frame.stamp_ns)
        self.publish(cmd)
        if isinstance(ctl, Stabilizer):
            self.shell.state["stabilizations"] = str(ctl.stabilizations)
        if cmd.mode == "done":
            log.info("trial %d done at frame %d", self.spec.trial, seq)
            self.ctl = None

    def publish(self, cmd: VelocityCommand) -> None:
        cmd = msgspec.structs.replace(cmd, run=self.spec.run)  # the arm takes only this run's
        self.shell.publish(self.key_cmd, cmd)
        self.trace.commands.append(cmd)
        self.shell.state["mode"] = cmd.mode

    # --- watchdog -----------------------------------------------------------------------------
    def on_tick(self) -> None:
        ctl = self.ctl
        if ctl is None:
            return
        if self.shell.queued() and ctl.predictor_alive:
            return  # inputs wait here (the predictions, perhaps): judge once they are taken in
        now = time.monotonic_ns()
        cmd = ctl.on_tick(now)
        if cmd is None:
            if self.realtime:
                self.advance()  # a frame put off behind an input that answers none (a query)
            return
        since = self.last_prediction_ns
        reaction_ms = (now - since) / 1e6 if since else 0.0
        reason = "stale predictions" if ctl.predictor_alive else "predictor lost"
        log.warning("safe mode (%s): %.1f ms after the last prediction", reason, reaction_ms)
        self.shell.state.update(safe_reaction_ms=f"{reaction_ms:.1f}", safe_reason=reason)
        self.publish(cmd)
        self.advance()  # frames waiting for a prediction are answered now (hold still)


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard controller`."""
    p = add_service_parser(
        sub,
        "controller",
        help="run the eq. (11) grip stabilizer as a service, with its watchdog",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--stale-ms", type=float, help="real time: no prediction this long -> safe")
    p.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    flags = {"stale_ms": args.stale_ms}
    return run_service(args, stack_config(args, "controller", **flags), ControllerService)


if __name__ == "__main__":
    raise SystemExit(service_main(add_subcommand))
