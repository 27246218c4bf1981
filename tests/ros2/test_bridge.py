"""The bridge: its pure core, then the real `slipguard ros2-bridge` process between a plain zenoh
client playing a BioTac driver (CDR BioTacHand at 100 Hz, rmw_zenoh attachments) and a servo
(reads TwistStamped), with the arm's allowed twists on the slipguard bus."""

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh
from test_ros2_types import FINGERS, biotac_hand

from slipguard.bus import Keys, endpoint, free_ports, zenoh_config
from slipguard.bus.health import Health
from slipguard.messages import (
    ArmState,
    BioTacFrame,
    SensorBaseline,
    VelocityCommand,
    decode,
    encode,
)
from slipguard.ros2 import types as t
from slipguard.ros2.bridge import BridgeCore, gid_of
from slipguard.ros2.graph import Ros2FormatError, decode_attachment, encode_attachment, topic_key

GID = bytes(range(16))
WAIT_S = 60.0  # generous: a busy machine imports slowly; never a timed assertion


def hand_bytes(ns: int, fingers=FINGERS, frame_id: str = "left_hand") -> bytes:
    return t.encode(biotac_hand(ns, frame_id, "left", fingers), t.BIOTAC_HAND)


def pose_bytes(ns: int, xyz) -> bytes:
    p = t.msg(
        "geometry_msgs/msg/Pose",
        position=t.msg("geometry_msgs/msg/Point", x=xyz[0], y=xyz[1], z=xyz[2]),
        orientation=t.msg("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0),
    )
    header = t.msg("std_msgs/msg/Header", stamp=t.time_msg(ns), frame_id="world")
    return t.encode(t.msg(t.POSE_STAMPED, header=header, pose=p), t.POSE_STAMPED)


def test_a_hand_becomes_one_frame_per_finger_with_stamp_frame_id_seq_and_serial():
    core = BridgeCore(["index", "thumb"], "base_link", GID)
    out = core.on_hand(hand_bytes(1_000_000_007), encode_attachment(41, 0, GID))
    assert [f for f, _ in out] == ["index", "thumb"]
    index = out[0][1]
    assert (index.seq, index.stamp_ns, index.sensor_id, index.serial) == (
        41, 1_000_000_007, "left_hand", "BT-0123")  # fmt: skip
    assert index.electrodes == FINGERS[0][6] and index.pac == FINGERS[0][5]
    assert (index.tdc, index.tac, index.pdc) == FINGERS[0][2:5]


def test_a_sensor_without_a_finger_or_out_of_range_counts_is_refused_by_name():
    with pytest.raises(Ros2FormatError, match="bt_position 1: \\[bridge\\] positions names 1"):
        BridgeCore(["index"], "base_link", GID).on_hand(hand_bytes(0), None)
    fingers = [FINGERS[0][:5] + ([4096] * 22, FINGERS[0][6])]  # over the 12-bit ADC
    with pytest.raises(Ros2FormatError, match="BioTacFrame from ROS 2"):
        BridgeCore(["index"], "base_link", GID).on_hand(hand_bytes(0, fingers), None)


def test_the_arms_twist_becomes_a_twist_stamped_capped_once_more():
    core = BridgeCore(["index"], "base_link", GID)
    cmd = VelocityCommand(seq=3, stamp_ns=30_000_000, linear=[0.0, 0.0, 0.02],
                          angular=[0.0, 0.1, 0.0], mode="stabilize")  # fmt: skip
    payload, att = core.on_command(cmd, now_ns=123)
    twist = t.decode(payload, t.TWIST_STAMPED)
    assert (twist.twist.linear.z, twist.twist.angular.y) == (0.02, 0.1)
    assert twist.header.frame_id == "base_link" and t.time_ns(twist.header.stamp) == 30_000_000
    assert decode_attachment(att) == (1, 123, GID) and core.capped == 0
    forged = VelocityCommand(seq=4, stamp_ns=0, linear=[3.0, 4.0, 0.0], angular=[0.0, 0.0, 9.0])
    out = t.decode(core.on_command(forged, 124)[0], t.TWIST_STAMPED).twist
    assert np.hypot(out.linear.x, out.linear.y) == pytest.approx(0.25)  # ISO 10218-1
    assert (out.linear.x / out.linear.y, out.angular.z) == (pytest.approx(0.75), 1.0)
    assert core.capped == 2


def test_poses_give_the_tip_velocity():
    core = BridgeCore(["index"], "base_link", GID)
    first = core.on_pose(pose_bytes(1_000_000_000, (0.1, 0.2, 0.3)), None)
    second = core.on_pose(pose_bytes(1_010_000_000, (0.1, 0.2, 0.2999)), None)
    assert first.tip_velocity == [0.0, 0.0, 0.0]
    assert np.allclose(second.tip_velocity, [0.0, 0.0, -0.01])
    assert second.tip_orientation == [0.0, 0.0, 0.0, 1.0]
    assert gid_of("zid", 11) != gid_of("zid", 12) and len(gid_of("zid", 11)) == 16


# --- the real bridge process ------------------------------------------------------------------
class Collected:
    """Samples received on a key: (payload, attachment) pairs, thread-safe."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.items: list[tuple[bytes, bytes | None]] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, s: zenoh.Sample) -> None:
        with self._lock:
            att = None if s.attachment is None else s.attachment.to_bytes()
            self.items.append((s.payload.to_bytes(), att))

    def wait(self, n: int) -> list[tuple[bytes, bytes | None]]:
        end = time.monotonic() + WAIT_S
        while time.monotonic() < end:
            with self._lock:
                if len(self.items) >= n:
                    return list(self.items)
            time.sleep(0.02)
        raise AssertionError(f"only {len(self.items)} of {n} samples arrived")


@pytest.mark.stack
def test_the_bridge_process_between_a_ros2_driver_and_a_servo(tmp_path):
    (port,) = free_ports(1)
    ep = endpoint(port)
    bridge = subprocess.Popen(
        [sys.executable, "-m", "slipguard", "ros2-bridge", "--rig", "ros", "--listen", ep,
         "--pose-topic", "ee_pose"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    keys = Keys.for_rig("ros")
    conf = zenoh_config("peer", listen=(), connect=(ep,))  # a peer keeps dialling: no timeout
    try:
        with zenoh.open(conf) as session:
            alive = wait_for_tokens(session, 4)  # node, BioTacHand in, TwistStamped out, pose
            frames = Collected(session, keys.bridge_frame("index"))
            states = Collected(session, keys.bridge_arm_state())
            twists = Collected(session, topic_key(0, "servo_node/delta_twist_cmds",
                                                  t.TWIST_STAMPED))  # fmt: skip
            hand_key = topic_key(0, "biotac_pub", t.BIOTAC_HAND)
            one = [FINGERS[0][:1] + (0,) + FINGERS[0][2:]]  # one finger at position 0
            for i in range(100):  # one second of a 100 Hz driver
                session.put(hand_key, hand_bytes(5_000_000_000 + i * 10_000_000, one),
                            attachment=encode_attachment(i, time.time_ns(), GID))  # fmt: skip
                time.sleep(0.01)
            session.put(hand_key, b"\x00\x01\x00\x00garbage")  # refused, counted; no crash
            session.put(topic_key(0, "ee_pose", t.POSE_STAMPED), pose_bytes(1, (0.0, 0.0, 0.4)))
            got = [decode(BioTacFrame, p) for p, _ in frames.wait(100)]
            assert [f.seq for f in got] == list(range(100))
            assert got[-1].stamp_ns == 5_990_000_000 and got[-1].sensor_id == "left_hand"
            assert decode(ArmState, states.wait(1)[0][0]).tip_position == [0.0, 0.0, 0.4]
            for k in range(3):
                session.put(
                    keys.arm_twist("index"),
                    encode(
                        VelocityCommand(
                            seq=k,
                            stamp_ns=k * 10_000_000,
                            linear=[0.0, 0.0, 0.01 * k],
                            mode="track",
                        )
                    ),
                )
                twists.wait(k + 1)  # newest wins: one at a time, or the older are superseded
            out = twists.wait(3)
            assert [t.decode(p, t.TWIST_STAMPED).twist.linear.z for p, _ in out] == [
                0.0, 0.01, 0.02]  # fmt: skip
            assert [decode_attachment(a)[0] for _, a in out] == [1, 2, 3]
            health = decode(
                Health,
                next(iter(session.get(keys.health("bridge"), timeout=10.0))).ok.payload.to_bytes(),
            )
            assert health.keys[hand_key].rejected == 1 and health.keys[hand_key].received == 100
    finally:
        bridge.terminate()
        log = bridge.communicate(timeout=30)[0]
    assert bridge.returncode == 0, log
    assert any("@ros2_lv/0/" in k and "/NN/%/%/slipguard_bridge" in k for k in alive), alive
    assert any("/MS/%/%/slipguard_bridge/%biotac_pub/biotac_sensors::msg::dds_::BioTacHand_/"
               in k for k in alive), alive  # fmt: skip
    assert "rejected payload on 0/biotac_pub/" in log


def wait_for_tokens(session: zenoh.Session, n: int) -> list[str]:
    """The bridge's ROS 2 graph tokens, once it has declared them (it may import for long)."""
    end = time.monotonic() + WAIT_S
    while time.monotonic() < end:
        keys = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/**", timeout=2.0)
                if r.ok is not None]  # fmt: skip
        if len(keys) >= n:
            return keys
        time.sleep(0.2)
    raise AssertionError("the bridge declared no ROS 2 liveliness tokens")


@pytest.mark.stack
def test_the_sensor_takes_a_ros2_drivers_frames_through_the_bridge():
    """Router (this test's session) + bridge + `slipguard sensor --source ros2` as clients:
    a ROS 2 driver's hands become the sensor's frames and its rest baseline."""
    (port,) = free_ports(1)
    ep = endpoint(port)
    keys = Keys.for_rig("ros2s")
    with zenoh.open(zenoh_config("router", listen=(ep,), connect=())) as session:
        bus = ["--rig", "ros2s", "--mode", "client", "--connect", ep, "--no-listen"]
        procs = [subprocess.Popen([sys.executable, "-m", "slipguard", *cmd, *bus],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                 for cmd in (["ros2-bridge", "--pose-topic", ""],
                             ["sensor", "--source", "ros2"])]  # fmt: skip
        try:
            frames = Collected(session, keys.frame("index"))
            wait_for_tokens(session, 3)  # the bridge: node, hand in, twist out
            wait_alive(session, keys.alive("sensor"))
            hand_key = topic_key(0, "biotac_pub", t.BIOTAC_HAND)
            one = [FINGERS[0][:1] + (0,) + FINGERS[0][2:]]
            for i in range(40):
                session.put(hand_key, hand_bytes(7_000_000_000 + i * 10_000_000, one),
                            attachment=encode_attachment(i, time.time_ns(), GID))  # fmt: skip
                time.sleep(0.01)
            got = [decode(BioTacFrame, p) for p, _ in frames.wait(40)]
            replies = list(session.get(keys.baseline("index"), timeout=10.0))
            baseline = decode(SensorBaseline, replies[0].ok.payload.to_bytes())
        finally:
            for p in procs:
                p.terminate()
            logs = [p.communicate(timeout=30)[0] for p in procs]
    assert [f.seq for f in got] == list(range(40)) and got[0].serial == "BT-0123"
    assert baseline.frames == 20 and baseline.values[:19] == [float(v) for v in FINGERS[0][6]]
    assert all(p.returncode == 0 for p in procs), logs


def wait_alive(session: zenoh.Session, key: str) -> None:
    end = time.monotonic() + WAIT_S
    while time.monotonic() < end:
        if any(r.ok is not None for r in session.liveliness().get(key, timeout=2.0)):
            return
        time.sleep(0.2)
    raise AssertionError(f"no liveliness token on {key}")
