"""`slipguard arm` with `[arm] backend = "ros2"`: the shell around RealArmCore (real.py).

In: the controller's `<prefix>/controller/<finger>/cmd` (newest wins) and the robot's pose from
`slipguard ros2-bridge` (`<prefix>/bridge/arm/state`). Every 10 ms out: the allowed twist on
`<prefix>/arm/<finger>/twist` (the bridge sends it to the robot: only what passed the limits
reaches it; after a trial it brakes to zero, then stays zero) and `<prefix>/arm/state` with
that frame's seq. A trial starts with a TrialSpec query on `<prefix>/arm/trial`, where the
robot stands; it ends on the controller's "done", at max_frames, or aborted when no command
was taken (or no pose came) for `command_lost_s`, published on `<prefix>/arm/result`.
"""

from __future__ import annotations

import logging
import time

from slipguard.arm.real import RealArmCore
from slipguard.arm.safety import check_stop, safety_limits
from slipguard.bus.keys import NOT_RUNNING
from slipguard.bus.shell import QueryRequest, ServiceShell
from slipguard.config.stack import REALTIME_INBOX, StackConfig
from slipguard.constants import FRAME_DT
from slipguard.messages import ArmState, TrialSpec, VelocityCommand, decode

log = logging.getLogger("slipguard.arm")


class RealArmService:
    """A real arm's shell: the same limits as the simulated arm, twists out at 100 Hz."""

    def __init__(self, shell: ServiceShell, config: StackConfig) -> None:
        a = config.arm
        self.shell, keys = shell, shell.keys
        self.core = RealArmCore(safety_limits(a), a.command_fresh_ms, a.command_lost_s)
        self.key_cmd, self.key_twist = keys.cmd(a.finger), keys.arm_twist(a.finger)
        self.key_state, self.key_result = keys.arm_state(), keys.trial_result()
        shell.subscribe(self.key_cmd, VelocityCommand, self.on_command, capacity=REALTIME_INBOX,
                        latest=True)  # fmt: skip
        shell.subscribe(keys.bridge_arm_state(), ArmState, self.on_pose, latest=True)
        shell.queryable(keys.trial("arm"), self.on_trial)
        shell.queryable(keys.stop(), self.on_stop)
        shell.every(FRAME_DT, self.on_tick, "arm/tick")
        shell.state.update(backend="ros2", trial="-")

    def on_trial(self, req: QueryRequest) -> TrialSpec:
        if req.payload is None:
            raise ValueError("a trial query needs a TrialSpec payload")
        spec = decode(TrialSpec, req.payload)
        self.finish("aborted: a new trial started")
        self.core.start(spec, time.monotonic_ns())
        self.shell.state.update(trial=str(spec.trial))
        log.info("trial %d on the real arm, model %s", spec.trial, spec.model)
        return spec

    def on_stop(self, req: QueryRequest) -> str:
        """End the running trial now (the arm brakes to zero): an operator's stop."""
        if self.core.trial is None:
            return NOT_RUNNING
        spec = self.core.trial.spec
        check_stop(req.payload, spec)
        self.finish("stopped")
        return f"trial {spec.trial} stopped"

    def on_pose(self, state: ArmState) -> None:
        self.core.on_pose(state, time.monotonic_ns())

    def on_command(self, cmd: VelocityCommand) -> None:
        if refusal := self.core.on_command(cmd, time.monotonic_ns()):
            self.shell.counters.add(self.key_cmd, "refused")
            self.shell.state["last_refused"] = f"{refusal} (seq {cmd.seq}, run {cmd.run})"

    def on_tick(self) -> None:
        now = time.monotonic_ns()
        twist, state = self.core.tick(now, time.time_ns())
        self.shell.publish(self.key_twist, twist)
        if state is not None:
            self.shell.publish(self.key_state, state)
        if end := self.core.end(now):
            self.finish(end)

    def finish(self, end: str) -> None:
        trial = self.core.trial
        result = self.core.finish(end)
        if result is None or trial is None:
            return
        cut = trial.motion.cut
        if cut:
            self.shell.counters.add(self.key_cmd, "limited", sum(cut.values()))
            self.shell.state["limited"] = ", ".join(f"{k} {n}" for k, n in sorted(cut.items()))
        self.shell.publish(self.key_result, result)  # the next ticks brake, then idle
        log.info("trial %d ended (%s) after %d frames", result.trial, end, result.frames)

    def close(self) -> None:
        self.finish("aborted: the arm service stopped")
