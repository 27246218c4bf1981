"""ROS 2 CDR of every message the bridge uses, byte for byte against the layout of the CDR
spec (XCDR1, little endian, alignment from the end of the 4-byte encapsulation header), which
this file packs by hand with `struct`: an oracle independent of rosbags, which the bridge uses.
Type hashes against rmw_zenoh's design document and properties of the decoder."""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slipguard.ros2 import types as t

HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation


class Cdr:
    """A little-endian CDR body written field by field, aligned as the spec says."""

    def __init__(self) -> None:
        self.body = b""

    def put(self, fmt: str, *values) -> "Cdr":
        size = struct.calcsize("<" + fmt[-1])
        self.body += b"\0" * (-len(self.body) % size)
        self.body += struct.pack("<" + fmt, *values)
        return self

    def string(self, s: str) -> "Cdr":
        self.put("I", len(s.encode()) + 1)
        self.body += s.encode() + b"\0"
        return self

    def header(self, ns: int, frame_id: str) -> "Cdr":
        return self.put("iI", ns // 10**9, ns % 10**9).string(frame_id)

    def bytes(self) -> bytes:
        return HEADER + self.body


def test_std_msgs_string_and_its_hash_are_those_of_the_rmw_zenoh_design_document():
    assert t.encode(t.msg("std_msgs/msg/String", data="hello"), "std_msgs/msg/String") == (
        Cdr().string("hello").bytes()
    )
    assert t.type_hash("std_msgs/msg/String") == (  # docs/design.md's `chatter` key
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    )
    assert t.dds_name("std_msgs/msg/String") == "std_msgs::msg::dds_::String_"


def test_twist_stamped_is_byte_exact():
    m = t.msg(
        t.TWIST_STAMPED,
        header=t.msg(
            "std_msgs/msg/Header", stamp=t.time_msg(1_700_000_000_123_456_789), frame_id="base_link"
        ),
        twist=t.msg(
            "geometry_msgs/msg/Twist",
            linear=t.msg("geometry_msgs/msg/Vector3", x=0.01, y=-0.02, z=0.5),
            angular=t.msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=-1.0),
        ),
    )
    want = Cdr().header(1_700_000_000_123_456_789, "base_link")
    want.put("6d", 0.01, -0.02, 0.5, 0.0, 0.0, -1.0)
    assert t.encode(m, t.TWIST_STAMPED) == want.bytes()


def test_pose_stamped_is_byte_exact():
    raw = Cdr().header(5_000_000_007, "world").put("7d", 0.1, 0.2, 0.3, 0.0, 0.0, 0.6, 0.8)
    pose = t.decode(raw.bytes(), t.POSE_STAMPED)
    assert t.time_ns(pose.header.stamp) == 5_000_000_007 and pose.header.frame_id == "world"
    assert (pose.pose.position.z, pose.pose.orientation.w) == (0.3, 0.8)
    assert t.encode(pose, t.POSE_STAMPED) == raw.bytes()


def hand_cdr(ns: int, frame_id: str, hand_id: str, fingers: list[tuple]) -> bytes:
    """BioTacHand as the spec lays it out; fingers: (serial, position, tdc, tac, pdc, pac, e)."""
    c = Cdr().header(ns, frame_id).string(hand_id).put("I", len(fingers))
    for serial, pos, tdc, tac, pdc, pac, e in fingers:
        c.string(serial).put("4H", pos, tdc, tac, pdc).put("22H", *pac).put("19H", *e)
    c.put("iI", 1, 2).put("iI", 3, 4).put("3I", 5, 6, 7)
    return c.put("22I", *range(22)).put("19I", *range(19)).bytes()


def biotac_hand(ns: int, frame_id: str, hand_id: str, fingers: list[tuple]):
    data = [t.msg(t.BIOTAC_DATA, bt_serial=s, bt_position=p, tdc_data=tdc, tac_data=tac,
                  pdc_data=pdc, pac_data=np.array(pac, np.uint16),
                  electrode_data=np.array(e, np.uint16))
            for s, p, tdc, tac, pdc, pac, e in fingers]  # fmt: skip
    time = t.msg(t.BIOTAC_TIME, frame_start_time=t.msg("builtin_interfaces/msg/Time", sec=1,
                 nanosec=2), frame_end_time=t.msg("builtin_interfaces/msg/Time", sec=3,
                 nanosec=4), tdc_ns_offset=5, tac_ns_offset=6, pdc_ns_offset=7,
                 pac_ns_offset=np.arange(22, dtype=np.uint32),
                 electrode_ns_offset=np.arange(19, dtype=np.uint32))  # fmt: skip
    header = t.msg("std_msgs/msg/Header", stamp=t.time_msg(ns), frame_id=frame_id)
    return t.msg(t.BIOTAC_HAND, header=header, hand_id=hand_id, bt_data=data, bt_time=time)


FINGERS = [("BT-0123", 0, 2500, 2010, 2100, list(range(2000, 2022)), list(range(3000, 3019))),
           ("odd", 1, 1, 2, 3, [4095] * 22, [0] * 19)]  # fmt: skip


@pytest.mark.parametrize("serials", [("BT-0123", "odd"), ("", "a"), ("xyz", "")])
def test_biotac_hand_is_byte_exact_whatever_the_string_padding(serials):
    fingers = [(s, *rest) for s, (_, *rest) in zip(serials, FINGERS, strict=True)]
    want = hand_cdr(1_000_000_123, "hand_frame", "left", fingers)
    assert (
        t.encode(biotac_hand(1_000_000_123, "hand_frame", "left", fingers), t.BIOTAC_HAND) == want
    )
    back = t.decode(want, t.BIOTAC_HAND)
    assert [d.bt_serial for d in back.bt_data] == list(serials)
    assert back.bt_data[0].electrode_data.tolist() == FINGERS[0][6]


def test_the_biotac_types_have_their_own_stable_hashes():
    hashes = {n: t.type_hash(n) for n in (t.BIOTAC_HAND, t.BIOTAC_DATA, t.BIOTAC_TIME)}
    assert all(h.startswith("RIHS01_") and len(h) == 7 + 64 for h in hashes.values())
    assert len(set(hashes.values())) == 3
    assert t.dds_name(t.BIOTAC_HAND) == "biotac_sensors::msg::dds_::BioTacHand_"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_any_bytes_decode_to_a_hand_or_raise_one_named_error(data):
    try:
        t.decode(data, t.BIOTAC_HAND)
    except t.Ros2TypeError as err:
        assert "not a CDR biotac_sensors/msg/BioTacHand" in str(err)


@settings(max_examples=100, deadline=None)
@given(
    st.integers(0, 2**31 * 10**9 - 1),
    st.text(max_size=20),
    st.lists(st.integers(0, 65535), min_size=41, max_size=41),
)
def test_a_hand_survives_encode_and_decode(ns, frame_id, values):
    fingers = [("s", 0, values[0], values[1], values[2], values[:22], values[22:])]
    raw = t.encode(biotac_hand(ns, frame_id, "h", fingers), t.BIOTAC_HAND)
    back = t.decode(raw, t.BIOTAC_HAND)
    assert t.time_ns(back.header.stamp) == ns and back.header.frame_id == frame_id
    assert back.bt_data[0].pac_data.tolist() == values[:22]
    assert t.encode(back, t.BIOTAC_HAND) == raw


def test_a_stamp_past_2038_is_refused_by_name_not_wrapped():
    t.time_msg(2**31 * 10**9 - 1)
    with pytest.raises(t.Ros2TypeError, match="int32 seconds"):
        t.time_msg(2**31 * 10**9)
