"""Configuration files (TOML) for long-running jobs, decoded strictly: a wrong key is an error.

Every section has defaults that run with no set-up; a file only names what it changes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, TypeVar

import msgspec
from msgspec import Meta

from slipguard.constants import (
    DQ_THRESH_M,
    NOVEL_OBJECT,
    OBJECTS,
    P_THRESH_COUNTS,
    PENN_LOAD_PDC,
    SENSOR_MODEL,
    SETTLE_FRAMES,
    SLIP_SPEED_THRESH_M_S,
    SURVEY_S,
    SURVEY_S_MAX,
    SURVEY_SPEED_MAX,
    TARGET_PDC,
    TRIALS_PER_PRESSURE,
)
from slipguard.errors import UserError
from slipguard.messages import RigPhysics


class ConfigError(UserError, ValueError):
    """A configuration file that is missing, not TOML, or has a wrong key or value."""


class CollectConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """Data collection of §3.2 and its labels: the skin's true sliding by default, the
    paper's §3.3 end-effector motion with `labels = "paper"`."""

    objects: list[str] = msgspec.field(default_factory=lambda: list(OBJECTS))
    target_pdc: list[Annotated[float, Meta(gt=0)]] = msgspec.field(
        default_factory=lambda: list(TARGET_PDC)
    )
    repetitions: Annotated[int, Meta(ge=1)] = TRIALS_PER_PRESSURE  # per pressure and procedure
    procedures: list[str] = msgspec.field(default_factory=lambda: ["slip", "static"])
    labels: Literal["sliding", "tangential", "paper"] = "sliding"  # slipguard.tactile.labels
    p_thresh: Annotated[float, Meta(ge=0)] = P_THRESH_COUNTS  # contact threshold, tared Pdc
    dq_thresh: Annotated[float, Meta(ge=0)] = DQ_THRESH_M  # m per frame (tangential, paper)
    slip_speed_thresh: Annotated[float, Meta(ge=0)] = SLIP_SPEED_THRESH_M_S  # m/s (sliding)
    tilt_deg: Annotated[float, Meta(ge=0, le=45)] = 15.0  # range of the two random rotations
    survey_speed_min: Annotated[float, Meta(ge=0, le=SURVEY_SPEED_MAX)] = 0.01  # m/s
    survey_speed_max: Annotated[float, Meta(ge=0, le=SURVEY_SPEED_MAX)] = SURVEY_SPEED_MAX
    survey_s: Annotated[float, Meta(gt=0, le=SURVEY_S_MAX)] = SURVEY_S  # a slip trial's slide, s
    # The survey starts after SETTLE_FRAMES..settle_frames_max frames in the target band
    # (uniform per trial); the default, a fixed SETTLE_FRAMES, lets a model time the onset
    settle_frames_max: Annotated[int, Meta(ge=SETTLE_FRAMES)] = SETTLE_FRAMES
    physics: RigPhysics = msgspec.field(default_factory=RigPhysics)  # the simulated rig

    def __post_init__(self) -> None:
        known = set(OBJECTS) | {NOVEL_OBJECT}
        if unknown := [o for o in self.objects if o not in known]:
            raise ValueError(f"unknown object(s) {unknown}; known: {sorted(known)}")
        if bad := [p for p in self.procedures if p not in ("slip", "static")]:
            raise ValueError(f"unknown procedure(s) {bad}; known: slip, static")
        if self.survey_speed_min > self.survey_speed_max:
            raise ValueError(f"survey_speed_min {self.survey_speed_min} exceeds "
                             f"survey_speed_max {self.survey_speed_max}")  # fmt: skip


# Tared Pdc targets of the stabilization campaigns' and the demo's training collections: the
# paper's 20-80 counts (0.2-0.8 N on the FE Pdc map, physics.pdc_law) lie below the loads the
# stabilization meets (pinned at 3x the hold force: ~65 counts for the marker, ~200 for the cup,
# ~800 for the box, ~1,050 for the watering can: tared Pdc before the plane exits on this map),
# so these add the loads up to 1,000 counts, about the arm's 10 N press limit (PRESS_LIMIT_N).
STABILIZATION_TARGET_PDC = (*TARGET_PDC, 150.0, 300.0, 500.0, 750.0, 1000.0)

QUICK_COLLECT = CollectConfig(
    objects=["ball", "box", "tape"], target_pdc=[50.0], repetitions=2
)  # a small variant for tests and the README demo
DEMO_COLLECT = CollectConfig(
    objects=["ball", "box", "tape"], target_pdc=list(STABILIZATION_TARGET_PDC), repetitions=2
)  # `slipguard demo`: the quick objects at the loads the campaigns train on (84 trials)
SIM_TO_REAL_COLLECT = CollectConfig(
    target_pdc=list(STABILIZATION_TARGET_PDC), repetitions=2
)  # `slipguard realism`'s sim-to-real models: every object at the loads the served models of
# the demo and the campaigns learn (224 trials), so the check judges what the product serves
# The sim-to-real figures of one collection swing with which trials its train half holds (the
# default detector's Penn hits on the train half of one such collection: 40-45% over forest
# seeds, its test half 84-86%): the check learns this many collections in turn (seeds 0..n-1)
SIM_TO_REAL_COLLECTIONS = 3
# `slipguard realism`: one collection per real source, at its load, its sliding speed and on
# objects like its own. Penn: a cork block and a metal bar (the catalogue's flat, stiff box and
# measuring stick, and the steel watering can for a metal's effusivity), squeezes held at ~150
# tared counts, then the arm slides 5 cm along the object in a 5 s impedance trajectory, 1 cm/s
# (Penn-haptics-bolt at the recordings' commit 441c64d: gripper_controller.cpp
# SlideArmDistance = 0.05, biotac_arm_controller.cpp slide_down over 5 s). The slide CSVs:
# ~34 counts at a constant ~0.02-0.03 m/s (their README; 0.025 measured), materials unnamed,
# sliding for their whole ~6 s (a median 604 slip frames): slid for SURVEY_S_MAX (5 s). Each
# slides about as long as its source, not the collection's 0.8 s, so the slide's onset weighs
# in its statistics about as much as in the real ones.
REALISM_COLLECTS = {
    "penn-haptics": CollectConfig(objects=["box", "measuring_stick", "watering_can"],
                                  target_pdc=[PENN_LOAD_PDC], repetitions=2,
                                  survey_speed_min=0.01, survey_speed_max=0.01, survey_s=5.0),
    "biotac-slide": CollectConfig(objects=["ball", "box", "tape"], target_pdc=[35.0],
                                  repetitions=2, survey_speed_min=0.02, survey_speed_max=0.03,
                                  survey_s=SURVEY_S_MAX),
}  # fmt: skip

C = TypeVar("C", bound=msgspec.Struct)


def load_config(kind: type[C], path: Path | None) -> C:
    """Defaults when `path` is None, else the TOML file decoded strictly into `kind`."""
    if path is None:
        return kind()
    try:
        text = Path(path).read_bytes()
    except OSError as err:
        raise ConfigError(f"{path}: cannot read config ({err.strerror})") from None
    try:
        config = msgspec.toml.decode(text, type=kind)
    except (msgspec.DecodeError, msgspec.ValidationError) as err:
        raise ConfigError(f"{path}: {err}") from None
    sensor = getattr(getattr(config, "physics", None), "sensor", SENSOR_MODEL)
    if sensor != SENSOR_MODEL:  # the sensor would refuse every trial, the first one late
        raise ConfigError(f"{path}: [physics] sensor {sensor!r}: this checkout simulates sensor "
                          f"model {SENSOR_MODEL} only (leave the key out)")  # fmt: skip
    return config
