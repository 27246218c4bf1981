"""Key expressions of docs/design.md §4, one source of truth, and the message type carried by each.

Every key lives under a prefix (default `slipguard/<rig>`, rig "sim"). Names put into a key
(finger, model, service) must be single, literal chunks: no `/`, no wildcards, no `$`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import zenoh

from slipguard.errors import UserError

DEFAULT_RIG = "sim"
PREFIX_ROOT = "slipguard"

_CHUNK = re.compile(r"[A-Za-z0-9_.\-]+")  # literal chunk: no '/', '*', '$', '?', '#', spaces


class KeyExprError(UserError, ValueError):
    """A name or prefix that cannot be part of a slipguard key expression."""


def check_chunk(kind: str, value: str) -> str:
    """Return `value` if it is one literal key chunk, else raise KeyExprError naming `kind`."""
    if not isinstance(value, str) or not _CHUNK.fullmatch(value):
        raise KeyExprError(f"{kind} {value!r} is not a key chunk (letters, digits, _ . - only)")
    return value


def prefix_for(rig: str = DEFAULT_RIG) -> str:
    """The default prefix of a rig: `slipguard/<rig>`."""
    return f"{PREFIX_ROOT}/{check_chunk('rig', rig)}"


def check_prefix(prefix: str) -> str:
    """Return `prefix` if it is one or more literal chunks joined by '/'."""
    if not isinstance(prefix, str) or not prefix:
        raise KeyExprError(f"prefix {prefix!r} is empty")
    for chunk in prefix.split("/"):
        check_chunk(f"prefix {prefix!r} chunk", chunk)
    return prefix


NOT_RUNNING = "no trial running"  # the arm's answer to a stop when it runs no trial


@dataclass(frozen=True)
class Keys:
    """Every key expression of the stack under one prefix (docs/design.md §4)."""

    prefix: str = f"{PREFIX_ROOT}/{DEFAULT_RIG}"

    def __post_init__(self) -> None:
        check_prefix(self.prefix)

    @classmethod
    def for_rig(cls, rig: str = DEFAULT_RIG) -> Keys:
        """Keys under `slipguard/<rig>`."""
        return cls(prefix_for(rig))

    def _k(self, *parts: str) -> str:
        return "/".join((self.prefix, *parts))

    def frame(self, finger: str) -> str:
        """BioTac frames of one finger, 100 Hz (BioTacFrame)."""
        return self._k("sensor", check_chunk("finger", finger), "frame")

    def sensor(self, finger: str) -> str:
        """Every stream of one finger's sensor (frames and baseline), one key expression."""
        return self._k("sensor", check_chunk("finger", finger), "*")

    def baseline(self, finger: str) -> str:
        """The sensor's rest baseline, taken with no contact (eq. 2 taring)."""
        return self._k("sensor", check_chunk("finger", finger), "baseline")

    def arm_state(self) -> str:
        """Arm joints and fingertip pose after each frame (ArmState)."""
        return self._k("arm", "state")

    def arm_contact(self) -> str:
        """Simulated contact ground truth over the frame's substeps (ContactState)."""
        return self._k("arm", "contact")

    def slip(self, finger: str, model: str | None = None) -> str:
        """Slip predictions of one model for one finger; every model's when `model` is None."""
        name = "*" if model is None else check_chunk("model", model)
        return self._k("predictor", check_chunk("finger", finger), "slip", name)

    def cmd(self, finger: str) -> str:
        """Task-space velocity commands for the arm (VelocityCommand)."""
        return self._k("controller", check_chunk("finger", finger), "cmd")

    def arm_twist(self, finger: str) -> str:
        """A real arm's allowed twist per frame, after its limits (VelocityCommand; the bridge
        sends it to the robot as TwistStamped)."""
        return self._k("arm", check_chunk("finger", finger), "twist")

    def bridge_frame(self, finger: str) -> str:
        """BioTac frames of one finger from a ROS 2 driver, through the bridge (BioTacFrame)."""
        return self._k("bridge", check_chunk("finger", finger), "frame")

    def bridge_arm_state(self) -> str:
        """The arm's pose from a ROS 2 pose topic, through the bridge (ArmState)."""
        return self._k("bridge", "arm", "state")

    def models(self, name: str | None = None) -> str:
        """The predictor's model registry queryable, or one model in it."""
        if name is None:
            return self._k("predictor", "models")
        return self._k("predictor", "models", check_chunk("model", name))

    def trial(self, service: str) -> str:
        """A service's trial queryable: a TrialSpec in, the service reset for it."""
        return self._k(check_chunk("service", service), "trial")

    def stop(self) -> str:
        """The arm's stop queryable: ends the running trial ("stopped"); with a run id as its
        payload, only if the running trial is that attempt."""
        return self._k("arm", "stop")

    def trace(self) -> str:
        """Queryable: the controller's TrialTrace of the running (or last) trial."""
        return self._k("controller", "trace")

    def trial_result(self) -> str:
        """How each trial ended, from the arm (TrialResult)."""
        return self._k("arm", "result")

    def health(self, service: str | None = None) -> str:
        """A service's health queryable; all of them when `service` is None."""
        return self._k("*" if service is None else check_chunk("service", service), "health")

    def alive(self, service: str | None = None) -> str:
        """A service's liveliness token; all of them when `service` is None."""
        return self._k("alive", "*" if service is None else check_chunk("service", service))

    def everything(self) -> str:
        """Every key under the prefix."""
        return self._k("**")

    def service_of_alive(self, key: str) -> str:
        """The service name in a liveliness key `<prefix>/alive/<service>`."""
        head = self._k("alive", "")
        if not key.startswith(head) or "/" in key[len(head) :] or key == head:
            raise KeyExprError(f"{key!r} is not a liveliness key under {head}*")
        return key[len(head) :]

    def service_of_health(self, key: str) -> str:
        """The service name in a health key `<prefix>/<service>/health`."""
        head, tail = self._k(""), "/health"
        middle = key[len(head) : -len(tail)] if key.endswith(tail) else ""
        if not key.startswith(head) or not middle or "/" in middle:
            raise KeyExprError(f"{key!r} is not a health key under {head}<service>{tail}")
        return middle


# Stream key patterns (relative to the prefix) and the name of the message type they carry.
# Types are looked up by name in slipguard.messages, then slipguard.bus.health, so that a message
# the lead adds to messages.py (SensorBaseline, SlipPrediction) is picked up without an edit here.
STREAM_TYPES: tuple[tuple[str, str], ...] = (
    ("sensor/*/frame", "BioTacFrame"),
    ("sensor/*/baseline", "SensorBaseline"),
    ("arm/state", "ArmState"),
    ("arm/contact", "ContactState"),
    ("arm/result", "TrialResult"),
    ("predictor/*/slip/*", "SlipPrediction"),
    ("controller/*/cmd", "VelocityCommand"),
    ("bridge/arm/state", "ArmState"),
    ("arm/*/twist", "VelocityCommand"),
    ("bridge/*/frame", "BioTacFrame"),
    ("*/health", "Health"),
)


def resolve_type(type_name: str) -> type | None:
    """The message class named `type_name` (slipguard.messages, then bus.health), or None."""
    from slipguard import messages
    from slipguard.bus import health

    return getattr(messages, type_name, None) or getattr(health, type_name, None)


def message_type(key: str, prefix: str) -> type | None:
    """The message type carried on concrete key `key` under `prefix`, or None if unknown."""
    try:
        concrete = zenoh.KeyExpr(key)
    except zenoh.ZError:
        return None
    for pattern, type_name in STREAM_TYPES:
        if zenoh.KeyExpr(f"{prefix}/{pattern}").includes(concrete):
            return resolve_type(type_name)
    return None
