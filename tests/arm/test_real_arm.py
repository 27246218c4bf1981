"""The real arm's safety core (`[arm] backend = "ros2"`): forged, stale and wild commands meet
the same limits as on the simulated arm, with freshness by wall clock."""

import numpy as np
import pytest

from slipguard.arm.real import RealArmCore
from slipguard.arm.safety import SafetyLimits
from slipguard.messages import ArmState, TrialSpec, VelocityCommand

MS = 1_000_000
LIMITS = SafetyLimits()  # 0.25 m/s, 20 m/s^2 (0.2 m/s per frame), 0.5 m workspace


def pose(z: float = 0.4) -> ArmState:
    return ArmState(seq=0, stamp_ns=0, joints=[0.0] * 7, tip_position=[0.0, 0.0, z],
                    tip_orientation=[0.0, 0.0, 0.0, 1.0], tip_velocity=[0.0, 0.0, 0.0])  # fmt: skip


def spec(run: int = 7, max_frames: int = 1000) -> TrialSpec:
    return TrialSpec(trial=0, object="box", seed=0, model="m", exit_velocity=[0.0, 0.0, 0.0],
                     run=run, max_frames=max_frames)  # fmt: skip


def cmd(seq: int, linear, run: int = 7, mode: str = "stabilize") -> VelocityCommand:
    return VelocityCommand(seq=seq, stamp_ns=0, linear=list(linear), mode=mode, run=run)


def started(**kw) -> RealArmCore:
    core = RealArmCore(LIMITS, fresh_ms=50, lost_s=2.0)
    core.on_pose(pose(), 0)
    core.start(spec(**kw), now_ns=0)
    return core


def test_no_trial_and_no_pose_take_no_motion():
    core = RealArmCore(LIMITS, fresh_ms=50, lost_s=2.0)
    assert core.on_command(cmd(0, [0, 0, 0.1]), 0) == "refused_idle"
    twist, state = core.tick(0, 0)
    assert (twist.linear, twist.mode, state) == ([0.0, 0.0, 0.0], "idle", None)
    with pytest.raises(ValueError, match="no pose from the robot yet"):
        core.start(spec(), 0)


def test_forged_runs_and_far_ahead_seqs_are_refused():
    core = started()
    assert core.on_command(cmd(0, [0.3, 0, 0], run=8), 0) == "refused_run"
    assert core.on_command(cmd(2**62, [0.3, 0, 0]), 0) == "refused_seq"
    twist, state = core.tick(1 * MS, 0)
    assert twist.linear == [0.0, 0.0, 0.0] and twist.mode == "stale" and state.seq == 0


def test_a_five_metre_per_second_command_ramps_to_the_speed_limit():
    core = started()
    speeds = []
    for k in range(5):
        assert core.on_command(cmd(k, [5.0, 0.0, 0.0]), k * 10 * MS) is None
        core.on_pose(pose(), k * 10 * MS)
        twist, _ = core.tick(k * 10 * MS, 0)
        speeds.append(float(np.linalg.norm(twist.linear)))
    assert speeds[0] == pytest.approx(0.2) and max(speeds) == pytest.approx(0.25)
    assert all(b - a <= 0.2 + 1e-12 for a, b in zip([0.0, *speeds], speeds, strict=False))


def test_a_stale_command_is_not_used_and_the_arm_brakes_within_the_acceleration_limit():
    core = started()
    for k in range(3):
        core.on_command(cmd(k, [0.25, 0.0, 0.0]), k * 10 * MS)
        core.tick(k * 10 * MS, 0)
    now = 20 * MS + 51 * MS  # the newest command is 51 ms old: stale (the pose is fresh)
    core.on_pose(pose(), now)
    first, _ = core.tick(now, 0)
    second, _ = core.tick(now + 10 * MS, 0)
    assert first.mode == "stale"
    assert first.linear[0] == pytest.approx(0.05)  # 0.25 - 0.2: braking, not an instant stop
    assert second.linear == [0.0, 0.0, 0.0]


def test_safe_mode_holds_still_and_done_max_frames_and_silence_end_the_trial():
    core = started()
    core.on_command(cmd(0, [0.1, 0, 0], mode="safe"), 0)
    assert core.tick(0, 0)[0].linear == [0.0, 0.0, 0.0]
    assert core.end(1 * MS) is None
    assert core.end(2_001 * MS).startswith("aborted: no command taken for 2.0 s")
    core.on_command(cmd(1, [0, 0, 0], mode="done"), 2_002 * MS)
    assert core.end(2_002 * MS) == "done"
    result = core.finish("done")
    assert (result.run, result.frames, result.dropped) == (7, 1, False) and core.trial is None
    short = started(max_frames=2)
    short.tick(0, 0)
    short.tick(10 * MS, 0)
    assert short.end(10 * MS) == "max_frames"


def test_the_workspace_is_a_sphere_around_where_the_trial_started():
    core = started()
    core.on_pose(pose(z=0.4 + 0.5), 0)  # at the border, 0.5 m above the start
    core.on_command(cmd(0, [0.0, 0.0, 0.2]), 0)
    twist, _ = core.tick(0, 0)
    assert twist.linear[2] <= 1e-9  # no farther out
    assert core.trial.motion.cut.get("workspace") == 1


def test_a_stale_pose_brakes_a_fresh_command_and_a_lost_pose_ends_the_trial():
    core = started()
    for k in range(3):  # moving at 0.25 m/s, the robot's pose arriving
        core.on_command(cmd(k, [0.25, 0.0, 0.0]), k * 10 * MS)
        core.on_pose(pose(), k * 10 * MS)
        core.tick(k * 10 * MS, 0)
    now = 20 * MS + 51 * MS  # fresh commands go on; the pose stopped 51 ms ago
    core.on_command(cmd(3, [0.25, 0.0, 0.0]), now)
    braking, _ = core.tick(now, 0)
    assert braking.mode == "no_pose" and braking.linear[0] == pytest.approx(0.05)
    assert core.end(now) is None
    core.on_command(cmd(4, [0.25, 0.0, 0.0]), 2_100 * MS)
    assert core.end(2_100 * MS).startswith("aborted: no pose from the robot for 2.1 s")


def test_after_a_trial_the_arm_brakes_to_zero_then_idles_stamped_with_the_wall_clock():
    core = started()
    for k in range(3):
        core.on_command(cmd(k, [0.25, 0.0, 0.0]), k * 10 * MS)
        core.tick(k * 10 * MS, 0)
    core.finish("done")
    ramp = [core.tick(30 * MS + k * 10 * MS, 1_700_000_000 * 10**9 + k)[0] for k in range(3)]
    assert [r.mode for r in ramp] == ["braking", "braking", "idle"]
    assert [r.linear[0] for r in ramp] == pytest.approx([0.05, 0.0, 0.0])
    assert ramp[0].stamp_ns == 1_700_000_000 * 10**9  # epoch time for ROS 2, not monotonic


def test_a_turning_arm_is_spun_up_and_braked_within_the_angular_acceleration():
    core = started()
    step = LIMITS.max_angular_accel_rad_s2 * 0.01  # rad/s per 10 ms frame
    spins = []
    for k in range(12):
        turn = VelocityCommand(seq=k, stamp_ns=0, linear=[0.0] * 3, angular=[0.0, 0.0, 3.0],
                               mode="stabilize", run=7)  # fmt: skip
        core.on_command(turn, k * 10 * MS)
        core.on_pose(pose(), k * 10 * MS)
        spins.append(core.tick(k * 10 * MS, 0)[0].angular[2])
    assert spins[:10] == pytest.approx(step * np.arange(1, 11))  # a ramp, not 3 rad/s at once
    assert spins[-1] == pytest.approx(LIMITS.max_angular_rad_s)
    core.finish("done")
    brake = [core.tick(200 * MS + k * 10 * MS, 0)[0] for k in range(11)]
    assert [b.angular[2] for b in brake[:10]] == pytest.approx(1.0 - step * np.arange(1, 11),
                                                              abs=1e-12)  # fmt: skip
    assert brake[-1].mode == "idle" and brake[-1].angular == [0.0, 0.0, 0.0]
