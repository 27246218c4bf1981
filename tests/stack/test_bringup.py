"""Bring-up on a busy machine: nothing fails because a process is slow to start.

A service that takes longer than a client's 10 s connect timeout to open its session (as a
service importing scipy on a loaded 2-core machine does) still comes up through `stack_up`, in
the peer mesh and behind a router; a client of a router that starts late waits for it.
"""

from __future__ import annotations

import io
import threading
import time

import msgspec
import pytest
import zenoh

from slipguard.bus.config import DEFAULT_CONNECT_TIMEOUT_MS, endpoint, free_ports, zenoh_config
from slipguard.bus.keys import Keys
from slipguard.stack.bringup import stack_up
from slipguard.stack.launcher import HEARTBEAT_STACK, Stack, plan_stack

pytestmark = pytest.mark.stack

SLOW_S = DEFAULT_CONNECT_TIMEOUT_MS / 1e3 + 2  # longer than a client would wait at open
WAIT_S = 120.0  # generous bound of a wait (never a timed assertion)
# The heartbeat service, started only after SLOW_S (python -c CODE <bus options>).
SLOW = (
    f"import runpy, sys, time; time.sleep({SLOW_S:g}); sys.argv[0] = 'heartbeat'; "
    "runpy.run_module('slipguard.testing.heartbeat', run_name='__main__')"
)


def slow_first_stack() -> Stack:
    """The heartbeat stack whose first service (the one a client would dial) starts late."""
    first, *rest = HEARTBEAT_STACK.service
    slow = msgspec.structs.replace(first, args=["-c", SLOW, "--rate", "10"])
    return Stack([slow, *rest])


def frames_seen(session: zenoh.Session, keys: Keys, name: str, wait_s: float = 30.0) -> int:
    """Heartbeat frames of service `name` seen on `session` within `wait_s` (stops at 3)."""
    got: list[int] = []
    sub = session.declare_subscriber(keys.frame(name), lambda s: got.append(1))
    deadline = time.monotonic() + wait_s
    while len(got) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    sub.undeclare()
    return len(got)


def test_a_first_service_slower_than_a_connect_timeout_still_comes_up_in_the_mesh():
    plan = plan_stack(slow_first_stack(), prefix="slipguard/slowmesh")
    out = io.StringIO()
    start = time.monotonic()
    with stack_up(plan, out=out) as (launcher, session):
        took = time.monotonic() - start
        alive = {str(r.ok.key_expr) for r in session.liveliness().get(Keys(plan.prefix).alive())}
        assert len(alive) == 3, alive
        assert frames_seen(session, Keys(plan.prefix), "hb1") == 3, out.getvalue()
    assert took >= SLOW_S  # it really waited past a client's connect timeout
    assert "waiting for hb1" in out.getvalue()  # and said who it was waiting for
    assert all(rc == 0 for rc in launcher.codes.values()), out.getvalue()


def test_services_behind_a_router_come_up_when_one_is_slow():
    plan = plan_stack(slow_first_stack(), prefix="slipguard/slowrouter", router=True)
    with stack_up(plan, out=io.StringIO()) as (launcher, session):
        assert frames_seen(session, Keys(plan.prefix), "hb1") == 3
    assert all(rc == 0 for rc in launcher.codes.values())


def test_a_routers_client_waits_for_a_router_that_starts_late():
    """The launcher gives router clients no connect limit (-1): they wait, retrying."""
    plan = plan_stack(HEARTBEAT_STACK, prefix="slipguard/late", router=True)
    client = next(n for n in plan.nodes if n.bus.mode == "client")
    (port,) = free_ports(1)
    conf = client.bus.with_(connect=(endpoint(port),)).zenoh()
    routers: list[zenoh.Session] = []

    def late_router() -> None:
        time.sleep(SLOW_S)
        routers.append(zenoh.open(zenoh_config("router", [endpoint(port)], [])))

    assert client.bus.connect_timeout_ms == -1  # what the launcher gives a router's client
    opened: list[float] = []

    def client_session() -> None:
        start = time.monotonic()
        with zenoh.open(conf):
            opened.append(time.monotonic() - start)

    router, dialler = threading.Thread(target=late_router), threading.Thread(target=client_session)
    router.start()
    dialler.start()
    try:
        dialler.join(SLOW_S + WAIT_S)  # a router that never came would leave it waiting
        assert opened and opened[0] >= SLOW_S * 0.9, opened  # it waited for the router
    finally:
        router.join()
        for r in routers:
            r.close()
