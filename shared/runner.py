"""In-process composition of the service cores: the same loop the Zenoh stack runs, in one
process, for experiments and tests (DESIGN §3). Lockstep order per frame k:

    arm: cmd(k-1) -> ArmState(k), ContactState(k)
    sensor: ContactState(k) -> BioTacFrame(k) [+ SensorBaseline once]
    predictor: BioTacFrame(k) -> SlipPrediction(k) per model
    controller: ArmState(k), BioTacFrame(k), SlipPrediction(k) -> VelocityCommand(k)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from slipguard.constants import FRAME_DT
from slipguard.messages import (
    ArmState,
    BioTacFrame,
    SensorBaseline,
    SlipPrediction,
    VelocityCommand,
)


class PredictorLike(Protocol):
    def on_baseline(self, baseline: SensorBaseline) -> None: ...
    def on_frame(self, frame: BioTacFrame) -> list[SlipPrediction]: ...


@dataclass
class Trace:
    """Everything the loop exchanged, frame by frame (for equality tests and plots)."""

    frames: list[BioTacFrame] = field(default_factory=list)
    arm: list[ArmState] = field(default_factory=list)
    predictions: list[SlipPrediction] = field(default_factory=list)
    commands: list[VelocityCommand] = field(default_factory=list)
    baseline: SensorBaseline | None = None


def run_loop(arm, sensor, predictor: PredictorLike, controller, max_frames: int) -> Trace:
    """Run the lockstep loop until the controller is done or `max_frames` frames passed."""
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
        cmd = cmd or VelocityCommand(seq=seq, stamp_ns=contact.stamp_ns, linear=[0.0] * 3,
                                     mode="idle")  # fmt: skip
        trace.commands.append(cmd)
        if controller.mode == "done":
            break
        state, contact = arm.on_command(cmd)
    return trace
