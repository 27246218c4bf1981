"""The Zenoh plumbing every slipguard service stands on (docs/design.md §3-4).

- keys: every key expression under `slipguard/<rig>` and the message type of each stream;
- config: zenoh.Config with explicit endpoints and multicast off; bus options for processes;
- shell: ServiceShell (session, liveliness, strict subscriptions, health, shutdown);
- health: the Health reply message and counters;
- router: a zenoh router process (no zenohd here); service_main: what every service's command
  has in common (bus options, the stack config, the loop).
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
