"""The sensor service's pure core: simulated contact in, BioTac frames and the baseline out.

The rest baseline (§3.2) is the mean of the first `rest_frames` frames, which the scenarios
record with the finger away from everything; it is published once as a SensorBaseline.
"""

from __future__ import annotations

import numpy as np

from slipguard.constants import REST_FRAMES
from slipguard.messages import BioTacFrame, ContactState, SensorBaseline
from slipguard.sensor.biotac import BioTacModel


class RestTare:
    """Averages the first `rest_frames` frames into the SensorBaseline (taring, eq. 2)."""

    def __init__(self, rest_frames: int = REST_FRAMES) -> None:
        if rest_frames < 1:
            raise ValueError(f"rest_frames must be >= 1, got {rest_frames}")
        self.rest_frames = rest_frames
        self.baseline: SensorBaseline | None = None
        self._rest: list[np.ndarray] = []

    def push(self, frame: BioTacFrame) -> SensorBaseline | None:
        """The baseline once this frame completes the rest window, else None."""
        if self.baseline is not None:
            return None
        self._rest.append(frame.vector())
        if len(self._rest) < self.rest_frames:
            return None
        self.baseline = SensorBaseline(
            stamp_ns=frame.stamp_ns,
            sensor_id=frame.sensor_id,
            values=np.mean(self._rest, axis=0).tolist(),
            frames=self.rest_frames,
        )
        return self.baseline


class SimSensorCore:
    """ContactState -> BioTacFrame (+ the SensorBaseline once the rest frames are in)."""

    def __init__(self, model: BioTacModel, rest_frames: int = REST_FRAMES) -> None:
        self.model = model
        self.tare = RestTare(rest_frames)

    @property
    def baseline(self) -> SensorBaseline | None:
        return self.tare.baseline

    def on_contact(self, contact: ContactState) -> list[BioTacFrame | SensorBaseline]:
        frame = self.model.frame(contact)
        baseline = self.tare.push(frame)
        return [frame] if baseline is None else [frame, baseline]
