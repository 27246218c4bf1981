"""A real arm behind ROS 2 (`[arm] backend = "ros2"`): the arm's safety layer in front of it.

No physics here: the arm's pose comes from the robot (the bridge's `bridge/arm/state`) and its
motion goes out as a twist (`arm/<finger>/twist`, which the bridge sends as TwistStamped). What
the pybullet arm enforces, this core enforces too, whatever the controller sends (safety.py):
only the running trial's commands, near the frame the arm is on; speed, acceleration, angular
speed and the workspace sphere around the pose at the trial's start. And freshness by wall
clock: a command older than `fresh_ms` is not used, the arm decelerates to zero within the
acceleration limit (never an instant stop order to a robot that is moving), and with no
command taken for `lost_s` the trial is aborted with the reason. So is a pose older than
`fresh_ms` (the workspace cannot be kept without it: brake), and one lost for `lost_s` ends
the trial. After a trial the arm brakes to zero, then idles at zero; the angular part is
ramped like the linear part. Pure: the shell passes time.
"""

from __future__ import annotations

from dataclasses import dataclass

import msgspec
import numpy as np

from slipguard.arm.safety import CommandGate, MotionLimits, SafetyLimits
from slipguard.messages import ArmState, TrialResult, TrialSpec, VelocityCommand


@dataclass
class RealTrial:
    """The running trial on the real arm."""

    spec: TrialSpec
    gate: CommandGate
    motion: MotionLimits
    frame: int = 0  # the frame the arm is on: its arm states and twists carry it
    taken_ns: int = 0  # when a command was last taken
    latest: VelocityCommand | None = None
    latest_ns: int = 0  # when `latest` arrived


class RealArmCore:
    """Commands and poses in; each tick the allowed twist and the arm state out."""

    def __init__(self, limits: SafetyLimits, fresh_ms: float, lost_s: float) -> None:
        self.limits = limits
        self.fresh_ns, self.lost_ns = int(fresh_ms * 1e6), int(lost_s * 1e9)
        self.pose: ArmState | None = None  # the robot's newest pose
        self.pose_ns = 0  # when it arrived
        self.trial: RealTrial | None = None
        self.braking: MotionLimits | None = None  # after a trial: brake to zero, then idle

    def on_pose(self, state: ArmState, now_ns: int) -> None:
        self.pose, self.pose_ns = state, now_ns

    def start(self, spec: TrialSpec, now_ns: int) -> None:
        """A trial starts where the robot is: its workspace is centred on this pose."""
        if self.pose is None:
            raise ValueError("no pose from the robot yet (is the bridge's pose topic up?)")
        motion = MotionLimits(np.asarray(self.pose.tip_position), self.limits)
        self.trial = RealTrial(spec, CommandGate(spec.run, self.limits), motion, taken_ns=now_ns)

    def on_command(self, cmd: VelocityCommand, now_ns: int) -> str | None:
        """Take `cmd` (the newest of this trial) or say why not."""
        t = self.trial
        if t is None:
            return "refused_idle"  # no trial: the arm takes no motion
        if refusal := t.gate.refusal(cmd, t.frame):
            return refusal
        t.taken_ns = now_ns
        if t.latest is None or cmd.seq >= t.latest.seq:
            t.latest, t.latest_ns = cmd, now_ns
        return None

    def tick(self, now_ns: int, wall_ns: int) -> tuple[VelocityCommand, ArmState | None]:
        """This frame's allowed twist (stamped `wall_ns`, the epoch time ROS 2 expects) and,
        in a trial, the arm state it answers. A stale command or a stale pose (the robot's
        position unknown: the workspace cannot be kept) means braking to zero within the
        acceleration limit; after a trial the arm brakes to zero before it idles."""
        t, pose = self.trial, self.pose
        pose_fresh = pose is not None and now_ns - self.pose_ns <= self.fresh_ns
        if t is None:
            return self._brake(wall_ns), None
        fresh = t.latest is not None and now_ns - t.latest_ns <= self.fresh_ns and pose_fresh
        want = t.latest if fresh else None
        v = np.zeros(3) if want is None else np.asarray(want.linear, float)
        w = np.zeros(3) if want is None else np.asarray(want.angular, float)
        if want is not None and want.mode == "safe":
            v, w = np.zeros(3), np.zeros(3)
        v, w = t.motion(v, w, np.asarray(pose.tip_position, float))
        mode = ("stale" if pose_fresh else "no_pose") if want is None else want.mode
        twist = VelocityCommand(seq=t.frame, stamp_ns=wall_ns, linear=v.tolist(),
                                angular=w.tolist(), mode=mode, run=t.spec.run)  # fmt: skip
        state = msgspec.structs.replace(pose, seq=t.frame, stamp_ns=wall_ns)
        t.frame += 1
        return twist, state

    def _brake(self, wall_ns: int) -> VelocityCommand:
        """Outside a trial: the last trial's twist ramped down to zero, then zero (idle)."""
        m = self.braking
        if m is None or not np.any(m.twist):
            self.braking = None
            return VelocityCommand(seq=0, stamp_ns=wall_ns, linear=[0.0] * 3, mode="idle")
        tip = m.start if self.pose is None else np.asarray(self.pose.tip_position, float)
        v, w = m(np.zeros(3), np.zeros(3), tip)
        return VelocityCommand(seq=0, stamp_ns=wall_ns, linear=v.tolist(), angular=w.tolist(),
                               mode="braking")  # fmt: skip

    def end(self, now_ns: int) -> str | None:
        """Why the trial ends now (None: it goes on): done, max_frames, a lost controller or
        a lost pose."""
        t = self.trial
        if t is None:
            return None
        if t.latest is not None and t.latest.mode == "done":
            return "done"
        if t.frame >= t.spec.max_frames:
            return "max_frames"
        if now_ns - t.taken_ns > self.lost_ns:
            return f"aborted: no command taken for {(now_ns - t.taken_ns) / 1e9:.1f} s"
        if now_ns - self.pose_ns > self.lost_ns:
            return f"aborted: no pose from the robot for {(now_ns - self.pose_ns) / 1e9:.1f} s"
        return None

    def finish(self, end: str) -> TrialResult | None:
        """The result (a real rig has no ground truth of a drop: `dropped` is False)."""
        t, self.trial = self.trial, None
        if t is None:
            return None
        self.braking = t.motion  # the twist it allowed last: braked down from there
        return TrialResult(trial=t.spec.trial, object=t.spec.object, model=t.spec.model,
                           frames=t.frame, dropped=False, end=end, run=t.spec.run)  # fmt: skip
