"""Wire messages, defined once (docs/design.md §4): msgspec Structs, MessagePack on the wire.

Decoding is strict: a payload of the wrong type, size or schema version, or carrying a
non-finite number, raises `MessageError` with one line naming the message and the problem.
Every stream message carries `seq` (frame index) and `stamp_ns` so that predictions and commands
trace back to their frame.
"""

from __future__ import annotations

import math
import types
from typing import Annotated, Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import msgspec
import numpy as np
from msgspec import Meta

from slipguard.constants import (
    ADC_MAX,
    FEATURE_SIZE,
    N_ELECTRODES,
    NO_SLIP_END_S,
    PAC_PER_FRAME,
    SENSOR_MODEL,
    SERVO_TIME_CONSTANT_S,
    SUBSTEPS,
    SURVEY_S,
    SURVEY_S_MAX,
    TRIAL_MAX_S,
)
from slipguard.errors import UserError
from slipguard.skin_mechanics import DEFAULT_PDC_LAW, DEFAULT_TIP_LAW, PDC_LAWS, TIP_LAWS

SCHEMA_VERSION = 1

Count = Annotated[int, Meta(ge=0, le=ADC_MAX)]  # raw 12-bit BioTac count
Seq = Annotated[int, Meta(ge=0)]
Vec3 = Annotated[list[float], Meta(min_length=3, max_length=3)]
Quat = Annotated[list[float], Meta(min_length=4, max_length=4)]  # x, y, z, w (pybullet order)
# Bounds on what a decoder takes (a 100 MB sensor_id is not a frame): names and reasons are
# short, a swapped ONNX model at most MODEL_BYTES_MAX, any payload at most MAX_PAYLOAD_BYTES
# (also zenoh's receive limit, bus/config.py: larger messages are dropped by the transport).
Name = Annotated[str, Meta(max_length=128)]
Reason = Annotated[str, Meta(max_length=1024)]
MODEL_BYTES_MAX = 64 * 2**20
CARD_BYTES_MAX = 2**20
MAX_PAYLOAD_BYTES = MODEL_BYTES_MAX + 2 * CARD_BYTES_MAX


class MessageError(UserError, ValueError):
    """A payload that is not a valid slipguard message."""


def _check_finite(name: str, value: Any) -> None:
    """Reject NaN/inf anywhere in a (nested) list of numbers. A list of numbers (or of number
    lists) is summed first, in C: a finite sum proves every term finite; only a non-finite
    sum, which overflow alone can also cause, is looked at number by number."""
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{name} holds a non-finite number")
    elif isinstance(value, list | tuple):
        if math.isfinite(_sum(value)):
            return
        for v in value:
            _check_finite(name, v)


def _sum(value: list | tuple) -> float:
    """Sum of a list of numbers or of number lists; NaN for anything else (strings, deeper)."""
    try:
        total = sum(value)
    except TypeError:
        try:
            total = sum(map(sum, value))
        except TypeError:
            return math.nan
    try:
        return float(total)
    except (OverflowError, TypeError):  # an int beyond float range; not numbers after all
        return math.nan


def _may_hold_float(hint: Any) -> bool:
    """Whether a field of this type can hold a float (so a NaN). Only int, bool, str, bytes,
    None, a nested Struct (checked itself) and a Literal of no float cannot; a list, tuple,
    dict or union can if a member type can; anything else is assumed to (a bare list, object).
    An int field given a float in Python is not looked at: msgspec refuses it on decode."""
    if get_origin(hint) is Annotated:
        hint = get_args(hint)[0]
    if hint in (int, bool, str, bytes, type(None)):
        return False
    if isinstance(hint, type) and issubclass(hint, msgspec.Struct):
        return False
    origin = get_origin(hint)
    if origin is Literal:
        return any(isinstance(a, float) for a in get_args(hint))
    if origin in (list, tuple, dict, Union, types.UnionType) and get_args(hint):
        return any(_may_hold_float(a) for a in get_args(hint) if a is not Ellipsis)
    return True


_FLOAT_FIELDS: dict[type, tuple[str, ...]] = {}  # per message type, its fields _may_hold_float


def _float_fields(kind: type) -> tuple[str, ...]:
    fields = _FLOAT_FIELDS.get(kind)
    if fields is None:
        hints = get_type_hints(kind, include_extras=True)
        fields = tuple(f for f in kind.__struct_fields__ if _may_hold_float(hints[f]))
        _FLOAT_FIELDS[kind] = fields
    return fields


class _Message(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Base: schema version check and finiteness of every float field, run on decode too."""

    version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        if self.version != SCHEMA_VERSION:
            raise ValueError(f"schema version {self.version}, expected {SCHEMA_VERSION}")
        for field in _float_fields(type(self)):
            _check_finite(field, getattr(self, field))


class BioTacFrame(_Message, frozen=True, kw_only=True):
    """One 10 ms BioTac frame in raw counts, as ROS `biotac_sensors/BioTacData` (eq. 2)."""

    seq: Seq
    stamp_ns: Seq
    sensor_id: Name = "biotac0"
    serial: Name = ""
    electrodes: Annotated[list[Count], Meta(min_length=N_ELECTRODES, max_length=N_ELECTRODES)]
    pac: Annotated[list[Count], Meta(min_length=PAC_PER_FRAME, max_length=PAC_PER_FRAME)]
    pdc: Count
    tdc: Count
    tac: Count

    def vector(self) -> np.ndarray:
        """x_t of eq. (2) in raw counts: [E(19), Pac(22), Pdc, Tdc, Tac] as float64 (44,)."""
        return np.array([*self.electrodes, *self.pac, self.pdc, self.tdc, self.tac], float)


class Material(_Message, frozen=True, kw_only=True):
    """Surface properties of the touched object that shape the signal (docs/design.md §6)."""

    name: Name
    friction: Annotated[float, Meta(ge=0.0)]  # combined Coulomb coefficient mu
    texture_wavelength_m: Annotated[float, Meta(gt=0.0)]  # vibration f = speed / wavelength
    roughness: Annotated[float, Meta(ge=0.0)]  # texture vibration gain, 0 = glass-smooth
    effusivity: Annotated[float, Meta(ge=0.0)]  # thermal effusivity, W s^0.5 / (m^2 K)


SubstepFloats = Annotated[list[float], Meta(min_length=SUBSTEPS, max_length=SUBSTEPS)]
SubstepVec3 = Annotated[list[Vec3], Meta(min_length=SUBSTEPS, max_length=SUBSTEPS)]


class ContactState(_Message, frozen=True, kw_only=True):
    """Simulated fingertip contact over the 22 physics substeps of one frame (sensor frame).

    This is ground truth from the physics engine. The BioTac model turns it into a frame; the
    slip label never enters it (labels come from the sliding speed or the kinematics).
    """

    seq: Seq
    stamp_ns: Seq
    normal_force: SubstepFloats  # N, >= 0
    tangential_force: SubstepVec3  # N, force of the object on the skin, tangential part
    point: SubstepVec3  # m, contact point in the sensor frame
    normal: SubstepVec3  # unit contact normal in the sensor frame, pointing into the skin
    slip_velocity: SubstepVec3  # m/s, skin relative to the object at the contact point
    motor_speed: SubstepFloats  # rad/s, norm of the joint velocities (motor vibration source)
    material: Material | None = None  # None when nothing is touched
    # m, sensor frame: the skin's elastic shear deflection (the arm's skin friction state); None
    # from a producer without it: the sensor then infers it from the tangential force
    skin_shear: SubstepVec3 | None = None


class ArmState(_Message, frozen=True, kw_only=True):
    """Arm pose after a frame: joints, fingertip pose and velocity in the world frame."""

    seq: Seq
    stamp_ns: Seq
    joints: Annotated[list[float], Meta(min_length=7, max_length=7)]  # rad
    tip_position: Vec3  # m, sensor-frame origin in the world
    tip_orientation: Quat
    tip_velocity: Vec3  # m/s
    object_position: Vec3 | None = None  # m, held/touched object (simulation only)
    partner_position: Vec3 | None = None  # m, the simulated partner's finger (§3.7 only)
    partner_velocity: Vec3 | None = None  # m/s, the partner's commanded (target) velocity
    sliding_speed: float | None = None  # m/s, the skin's true speed over the object (sim only)


class VelocityCommand(_Message, frozen=True, kw_only=True):
    """Task-space fingertip velocity for the next frame (eq. 10, eq. 11), world frame."""

    seq: Seq
    stamp_ns: Seq
    linear: Vec3  # m/s
    angular: Vec3 = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])  # rad/s
    mode: Name = "track"  # which law produced it: survey, stabilize, hold, safe, ...
    run: Seq = 0  # the trial attempt it belongs to (TrialSpec.run): the arm takes no other


class SensorBaseline(_Message, frozen=True, kw_only=True):
    """The sensor's rest baseline (mean raw counts with no contact, x_t order of eq. 2).

    Frames stay raw counts on the wire (as the ROS message); consumers tare with this.
    """

    stamp_ns: Seq
    sensor_id: Name = "biotac0"
    values: Annotated[list[float], Meta(min_length=FEATURE_SIZE, max_length=FEATURE_SIZE)]
    frames: Annotated[int, Meta(ge=1)]  # how many rest frames were averaged
    run: int = 0  # the trial attempt it belongs to (TrialSpec.run; 0 outside a trial)


class SlipPrediction(_Message, frozen=True, kw_only=True):
    """One model's answer for one frame: will the contact slip tau_f frames from now (eq. 1)?"""

    seq: Seq
    stamp_ns: Seq  # the frame's stamp, so the prediction traces back to its frame
    model: Name
    horizon_frames: Annotated[int, Meta(ge=0)]
    probability: Annotated[float, Meta(ge=0.0, le=1.0)]
    slip: bool
    contact: bool = True  # False: the frame is out of contact, so never slip (probability 0)
    latency_ns: Annotated[int, Meta(ge=0)] = 0  # frame received -> prediction published
    run: int = 0  # the trial attempt of the baseline it was tared with (SensorBaseline.run)


class CollectionPlan(_Message, frozen=True, kw_only=True):
    """A §3.2 data-collection trial's draws (`scenario = "collect"`): the procedure the
    controller runs and, on the simulated rig, where the tip starts above the object."""

    procedure: Name  # "slip" or "static"
    target_pdc: Annotated[float, Meta(gt=0.0)]  # tared counts
    survey_speed: Annotated[float, Meta(ge=0.0)] = 0.0  # m/s, tangential (slip trial)
    survey_angle: float = 0.0  # rad, direction in the tangent plane
    settle_frames: Annotated[int, Meta(ge=1)]  # frames at the target before the survey
    start_offset: Annotated[list[float], Meta(min_length=2, max_length=2)]  # m, x y (sim)
    rotations_deg: Annotated[list[float], Meta(min_length=2, max_length=2)]  # Fig. 5a (sim)
    survey_s: Annotated[float, Meta(gt=0.0, le=SURVEY_S_MAX)] = SURVEY_S  # s, the slide's length


TipLawName = Literal[tuple(TIP_LAWS)]  # the laws a trial may name (skin_mechanics)
PdcLawName = Literal[PDC_LAWS]  # the sensor's Pdc maps (skin_mechanics)
# Which contact normal eq. (11) presses along: "live", re-estimated from the electrodes every
# frame (the paper, §2.6), or "exit", the estimate on the still contact when the exit began,
# held after it (a sheared skin tilts the estimate toward the pad: tests/tactile/test_normal.py).
PRESS_NORMALS = ("live", "exit")
PressNormal = Literal[PRESS_NORMALS]


class RigPhysics(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """The simulated rig's physics a trial chooses: the fingertip's force-indentation law and
    the arm's lag behind every velocity command (the arm's World), and the sensor's Pdc map."""

    tip_law: TipLawName = DEFAULT_TIP_LAW  # skin_mechanics.TIP_LAWS
    servo_lag_s: Annotated[float, Meta(ge=0.0, le=1.0)] = SERVO_TIME_CONSTANT_S  # 0: no lag
    pdc_law: PdcLawName = DEFAULT_PDC_LAW  # skin_mechanics.PDC_LAWS
    sensor: Name = SENSOR_MODEL  # the simulated BioTac's parameters: a sensor runs its own only


# The rig of every store (dataset, campaign) written before `physics` existed: the Hertz tip and
# an arm without lag, the default until issue 12 made the FE tip and the servo lag the rig.
UNRECORDED_SENSOR = "unrecorded"  # the sensor of a store made before stores named it
LEGACY_PHYSICS = RigPhysics(tip_law="hertz", servo_lag_s=0.0, pdc_law="tanh",
                            sensor=UNRECORDED_SENSOR)  # fmt: skip
# Keys added to `physics` since stores began to record it, with the value those stores ran.
PHYSICS_ADDED = {"pdc_law": "tanh", "sensor": UNRECORDED_SENSOR}
S = TypeVar("S", bound=msgspec.Struct)


def decode_stored(settings: dict[str, Any], kind: type[S]) -> S:
    """Stored settings (a campaign.json, a dataset's config) as `kind`: a key added since
    resumes at its default, except `physics`, which a store older than it ran as LEGACY_PHYSICS,
    and the keys of `physics` added since (PHYSICS_ADDED), which it ran as named there."""
    if "physics" in kind.__struct_fields__:
        physics = settings.get("physics", msgspec.to_builtins(LEGACY_PHYSICS))
        if isinstance(physics, dict):  # anything else: msgspec names the problem
            physics = {**PHYSICS_ADDED, **physics}
        settings = {**settings, "physics": physics}
    return msgspec.convert(settings, kind)


class TrialSpec(_Message, frozen=True, kw_only=True):
    """One trial, sent to every service before it starts: a stabilization trial (§3.6, §3.7)
    or a data-collection trial (§3.2, `collection`).

    The arm builds the scenario, the sensor seeds its model, the controller follows `model`
    with eq. (11) after the exit velocity (or runs the collection procedure); the same spec
    in-process gives the same trial.
    """

    trial: Seq  # index within a campaign (also names the trial in results)
    scenario: Name = "plane"  # "plane" (§3.6), "partner" (§3.7) or "collect" (§3.2)
    object: Name
    seed: Seq
    model: Name  # the prediction stream the controller follows
    exit_velocity: Vec3  # m/s, world frame, from the settle's end until slip is predicted
    delta: Annotated[float, Meta(gt=0.0)] = 0.02  # m/s along N while slip (eq. 11)
    ramp: Annotated[float, Meta(ge=0.0)] = 0.0  # m/s^2, the ramped delta(t) of §4.6
    pin_factor: Annotated[float, Meta(gt=0.0)] = 3.0  # pinning force / hold force
    no_slip_end_s: Annotated[float, Meta(gt=0.0)] = NO_SLIP_END_S
    trial_max_s: Annotated[float, Meta(gt=0.0)] = TRIAL_MAX_S
    max_frames: Annotated[int, Meta(ge=1)] = 2000
    settle_s: Annotated[float, Meta(ge=0.0)] = 0.0  # held still after contact before the exit
    press_normal: PressNormal = "live"  # eq. (11)'s N: see PRESS_NORMALS
    end_on_drop: bool = False  # the trial ends once the object has dropped (campaigns)
    run: Seq = 0  # the driver's attempt id, echoed in the TrialResult: a retry of a trial
    # number is never answered by the result (or the abort) of an earlier attempt
    collection: CollectionPlan | None = None  # the "collect" scenario's plan (only there)
    physics: RigPhysics = msgspec.field(default_factory=RigPhysics)  # the simulated rig's


class TrialResult(_Message, frozen=True, kw_only=True):
    """How a trial ended, published by the arm (ground truth of the simulation)."""

    trial: Seq
    object: Name
    model: Name
    frames: Seq  # frames stepped
    dropped: bool  # the object fell from where it was held (failure, §3.6)
    end: Reason  # "done" (the controller's §3.6 rules), "max_frames", or "aborted: <why>"
    pinned_force: Annotated[float, Meta(ge=0.0)] = 0.0  # N at the start of the hold
    run: Seq = 0  # the spec's attempt id
    slide_onset: int = -1  # frame the skin first slid over the object (>= 3 frames); -1 never


class TrialTrace(_Message, frozen=True, kw_only=True):
    """Every arm state, frame, prediction and command of one trial as the controller received
    and sent them, answered on `<prefix>/controller/trace` (a campaign records a trial with
    one query instead of subscribing to four streams)."""

    trial: Seq
    run: Seq = 0  # the spec's attempt id
    frames: list[BioTacFrame] = []
    arm: list[ArmState] = []
    predictions: list[SlipPrediction] = []
    commands: list[VelocityCommand] = []
    baseline: SensorBaseline | None = None


class ModelSwap(_Message, frozen=True, kw_only=True):
    """Payload of a swap query: a model card (JSON bytes) and its ONNX bytes."""

    card: Annotated[bytes, Meta(max_length=CARD_BYTES_MAX)]
    onnx: Annotated[bytes, Meta(max_length=MODEL_BYTES_MAX)]
    signature: Annotated[bytes, Meta(max_length=256)] = b""  # the operator's, over the card


M = TypeVar("M", bound=_Message)

_encoder = msgspec.msgpack.Encoder()
_decoders: dict[type, msgspec.msgpack.Decoder] = {}


def encode(message: _Message) -> bytes:
    """MessagePack bytes of a message."""
    return _encoder.encode(message)


def decode(kind: type[M], payload: bytes | bytearray | memoryview) -> M:
    """Strictly decode `payload` as `kind`; raises MessageError naming the problem."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError(
            f"bad {kind.__name__} message: {len(payload)} bytes, above {MAX_PAYLOAD_BYTES}"
        )
    decoder = _decoders.get(kind)
    if decoder is None:
        decoder = _decoders[kind] = msgspec.msgpack.Decoder(kind)
    try:
        return decoder.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as err:
        raise MessageError(f"bad {kind.__name__} message: {err}") from None
