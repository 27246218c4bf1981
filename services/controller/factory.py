"""The controller's part of a trial: the eq. (11) stabilizer from a TrialSpec."""

from __future__ import annotations

import numpy as np

from slipguard.controller.stabilize import Stabilizer, StabilizerConfig
from slipguard.messages import TrialSpec


def controller_core(spec: TrialSpec, **limits: float) -> Stabilizer:
    """The eq. (11) stabilizer following `spec.model`; `limits` are other StabilizerConfig
    fields (max_speed, stale_ms); the pressing limit is the arm's (max_press_force_n)."""
    config = StabilizerConfig(
        model=spec.model,
        delta=spec.delta,
        ramp=spec.ramp,
        no_slip_end_s=spec.no_slip_end_s,
        trial_max_s=spec.trial_max_s,
        settle_s=spec.settle_s,
        **limits,
    )
    return Stabilizer(config, exit_velocity=np.asarray(spec.exit_velocity, float))
