"""A trial's trace: everything the loop exchanged, frame by frame (tests, campaigns, plots).

The in-process runner fills it; the controller service keeps one per trial and answers it as the
TrialTrace wire message; the driver rebuilds it from that message.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from slipguard.messages import (
    ArmState,
    BioTacFrame,
    SensorBaseline,
    SlipPrediction,
    TrialResult,
    TrialTrace,
    VelocityCommand,
)


@dataclass
class Trace:
    """Everything the loop exchanged, frame by frame (for equality tests and plots)."""

    frames: list[BioTacFrame] = field(default_factory=list)
    arm: list[ArmState] = field(default_factory=list)
    predictions: list[SlipPrediction] = field(default_factory=list)
    commands: list[VelocityCommand] = field(default_factory=list)
    baseline: SensorBaseline | None = None
    result: TrialResult | None = None

    def message(self, trial: int, run: int) -> TrialTrace:
        """The wire form (without the result), for the controller's trace queryable."""
        return TrialTrace(trial=trial, run=run, frames=self.frames, arm=self.arm,
                          predictions=self.predictions, commands=self.commands,
                          baseline=self.baseline)  # fmt: skip

    def drop_before(self, seq: int) -> None:
        """Forget every message of a frame before `seq` (a continuous run keeps a window)."""
        for name in ("frames", "arm", "predictions", "commands"):
            kept = getattr(self, name)
            kept[:] = [m for m in kept if m.seq >= seq]

    @classmethod
    def of(cls, msg: TrialTrace) -> Trace:
        """A Trace from its wire form."""
        return cls(list(msg.frames), list(msg.arm), list(msg.predictions), list(msg.commands),
                   msg.baseline)  # fmt: skip
