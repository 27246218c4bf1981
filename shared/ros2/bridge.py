"""The ROS 2 bridge's pure core: CDR from a ROS 2 graph in, slipguard messages out, and back.

- `biotac_sensors/BioTacHand` -> one BioTacFrame per finger (bt_position names the finger; the
  header's stamp and frame id, the driver's sequence number and each sensor's serial carried);
- the arm's allowed twist (a VelocityCommand after the arm's limits and braking,
  services/arm/real.py) -> `geometry_msgs/TwistStamped` for MoveIt Servo or a ros2_control
  velocity controller; a last cap on speed and angular speed behind the arm's limits (a twist
  put on the key by anyone else still cannot go faster);
- `geometry_msgs/PoseStamped` -> ArmState (tip velocity from successive poses; a pose topic has
  no joints, so they are zeros).
No I/O and no clock: the shell passes the time a twist is sent.
"""

from __future__ import annotations

import hashlib
from typing import Any

import msgspec
import numpy as np

from slipguard.constants import ISO_10218_REDUCED_SPEED_M_S
from slipguard.messages import ArmState, BioTacFrame, VelocityCommand
from slipguard.ros2.graph import Ros2FormatError, decode_attachment, encode_attachment
from slipguard.ros2.types import (
    BIOTAC_HAND,
    POSE_STAMPED,
    TWIST_STAMPED,
    decode,
    encode,
    msg,
    time_msg,
    time_ns,
)


def gid_of(zid: str, entity_id: int) -> bytes:
    """A stable 16-byte publisher gid for an entity of this session (rmw_zenoh's size)."""
    return hashlib.sha256(f"{zid}/{entity_id}".encode()).digest()[:16]


class BridgeCore:
    """Translates one hand's frames, one arm's pose and the controller's commands."""

    def __init__(
        self,
        positions: list[str],
        twist_frame: str,
        twist_gid: bytes,
        max_speed: float = ISO_10218_REDUCED_SPEED_M_S,
        max_angular: float = 1.0,
    ) -> None:
        self.positions = list(positions)  # finger name of bt_position 0, 1, ...
        self.twist_frame = twist_frame
        self.twist_gid = twist_gid
        self.max_speed, self.max_angular = max_speed, max_angular
        self.capped = 0  # twists the last cap cut (the arm's limits should have already)
        self.hands = 0  # BioTacHand messages taken (the seq when a sample has no attachment)
        self.twists = 0  # TwistStamped sent (their attachment's sequence number)
        self._pose: tuple[int, list[float]] | None = None  # last pose: stamp ns, position

    def on_hand(self, payload: bytes, attachment: bytes | None) -> list[tuple[str, BioTacFrame]]:
        """(finger, frame) for each BioTacData of a CDR BioTacHand; ValueError naming the
        problem for a payload that is not one or holds a sensor no finger is configured for."""
        hand = decode(payload, BIOTAC_HAND)
        seq = self.hands if attachment is None else decode_attachment(attachment)[0]
        stamp = time_ns(hand.header.stamp)
        sensor_id = hand.header.frame_id or hand.hand_id or "biotac0"
        out = []
        for data in hand.bt_data:
            if data.bt_position >= len(self.positions):
                raise Ros2FormatError(
                    f"BioTacHand sensor {data.bt_serial!r} at bt_position {data.bt_position}: "
                    f"[bridge] positions names {len(self.positions)} finger(s)"
                )
            fields = {"seq": seq, "stamp_ns": stamp, "sensor_id": sensor_id,
                      "serial": data.bt_serial, "electrodes": data.electrode_data.tolist(),
                      "pac": data.pac_data.tolist(), "pdc": int(data.pdc_data),
                      "tdc": int(data.tdc_data), "tac": int(data.tac_data)}  # fmt: skip
            out.append((self.positions[data.bt_position], _strict(BioTacFrame, fields)))
        self.hands += 1
        return out

    def on_command(self, cmd: VelocityCommand, now_ns: int) -> tuple[bytes, bytes]:
        """CDR TwistStamped of the arm's allowed twist (capped) and its rmw_zenoh attachment."""
        linear = self._capped(cmd.linear, self.max_speed)
        angular = self._capped(cmd.angular, self.max_angular)
        header = msg("std_msgs/msg/Header", stamp=time_msg(cmd.stamp_ns), frame_id=self.twist_frame)
        twist = msg("geometry_msgs/msg/Twist", linear=_vector3(linear), angular=_vector3(angular))
        payload = encode(msg(TWIST_STAMPED, header=header, twist=twist), TWIST_STAMPED)
        self.twists += 1
        return payload, encode_attachment(self.twists, now_ns, self.twist_gid)

    def on_pose(self, payload: bytes, attachment: bytes | None) -> ArmState:
        """ArmState of a CDR PoseStamped: tip pose, velocity from the previous pose."""
        pose = decode(payload, POSE_STAMPED)
        seq = 0 if attachment is None else decode_attachment(attachment)[0]
        stamp = time_ns(pose.header.stamp)
        p, q = pose.pose.position, pose.pose.orientation
        position = [float(p.x), float(p.y), float(p.z)]
        velocity = [0.0, 0.0, 0.0]
        if self._pose is not None and stamp > self._pose[0]:
            dt = (stamp - self._pose[0]) / 1e9
            velocity = [(a - b) / dt for a, b in zip(position, self._pose[1], strict=True)]
        self._pose = (stamp, position)
        fields = {"seq": seq, "stamp_ns": stamp, "joints": [0.0] * 7, "tip_position": position,
                  "tip_orientation": [float(q.x), float(q.y), float(q.z), float(q.w)],
                  "tip_velocity": velocity}  # fmt: skip
        return _strict(ArmState, fields)

    def _capped(self, v: list[float], cap: float) -> list[float]:
        x = np.nan_to_num(np.asarray(v, float), nan=0.0, posinf=0.0, neginf=0.0)
        n = float(np.linalg.norm(x))
        if n <= cap:
            return x.tolist()
        self.capped += 1
        return (x * (cap / n)).tolist()


def _vector3(v: list[float]) -> Any:
    return msg("geometry_msgs/msg/Vector3", x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _strict(kind: type, fields: dict) -> Any:
    """A message built with every constraint checked (counts <= 4095, seq >= 0, finite)."""
    try:
        return msgspec.convert(fields, kind)
    except (msgspec.ValidationError, ValueError) as err:
        raise Ros2FormatError(f"{kind.__name__} from ROS 2: {err}") from None
