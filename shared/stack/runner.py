"""In-process composition of the service cores: the same loop the Zenoh stack runs, in one
process, for experiments and tests (docs/design.md §3). Lockstep order per frame k:

    arm: cmd(k-1) -> ArmState(k), ContactState(k)
    sensor: ContactState(k) -> BioTacFrame(k) [+ SensorBaseline once]
    predictor: BioTacFrame(k) -> SlipPrediction(k) per model
    controller: ArmState(k), BioTacFrame(k), SlipPrediction(k) -> VelocityCommand(k)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from slipguard.arm.core import ScenarioCore
from slipguard.arm.factory import arm_core, trial_end, trial_result
from slipguard.constants import FRAME_DT
from slipguard.controller.factory import controller_core
from slipguard.controller.procedures import CollectionCore
from slipguard.controller.stabilize import Stabilizer
from slipguard.data.trace import Trace
from slipguard.messages import BioTacFrame, SensorBaseline, SlipPrediction, TrialSpec
from slipguard.sensor.core import SimSensorCore
from slipguard.sensor.factory import sensor_core


class PredictorLike(Protocol):
    def reset(self) -> None: ...
    def on_baseline(self, baseline: SensorBaseline) -> None: ...
    def on_frame(self, frame: BioTacFrame) -> list[SlipPrediction]: ...


def run_loop(
    arm: ScenarioCore,
    sensor: SimSensorCore,
    predictor: PredictorLike,
    controller: Stabilizer | CollectionCore,
    max_frames: int,
    end_on_drop: bool = False,
) -> Trace:
    """Run the lockstep loop until the controller is done, `max_frames` frames passed, or (with
    `end_on_drop`) the arm's object has dropped."""
    trace = Trace()
    state, contact = arm.start()
    for seq in range(max_frames):
        trace.arm.append(state)
        controller.on_arm(state)
        cmd = None
        for msg in sensor.on_contact(contact):
            if isinstance(msg, SensorBaseline):
                trace.baseline = msg
                predictor.on_baseline(msg)
                controller.on_baseline(msg)
                continue
            trace.frames.append(msg)
            controller.on_frame(msg)
            for pred in predictor.on_frame(msg):
                trace.predictions.append(pred)
                cmd = controller.on_prediction(pred, now_ns=int(seq * FRAME_DT * 1e9)) or cmd
        cmd = cmd or controller.unanswered(seq, contact.stamp_ns)
        trace.commands.append(cmd)
        if cmd.mode == "done" or (end_on_drop and arm.dropped) or seq + 1 >= max_frames:
            break  # the arm service decides before stepping too: no step after the last
        state, contact = arm.on_command(cmd)
    return trace


def run_trial(spec: TrialSpec, predictor: PredictorLike, *, sensor_seed: int = 0) -> Trace:
    """One trial of `spec` in-process: the cores every service builds, composed directly."""
    predictor.reset()
    return run_composed(spec, lambda _controller, _arm: predictor, sensor_seed=sensor_seed)


def run_composed(
    spec: TrialSpec,
    predictor_for: Callable[[Stabilizer, ScenarioCore], PredictorLike],
    *,
    sensor_seed: int = 0,
) -> Trace:
    """One trial of `spec` whose predictor is made from the trial's controller and arm (a
    scripted trigger reads the controller's state or the scenario's ground truth; a model
    ignores both)."""
    arm = arm_core(spec)
    try:
        sensor, controller = sensor_core(spec, sensor_seed), controller_core(spec)
        predictor = predictor_for(controller, arm)
        trace = run_loop(arm, sensor, predictor, controller, spec.max_frames, spec.end_on_drop)
        end = trial_end(spec, arm, trace.commands[-1])
        trace.result = trial_result(spec, arm, len(trace.commands), end)
    finally:
        arm.close()
    return trace
