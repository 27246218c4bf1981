"""The arm's own safety layer (services/arm/safety.py): limits whatever the command, a gate on
whose commands are taken, and the arm service keeping both against forged commands."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slipguard.arm.core import PlaneArmCore, PlaneScenario
from slipguard.arm.safety import CommandGate, MotionLimits, SafetyLimits
from slipguard.arm.service import ArmService
from slipguard.bus.keys import NOT_RUNNING
from slipguard.config.stack import ArmConfig, StackConfig
from slipguard.constants import FRAME_DT
from slipguard.messages import ArmState, TrialResult, VelocityCommand
from slipguard.testing.fake_shell import FakeShell
from slipguard.trials import plane_trial

LIMITS = SafetyLimits()
EPS = 1e-9
component = st.one_of(
    st.floats(-1e3, 1e3), st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e300])
)
vec = st.lists(component, min_size=3, max_size=3)


def cmd(seq: int, v: list[float], *, run: int = 0, mode: str = "track") -> VelocityCommand:
    return VelocityCommand(seq=seq, stamp_ns=seq, linear=v, mode=mode, run=run)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(vec, vec, st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3)),
                min_size=1, max_size=30))  # fmt: skip
def test_whatever_is_commanded_the_allowed_twist_keeps_every_limit(frames):
    limits = MotionLimits(np.zeros(3), LIMITS)
    before, before_w, cut_before = np.zeros(3), np.zeros(3), 0
    for v, w, tip in frames:
        tip = np.asarray(tip)
        out_v, out_w = limits(np.asarray(v), np.asarray(w), tip)
        assert np.all(np.isfinite(out_v)) and np.all(np.isfinite(out_w))
        assert np.linalg.norm(out_v) <= LIMITS.max_speed_m_s + EPS
        assert np.linalg.norm(out_w) <= LIMITS.max_angular_rad_s + EPS
        turn = np.linalg.norm(out_w - before_w)
        assert turn <= LIMITS.max_angular_accel_rad_s2 * FRAME_DT + EPS
        before_w = out_w
        walled = limits.cut.get("workspace", 0) > cut_before  # the border stops hard
        cut_before = limits.cut.get("workspace", 0)
        assert walled or np.linalg.norm(out_v - before) <= LIMITS.max_accel_m_s2 * FRAME_DT + EPS
        radius = np.linalg.norm(tip)
        if radius >= LIMITS.workspace_radius_m:  # at or past the border: no outward motion
            assert out_v @ (tip / radius) <= EPS
        before = out_v


def test_motion_along_the_border_does_not_creep_out_of_the_workspace():
    limits = MotionLimits(np.zeros(3), LIMITS)
    r = LIMITS.workspace_radius_m
    tip = np.array([r, 0.0, 0.0])
    for _ in range(2000):  # a trial's worth of frames pushing along and out of the sphere
        v, _ = limits(np.array([0.02, 0.2, 0.0]), np.zeros(3), tip)
        tip = tip + v * FRAME_DT
        assert np.linalg.norm(tip) <= r + 1e-9
    assert limits.cut["workspace"] > 1000


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3), min_size=1,
                max_size=20))  # fmt: skip
def test_a_command_within_the_limits_passes_unchanged(commands):
    limits = MotionLimits(np.zeros(3), LIMITS)
    for v in commands:  # |v| <= 0.087 m/s, steps <= 0.17 m/s: inside every limit
        out_v, _ = limits(np.asarray(v), np.zeros(3), np.zeros(3))
        np.testing.assert_allclose(out_v, v)
    assert limits.cut == {}


def test_the_press_limit_cuts_last_so_no_other_limit_makes_the_arm_press_harder():
    def no_pressing(v):  # a press limit at the force limit: nothing more along -z
        return np.array([v[0], v[1], max(v[2], 0.0)])

    pressing = np.array([0.0, 0.0, -0.25])  # into the object at the speed limit
    for last, expect_z in ((None, -0.05), (no_pressing, 0.0)):
        limits = MotionLimits(np.zeros(3), LIMITS)
        limits(pressing, np.zeros(3), np.zeros(3))
        limits.twist[:3] = pressing  # (reached after a few frames of acceleration)
        v, _ = limits(np.zeros(3), np.zeros(3), np.zeros(3), last=last)
        assert v[2] == pytest.approx(expect_z)  # braking alone would still press


def test_the_gate_takes_only_this_runs_commands_near_the_pending_frame():
    gate = CommandGate(run=7, limits=SafetyLimits(command_expiry_frames=5))
    assert gate.refusal(cmd(100, [0, 0, 0], run=7), pending=100) is None
    assert gate.refusal(cmd(101, [0, 0, 0], run=7), pending=100) is None
    assert gate.refusal(cmd(95, [0, 0, 0], run=7), pending=100) is None
    assert gate.refusal(cmd(94, [0, 0, 0], run=7), pending=100) == "refused_seq"
    assert gate.refusal(cmd(102, [0, 0, 0], run=7), pending=100) == "refused_seq"
    assert gate.refusal(cmd(2**62, [0, 0, 0], run=7), pending=100) == "refused_seq"
    assert gate.refusal(cmd(100, [0, 0, 0], run=8), pending=100) == "refused_run"
    # a late "done" or hold-still still counts: a slow controller can end its trial
    assert gate.refusal(cmd(10, [0, 0, 0], run=7, mode="done"), pending=100) is None
    assert gate.refusal(cmd(10, [0, 0, 0], run=7, mode="safe"), pending=100) is None
    assert gate.refusal(cmd(2**62, [0, 0, 0], run=7, mode="done"), pending=100) == "refused_seq"


def test_a_forged_five_metre_per_second_command_moves_the_real_tip_at_most_the_limit():
    core = PlaneArmCore(PlaneScenario("box", seed=1))
    try:
        core.start()
        speeds = []
        for seq in range(40):
            arm, _ = core.on_command(cmd(seq, [0.0, 5.0, 5.0]))
            speeds.append(np.linalg.norm(arm.tip_velocity))
    finally:
        core.close()
    assert max(speeds) <= 1.1 * LIMITS.max_speed_m_s, max(speeds)
    assert max(speeds) > 0.5 * LIMITS.max_speed_m_s  # it did move: the limit, not a stall
    assert core.motion.cut["speed"] == 40


class Arm:
    """A real-time ArmService (real pybullet) on a fake shell, in one plane trial."""

    def __init__(self, **arm: float) -> None:
        self.shell = FakeShell()
        config = StackConfig(clock="realtime", arm=ArmConfig(**arm))
        self.service = ArmService(self.shell, config)
        k = self.shell.keys
        self.key_cmd, self.key_state = k.cmd("index"), k.arm_state()
        self.key_result = k.trial_result()
        self.spec = plane_trial(0, "box", "m", seed=0, max_frames=400, run=7)
        self.shell.ask(k.trial("arm"), self.spec)

    def send(self, command: VelocityCommand) -> None:
        self.shell.deliver(self.key_cmd, command)

    def refused(self, reason: str) -> int:
        """Commands refused so far, once the last refusal's reason is `reason`."""
        assert self.shell.state["last_refused"].startswith(reason)
        return self.shell.counters.get(self.key_cmd, "refused")

    def frames(self) -> list[ArmState]:
        return self.shell.sent(self.key_state)

    def results(self) -> list[TrialResult]:
        return self.shell.sent(self.key_result)

    def close(self) -> None:
        self.service.close()


@pytest.fixture
def arm():
    a = Arm()
    yield a
    a.close()


def test_a_forged_far_ahead_seq_does_not_take_the_arm_over(arm):
    arm.send(cmd(2**62, [0.0, 0.0, 0.3], run=7))  # the forger's "newest" command
    assert arm.refused("refused_seq") == 1
    arm.send(cmd(arm.service.pending, [0.0, 0.0, -0.01], run=7))  # the controller's own
    assert arm.service.latest.seq == arm.service.pending
    assert arm.service.latest.linear == [0.0, 0.0, -0.01]


def test_another_runs_commands_are_refused_even_a_done(arm):
    arm.send(cmd(arm.service.pending, [0.0, 0.0, 0.3], run=8, mode="done"))
    assert arm.refused("refused_run") == 1
    assert arm.results() == [] and arm.service.core is not None  # the trial goes on
    arm.send(cmd(arm.service.pending, [0.0, 0.0, 0.0], run=7, mode="done"))
    assert [r.end for r in arm.results()] == ["done"]


def test_a_stop_ends_only_the_attempt_it_names_and_says_when_none_runs(arm):
    stop = arm.shell.keys.stop()
    with pytest.raises(ValueError, match="another attempt \\(run 7\\), not run 8"):
        arm.shell.ask_bytes(stop, b"8")  # another driver's run: the trial goes on
    with pytest.raises(ValueError, match="payload is a run id"):
        arm.shell.ask_bytes(stop, b"seven")
    assert arm.results() == [] and arm.service.core is not None
    assert arm.shell.ask_bytes(stop, b"7") == "trial 0 stopped"
    assert [r.end for r in arm.results()] == ["stopped"]
    assert arm.shell.ask(stop) == NOT_RUNNING  # nothing left to stop


def test_with_no_command_taken_the_arm_stops_and_aborts_the_trial_with_a_reason():
    arm = Arm(command_lost_s=0.3, hold_frames=2)
    try:
        arm.send(cmd(0, [0.0, 0.0, 0.05], run=7))
        deadline = time.monotonic() + 30.0
        while not arm.results() and time.monotonic() < deadline:
            arm.shell.tick()
            time.sleep(FRAME_DT / 2)
        (result,) = arm.results()
        assert result.end.startswith("aborted: no command taken for")
        speeds = [np.linalg.norm(s.tip_velocity) for s in arm.frames()]
        assert len(speeds) > 10 and max(speeds[-5:]) < 1e-3  # standing still before the abort
    finally:
        arm.close()


def test_the_angular_speed_ramps_up_and_down_within_the_angular_acceleration():
    limits = MotionLimits(np.zeros(3), LIMITS)
    step = LIMITS.max_angular_accel_rad_s2 * FRAME_DT
    spins = [limits(np.zeros(3), np.array([0.0, 0.0, 5.0]), np.zeros(3))[1][2] for _ in range(15)]
    np.testing.assert_allclose(spins[:10], step * np.arange(1, 11))  # 0.1 rad/s more a frame
    assert spins[-1] == pytest.approx(LIMITS.max_angular_rad_s)  # then held at the cap
    stops = [limits(np.zeros(3), np.zeros(3), np.zeros(3))[1][2] for _ in range(12)]
    np.testing.assert_allclose(stops[:10], LIMITS.max_angular_rad_s - step * np.arange(1, 11),
                               atol=1e-12)  # fmt: skip
    # cut on 9 frames each way: the tenth step is the limit itself, taken as commanded
    assert limits.cut["angular_acceleration"] == 18 and limits.cut["angular_speed"] == 15
