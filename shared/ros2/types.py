"""The ROS 2 message types the bridge speaks, CDR-encoded by rosbags (pure Python; its type
store also gives the RIHS01 type hashes rmw_zenoh puts in every key, REP-2016).

The BioTac messages are a ROS 2 port of `biotac_sensors` (the University of Pennsylvania
BioTac driver, SynTouch's Cheetah SPI board; message definition md5
d96f900cbfb096d61de125081e11dcab in ROS 1): field for field the same, with ROS 2's
`std_msgs/Header` (no seq) and `builtin_interfaces/Time` in place of ROS 1's `time`.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

BIOTAC_HAND = "biotac_sensors/msg/BioTacHand"
BIOTAC_DATA = "biotac_sensors/msg/BioTacData"
BIOTAC_TIME = "biotac_sensors/msg/BioTacTime"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"

BIOTAC_MSGS = {
    BIOTAC_DATA: """
string bt_serial
uint16 bt_position
uint16 tdc_data
uint16 tac_data
uint16 pdc_data
uint16[22] pac_data
uint16[19] electrode_data
""",
    BIOTAC_TIME: """
builtin_interfaces/Time frame_start_time
builtin_interfaces/Time frame_end_time
uint32 tdc_ns_offset
uint32 tac_ns_offset
uint32 pdc_ns_offset
uint32[22] pac_ns_offset
uint32[19] electrode_ns_offset
""",
    BIOTAC_HAND: """
std_msgs/Header header
string hand_id
biotac_sensors/BioTacData[] bt_data
biotac_sensors/BioTacTime bt_time
""",
}


class Ros2TypeError(ValueError):
    """A payload that is not valid CDR of the expected ROS 2 type."""


@cache
def typestore() -> Any:
    """ROS 2 Jazzy's types plus the BioTac messages (built once)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict = {}
    for name, text in BIOTAC_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def msg(typename: str, **fields: Any) -> Any:
    """A message object of `typename` (e.g. geometry_msgs/msg/Twist) from its fields."""
    return typestore().types[typename](**fields)


def encode(message: Any, typename: str) -> bytes:
    """CDR (little endian, with the 4-byte encapsulation header) of `message`."""
    return bytes(typestore().serialize_cdr(message, typename))


def decode(payload: bytes, typename: str) -> Any:
    """The message in a CDR payload; Ros2TypeError naming the type when it is not one."""
    try:
        return typestore().deserialize_cdr(payload, typename)
    except Exception as err:  # rosbags raises struct, index and its own errors alike
        raise Ros2TypeError(f"not a CDR {typename}: {type(err).__name__}: {err}") from None


def type_hash(typename: str) -> str:
    """RIHS01_<sha256> of `typename` (REP-2016), as rmw_zenoh puts it in keys and tokens."""
    return typestore().hash_rihs01(typename)


def dds_name(typename: str) -> str:
    """The DDS type name rmw_zenoh uses: `std_msgs/msg/String` -> `std_msgs::msg::dds_::String_`."""
    package, kind, name = typename.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def time_msg(ns: int) -> Any:
    """builtin_interfaces/Time of a nanosecond stamp (int32 seconds: before 2038-01-19)."""
    sec, nanosec = divmod(ns, 1_000_000_000)
    if not -(2**31) <= sec < 2**31:
        raise Ros2TypeError(f"stamp {ns} ns does not fit builtin_interfaces/Time (int32 seconds)")
    return msg("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)


def time_ns(stamp: Any) -> int:
    """Nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
