"""The data-collection controllers of §2.5 and §3.2: eq. (10) surveying and the trial phases."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from slipguard.constants import (
    FRAME_DT,
    FRAME_HZ,
    P_THRESH_COUNTS,
    STATIC_HOLD_S,
    X_ELECTRODES,
    X_PDC,
)
from slipguard.controller.procedures import (
    CollectionProcedure,
    Phase,
    ProcedurePlan,
    procedure_plan,
    tangent_direction,
)
from slipguard.controller.survey import SurveyController, SurveyGains
from slipguard.tactile.normal import contact_normal

REST = np.array([3300.0] * 19 + [2040.0] * 22 + [800.0, 1940.0, 2040.0])
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
DOWN = np.array([0.0, 0.0, -1.0])  # the default approach: toward the object below


def raw(tared_pdc: float) -> np.ndarray:
    x = REST.copy()
    x[X_PDC] += tared_pdc
    return x


@given(st.floats(-300, 300), st.floats(0, 1e-3), st.floats(0, 1e-5), st.floats(1e-3, 0.1))
def test_the_survey_correction_follows_the_pressure_error_along_the_normal(pdc, kp, kd, limit):
    ctl = SurveyController(50.0, SurveyGains(kp=kp, kd=kd, max_correction=limit))
    v_des = np.array([0.01, 0.02, 0.0])
    v = ctl.command(pdc, DOWN, v_des)
    correction = (v - v_des) @ DOWN
    np.testing.assert_allclose(v - v_des, correction * DOWN, atol=1e-15)  # only along N
    assert abs(correction) <= limit + 1e-15
    # first call: no derivative yet, so the sign is the error's (press on when too light)
    assert correction == pytest.approx(np.clip(kp * (50.0 - pdc), -limit, limit), abs=1e-15)


def test_the_derivative_term_damps_a_rising_pressure():
    ctl = SurveyController(50.0, SurveyGains(kp=0.0, kd=1e-4, max_correction=1.0))
    ctl.command(10.0, DOWN, np.zeros(3))
    v = ctl.command(20.0, DOWN, np.zeros(3))  # error fell by 10 counts in one frame
    assert (v @ DOWN) == pytest.approx(1e-4 * -10.0 * FRAME_HZ)
    with pytest.raises(ValueError, match="non-negative"):
        SurveyGains(kp=-1.0)


@given(st.floats(0.0, 0.5))
def test_a_servo_lag_scales_the_pressure_loop_by_the_frame_over_the_loop_delay(lag):
    base = SurveyGains()
    lagged = base.for_servo_lag(lag)
    scale = FRAME_DT / (FRAME_DT + lag)
    for name in ("kp", "kd", "max_correction"):
        assert getattr(lagged, name) == pytest.approx(getattr(base, name) * scale, rel=1e-12)
    assert base.for_servo_lag(0.0) == base  # an arm without lag keeps the loop as it was
    with pytest.raises(ValueError, match="servo lag"):
        base.for_servo_lag(-0.01)


def test_a_collection_plan_takes_its_pressure_loop_from_the_rig():
    """The FE rig (the default) gets the PI loop designed on its Pdc stiffness at the target;
    the rigs of older stores keep the lag-scaled PD gains they were collected with."""
    from slipguard.messages import LEGACY_PHYSICS, CollectionPlan, RigPhysics
    from slipguard.skin_mechanics import fem_pdc_stiffness

    def gains(target: float, rig: RigPhysics) -> SurveyGains:
        plan = CollectionPlan(procedure="static", target_pdc=target, settle_frames=15,
                              start_offset=[0.0, 0.0], rotations_deg=[0.0, 0.0])  # fmt: skip
        return procedure_plan(plan, rig).gains

    light, firm = gains(20.0, RigPhysics()), gains(80.0, RigPhysics())
    assert light.ti == firm.ti > 0  # the slide integrates, at one crossover
    # the same loop gain on the skin's stiffer stretch: kp falls as the stiffness rises
    ratio = fem_pdc_stiffness(80.0) / fem_pdc_stiffness(20.0)
    assert light.kp / firm.kp == pytest.approx(ratio, rel=1e-9) and ratio > 2
    legacy = gains(20.0, LEGACY_PHYSICS)
    assert legacy == gains(80.0, LEGACY_PHYSICS) and legacy.ti == 0  # one PD loop for all
    assert legacy.kp == pytest.approx(4e-4 * FRAME_DT / (FRAME_DT + LEGACY_PHYSICS.servo_lag_s))


@given(st.floats(1e3, 1e7), st.floats(0.0, 0.2))
def test_the_designed_loop_crosses_over_with_its_phase_margin(stiffness, lag):
    """The open loop (PID, Pdc integrating the finger's travel, the servo's first-order lag, the
    sensor's fluid lag and the loop delay), evaluated on a frequency grid: where its gain falls
    through 1, its phase leaves PHASE_MARGIN_DEG to -180."""
    from slipguard.controller.survey import LOOP_DELAY_S, PHASE_MARGIN_DEG
    from slipguard.sensor.params import BioTacParams

    g = SurveyGains.designed(stiffness, lag)
    w = np.geomspace(1e-2, 1e4, 200_001)
    s = 1j * w
    pid = g.kp * (1 + 1 / (s * g.ti)) + g.kd * s
    fluid = 1 / (BioTacParams().fluid_tau_s * s + 1)  # the simulated sensor's Pdc lag
    loop = pid * stiffness / s / (lag * s + 1) * fluid * np.exp(-s * LOOP_DELAY_S)
    cross = int(np.argmax(np.abs(loop) < 1.0))
    margin = 180.0 + np.degrees(np.angle(loop[cross]))
    assert margin == pytest.approx(PHASE_MARGIN_DEG, abs=0.2)
    with pytest.raises(ValueError, match="stiffness"):
        SurveyGains.designed(0.0, lag)


def _slide(gains: SurveyGains, lag: float, leak: float, stiffness: float, frames: int):
    """Pdc of a finger on a flat surface (Pdc = stiffness x indentation) following the survey
    loop through the arm's servo lag while v_des leaks `leak` m/s into the normal."""
    from slipguard.arm.servo import ServoLag

    ctl, servo = SurveyController(50.0, gains), ServoLag(lag)
    ctl.integrate = True
    depth, out = 50.0 / stiffness, []
    for _ in range(frames):
        pdc = stiffness * max(depth, 0.0)
        v = ctl.command(pdc, DOWN, leak * DOWN)
        depth += float(servo.step(np.r_[v, 0.0, 0.0, 0.0])[:3] @ DOWN)
        out.append(pdc)
    return np.array(out)


@pytest.mark.parametrize("leak", [-0.004, 0.004])
def test_the_integral_learns_a_slides_leak_into_the_normal(leak):
    """A v_des a few degrees off the surface leaks mm/s into the normal: eq. (10)'s PD loop
    holds it only with a standing error of leak / kp (or lifts off), the designed PI loop
    brings Pdc back to its target."""
    lag, stiffness = 0.05, 1.07e5  # the FE BioTac at 50 counts
    pi = _slide(SurveyGains.designed(stiffness, lag), lag, leak, stiffness, 300)
    pd_gains = SurveyGains.designed(stiffness, lag)
    pd = _slide(SurveyGains(pd_gains.kp, pd_gains.kd, pd_gains.max_correction), lag, leak,
                stiffness, 300)  # fmt: skip
    assert abs(pi[-50:] - 50.0).max() < 1.0
    assert abs(pd[-50:] - 50.0).min() > 20.0
    assert np.abs(np.diff(pi)).max() < 10.0  # no ringing on the way


@given(st.floats(1.0, 500.0), st.floats(0.0, P_THRESH_COUNTS - 0.01), st.floats(0.0, 0.2))
def test_before_contact_the_finger_descends_at_least_at_the_guarded_speed(target, pdc, lag):
    """A lag-scaled loop alone would creep toward a light target (1.3 mm/s at 20 counts with a
    50 ms lag: past the approach timeout over the 4 mm gap); in contact the loop takes over."""
    plan = ProcedurePlan("static", target_pdc=target, gains=SurveyGains().for_servo_lag(lag))
    proc = CollectionProcedure(plan)
    run(proc, [0.0] * plan.rest_frames)
    ((_, v),) = run(proc, [pdc])
    loop = min(plan.gains.kp * (target - pdc), plan.gains.max_correction)
    assert v @ DOWN == pytest.approx(max(loop, plan.approach_speed_min), rel=1e-6, abs=1e-9)
    ((_, v),) = run(proc, [P_THRESH_COUNTS])  # touching: the pressure loop's command only
    g = plan.gains
    e0, e1 = target - pdc, target - P_THRESH_COUNTS
    pd = np.clip(g.kp * e1 + g.kd * (e1 - e0) / FRAME_DT, -g.max_correction, g.max_correction)
    assert v @ DOWN == pytest.approx(pd, rel=1e-6, abs=1e-9)


@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.floats(-np.pi, np.pi))
def test_a_tangent_direction_is_a_unit_vector_orthogonal_to_the_normal(n, angle):
    normal = np.asarray(n)
    if np.linalg.norm(normal) < 1e-3:
        return
    normal = normal / np.linalg.norm(normal)
    t = tangent_direction(normal, angle)
    assert np.linalg.norm(t) == pytest.approx(1.0) and abs(t @ normal) < 1e-9


def run(proc: CollectionProcedure, pdcs: list[float]) -> list[tuple[Phase, np.ndarray]]:
    out = []
    for p in pdcs:
        v = proc.step(raw(p), IDENTITY)
        out.append((proc.phase, v))
    return out


@pytest.mark.parametrize("procedure", ["slip", "static"])
def test_a_trial_rests_approaches_settles_surveys_and_retreats(procedure):
    plan = ProcedurePlan(procedure, target_pdc=50.0, survey_speed=0.04, survey_angle=0.3)
    proc = CollectionProcedure(plan)
    rest = run(proc, [0.0] * plan.rest_frames)
    assert all(v.tolist() == [0.0] * 3 for _, v in rest) and proc.phase == Phase.APPROACH
    np.testing.assert_allclose(proc.baseline, REST)
    ((_, v),) = run(proc, [0.0])  # no contact yet: press on along the approach direction
    assert v @ DOWN > 0
    settle = run(proc, [50.0] * plan.settle_frames)
    assert proc.phase == Phase.SURVEY and proc.reached_target
    assert [p for p, _ in settle][:-1] == [Phase.APPROACH] * (plan.settle_frames - 1)
    hold = plan.survey_s if procedure == "slip" else STATIC_HOLD_S
    survey = run(proc, [50.0] * int(round(hold * FRAME_HZ)))
    speeds = [np.linalg.norm(v - (v @ DOWN) * DOWN) for _, v in survey[:-1]]
    want = plan.survey_speed if procedure == "slip" else 0.0
    np.testing.assert_allclose(speeds, want, atol=1e-12)  # tangential |v| = survey speed
    if procedure == "static":  # holds still whatever the pressure does (§3.2)
        wobble = run(CollectionProcedure(plan), [0.0] * plan.rest_frames + [50.0] * 16 + [70.0])
        assert wobble[-1][0] == Phase.SURVEY and not wobble[-1][1].any()
    assert proc.phase == Phase.RETREAT
    retreat = run(proc, [0.0] * plan.retreat_frames)
    np.testing.assert_allclose(retreat[0][1], -plan.retreat_speed * DOWN)
    assert proc.done


def test_a_target_never_reached_retreats_after_the_approach_timeout():
    plan = ProcedurePlan("slip", target_pdc=80.0, approach_timeout_s=0.2)
    proc = CollectionProcedure(plan)
    run(proc, [0.0] * plan.rest_frames + [5.0] * (int(0.2 * FRAME_HZ) + 1))
    assert proc.phase == Phase.RETREAT and not proc.reached_target
    with pytest.raises(ValueError, match="procedure"):
        ProcedurePlan("wiggle", target_pdc=50.0)


@given(st.lists(st.floats(-3.0, 3.0), min_size=19, max_size=19), st.floats(0.0, 7.9))
def test_electrode_noise_out_of_contact_does_not_steer_the_approach(noise, pdc):
    """Rest noise can sum past the normal estimate's 5 counts (16% of pre-contact frames in a
    quick collection): below the contact threshold the approach keeps its direction."""
    proc = CollectionProcedure(ProcedurePlan("static", target_pdc=50.0))
    run(proc, [0.0] * proc.plan.rest_frames)
    x = raw(pdc)
    x[:19] -= np.abs(noise) + 1.0  # every electrode "responds": a normal estimate exists
    v = proc.step(x, IDENTITY)
    np.testing.assert_allclose(v / np.linalg.norm(v), DOWN, atol=1e-12)


def test_a_slide_ramps_in_over_the_integral_time_and_integrates_only_then():
    """The approach is eq. (10)'s PD loop (an integral wound up out of contact would overshoot
    the touch); the slide integrates, and its tangential speed ramps in over `ti`."""
    gains = SurveyGains.designed(1e5, 0.05)
    plan = ProcedurePlan("slip", target_pdc=50.0, survey_speed=0.04, gains=gains)
    proc = CollectionProcedure(plan)
    run(proc, [0.0] * plan.rest_frames + [10.0] * 30)
    ((_, v),) = run(proc, [12.0])  # 30 frames short of the target: PD only
    e0, e1 = 40.0, 38.0
    assert v @ DOWN == pytest.approx(min(gains.kp * e1 + gains.kd * (e1 - e0) / FRAME_DT,
                                         gains.max_correction), rel=1e-9)  # fmt: skip
    run(proc, [50.0] * plan.settle_frames)
    assert proc.phase == Phase.SURVEY
    survey = run(proc, [50.0] * int(plan.survey_s * FRAME_HZ - 1))
    speeds = np.array([np.linalg.norm(v - (v @ DOWN) * DOWN) for _, v in survey])
    ramp = np.minimum(1.0, np.arange(1, len(speeds) + 1) / (gains.ti * FRAME_HZ))
    np.testing.assert_allclose(speeds, plan.survey_speed * ramp, rtol=1e-9)
    ((_, v),) = run(proc, [40.0])  # the integral started from zero with the slide
    want = gains.kp * 10.0 + gains.kd * 10.0 / FRAME_DT + gains.kp * 10.0 * FRAME_DT / gains.ti
    assert v @ DOWN == pytest.approx(min(want, gains.max_correction), rel=1e-9)


def test_the_descent_and_the_retreat_go_straight_whatever_the_electrodes_estimate():
    """§3.2: "moved the fingertip down toward the object", "returned to its initial position".
    A dragged skin tilts the estimate toward the finger's side (the Penn slides: 48 degrees),
    so only the survey's corrections follow it (eq. 10); the approach and the retreat do not."""
    plan = ProcedurePlan("slip", target_pdc=50.0, survey_speed=0.02, survey_angle=0.0)
    tilted = raw(50.0)
    tilted[0] -= 120.0  # electrode 1 closes: the estimate leans toward its normal
    tilted[16] -= 40.0  # and the pad's 17, below
    estimate = contact_normal(tilted[X_ELECTRODES], REST[X_ELECTRODES])
    assert np.degrees(np.arccos(estimate @ DOWN)) > 30
    procs = [CollectionProcedure(plan) for _ in range(2)]
    for proc in procs:
        run(proc, [0.0] * plan.rest_frames)
        light = tilted.copy()
        light[X_PDC] -= 20.0  # in contact, short of the target: pressing on, straight down
        v = proc.step(light, IDENTITY)
        np.testing.assert_allclose(v / np.linalg.norm(v), DOWN, atol=1e-12)
        for _ in range(plan.settle_frames):
            proc.step(tilted, IDENTITY)
        assert proc.phase == Phase.SURVEY
    pressed = tilted.copy()
    pressed[X_PDC] += 30.0  # over the target: the correction backs off along the estimate
    correction = procs[1].step(pressed, IDENTITY) - procs[0].step(tilted, IDENTITY)
    np.testing.assert_allclose(correction / np.linalg.norm(correction), -estimate, atol=1e-9)
    proc = procs[0]
    while proc.phase == Phase.SURVEY:
        proc.step(tilted, IDENTITY)
    np.testing.assert_allclose(proc.step(tilted, IDENTITY), -plan.retreat_speed * DOWN)
