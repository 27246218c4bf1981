"""Loopback round-trip latency: raw zenoh (put -> subscriber -> put back) and through the shell.

`python -m slipguard.testing.rtt [--n 1000] [--router]` starts an echo process (spawn) and prints
p50/p90/p99 of the round trip in microseconds for a BioTac-frame-sized payload at 100 Hz: first
a bare zenoh callback echo, then a ServiceShell echo (strict decode, inbox, handler, encode),
and the shell/raw ratio of the medians.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import threading
import time

import numpy as np
import zenoh

from slipguard.bus.config import BusConfig, endpoint, free_ports, zenoh_config
from slipguard.bus.shell import ServiceShell
from slipguard.messages import BioTacFrame, encode
from slipguard.testing.heartbeat import rest_frame

PING, PONG = "bench/ping", "bench/pong"


def _raw_echo(ep: str, ready: mp.Event, done: mp.Event, client: bool) -> None:
    with zenoh.open(zenoh_config("client" if client else "peer", [], [ep])) as s:
        pub = s.declare_publisher(PONG, express=True)
        s.declare_subscriber(PING, lambda sample: pub.put(sample.payload))
        ready.set()
        done.wait()


def _shell_echo(ep: str, ready: mp.Event, done: mp.Event, client: bool) -> None:
    bus = BusConfig(name="echo", mode="client" if client else "peer", listen=(), connect=(ep,))
    with ServiceShell(bus) as shell:
        shell.subscribe(PING, BioTacFrame, lambda frame: shell.publish(PONG, frame))
        ready.set()
        shell.run(until=done.is_set)


def _router(ep: str, ready: mp.Event, done: mp.Event) -> None:
    with zenoh.open(zenoh_config("router", [ep], [])):
        ready.set()
        done.wait()


def round_trips(echo: str, n: int, period_s: float = 0.01, router: bool = False) -> np.ndarray:
    """Round-trip times (us) of `n` frames to an echo process of kind "raw" or "shell".

    Peer to peer by default; with `router`, both ends are clients of a router process.
    """
    ctx = mp.get_context("spawn")  # sessions are opened only after the child starts
    (port,) = free_ports(1)
    ep = endpoint(port)
    ready, done = ctx.Event(), ctx.Event()
    hub = None
    if router:
        hub_ready = ctx.Event()
        hub = ctx.Process(target=_router, args=(ep, hub_ready, done))
        hub.start()
        if not hub_ready.wait(30):
            raise TimeoutError("router process did not start")
    mode, listen, connect = ("client", [], [ep]) if router else ("peer", [ep], [])
    target = _raw_echo if echo == "raw" else _shell_echo
    child = ctx.Process(target=target, args=(ep, ready, done, router))
    with zenoh.open(zenoh_config(mode, listen, connect)) as s:
        child.start()
        got = threading.Event()
        s.declare_subscriber(PONG, lambda _sample: got.set())
        pub = s.declare_publisher(PING, express=True)
        payload = encode(rest_frame(0, 0))
        if not ready.wait(30):
            raise TimeoutError("echo process did not start")
        while not got.is_set():  # until the route exists both ways
            pub.put(payload)
            got.wait(0.05)
        rtt = []
        for _ in range(n):
            got.clear()
            t0 = time.perf_counter_ns()
            pub.put(payload)
            if got.wait(1.0):
                rtt.append(time.perf_counter_ns() - t0)
            time.sleep(period_s)
        done.set()
    child.join(10)
    if hub is not None:
        hub.join(10)
    return np.asarray(rtt, dtype=np.float64) / 1e3


def main(argv: list[str] | None = None) -> int:
    """Print the two latency rows and their ratio."""
    p = argparse.ArgumentParser(prog="python -m slipguard.testing.rtt", description=__doc__)
    p.add_argument("--n", type=int, default=1000, help="round trips per row")
    p.add_argument("--router", action="store_true", help="both ends clients of a router")
    args = p.parse_args(argv)
    medians = {}
    for echo in ("raw", "shell"):
        us = round_trips(echo, args.n, router=args.router)
        p50, p90, p99 = np.percentile(us, [50, 90, 99])
        medians[echo] = p50
        print(f"{echo:5s} n={us.size:5d}  p50 {p50:7.0f} us  p90 {p90:7.0f} us  p99 {p99:7.0f} us")
    print(f"shell/raw median ratio {medians['shell'] / medians['raw']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
