"""Stabilization trials as data: a TrialSpec builds the same cores in-process and in every service.

A fixed-plane trial (§3.6): the object is pinned against the wall, then the finger leaves with
an exit velocity whose lateral components are N(0, 0.05) m/s and whose component away from the
wall (-x, the wall's normal) is N(0.05, 0.05) m/s, until slip is predicted; from then on eq. (11).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from slipguard.constants import EXIT_LATERAL_STD, EXIT_NORMAL_MEAN, EXIT_NORMAL_STD, REST_FRAMES
from slipguard.messages import TrialSpec

if TYPE_CHECKING:  # the cores import pybullet, scipy, onnx: only when a trial is built
    from slipguard.arm.core import ScenarioCore
    from slipguard.controller.stabilize import Stabilizer
    from slipguard.sensor.core import SimSensorCore

WALL_EXIT = np.array([-1.0, 0.0, 0.0])  # away from the wall's face (scene.WALL_X, normal -x)
SCENARIOS = ("plane", "partner")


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


def check_spec(spec: TrialSpec) -> TrialSpec:
    """Reject a spec no service can run (one line naming the field)."""
    from slipguard.arm.objects import get_spec

    if spec.scenario not in SCENARIOS:
        raise ValueError(f"trial {spec.trial}: scenario {spec.scenario!r}, expected {SCENARIOS}")
    get_spec(spec.object)
    return spec


# --- the cores of one trial (the services build exactly these) ------------------------------
def arm_core(spec: TrialSpec) -> ScenarioCore:
    """The arm's scenario core for `spec` (pybullet world; close() it when done)."""
    from slipguard.arm.core import PlaneArmCore, PlaneScenario

    check_spec(spec)
    if spec.scenario == "partner":
        from slipguard.arm.partner import PartnerArmCore, PartnerScenario

        scenario = PartnerScenario(
            object=spec.object, seed=spec.seed, squeeze_factor=spec.pin_factor
        )
        return PartnerArmCore(scenario)
    return PlaneArmCore(PlaneScenario(spec.object, pin_factor=spec.pin_factor, seed=spec.seed))


def sensor_core(
    spec: TrialSpec,
    sensor_seed: int = 0,
    sensor_id: str = "biotac0",
    rest_frames: int = REST_FRAMES,
) -> SimSensorCore:
    """The simulated BioTac of a trial: the physical sensor is `sensor_seed` (the dataset seed
    the models were trained on, as collect.py builds it), the noise follows the trial's seed
    (trials of one seed meet the same noise, whichever model they follow)."""
    from slipguard.sensor.biotac import BioTacModel
    from slipguard.sensor.core import SimSensorCore

    noise_seed = int(np.random.default_rng([spec.seed, 1]).integers(2**31))  # paired by seed
    model = BioTacModel(sensor_seed, sensor_id=sensor_id, noise_seed=noise_seed)
    return SimSensorCore(model, rest_frames)


def controller_core(spec: TrialSpec, **limits: float) -> Stabilizer:
    """The eq. (11) stabilizer following `spec.model`; `limits` are other StabilizerConfig
    fields (max_pdc, max_speed, stale_ms)."""
    from slipguard.controller.stabilize import Stabilizer, StabilizerConfig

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
