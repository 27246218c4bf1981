"""The controller's part of a trial from a TrialSpec: the eq. (11) stabilizer, or the §3.2
collection procedure for a "collect" spec."""

from __future__ import annotations

import numpy as np

from slipguard.controller.procedures import CollectionCore
from slipguard.controller.stabilize import Stabilizer, StabilizerConfig
from slipguard.messages import TrialSpec
from slipguard.trials import check_scenario


def controller_core(spec: TrialSpec, **limits: float) -> Stabilizer | CollectionCore:
    """The eq. (11) stabilizer following `spec.model`; `limits` are other StabilizerConfig
    fields (max_speed, stale_ms); the pressing limit is the arm's (max_press_force_n). A
    "collect" spec gets its collection procedure, its pressure loop designed for the rig
    (procedures.survey_gains; the arm's limits hold there too)."""
    if check_scenario(spec).collection is not None:
        return CollectionCore(spec.collection, spec.physics)
    config = StabilizerConfig(
        model=spec.model,
        delta=spec.delta,
        ramp=spec.ramp,
        no_slip_end_s=spec.no_slip_end_s,
        trial_max_s=spec.trial_max_s,
        settle_s=spec.settle_s,
        press_normal=spec.press_normal,
        continuous=spec.scenario == "continuous",
        **limits,
    )
    return Stabilizer(config, exit_velocity=np.asarray(spec.exit_velocity, float))
