"""The Zenoh plumbing every slipguard service stands on (DESIGN §3-4).

- keys: every key expression under `slipguard/<rig>` and the message type of each stream;
- config: zenoh.Config with explicit endpoints and multicast off; bus options for processes;
- shell: ServiceShell (session, liveliness, strict subscriptions, health, shutdown);
- health: the Health reply message and counters;
- heartbeat, router: a demo service and a zenoh router process (no zenohd here).
"""

from slipguard.bus.config import (
    BusConfig,
    BusConfigError,
    add_bus_arguments,
    endpoint,
    free_ports,
    zenoh_config,
)
from slipguard.bus.health import Health, KeyCounters
from slipguard.bus.keys import KeyExprError, Keys, message_type, prefix_for
from slipguard.bus.shell import BusConnectError, QueryReply, QueryRequest, ServiceShell

__all__ = [
    "BusConfig",
    "BusConfigError",
    "BusConnectError",
    "Health",
    "KeyCounters",
    "KeyExprError",
    "Keys",
    "QueryReply",
    "QueryRequest",
    "ServiceShell",
    "add_bus_arguments",
    "endpoint",
    "free_ports",
    "message_type",
    "prefix_for",
    "zenoh_config",
]
