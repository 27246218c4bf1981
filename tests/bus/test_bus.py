"""The Zenoh plumbing: keys, session config, the service shell, over real loopback sessions.

Every session uses explicit tcp/127.0.0.1 endpoints with multicast scouting off; other processes
are started with spawn (multiprocessing) or as fresh interpreters (subprocess), never forked
after a session is open (docs/design.md §4).
"""

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgspec
import numpy as np
import pytest
import zenoh

from slipguard.bus import (
    BusConfig,
    BusConfigError,
    BusConnectError,
    Health,
    KeyExprError,
    Keys,
    ServiceShell,
    add_bus_arguments,
    endpoint,
    free_ports,
    message_type,
    zenoh_config,
)
from slipguard.messages import (
    ArmState,
    BioTacFrame,
    ContactState,
    SensorBaseline,
    VelocityCommand,
    decode,
    encode,
)
from slipguard.testing import heartbeat

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
WAIT_S = 30.0  # generous: the machine is shared and slow; no test asserts a duration


def spin_until(shell: ServiceShell, cond, timeout: float = WAIT_S) -> bool:
    """Run the shell's loop until `cond()` holds (True) or `timeout` passes (False)."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        shell.spin(0.05)
    return True


def answered(shell: ServiceShell, selector: str, payload=None) -> list:
    """Query until a reply comes or WAIT_S passes: readiness of the queryable and of its
    service's loop, not a fixed timeout (a query returns as soon as its replies are in)."""
    end = time.monotonic() + WAIT_S
    while True:
        replies = shell.query(selector, payload=payload, timeout=WAIT_S)
        if replies or time.monotonic() > end:
            return replies


def shell_of(bus: BusConfig) -> ServiceShell:
    """A shell that leaves pytest's signal handlers alone."""
    return ServiceShell(bus, handle_signals=False)


def probe(name: str = "probe") -> tuple[ServiceShell, str]:
    """An open shell listening on a fresh loopback port, and that endpoint."""
    for attempt in range(3):  # a just-freed port can be taken by someone's outgoing connection
        (port,) = free_ports(1)
        ep = endpoint(port)
        try:
            return shell_of(BusConfig(name=name, listen=(ep,))).open(), ep
        except BusConnectError:
            if attempt == 2:
                raise
    raise AssertionError("unreachable")


def start_heartbeat(ep: str, *args: str) -> subprocess.Popen:
    """A heartbeat service in a fresh interpreter, dialling `ep`, listening nowhere."""
    cmd = [sys.executable, "-m", "slipguard.testing.heartbeat", "--connect", ep, "--no-listen"]
    return subprocess.Popen([*cmd, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def health_of(shell: ServiceShell, service: str) -> Health | None:
    replies = shell.query(shell.keys.health(service), timeout=5.0)
    ok = [r for r in replies if r.ok]
    return decode(Health, ok[0].payload) if ok else None


def wait_matched(publisher: zenoh.Publisher, timeout: float = WAIT_S) -> None:
    """Block until a subscriber matches `publisher` (puts before that are lost)."""
    end = time.monotonic() + timeout
    while not publisher.matching_status.matching:
        assert time.monotonic() < end, "no subscriber matched the publisher"
        time.sleep(0.02)


# -- keys ------------------------------------------------------------------------------------
def test_keys_follow_design_section_4():
    k = Keys.for_rig("lab1")
    assert k.frame("ff") == "slipguard/lab1/sensor/ff/frame"
    assert k.baseline("ff") == "slipguard/lab1/sensor/ff/baseline"
    assert k.arm_state() == "slipguard/lab1/arm/state"
    assert k.arm_contact() == "slipguard/lab1/arm/contact"
    assert k.slip("ff", "forest-t5") == "slipguard/lab1/predictor/ff/slip/forest-t5"
    assert k.cmd("ff") == "slipguard/lab1/controller/ff/cmd"
    assert k.models() == "slipguard/lab1/predictor/models"
    assert k.models("forest-t5") == "slipguard/lab1/predictor/models/forest-t5"
    assert k.health("sensor") == "slipguard/lab1/sensor/health"
    assert k.alive("sensor") == "slipguard/lab1/alive/sensor"
    assert Keys().prefix == "slipguard/sim"
    assert k.service_of_alive(k.alive("arm")) == "arm"
    assert k.service_of_health(k.health("predictor")) == "predictor"


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "x$y", "a b", "f?"])
def test_names_that_are_not_one_literal_chunk_are_refused(bad):
    with pytest.raises(KeyExprError, match="finger"):
        Keys().frame(bad)


@pytest.mark.parametrize("bad", ["", "slipguard/*", "slipguard//x", "/slipguard", "slip guard"])
def test_prefixes_with_wildcards_or_empty_chunks_are_refused(bad):
    with pytest.raises(KeyExprError, match="prefix"):
        Keys(prefix=bad)


def test_every_stream_key_maps_to_its_message_type():
    k = Keys()
    assert message_type(k.frame("ff"), k.prefix) is BioTacFrame
    assert message_type(k.arm_state(), k.prefix) is ArmState
    assert message_type(k.arm_contact(), k.prefix) is ContactState
    assert message_type(k.cmd("th"), k.prefix) is VelocityCommand
    assert message_type(k.health("arm"), k.prefix) is Health
    assert message_type("slipguard/other/sensor/ff/frame", k.prefix) is None
    assert message_type(k.models("m"), k.prefix) is None


# -- config ----------------------------------------------------------------------------------
def test_default_config_is_explicit_loopback_with_multicast_off():
    conf = zenoh_config()
    assert msgspec.json.decode(conf.get_json("scouting/multicast/enabled")) is False
    assert msgspec.json.decode(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    router = zenoh_config("router")
    assert msgspec.json.decode(router.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]


def test_config_errors_are_one_line_and_named():
    with pytest.raises(BusConfigError, match="mode 'hub'"):
        zenoh_config("hub")
    with pytest.raises(BusConfigError, match="client mode needs"):
        zenoh_config("client")
    with pytest.raises(BusConfigError, match="'localhost:7447'"):
        zenoh_config("peer", connect=["localhost:7447"])
    with pytest.raises(BusConfigError, match="nope.json5"):
        zenoh_config(file="nope.json5")


@pytest.mark.parametrize("name", ["router", "client"])
def test_deploy_files_load_with_multicast_off(name):
    conf = zenoh_config(file=DEPLOY / f"{name}.json5")
    assert msgspec.json.decode(conf.get_json("mode")) == name
    assert msgspec.json.decode(conf.get_json("scouting/multicast/enabled")) is False
    assert BusConfig(name="svc", config_file=DEPLOY / f"{name}.json5").mode == name


def test_bus_options_round_trip_through_the_command_line():
    import argparse

    cases = [
        BusConfig(name="a", prefix="slipguard/lab", listen=("tcp/127.0.0.1:7001",)),
        BusConfig(name="b", mode="client", listen=(), connect=("tcp/127.0.0.1:7447",)),
        BusConfig(name="c", config_file=DEPLOY / "client.json5", lease_ms=1500),
    ]
    for bus in cases:
        parser = argparse.ArgumentParser()
        add_bus_arguments(parser, "default")
        assert BusConfig.from_args(parser.parse_args(bus.to_args())) == bus


def test_deploy_router_and_client_files_talk(tmp_path):
    (port,) = free_ports(1)
    ep = endpoint(port)
    router = BusConfig(name="router", config_file=DEPLOY / "router.json5", listen=(ep,))
    client = BusConfig(name="svc", config_file=DEPLOY / "client.json5", connect=(ep,))
    with shell_of(router) as r, shell_of(client) as c:
        assert r.bus.mode == "router" and c.bus.mode == "client"
        assert spin_until(c, lambda: {"router", "svc"} <= c.alive_services())
        assert health_of(c, "router").mode == "router"


# -- pub/sub across processes ----------------------------------------------------------------
def test_frames_cross_a_spawned_process_decoded_and_in_order():
    shell, ep = probe()
    with shell:
        frames: list[BioTacFrame] = []
        shell.subscribe(shell.keys.frame("hbs"), BioTacFrame, frames.append)
        argv = ["--name", "hbs", "--connect", ep, "--no-listen", "--rate", "100"]
        child = mp.get_context("spawn").Process(target=heartbeat.main, args=(argv,))
        child.start()
        try:
            assert spin_until(shell, lambda: len(frames) >= 30), "no frames from the child"
        finally:
            child.terminate()  # SIGTERM: the shell stops its loop and closes the session
            child.join(WAIT_S)
        seqs = [f.seq for f in frames]
        assert all(isinstance(f, BioTacFrame) and f.sensor_id == "hbs" for f in frames)
        assert seqs == sorted(set(seqs)), "frames arrived out of order or twice"
        assert child.exitcode == 0


def _bad_payloads(good: BioTacFrame) -> list[bytes]:
    rng = np.random.default_rng(0)
    fields = msgspec.structs.asdict(good)
    return [
        b"",
        rng.integers(0, 256, 64, dtype=np.uint8).tobytes(),
        encode(good)[:-7],  # truncated
        msgspec.msgpack.encode({**fields, "pdc": 5000}),  # beyond the 12-bit range
        msgspec.msgpack.encode({**fields, "version": 2}),  # wrong schema version
        encode(ArmState(seq=0, stamp_ns=0, joints=[0.0] * 7, tip_position=[0.0] * 3,
                        tip_orientation=[0.0, 0.0, 0.0, 1.0], tip_velocity=[0.0] * 3)),
    ]  # fmt: skip


def test_bad_payloads_are_rejected_counted_and_good_ones_still_flow():
    shell, ep = probe()
    with shell:
        key = shell.keys.frame("probe")
        child = start_heartbeat(ep, "--name", "hbr", "--rate", "0", "--listen-to", key)
        try:
            assert spin_until(shell, lambda: "hbr" in shell.alive_services(timeout=1.0))
            pub = shell.session.declare_publisher(key)
            wait_matched(pub)
            good = heartbeat.rest_frame(0, 0)
            bad = _bad_payloads(good)
            for payload in bad:
                pub.put(payload)
            for seq in range(10):
                pub.put(encode(heartbeat.rest_frame(seq, seq)))

            def counted() -> bool:
                h = health_of(shell, "hbr")
                return h is not None and h.received + h.rejected >= 10 + len(bad)

            assert spin_until(shell, counted), "the heartbeat did not count every payload"
            h = health_of(shell, "hbr")
            assert (h.received, h.rejected) == (10, len(bad))
            assert h.keys[key].rejected == len(bad)
            assert h.pid == child.pid and h.latency_n == 10
            assert "BioTacFrame" in h.last_error
            assert child.poll() is None, "a bad payload crashed the service"
        finally:
            child.send_signal(signal.SIGINT)
            rc = child.wait(WAIT_S)
        assert rc == 0
        assert b"rejected payload" in child.stderr.read()  # logged, rate-limited


# -- queries, handlers, drops (two sessions in this process) ---------------------------------
@pytest.fixture()
def pair():
    a, ep = probe("svc-a")
    b = shell_of(BusConfig(name="svc-b", listen=(), connect=(ep,))).open()
    assert spin_until(b, lambda: "svc-a" in b.alive_services(timeout=1.0))
    yield a, b
    b.close()
    a.close()


def test_queryable_replies_and_turns_exceptions_into_error_replies(pair):
    a, b = pair

    def models(req):
        if "fail" in req.params:
            raise ValueError("no such model")
        return f"{req.key}:{req.payload.decode()}"

    a.queryable(a.keys.models() + "/*", models)
    loop = threading.Thread(target=a.run, daemon=True)
    loop.start()
    try:  # a busy machine may take seconds to declare and serve: wait for the first answer
        ok = answered(b, a.keys.models("forest"), payload="x")
        err = b.query(a.keys.models("forest") + "?fail=1", timeout=WAIT_S)
        wild = b.query(a.keys.models() + "/*", payload="y", timeout=WAIT_S)
    finally:
        a.stop()
        loop.join(WAIT_S)
    forest = a.keys.models("forest")
    assert [(r.key, r.payload) for r in ok] == [(forest, f"{forest}:x".encode())]
    assert len(err) == 1 and not err[0].ok and "ValueError: no such model" in err[0].error
    assert len(wild) == 1 and "concrete key" in wild[0].error
    h = health_of(b, "svc-a")
    assert (h.service, h.pid, h.errors) == ("svc-a", os.getpid(), 2)


def test_a_full_inbox_drops_the_oldest_and_handler_errors_are_counted(pair):
    a, b = pair
    key = a.keys.cmd("ff")
    handled: list[int] = []

    def handler(cmd: VelocityCommand) -> None:
        handled.append(cmd.seq)
        raise RuntimeError("core bug")

    a.subscribe(key, VelocityCommand, handler, capacity=3)
    pub = b.session.declare_publisher(key)
    wait_matched(pub)
    for seq in range(50):  # a's loop is not running: the lane fills up
        pub.put(encode(VelocityCommand(seq=seq, stamp_ns=seq, linear=[0.0, 0.0, 0.01])))
    end = time.monotonic() + WAIT_S
    while a.counters.get(key, "dropped") < 47 and time.monotonic() < end:
        time.sleep(0.02)
    a.spin(0.2)
    assert handled == [47, 48, 49], "the newest messages should survive"
    h = a.health()
    assert (h.dropped, h.received, h.errors) == (47, 3, 3)
    assert "RuntimeError: core bug" in h.last_error


def test_an_ordered_subscription_counts_drops_and_receipts_under_the_same_keys(pair):
    a, b = pair
    frames, baseline = a.keys.frame("ff"), a.keys.baseline("ff")
    got: list[int] = []
    routes = {frames: (BioTacFrame, lambda f: got.append(f.seq)),
              baseline: (SensorBaseline, lambda m: got.append(-1))}  # fmt: skip
    a.subscribe_ordered(a.keys.sensor("ff"), routes, capacity=4)
    pub_f, pub_b = b.session.declare_publisher(frames), b.session.declare_publisher(baseline)
    wait_matched(pub_f)
    wait_matched(pub_b)
    pub_b.put(encode(SensorBaseline(stamp_ns=0, values=[0.0] * 44, frames=20)))
    for seq in range(20):  # a's loop is not running: the lane fills up
        pub_f.put(encode(heartbeat.rest_frame(seq, seq)))
    end = time.monotonic() + WAIT_S
    while a.counters.get(frames, "dropped") < 16 and time.monotonic() < end:
        time.sleep(0.02)
    a.spin(0.2)
    assert got == [16, 17, 18, 19], "the newest frames should survive, in order"
    assert a.counters.get(baseline, "dropped") == 1  # the oldest item went first
    assert (a.counters.get(frames, "dropped"), a.counters.get(frames, "received")) == (16, 4)
    assert a.counters.get(a.keys.sensor("ff"), "dropped") == 0


def test_a_latest_lane_keeps_the_newest_message_and_counts_the_rest_superseded(pair):
    """Real time: the arm's commands. Nothing is decoded or handled twice, nothing is lost
    without a count, and the ordered lane says how much waits behind the message in hand."""
    a, b = pair
    key = a.keys.cmd("ff")
    handled: list[int] = []
    a.subscribe(key, VelocityCommand, lambda c: handled.append(c.seq), latest=True)
    frames = a.keys.frame("ff")
    waiting: list[int] = []
    routes = {frames: (BioTacFrame, lambda f: waiting.append(a.queued(a.keys.sensor("ff"))))}
    a.subscribe_ordered(a.keys.sensor("ff"), routes)
    block = zenoh.CongestionControl.BLOCK  # the default (DROP) may lose a sample of a burst
    pub = b.session.declare_publisher(key, congestion_control=block)
    pub_f = b.session.declare_publisher(frames, congestion_control=block)
    wait_matched(pub)
    wait_matched(pub_f)
    for seq in range(30):  # a's loop is not running: only the newest command stays
        pub.put(encode(VelocityCommand(seq=seq, stamp_ns=seq, linear=[0.0, 0.0, 0.01])))
    for seq in range(5):
        pub_f.put(encode(heartbeat.rest_frame(seq, seq)))
    end = time.monotonic() + WAIT_S
    while (a.counters.get(key, "superseded") < 29 or a.queued() < 6) and time.monotonic() < end:
        time.sleep(0.02)
    assert a.queued() == 6  # one command and five frames wait
    a.spin(0.2)
    assert handled == [29]
    assert waiting == [4, 3, 2, 1, 0]  # newer frames waiting behind each one handled
    h = a.health()
    assert (h.superseded, h.dropped, h.keys[key].received) == (29, 0, 1)


def test_a_handler_takes_the_other_streams_waiting_heads_out_of_turn(pair):
    """A hand's predictor: the frame in hand, then the oldest waiting frame of each other
    finger, handled through its own route and counted; nothing else is taken."""
    a, b = pair
    got: list[tuple[str, int]] = []
    fingers = ["f0", "f1", "f2"]

    def on_frame(finger: str, frame: BioTacFrame) -> None:
        got.append((finger, frame.seq))
        if finger == "f0" and frame.seq == 0:
            took = a.deliver_queued(a.keys.sensor(f) for f in fingers if f != "f0")
            got.append(("took", took))

    for f in fingers:
        routes = {a.keys.frame(f): (BioTacFrame, lambda m, f=f: on_frame(f, m))}
        a.subscribe_ordered(a.keys.sensor(f), routes)
    block = zenoh.CongestionControl.BLOCK
    pubs = {f: b.session.declare_publisher(a.keys.frame(f), congestion_control=block)
            for f in fingers}  # fmt: skip
    for pub in pubs.values():
        wait_matched(pub)
    pubs["f0"].put(encode(heartbeat.rest_frame(0, 0)))
    for seq in range(2):  # f1 has two frames waiting, f2 one
        pubs["f1"].put(encode(heartbeat.rest_frame(seq, seq)))
    pubs["f2"].put(encode(heartbeat.rest_frame(0, 0)))
    end = time.monotonic() + WAIT_S
    while a.queued() < 4 and time.monotonic() < end:
        time.sleep(0.02)
    a.spin(0.2)
    assert got == [("f0", 0), ("f1", 0), ("f2", 0), ("took", 2), ("f1", 1)]
    assert a.counters.get(a.keys.frame("f1"), "received") == 2


# -- liveliness ------------------------------------------------------------------------------
def test_liveliness_watcher_sees_a_killed_process_go(capsys):
    shell, ep = probe()
    with shell:
        events: list[tuple[str, bool, float]] = []
        shell.watch_liveliness("hbk", lambda n, a: events.append((n, a, time.perf_counter())))
        child = start_heartbeat(ep, "--name", "hbk", "--rate", "0")
        try:
            assert spin_until(shell, lambda: ("hbk", True) in [e[:2] for e in events])
        finally:
            killed = time.perf_counter()
            child.kill()
            child.wait(WAIT_S)
        assert spin_until(shell, lambda: ("hbk", False) in [e[:2] for e in events])
        gone = next(t for n, a, t in events if not a)
    with capsys.disabled():
        print(f"\n[bus] liveliness loss seen {1e3 * (gone - killed):.1f} ms after SIGKILL")
