"""The human-partner scenario of §3.7 (services/arm/partner.py), on real pybullet DIRECT."""

from __future__ import annotations

import numpy as np
import pytest

from slipguard.arm.core import DROP_M
from slipguard.arm.objects import ObjectError
from slipguard.arm.partner import (
    PartnerArmCore,
    PartnerError,
    PartnerMotion,
    PartnerScenario,
    partner_trajectory,
)
from slipguard.constants import FRAME_DT, NOVEL_OBJECT
from slipguard.messages import VelocityCommand, encode

REST = 20


def _cmd(seq: int, vx: float) -> VelocityCommand:
    return VelocityCommand(seq=seq, stamp_ns=0, linear=[vx, 0.0, 0.0])


def _run(scenario: PartnerScenario, vx: float, frames: int, stop_on_drop: bool = False):
    """Frames 0..frames-1 under a constant +x (toward the object) command; per-frame
    (arm, contact, partner_state, dropped) and the core's squeezed force."""
    core = PartnerArmCore(scenario)
    try:
        arm, contact = core.start()
        out = [(arm, contact, core.partner_state(), core.dropped)]
        for k in range(1, frames):
            arm, contact = core.on_command(_cmd(k - 1, vx))
            out.append((arm, contact, core.partner_state(), core.dropped))
            if stop_on_drop and core.dropped:
                break
        return out, core.squeezed_force, core.squeeze_target_n
    finally:
        core.close()


@pytest.fixture(scope="module")
def pressing():
    """The cup, the robot pressing toward it at 2 mm/s for 4 s after the squeeze, with a
    partner that moves along the normal at mm/s (the mechanics, not the default cm/s moves)."""
    gentle = PartnerMotion(normal_speed_mean=0.002, normal_speed_std=0.001)
    return _run(PartnerScenario(NOVEL_OBJECT, seed=1, motion=gentle), 0.002, REST + 400)


# --- determinism ----------------------------------------------------------------------------
def test_the_same_seed_gives_the_same_frames_and_another_seed_does_not():
    def frames(seed: int) -> list[bytes]:
        out, _, _ = _run(PartnerScenario(NOVEL_OBJECT, seed=seed), 0.001, REST + 110)
        return [encode(a) + encode(c) + s.finger_position.tobytes() for a, c, s, _ in out]

    first = frames(4)
    assert first == frames(4)
    other = frames(5)
    assert first[: REST + 20] == other[: REST + 20]  # the partner is still for 0.2 s
    assert first[-1] != other[-1]  # then it moves differently


# --- winnable and losable -------------------------------------------------------------------
def test_pressing_toward_the_object_keeps_it_up(pressing):
    out, squeezed, target = pressing
    assert squeezed == pytest.approx(target, rel=0.05)
    z0 = out[REST][2].object_position[2]
    assert not any(d for *_, d in out)
    assert all(s.held for _, _, s, _ in out[REST:])
    assert abs(out[-1][2].object_position[2] - z0) < 0.01  # moved with the partner, not fallen
    assert out[-1][1].material is not None and out[-1][1].material.name == NOVEL_OBJECT
    # the pad's press raised the squeeze well above the partner's own
    assert np.mean(out[-1][1].normal_force) > 3 * squeezed


def test_retreating_along_the_normal_drops_the_object():
    out, squeezed, _ = _run(PartnerScenario(NOVEL_OBJECT, seed=1), -0.01, REST + 60)
    z0 = out[REST][2].object_position[2]
    dropped_at = next(k for k, (*_, d) in enumerate(out) if d)
    assert REST < dropped_at <= REST + 30  # within 0.3 s of retreating at 1 cm/s
    assert out[-1][2].object_position[2] < z0 - 2 * DROP_M  # it really fell
    assert out[-1][1].material is None  # and the pad no longer touches it
    assert not out[-1][2].held


def test_with_the_robot_idle_the_partner_relaxing_drops_the_cup():
    scenario = PartnerScenario(NOVEL_OBJECT, seed=3)
    out, _, _ = _run(scenario, 0.0, REST + 300, stop_on_drop=True)
    assert out[-1][3]
    # it fell only after the partner's squeeze went below the cup's hold force
    relaxed = [s.squeeze < -(1.0 - 1.0 / scenario.squeeze_factor) for _, _, s, _ in out]
    assert any(relaxed) and relaxed.index(True) < len(out) - 1


# --- the partner's motion -------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_partner_reference_is_bounded_and_keeps_changing(seed):
    motion = PartnerMotion()
    depth = 1e-3
    traj = partner_trajectory(motion, depth, np.random.default_rng(seed))
    n = round(motion.duration_s / FRAME_DT)
    still = round(motion.still_s / FRAME_DT)
    assert traj.offset.shape == (n + 1, 3) and traj.squeeze.shape == (n + 1,)
    r = motion.tangential_range_m
    assert np.all(np.abs(traj.offset[:, 1:]) <= r + 1e-12)
    lo, hi = motion.squeeze_range
    assert np.all((traj.squeeze >= lo - 1e-12) & (traj.squeeze <= hi + 1e-12))
    assert np.allclose(traj.offset[:, 0], -depth * traj.squeeze)
    v = traj.velocity
    assert np.all(np.abs(v[:, 1:]) <= motion.tangential_speed_max + 1e-9)
    assert np.all(np.abs(v[:, 0]) <= motion.normal_speed_max + 1e-9)
    assert np.all(v[:still] == 0.0)  # still after the squeeze
    assert len(traj.onsets) > 50  # segments of <= 0.5 s over 29.8 s
    assert np.all(traj.onsets > still) and np.all(np.diff(traj.onsets) > 0)
    # the motion covers its range, with many different velocities
    assert np.ptp(traj.offset[:, 1]) > r and np.ptp(traj.squeeze) > 1.0
    assert len(np.unique(np.round(v[:, 1], 6))) > 10


def test_the_partner_reference_reaches_the_configured_speeds_and_first_retreats():
    motion = PartnerMotion()
    depth = 5e-3  # the cup's: a retreat of 0.1-0.5 s at cm/s goes past the let-go point
    speeds, first = [], []
    for seed in range(20):
        traj = partner_trajectory(motion, depth, np.random.default_rng(seed))
        vn = traj.velocity[:, 0]  # + = away from the pad (a retreat)
        start = round(motion.still_s / FRAME_DT)
        first.append(vn[start])
        moving = np.abs(vn) > 1e-9
        speeds.append(np.abs(vn[moving]))
    speeds = np.concatenate(speeds)
    assert all(v > 0 for v in first)  # the hand's repositioning retreats
    # |N(0.05, 0.05)|: median ~0.055 m/s, clipped at 0.15 (frame-weighted, so near it)
    assert 0.04 < np.median(speeds) < 0.07 and speeds.max() <= motion.normal_speed_max + 1e-9
    assert np.mean(speeds > 0.1) > 0.05  # the fast tail is there
    slow = PartnerMotion(normal_speed_mean=0.01, normal_speed_std=0.0)
    v = partner_trajectory(slow, depth, np.random.default_rng(0)).velocity[:, 0]
    np.testing.assert_allclose(np.unique(np.round(np.abs(v[np.abs(v) > 1e-9]), 9)), 0.01)


def test_the_simulated_finger_follows_its_reference_and_carries_the_object(pressing):
    out, _, _ = pressing
    moving = [s for _, _, s, _ in out[REST + 51 :]]
    pos = np.array([s.finger_position for s in moving])
    ref = np.array([s.target_position for s in moving])
    vel = np.array([s.finger_velocity for s in moving])
    ref_v = np.array([s.target_velocity for s in moving])
    assert np.ptp(ref[:, 1]) > 2e-3  # the reference moved in the contact plane
    assert np.max(np.abs(pos[:, 1:] - ref[:, 1:])) < 1e-3  # tracked within a millimetre
    assert np.corrcoef(vel[:, 1], ref_v[:, 1])[0, 1] > 0.8
    # squeezed object: the partner's force balances the pad's (the weight is tangential)
    fp = np.array([s.partner_force for s in moving])
    ft = np.array([s.tip_force for s in moving])
    balanced = np.isclose(fp, ft, rtol=0.1, atol=0.02)  # but for the ringing after an event
    assert balanced.mean() > 0.97 and np.median(np.abs(fp - ft) / ft) < 0.02
    obj = np.array([s.object_position for s in moving])
    assert np.corrcoef(obj[:, 1], pos[:, 1])[0, 1] > 0.5  # the partner moves the object


# --- parameters -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("make", "error", "words"),
    [
        (lambda: PartnerMotion(segment_s=(0.8, 0.2)), PartnerError, "segment_s"),
        (lambda: PartnerMotion(segment_s=(0.001, 0.2)), PartnerError, "one frame"),
        (lambda: PartnerMotion(squeeze_range=(0.2, 1.0)), PartnerError, "contain 0"),
        (lambda: PartnerMotion(pause_probability=1.5), PartnerError, "pause_probability"),
        (lambda: PartnerMotion(tangential_speed_std=-0.1), PartnerError, "tangential_speed_std"),
        (lambda: PartnerMotion(tangential_range_m=0.0), PartnerError, "tangential_range_m"),
        (lambda: PartnerMotion(normal_speed_max=float("nan")), PartnerError, "normal_speed_max"),
        (lambda: PartnerMotion(normal_speed_std=-1.0), PartnerError, "normal_speed_std"),
        (lambda: PartnerMotion(duration_s=0.2), PartnerError, "duration_s"),
        (lambda: PartnerScenario("teapot"), ObjectError, "unknown object"),
        (lambda: PartnerScenario(NOVEL_OBJECT, squeeze_factor=0.0), PartnerError, "squeeze"),
        (lambda: PartnerScenario(NOVEL_OBJECT, seed=-1), PartnerError, "seed"),
        (lambda: PartnerScenario(NOVEL_OBJECT, rest_frames=0), PartnerError, "rest_frames"),
        (lambda: PartnerScenario(NOVEL_OBJECT, motion={"still_s": 1}), PartnerError, "motion"),
    ],
)
def test_bad_parameters_are_refused_with_a_clear_error(make, error, words):
    with pytest.raises(error, match=words):
        make()
