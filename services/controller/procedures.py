"""The data-collection procedures of §3.2 as a pure, frame-by-frame state machine.

Slip trial: rest (baseline), descend straight down (§3.2: "moved the fingertip down toward the
object") until the target tared Pdc holds, survey along a random velocity tangent to the
electrodes' contact normal under the eq. (10) controller (|v| <= 0.05 m/s; its corrections along
the live estimate), retreat straight up ("returned to its initial position"). The descent does
not follow the estimate: the estimate leans toward the side the skin is dragged to (a real
BioTac's does by 48 degrees on the Penn slides: sensor/params.py `drag_*`), so pressing along it
pushes the skin further that way, a loop that ran the collections' Pdc to 5-30x their target.

Static trial: the same, but the survey phase is one second of static contact in which the arm
holds still (§3.2: "the robot effectively stays in static contact"): the pressure loop, left on,
would answer the sensor's noise with a velocity step every frame, and those steps made the
simulated Pac during a hold twice as lively as a real squeeze's. Inputs are the frame's raw
counts and the fingertip orientation; output is a world-frame velocity command. No clock, no
I/O.

`CollectionCore` is what the controller service (and the in-process collection) runs for a
"collect" TrialSpec: the procedure behind the stabilizer's interface, answering every frame
from the frame itself (no prediction is awaited, no watchdog: collection needs no model).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from slipguard.constants import (
    FRAME_HZ,
    P_THRESH_COUNTS,
    SETTLE_FRAMES,
    STATIC_HOLD_S,
    SURVEY_S,
    SURVEY_SPEED_MAX,
    X_ELECTRODES,
    X_PDC,
)
from slipguard.controller.survey import SurveyController, SurveyGains
from slipguard.geometry import quat_to_matrix
from slipguard.messages import (
    ArmState,
    BioTacFrame,
    CollectionPlan,
    RigPhysics,
    SensorBaseline,
    SlipPrediction,
)
from slipguard.messages import VelocityCommand as Cmd
from slipguard.skin_mechanics import BIOTAC_FEM_TIP, fem_pdc_stiffness
from slipguard.tactile.normal import contact_normal


class Phase(IntEnum):
    REST = 0
    APPROACH = 1
    SURVEY = 2  # tangential motion (slip trial) or static hold (static trial)
    RETREAT = 3
    DONE = 4


@dataclass(frozen=True)
class ProcedurePlan:
    """One trial's parameters; the random ones are drawn by the caller from the trial seed."""

    procedure: str  # "slip" or "static"
    target_pdc: float  # tared counts
    survey_speed: float = 0.0  # m/s, <= SURVEY_SPEED_MAX
    survey_angle: float = 0.0  # rad, direction in the tangent plane at survey start
    survey_s: float = SURVEY_S  # duration of the tangential motion (slip trial)
    rest_frames: int = 20  # no-contact frames averaged into the baseline
    settle_frames: int = SETTLE_FRAMES  # frames within tolerance before the survey starts
    settle_tolerance: float = 0.25  # fraction of the target pressure
    approach_timeout_s: float = 2.5
    retreat_speed: float = 0.04  # m/s
    retreat_frames: int = 8  # frames out of contact before the trial ends
    retreat_timeout_s: float = 1.5
    approach_direction: tuple[float, float, float] = (0.0, 0.0, -1.0)  # world, before contact
    approach_speed_min: float = 0.003  # m/s toward the object before contact (a guarded move)
    gains: SurveyGains = SurveyGains()

    def __post_init__(self) -> None:
        if self.procedure not in ("slip", "static"):
            raise ValueError(f"procedure must be 'slip' or 'static', got {self.procedure!r}")
        if not 0.0 <= self.survey_speed <= SURVEY_SPEED_MAX:
            raise ValueError(f"survey speed {self.survey_speed} m/s exceeds {SURVEY_SPEED_MAX}")
        if self.target_pdc <= 0:
            raise ValueError(f"target pressure must be positive, got {self.target_pdc}")


def tangent_direction(normal: np.ndarray, angle: float) -> np.ndarray:
    """Unit vector at `angle` in the plane orthogonal to `normal` (Fig. 5b)."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(normal, ref)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(normal, t1)
    return np.cos(angle) * t1 + np.sin(angle) * t2


class CollectionProcedure:
    """Frame-by-frame driver of one §3.2 trial; `step` returns the next world velocity."""

    def __init__(self, plan: ProcedurePlan) -> None:
        self.plan = plan
        self.phase = Phase.REST
        self.baseline: np.ndarray | None = None  # (44,) x_t order, set after the rest phase
        self._rest: list[np.ndarray] = []
        self._pd = SurveyController(plan.target_pdc, plan.gains)
        self._approach = np.asarray(plan.approach_direction, float)  # toward the object
        self._normal = self._approach  # the electrodes' estimate, once in contact
        self._v_des = np.zeros(3)
        self._frames_in_phase = 0
        self._count = 0  # settle or out-of-contact counter
        self.reached_target = False  # the target pressure held and the survey phase began

    def step(self, raw: np.ndarray, tip_orientation: np.ndarray) -> np.ndarray:
        """Advance one frame given x_t in raw counts (44,) and the tip quaternion."""
        self._frames_in_phase += 1
        if self.phase == Phase.REST:
            return self._rest_step(raw)
        tared = raw - self.baseline
        pdc = tared[X_PDC]
        if pdc >= P_THRESH_COUNTS:  # out of contact the electrodes' "normal" is their noise
            self._update_normal(raw, tip_orientation)
        if self.phase == Phase.APPROACH:
            return self._approach_step(pdc)
        if self.phase == Phase.SURVEY:
            return self._survey_step(pdc)
        if self.phase == Phase.RETREAT:
            return self._retreat_step(pdc)
        return np.zeros(3)

    def _enter(self, phase: Phase) -> None:
        self.phase, self._frames_in_phase, self._count = phase, 0, 0

    def _rest_step(self, raw: np.ndarray) -> np.ndarray:
        self._rest.append(raw)
        if len(self._rest) >= self.plan.rest_frames:
            self.baseline = np.mean(self._rest, axis=0)
            self._enter(Phase.APPROACH)
        return np.zeros(3)

    def _update_normal(self, raw: np.ndarray, tip_orientation: np.ndarray) -> None:
        n = contact_normal(raw[X_ELECTRODES], self.baseline[X_ELECTRODES])
        if n is not None:
            self._normal = quat_to_matrix(np.asarray(tip_orientation, float)) @ n

    def _approach_step(self, pdc: float) -> np.ndarray:
        plan = self.plan
        in_band = abs(pdc - plan.target_pdc) < plan.settle_tolerance * plan.target_pdc
        self._count = self._count + 1 if in_band else 0
        if self._count >= plan.settle_frames:
            self._start_survey()
        elif self._frames_in_phase > plan.approach_timeout_s * FRAME_HZ:
            self._enter(Phase.RETREAT)
        v = self._pd.command(pdc, self._approach, np.zeros(3))
        if pdc < P_THRESH_COUNTS:  # not yet touching: at least the guarded move's speed
            v = max(float(v @ self._approach), plan.approach_speed_min) * self._approach
        return v

    def _start_survey(self) -> None:
        plan = self.plan
        if plan.procedure == "slip":
            self._v_des = plan.survey_speed * tangent_direction(self._normal, plan.survey_angle)
            self._pd.integrate = True  # the slide's leak into the normal (survey.py)
        self.reached_target = True
        self._enter(Phase.SURVEY)

    def _survey_step(self, pdc: float) -> np.ndarray:
        plan = self.plan
        duration = plan.survey_s if plan.procedure == "slip" else STATIC_HOLD_S
        if self._frames_in_phase >= duration * FRAME_HZ:
            self._enter(Phase.RETREAT)
        if plan.procedure == "static":
            return np.zeros(3)  # static contact: the arm stays where the target was reached
        ramp_frames = plan.gains.ti * FRAME_HZ  # v_des ramps in over the integral time
        ramp = min(1.0, self._frames_in_phase / ramp_frames) if ramp_frames > 0 else 1.0
        return self._pd.command(pdc, self._normal, ramp * self._v_des)

    def _retreat_step(self, pdc: float) -> np.ndarray:
        plan = self.plan
        self._count = self._count + 1 if pdc < P_THRESH_COUNTS else 0
        if self._count >= plan.retreat_frames or (
            self._frames_in_phase > plan.retreat_timeout_s * FRAME_HZ
        ):
            self._enter(Phase.DONE)
        return -plan.retreat_speed * self._approach

    @property
    def done(self) -> bool:
        return self.phase == Phase.DONE


# A collection's survey_loop (its manifest's): bump DESIGNED_LOOP's number whenever the
# designed loop (survey.py) or its ramp changes what a trial does.
PD_LOOP, DESIGNED_LOOP = "pd-lag-scaled", "pid-designed-3"


def survey_loop(physics: RigPhysics) -> str:
    """Which pressure loop a collection on the rig `physics` runs (survey_gains): a dataset's
    manifest records it, so that a resume never mixes two loops' trials."""
    fem = physics.tip_law == BIOTAC_FEM_TIP.name and physics.pdc_law == "biotac-fem"
    return DESIGNED_LOOP if fem else PD_LOOP


def survey_gains(target_pdc: float, physics: RigPhysics) -> SurveyGains:
    """The pressure loop of a collection on the rig `physics`: on the FE BioTac (its tip law
    and Pdc map, the default rig) the PID loop designed on the Pdc stiffness at the target;
    on the rigs of older stores the PD gains they were collected with, scaled for the lag."""
    if survey_loop(physics) == DESIGNED_LOOP:
        return SurveyGains.designed(fem_pdc_stiffness(target_pdc), physics.servo_lag_s)
    return SurveyGains().for_servo_lag(physics.servo_lag_s)


def procedure_plan(plan: CollectionPlan, physics: RigPhysics) -> ProcedurePlan:
    """The procedure of a TrialSpec's collection plan on the rig `physics` (its pressure
    loop, survey_gains; the defaults for everything else)."""
    return ProcedurePlan(
        procedure=plan.procedure,
        target_pdc=plan.target_pdc,
        survey_speed=plan.survey_speed,
        survey_angle=plan.survey_angle,
        settle_frames=plan.settle_frames,
        survey_s=plan.survey_s,
        gains=survey_gains(plan.target_pdc, physics),
    )


class CollectionCore:
    """A §3.2 procedure with the controller service's core interface: arm state and frame in,
    the frame's command out (its mode names the phase the procedure is in after the frame:
    rest, approach, survey, retreat, then done); predictions are ignored."""

    model = ""  # follows no prediction stream
    awaits_predictions = False
    predictor_alive = True  # not watched: collection needs no predictor

    def __init__(self, plan: CollectionPlan, physics: RigPhysics) -> None:
        self.procedure = CollectionProcedure(procedure_plan(plan, physics))
        self.mode = "rest"
        self._raw: np.ndarray | None = None
        self._turn = np.array([0.0, 0.0, 0.0, 1.0])

    def on_arm(self, state: ArmState) -> None:
        self._turn = np.asarray(state.tip_orientation, float)

    def on_frame(self, frame: BioTacFrame) -> None:
        self._raw = frame.vector()

    def unanswered(self, seq: int, stamp_ns: int) -> Cmd:
        """The command for frame `seq`: the procedure's next velocity."""
        v = self.procedure.step(self._raw, self._turn)
        self.mode = self.procedure.phase.name.lower()  # rest, approach, survey, retreat, done
        return Cmd(seq=seq, stamp_ns=stamp_ns, linear=[float(a) for a in v], mode=self.mode)

    # The stabilizer's other inputs: nothing to do for a collection procedure.
    def on_baseline(self, baseline: SensorBaseline) -> None:
        """The procedure tares with its own rest frames (§3.2)."""

    def on_prediction(self, pred: SlipPrediction, now_ns: int) -> Cmd | None:
        return None

    def on_predictor_alive(self, alive: bool) -> None: ...
    def on_alive(self, now_ns: int) -> None: ...
    def expect_prediction(self, now_ns: int) -> None: ...
    def nothing_awaited(self) -> None: ...
    def on_tick(self, now_ns: int) -> Cmd | None:
        return None
