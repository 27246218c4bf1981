"""What rmw_zenoh puts on Zenoh besides the payload (ros2/rmw_zenoh, docs/design.md): topic key
expressions, the attachment of every sample, and the liveliness tokens that make `ros2 topic
list` and `ros2 node list` see an endpoint."""

from __future__ import annotations

import struct
from dataclasses import dataclass

from slipguard.ros2.types import dds_name, type_hash

LIVELINESS_PREFIX = "@ros2_lv"  # a hermetic namespace: `*` and `**` never match it
GID_SIZE = 16
_ATTACHMENT = struct.Struct(f"<qqB{GID_SIZE}s")  # seq, source ns, gid length, gid
# rmw_zenoh's compact QoS (qos_to_keyexpr): fields left empty where they equal its defaults;
# reliable, volatile, keep last 10, no deadline, lifespan or liveliness lease.
DEFAULT_QOS = "::,10:,:,:,,"
KINDS = ("NN", "MP", "MS", "SS", "SC")  # node, publisher, subscription, service server, client


class Ros2FormatError(ValueError):
    """An attachment, name or key that is not in rmw_zenoh's format."""


def qualified(topic: str, namespace: str = "") -> str:
    """The fully qualified name without its leading slash: ("chatter", "/robot1") ->
    "robot1/chatter"; an absolute topic ignores the namespace."""
    if not topic or topic.endswith("/") or "//" in topic:
        raise Ros2FormatError(f"ROS 2 topic name {topic!r}: empty, or an empty name part")
    if topic.startswith("/"):
        return topic[1:]
    ns = namespace.strip("/")
    return f"{ns}/{topic}" if ns else topic


def topic_key(domain: int, topic: str, typename: str, namespace: str = "") -> str:
    """`<domain_id>/<fully_qualified_name>/<type_name>/<type_hash>` of a topic."""
    return f"{domain}/{qualified(topic, namespace)}/{dds_name(typename)}/{type_hash(typename)}"


def mangle(name: str) -> str:
    """A name in a liveliness token: each `/` becomes `%` (an empty one is `%`)."""
    return name.replace("/", "%") or "%"


@dataclass(frozen=True)
class Node:
    """A ROS 2 node as the graph sees it: domain, session (zenoh id), node id, name."""

    domain: int
    zid: str
    name: str
    namespace: str = ""
    node_id: int = 0
    enclave: str = ""

    def _head(self, entity_id: int, kind: str) -> str:
        ns = mangle("/" + self.namespace.strip("/")) if self.namespace.strip("/") else "%"
        return (f"{LIVELINESS_PREFIX}/{self.domain}/{self.zid}/{self.node_id}/{entity_id}/"
                f"{kind}/{mangle(self.enclave)}/{ns}/{self.name}")  # fmt: skip

    def token(self) -> str:
        """The node's own token (kind NN, entity id = node id)."""
        return self._head(self.node_id, "NN")

    def endpoint_token(
        self, entity_id: int, kind: str, topic: str, typename: str, qos: str = DEFAULT_QOS
    ) -> str:
        """A publisher's (MP) or subscription's (MS) token on `topic`."""
        if kind not in KINDS[1:]:
            raise Ros2FormatError(f"entity kind {kind!r}; expected one of {KINDS[1:]}")
        name = mangle("/" + qualified(topic, self.namespace))
        return (f"{self._head(entity_id, kind)}/{name}/{dds_name(typename)}/"
                f"{type_hash(typename)}/{qos}")  # fmt: skip


def encode_attachment(seq: int, source_ns: int, gid: bytes) -> bytes:
    """Sequence number and source time (little-endian int64), then the gid with its length."""
    if len(gid) != GID_SIZE:
        raise Ros2FormatError(f"publisher gid of {len(gid)} bytes; rmw_zenoh's are {GID_SIZE}")
    return _ATTACHMENT.pack(seq, source_ns, GID_SIZE, gid)


def decode_attachment(data: bytes | None) -> tuple[int, int, bytes]:
    """(sequence number, source ns, gid) of an rmw_zenoh attachment."""
    if data is None or len(data) != _ATTACHMENT.size:
        got = "none" if data is None else f"{len(data)} bytes"
        raise Ros2FormatError(f"rmw_zenoh attachment of {got}; expected {_ATTACHMENT.size}")
    seq, ns, n, gid = _ATTACHMENT.unpack(data)
    if n != GID_SIZE:
        raise Ros2FormatError(f"attachment gid length {n}; expected {GID_SIZE}")
    return seq, ns, gid
