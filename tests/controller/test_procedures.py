"""The data-collection controllers of §2.5 and §3.2: eq. (10) surveying and the trial phases."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from slipguard.constants import FRAME_DT, FRAME_HZ, P_THRESH_COUNTS, STATIC_HOLD_S, X_PDC
from slipguard.controller.procedures import (
    CollectionProcedure,
    Phase,
    ProcedurePlan,
    procedure_plan,
    tangent_direction,
)
from slipguard.controller.survey import SurveyController, SurveyGains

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


def test_a_collection_plan_takes_the_rigs_servo_lag_into_its_gains():
    from slipguard.messages import CollectionPlan

    plan = CollectionPlan(procedure="static", target_pdc=20.0, settle_frames=15,
                          start_offset=[0.0, 0.0], rotations_deg=[0.0, 0.0])  # fmt: skip
    assert procedure_plan(plan).gains == SurveyGains()
    assert procedure_plan(plan, servo_lag_s=0.05).gains == SurveyGains().for_servo_lag(0.05)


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
