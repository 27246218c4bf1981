"""Stabilization trials as data: the TrialSpec of a trial, from which every service (and the
in-process runner) builds its core with its own factory (`slipguard.<service>.factory`).

A fixed-plane trial (§3.6): the object is pinned against the wall, then the finger leaves with
an exit velocity whose lateral components are N(0, 0.05) m/s and whose component away from the
wall (-x, the wall's normal) is N(0.05, 0.05) m/s, until slip is predicted; from then on eq. (11).
"""

from __future__ import annotations

import numpy as np

from slipguard.constants import EXIT_LATERAL_STD, EXIT_NORMAL_MEAN, EXIT_NORMAL_STD, FRAME_HZ
from slipguard.messages import TrialSpec

WALL_EXIT = np.array([-1.0, 0.0, 0.0])  # away from the wall's face (scene.WALL_X, normal -x)
SCENARIOS = ("plane", "partner", "collect", "continuous")


def check_scenario(spec: TrialSpec) -> TrialSpec:
    """Reject a spec whose scenario no service runs, or a collection plan outside "collect"
    (one line naming the field)."""
    if spec.scenario not in SCENARIOS:
        raise ValueError(f"trial {spec.trial}: scenario {spec.scenario!r}, expected {SCENARIOS}")
    if (spec.scenario == "collect") != (spec.collection is not None):
        raise ValueError(f"trial {spec.trial}: a collection plan goes with scenario 'collect' "
                         f"and only there (scenario {spec.scenario!r})")  # fmt: skip
    return spec


def exit_velocity(rng: np.random.Generator) -> np.ndarray:
    """The §3.6 exit velocity (world frame, m/s): N(0.05, 0.05) off the wall, N(0, 0.05) along
    the wall's two lateral axes."""
    normal = rng.normal(EXIT_NORMAL_MEAN, EXIT_NORMAL_STD)
    lateral = rng.normal(0.0, EXIT_LATERAL_STD, 2)
    return normal * WALL_EXIT + np.array([0.0, lateral[0], lateral[1]])


def plane_trial(trial: int, object: str, model: str, seed: int, **settings: float) -> TrialSpec:
    """A seeded fixed-plane trial spec; `settings` are TrialSpec fields (delta, ramp, ...)."""
    velocity = exit_velocity(np.random.default_rng([seed, trial]))
    return TrialSpec(
        trial=trial,
        scenario="plane",
        object=object,
        seed=seed,
        model=model,
        exit_velocity=velocity.tolist(),
        **settings,
    )


def partner_trial(trial: int, object: str, model: str, seed: int, **settings: float) -> TrialSpec:
    """A seeded human-partner trial spec (§3.7): the partner's finger is the disturbance, so
    there is no exit velocity; `settings` are TrialSpec fields (ramp for §4.6's delta(t))."""
    return TrialSpec(
        trial=trial,
        scenario="partner",
        object=object,
        seed=seed,
        model=model,
        exit_velocity=[0.0, 0.0, 0.0],
        **settings,
    )


def continuous_trial(object: str, model: str, seed: int, seconds: float, **settings: float
                     ) -> TrialSpec:  # fmt: skip
    """A rig running all day: the controller stabilizes whenever slip is predicted in contact,
    with no exit and no end of its own; the arm ends it after `seconds` (or when stopped). On
    the simulated rig a partner moves the object against the finger (§3.7's scene). An object
    that fell ends it ("dropped")."""
    settings = {"end_on_drop": True, **settings}
    return TrialSpec(trial=0, scenario="continuous", object=object, seed=seed, model=model,
                     exit_velocity=[0.0, 0.0, 0.0], max_frames=max(1, round(seconds * FRAME_HZ)),
                     **settings)  # fmt: skip
