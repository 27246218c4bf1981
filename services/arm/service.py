"""`slipguard arm`: the pybullet stand-in of the PA-10 as a service (issue 4, paper §3.6-3.7).

A trial starts with a TrialSpec query on `<prefix>/arm/trial` (after the other services were
reset for it). Then, per frame k, the arm publishes ArmState(k) and the simulated contact
ContactState(k) and steps to k+1 under the command for frame k:
- lockstep: once VelocityCommand(k) has arrived, as fast as the loop allows (deterministic);
- realtime: frame k at t0 + k * 10 ms of wall clock, with the newest command (a command older
  than `hold_frames` frames is replaced by zero velocity; late commands are counted; with no
  command taken for `command_lost_s` the trial is aborted, the reason stated). Only the
  newest command is kept: one that a newer command replaced before the loop took it is counted
  `superseded`, so a busy arm never works through a backlog of old commands. After a stall it
  steps the missed frames back to back (counted late on `arm/frames`), so the rate holds at
  100 Hz on average; a stall of more than 10 frames drops the rest (counted).
Whatever arrives, the arm takes only this trial's commands (TrialSpec.run) for frames near the
one it waits on, and moves within its own limits (safety.py, from the [arm] config); refused
commands are counted `refused` on the command key (the last reason in the health state), the
frames a limit cut `limited`.
It publishes a TrialResult (dropped or not) on `<prefix>/arm/result` when the controller's
command says "done", at `max_frames`, when it aborts (no command within the timeout), or when
it is stopped (a query on `<prefix>/arm/stop`: the end of a continuous run).
"""

from __future__ import annotations

import logging
import time
from array import array

import msgspec
import numpy as np

from slipguard.arm.factory import arm_core, trial_end, trial_result
from slipguard.arm.safety import CommandGate, check_stop, safety_limits
from slipguard.bus.keys import NOT_RUNNING
from slipguard.bus.service_main import service_main
from slipguard.bus.shell import QueryRequest, ServiceShell
from slipguard.config.stack import LOCKSTEP_INBOX, StackConfig
from slipguard.constants import FRAME_DT
from slipguard.messages import (
    ArmState,
    ContactState,
    TrialSpec,
    VelocityCommand,
    decode,
)

log = logging.getLogger("slipguard.arm")
ZERO = VelocityCommand(seq=0, stamp_ns=0, linear=[0.0, 0.0, 0.0], mode="hold")
FRAMES_KEY = "arm/frames"  # real time: frames stepped late (catching up) or dropped (stalls)
MAX_CATCH_UP = 10  # real time: frames stepped back to back at most after a stall
LATENCY_KEPT = 360_000  # real time: end-to-end latencies kept (an hour's frames; 8 B each)


class ArmService:
    """The arm's shell: trials in, frames of arm state and contact out, one step per command."""

    def __init__(self, shell: ServiceShell, config: StackConfig) -> None:
        self.shell, self.config = shell, config
        self.realtime = config.clock == "realtime"
        keys, finger = shell.keys, config.arm.finger
        self.key_state, self.key_contact = keys.arm_state(), keys.arm_contact()
        self.key_result, self.key_cmd = keys.trial_result(), keys.cmd(finger)
        self.core = None
        self.limits = safety_limits(config.arm)
        self.gate = CommandGate(0, self.limits)
        self.spec: TrialSpec | None = None
        self.pending = 0  # the frame whose command we wait for
        self.latest: VelocityCommand | None = None  # real time: newest command received
        self.waiting_since = 0.0
        self.taken_at = 0.0  # real time: when a command was last taken (monotonic s)
        self.t0 = 0.0
        self.latency_ns = array("q")  # real time, this trial: frame stamp -> command received
        # lockstep: every command steps a frame; real time: only the newest command matters
        shell.subscribe(
            self.key_cmd,
            VelocityCommand,
            self.on_command,
            capacity=LOCKSTEP_INBOX,
            latest=self.realtime,
        )
        shell.queryable(keys.trial("arm"), self.on_trial)
        shell.queryable(keys.stop(), self.on_stop)
        self.clock = shell.every(FRAME_DT if self.realtime else 0.25, self.on_tick, "arm/tick")
        shell.state.update(trial="-", frame="-")

    # --- trials -------------------------------------------------------------------------------
    def on_trial(self, req: QueryRequest) -> TrialSpec:
        """Build the trial's scenario and publish its frame 0; replies with the spec."""
        if req.payload is None:
            raise ValueError("a trial query needs a TrialSpec payload")
        spec = decode(TrialSpec, req.payload)
        if self.core is not None:
            self.finish("aborted: a new trial started")
        core = arm_core(spec, self.limits)
        self.core, self.spec, self.latest = core, spec, None
        self.gate = CommandGate(spec.run, self.limits)
        self.latency_ns = array("q")
        self.shell.state.update(trial=str(spec.trial), object=spec.object, model=spec.model)
        log.info("trial %d: %s %s, model %s", spec.trial, spec.scenario, spec.object, spec.model)
        self.publish(*self.core.start())
        self.t0 = self.taken_at = time.monotonic()  # real time: frame k is due at t0 + k dt
        if self.realtime:  # tick half a period after each due time, clear of both neighbours
            self.clock.due = self.t0 + 1.5 * FRAME_DT
        return spec

    def on_stop(self, req: QueryRequest) -> str:
        """End the running trial now (an operator's stop of a continuous run)."""
        if self.core is None:
            return NOT_RUNNING
        spec = self.spec
        check_stop(req.payload, spec)
        self.finish("stopped")
        return f"trial {spec.trial} stopped"

    def finish(self, end: str) -> None:
        """Publish how the trial ended and free the world."""
        core, spec = self.core, self.spec
        if core is None or spec is None:
            return
        result = trial_result(spec, core, self.pending + 1, end)
        cut = core.motion.cut if core.motion else {}
        if cut:
            self.shell.counters.add(self.key_cmd, "limited", sum(cut.values()))
            self.shell.state["limited"] = ", ".join(f"{k} {n}" for k, n in sorted(cut.items()))
        if self.realtime and self.latency_ns:
            p50, p99 = np.percentile(self.latency_ms(), [50, 99])
            self.shell.state.update(e2e_p50_ms=f"{p50:.3f}", e2e_p99_ms=f"{p99:.3f}",
                                    e2e_n=str(len(self.latency_ns)))  # fmt: skip
        self.core = None
        self.shell.publish(self.key_result, result)  # first: the others stop following at once
        core.close()
        self.shell.state.update(last_result=f"trial {spec.trial} {end}, dropped {result.dropped}")
        log.info("trial %d ended (%s) after %d frames: dropped %s",
                 spec.trial, end, result.frames, result.dropped)  # fmt: skip

    # --- frames -------------------------------------------------------------------------------
    def publish(self, state: ArmState, contact: ContactState) -> None:
        if self.realtime:  # a real arm stamps with the wall clock; lockstep keeps sim time
            now = time.time_ns()
            state = msgspec.structs.replace(state, stamp_ns=now)
            contact = msgspec.structs.replace(contact, stamp_ns=now)
        self.pending = state.seq
        self.waiting_since = time.monotonic()
        self.shell.publish(self.key_state, state)
        self.shell.publish(self.key_contact, contact)
        self.shell.state["frame"] = str(state.seq)

    def on_command(self, cmd: VelocityCommand) -> None:
        if self.core is None or self.spec is None:
            return
        if refusal := self.gate.refusal(cmd, self.pending):
            self.shell.counters.add(self.key_cmd, "refused")
            self.shell.state["last_refused"] = f"{refusal} (seq {cmd.seq}, run {cmd.run})"
            return
        if self.realtime:
            self.taken_at = time.monotonic()
            if cmd.mode != "safe":  # a watchdog's command answers no new frame
                self.latency_ns.append(time.time_ns() - cmd.stamp_ns)
                if len(self.latency_ns) > 2 * LATENCY_KEPT:  # a continuous run: the last hour
                    del self.latency_ns[:LATENCY_KEPT]
            if self.latest is None or cmd.seq >= self.latest.seq:
                self.latest = cmd
            if cmd.mode == "done":
                self.finish("done")
            return
        if cmd.seq != self.pending:
            self.shell.count_late(self.key_cmd)  # an answer to a frame already stepped
            return
        self.step(cmd)

    def step(self, cmd: VelocityCommand) -> None:
        """Close frame `pending` with `cmd`: end the trial or publish the next frame."""
        end = trial_end(self.spec, self.core, msgspec.structs.replace(cmd, seq=self.pending))
        if end is not None:
            self.finish(end)
        else:
            self.publish(*self.core.on_command(cmd))

    def on_tick(self) -> None:
        if self.core is None:
            return
        if not self.realtime:
            waited = time.monotonic() - self.waiting_since
            if waited > self.config.arm.command_timeout_s:
                self.finish(f"aborted: no command for frame {self.pending} in {waited:.1f} s")
            return
        due = int((time.monotonic() - self.t0) / FRAME_DT)  # frames due since frame 0
        behind = due - self.pending
        if behind > MAX_CATCH_UP:  # stalled for long: skip the lost time, count the frames
            self.taken_at = time.monotonic()  # the arm's own stall: not the controller's silence
            self.shell.counters.add(FRAMES_KEY, "dropped", behind - 1)
            self.t0 += (behind - 1) * FRAME_DT
            behind = 1
        lost = time.monotonic() - self.taken_at
        if lost > self.config.arm.command_lost_s:  # standing still since hold_frames after it
            self.finish(f"aborted: no command taken for {lost:.1f} s (frame {self.pending})")
            return
        for extra in range(behind):
            if self.core is None:
                return
            if extra:  # stepped back to back to catch up with the clock
                self.shell.count_late(FRAMES_KEY)
            self.step(self.realtime_command())

    def realtime_command(self) -> VelocityCommand:
        """The newest command (counted late unless it answers the pending frame); zero once it
        is older than `hold_frames` (a lost controller must not keep the arm moving)."""
        cmd = self.latest
        if cmd is None or cmd.seq != self.pending:
            self.shell.count_late(self.key_cmd)
        if cmd is None or self.pending - cmd.seq > self.config.arm.hold_frames:
            cmd = msgspec.structs.replace(ZERO, seq=self.pending)
        return cmd

    def close(self) -> None:
        if self.core is not None:
            self.finish("aborted: the arm service stopped")

    def latency_ms(self) -> np.ndarray:
        """Real time: frame stamp -> command received at the arm, ms."""
        return np.asarray(self.latency_ns, float) / 1e6


if __name__ == "__main__":
    from slipguard.arm.command import add_subcommand

    raise SystemExit(service_main(add_subcommand))
