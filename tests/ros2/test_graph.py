"""rmw_zenoh's key expressions, liveliness tokens and attachment, against the examples of its
design document (ros2/rmw_zenoh, docs/design.md: demo_nodes_cpp's talker and listener)."""

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from slipguard.ros2.graph import (
    Node,
    Ros2FormatError,
    decode_attachment,
    encode_attachment,
    mangle,
    qualified,
    topic_key,
)

STRING = "std_msgs/msg/String"
HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


def test_topic_keys_of_the_design_document():
    assert topic_key(0, "chatter", STRING) == f"0/chatter/std_msgs::msg::dds_::String_/{HASH}"
    assert topic_key(0, "chatter", STRING, "/robot1") == (
        f"0/robot1/chatter/std_msgs::msg::dds_::String_/{HASH}"
    )
    assert topic_key(3, "/abs/topic", STRING, "/ignored").startswith("3/abs/topic/")


def test_liveliness_tokens_of_the_design_document():
    listener = Node(2, "aac3178e146ba6f1fc6e6a4085e77f21", "listener")
    assert listener.token() == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    assert listener.endpoint_token(10, "MS", "chatter", STRING) == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
        f"std_msgs::msg::dds_::String_/{HASH}/::,10:,:,:,,"
    )
    talker = Node(2, "8b20917502ee955ac4476e0266340d5c", "talker")
    assert talker.endpoint_token(10, "MP", "chatter", STRING, qos="::,7:,:,:,,") == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        f"std_msgs::msg::dds_::String_/{HASH}/::,7:,:,:,,"
    )


def test_a_namespace_is_mangled_in_tokens():
    node = Node(0, "ab" * 16, "bridge", namespace="/lab/rig1")
    assert node.token().endswith("/NN/%/%lab%rig1/bridge")
    assert "/bridge/%lab%rig1%chatter/" in node.endpoint_token(1, "MS", "chatter", STRING)
    assert mangle("") == "%"


def test_bad_names_and_kinds_are_refused():
    for bad in ("", "a//b", "trailing/"):
        with pytest.raises(Ros2FormatError, match="ROS 2 topic name"):
            qualified(bad)
    with pytest.raises(Ros2FormatError, match="entity kind 'NN'"):
        Node(0, "z", "n").endpoint_token(1, "NN", "t", STRING)


def test_the_attachment_layout():
    gid = bytes(range(16))
    raw = encode_attachment(7, 1_700_000_000_000_000_001, gid)
    assert (
        raw == struct.pack("<q", 7) + struct.pack("<q", 1_700_000_000_000_000_001) + b"\x10" + gid
    )
    assert decode_attachment(raw) == (7, 1_700_000_000_000_000_001, gid)


@given(
    st.integers(-(2**63), 2**63 - 1),
    st.integers(-(2**63), 2**63 - 1),
    st.binary(min_size=16, max_size=16),
)
def test_attachments_round_trip(seq, ns, gid):
    assert decode_attachment(encode_attachment(seq, ns, gid)) == (seq, ns, gid)


@given(st.one_of(st.none(), st.binary(max_size=64)))
def test_any_other_attachment_is_one_named_error(data):
    if data is not None and len(data) == 33 and data[16] == 16:
        assert decode_attachment(data)[0] == struct.unpack("<q", data[:8])[0]
        return
    with pytest.raises(Ros2FormatError, match="attachment"):
        decode_attachment(data)
