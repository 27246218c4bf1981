"""`slipguard ros2-bridge`: a ROS 2 graph on rmw_zenoh and the slipguard bus, one zenoh session.

In: a BioTac driver's `biotac_sensors/BioTacHand` (BIOTAC_TOPIC), the arm's end-effector
`geometry_msgs/PoseStamped` (POSE_TOPIC). Out on the slipguard bus: `<prefix>/bridge/<finger>/
frame` (BioTacFrame, one per finger by bt_position) and `<prefix>/bridge/arm/state` (ArmState).
The arm's allowed twist `<prefix>/arm/<finger>/twist` (the arm service with `backend = "ros2"`,
after its limits: never the controller's raw command) goes out as `geometry_msgs/TwistStamped`
on TWIST_TOPIC, capped once more, for MoveIt Servo or a ros2_control velocity controller.
Keys, attachments and the liveliness tokens that make `ros2 node list` / `ros2 topic list`
see the bridge follow rmw_zenoh's design document (docs/ros2.md). Connect it to the router the
ROS 2 side uses (rmw_zenohd listens on tcp/localhost:7447): `--connect tcp/localhost:7447`.
Settings: the [bridge] section of the stack config (topics, domain, finger per bt_position).
"""

from __future__ import annotations

import argparse
import logging
import time

from slipguard.bus.service_main import add_service_parser, run_service, service_main, stack_config
from slipguard.bus.shell import ServiceShell
from slipguard.config.stack import StackConfig, inbox_capacity
from slipguard.messages import VelocityCommand
from slipguard.ros2.bridge import BridgeCore, gid_of
from slipguard.ros2.graph import Node, topic_key
from slipguard.ros2.types import BIOTAC_HAND, POSE_STAMPED, TWIST_STAMPED

log = logging.getLogger("slipguard.bridge")
HAND_ID, TWIST_ID, POSE_ID = 10, 11, 12  # entity ids of the node's subscription/publishers


class BridgeService:
    """The bridge's shell around BridgeCore."""

    def __init__(self, shell: ServiceShell, config: StackConfig) -> None:
        b = config.bridge
        self.shell, self.keys, self.finger = shell, shell.keys, b.finger
        zid = str(shell.session.zid())
        self.core = BridgeCore(b.positions, b.twist_frame, gid_of(zid, TWIST_ID),
                               b.max_speed_m_s, b.max_angular_rad_s)  # fmt: skip
        node = Node(b.domain_id, zid, b.node, b.namespace)
        key = {t: topic_key(b.domain_id, topic, t, b.namespace)
               for t, topic in ((BIOTAC_HAND, b.biotac_topic), (TWIST_STAMPED, b.twist_topic),
                                (POSE_STAMPED, b.pose_topic)) if topic}  # fmt: skip
        self.twist_key = key[TWIST_STAMPED]
        cap = inbox_capacity(config.clock)
        shell.subscribe_raw(key[BIOTAC_HAND], self.on_hand, capacity=cap)
        # newest wins in either clock: the robot never works through a backlog of twists
        shell.subscribe(self.keys.arm_twist(b.finger), VelocityCommand, self.on_command,
                        capacity=cap, latest=True)  # fmt: skip
        tokens = [node.token(),
                  node.endpoint_token(HAND_ID, "MS", b.biotac_topic, BIOTAC_HAND),
                  node.endpoint_token(TWIST_ID, "MP", b.twist_topic, TWIST_STAMPED)]  # fmt: skip
        if POSE_STAMPED in key:
            shell.subscribe_raw(key[POSE_STAMPED], self.on_pose, capacity=cap, latest=True)
            tokens.append(node.endpoint_token(POSE_ID, "MS", b.pose_topic, POSE_STAMPED))
        for token in tokens:
            shell.declare_token(token)
        log.info("bridging %s", ", ".join(key.values()))

    def on_hand(self, _key: str, payload: bytes, attachment: bytes | None) -> None:
        for finger, frame in self.core.on_hand(payload, attachment):
            self.shell.publish(self.keys.bridge_frame(finger), frame)

    def on_pose(self, _key: str, payload: bytes, attachment: bytes | None) -> None:
        self.shell.publish(self.keys.bridge_arm_state(), self.core.on_pose(payload, attachment))

    def on_command(self, cmd: VelocityCommand) -> None:
        capped = self.core.capped
        payload, attachment = self.core.on_command(cmd, time.time_ns())
        self.shell.publish_raw(self.twist_key, payload, attachment)
        if self.core.capped > capped:
            self.shell.counters.add(self.keys.arm_twist(self.finger), "limited")


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard ros2-bridge`."""
    p = add_service_parser(sub, "ros2-bridge", help="bridge a ROS 2 graph (rmw_zenoh) and the bus",
                           description=__doc__.split("\n\n", 1)[1])  # fmt: skip
    p.set_defaults(run=_run, name="bridge")  # its keys and health: <prefix>/bridge/...
    p.add_argument("--biotac-topic", help="BioTacHand topic in (default biotac_pub)")
    p.add_argument("--twist-topic", help="TwistStamped topic out")
    p.add_argument("--pose-topic", help="PoseStamped topic in ('' = none)")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default 0)")


def _run(args: argparse.Namespace) -> int:
    flags = {k: getattr(args, k) for k in ("biotac_topic", "twist_topic", "pose_topic",
                                           "domain_id")}  # fmt: skip
    return run_service(args, stack_config(args, "bridge", **flags), BridgeService)


if __name__ == "__main__":
    raise SystemExit(service_main(add_subcommand))
