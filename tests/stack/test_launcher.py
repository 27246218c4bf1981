"""`slipguard up`, `status` and `echo`: the stack table, the topologies, real processes.

The launcher runs as its own process (`python -m slipguard up`), starting heartbeat
services; the tests talk to it the way an operator would: read its output, run the tools,
press Ctrl-C (SIGINT), then check that every child is gone.
"""

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgspec
import pytest

from slipguard.bus import Health, KeyCounters, Keys, free_ports
from slipguard.messages import encode
from slipguard.stack.launcher import (
    HEARTBEAT_STACK,
    ROUTER_NAME,
    StackError,
    load_stack,
    plan_stack,
)
from slipguard.testing.heartbeat import rest_frame
from slipguard.tools.bus import absolute_key
from slipguard.tools.echo import describe
from slipguard.tools.status import format_status

pytestmark = pytest.mark.stack
WAIT_S = 40.0  # generous: the machine is shared; no test asserts a duration
PY = sys.executable


def write_stack(path: Path, rows: list[str]) -> Path:
    path.write_text("\n".join(rows) + "\n")
    return path


def heartbeat_rows(names: list[str], rate: int = 50) -> list[str]:
    rows = []
    for n in names:
        rows += [
            "[[service]]",
            f'name = "{n}"',
            f'args = ["-m", "slipguard.testing.heartbeat", "--rate", "{rate}"]',
        ]
    return rows


class Up:
    """A running `slipguard up` process and the lines it printed so far."""

    def __init__(self, *args: str) -> None:
        cmd = [PY, "-m", "slipguard", "up", *args]
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def wait_for(self, pattern: str, timeout: float = WAIT_S) -> re.Match:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for line in list(self.lines):
                if m := re.search(pattern, line):
                    return m
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.05)
        raise AssertionError(f"no line matching {pattern!r}:\n" + "\n".join(self.lines))

    def child_pids(self) -> dict[str, int]:
        found = (re.search(r"started (\S+) pid (\d+)", ln) for ln in list(self.lines))
        return {m[1]: int(m[2]) for m in found if m}

    def wait(self) -> int:
        """The exit code of a launcher that ends by itself."""
        rc = self.proc.wait(WAIT_S)
        self._reader.join(5)
        return rc

    def finish(self, sig: int = signal.SIGINT) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(WAIT_S)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            self._reader.join(5)


def gone(pid: int, timeout: float = 10.0) -> bool:
    """True once no process `pid` exists (a zombie still counts as existing)."""
    end = time.monotonic() + timeout
    while Path(f"/proc/{pid}").exists():
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    return True


def tool(*args: str) -> subprocess.CompletedProcess:
    cmd = [PY, "-m", "slipguard", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=WAIT_S)


# -- the stack table and the plan (no processes) --------------------------------------------
@pytest.mark.parametrize(
    ("rows", "message"),
    [
        (["[[service]]", 'name = "a"', "colour = 1"], "unknown field `colour`"),
        (["[[service]]", 'name = "a"', "[[service]]", 'name = "a"'], "unique: a"),
        (["[[service]]", f'name = "{ROUTER_NAME}"'], "reserved"),
        (["[[service]]", 'name = "a/b"'], "not a key chunk"),
        (["service = []"], "at least one"),
        (["[[service]", 'name = "a"'], "stack"),
    ],
)
def test_bad_stack_files_are_refused_with_a_named_reason(tmp_path, rows, message):
    path = write_stack(tmp_path / "stack.toml", rows)
    with pytest.raises(StackError, match=re.escape(message)):
        load_stack(path)


def test_missing_stack_names_the_builtins(tmp_path):
    with pytest.raises(StackError, match="built-in stacks: slipguard, heartbeat"):
        load_stack(tmp_path / "nope.toml")


def test_peer_mesh_dials_every_earlier_service_once():
    plan = plan_stack(HEARTBEAT_STACK, prefix="slipguard/t")
    listens = [n.bus.listen[0] for n in plan.nodes]
    assert len(set(listens)) == len(listens) == 3
    for i, node in enumerate(plan.nodes):
        assert node.bus.mode == "peer"
        assert list(node.bus.connect) == listens[:i]
        assert node.argv[node.argv.index("--name") + 1] == node.spec.name
    assert plan.endpoint == listens[0]


def test_router_plan_makes_every_service_a_client_of_one_router():
    plan = plan_stack(HEARTBEAT_STACK, prefix="slipguard/t", router=True)
    router, *clients = plan.nodes
    assert (router.spec.name, router.bus.mode) == (ROUTER_NAME, "router")
    assert plan.endpoint == router.bus.listen[0]
    assert all(c.bus.mode == "client" and c.bus.connect == (plan.endpoint,) for c in clients)
    assert all(c.bus.listen == () for c in clients)


# -- the tools' pure parts -------------------------------------------------------------------
def test_echo_lines_decode_reject_or_show_hex():
    k = Keys()
    frame = rest_frame(7, 123)
    good = describe(k.frame("ff"), encode(frame), "application/msgpack", k.prefix)
    assert good.startswith(f"{k.frame('ff')} BioTacFrame ") and '"seq":7' in good
    bad = describe(k.frame("ff"), encode(frame)[:-4], "", k.prefix)
    assert "REJECTED bad BioTacFrame message" in bad
    raw = describe("slipguard/sim/other", b"\x01\xab", "", k.prefix)
    assert raw == "slipguard/sim/other raw 2 B 01ab"
    by_schema = describe("lab/x", encode(frame), "application/msgpack;BioTacFrame", k.prefix)
    assert " BioTacFrame " in by_schema
    assert absolute_key("sensor/*/frame", k.prefix) == "slipguard/sim/sensor/*/frame"
    assert absolute_key("slipguard/lab/**", k.prefix) == "slipguard/lab/**"


def test_status_table_shows_counters_and_missing_health():
    h = Health(
        service="sensor", pid=42, zid="z", mode="peer", stamp_ns=0, uptime_s=3.0,
        received=10, rejected=2, published=5, late=1, dropped=0, errors=0, latency_n=10,
        latency_p50_ms=0.25, latency_p90_ms=0.5, latency_p99_ms=1.5, superseded=7,
        keys={"k": KeyCounters(received=10, rejected=2, superseded=7)},
        queued_peak={"control": 1, "k": 3},
    )  # fmt: skip
    text = format_status([("sensor", h), ("arm", "no health reply")], per_key=True)
    header, sensor, arm, *notes = text.splitlines()
    assert header.split()[:3] == ["service", "pid", "mode"]
    assert sensor.split() == [
        "sensor",
        "42",
        "peer",
        "3",
        "10",
        "2",
        "5",
        "1",
        "0",
        "7",
        "0",
        "3",
        "0.25",
        "1.50",
    ]
    assert arm.split()[0] == "arm" and "arm: no health reply" in notes[-1]
    assert any("recv 10 rej 2" in n and "sup 7" in n for n in notes)


# -- real processes ----------------------------------------------------------------------------
@pytest.mark.parametrize("router", [False, True], ids=["peer-mesh", "router"])
def test_up_starts_the_stack_tools_see_it_and_ctrl_c_stops_everything(tmp_path, router,
                                                                       monkeypatch):  # fmt: skip
    monkeypatch.setenv("SLIPGUARD_RUN_DIR", str(tmp_path / "run"))  # the launcher's and tools'
    names = ["hb1", "hb2", "hb3"]
    stack = write_stack(tmp_path / "stack.toml", heartbeat_rows(names))
    up = Up("--stack", str(stack), "--rig", "t", *(["--router"] if router else []))
    try:
        up.wait_for(r"ready: ")
        ep = up.wait_for(r"endpoint (tcp/\S+)")[1]
        pids = up.child_pids()
        expected = names + ([ROUTER_NAME] if router else [])
        assert sorted(pids) == sorted(expected)

        status = tool("status", "--connect", ep, "--rig", "t", "--expect", ",".join(expected))
        assert status.returncode == 0, status.stdout + status.stderr
        rows = {ln.split()[0]: ln.split() for ln in status.stdout.splitlines()[1:] if ln[:1] != " "}
        assert sorted(rows) == sorted(expected)
        assert all(rows[n][1] == str(pids[n]) for n in expected)  # pid column
        found = tool("status", "--rig", "t", "--expect", ",".join(expected))  # no --connect
        assert found.returncode == 0, found.stdout + found.stderr
        assert sorted(ln.split()[0] for ln in found.stdout.splitlines()[1:]
                      if ln[:1] != " ") == sorted(expected)  # fmt: skip

        echo = tool("echo", "sensor/hb2/frame", "--connect", ep, "--rig", "t", "--count", "3",
                    "--timeout", "30", "--full")  # fmt: skip
        assert echo.returncode == 0, echo.stderr
        lines = echo.stdout.splitlines()
        assert len(lines) == 3
        assert all(ln.startswith("slipguard/t/sensor/hb2/frame BioTacFrame {") for ln in lines)
        seqs = [msgspec.json.decode(ln.split(" ", 2)[2])["seq"] for ln in lines]
        assert seqs == sorted(seqs) and len(set(seqs)) == 3
    finally:
        rc = up.finish(signal.SIGINT)
    assert rc == 0, "\n".join(up.lines)
    assert up.wait_for(r"stopped: ")[0]
    assert all(gone(pid) for pid in pids.values()), "a service outlived the launcher"
    assert not list((tmp_path / "run").iterdir())  # the launcher forgot its stack
    lost = tool("status", "--rig", "t")
    assert lost.returncode == 2 and "cannot connect to tcp/127.0.0.1:7447" in lost.stderr


def test_a_second_stack_on_the_ports_of_a_live_one_is_refused_naming_its_services(tmp_path):
    (port,) = free_ports(1)
    stack = write_stack(tmp_path / "stack.toml", heartbeat_rows(["hb1", "hb2"]))
    first = Up("--stack", str(stack), "--rig", "t", "--router", "--base-port", str(port))
    try:
        first.wait_for(r"ready: ")
        second = Up("--stack", str(stack), "--rig", "t", "--router", "--base-port", str(port))
        rc = second.wait()
    finally:
        first.finish(signal.SIGINT)
    text = "\n".join(second.lines)
    assert rc == 2, text
    assert f"hb1, hb2, router already live on slipguard/t at tcp/127.0.0.1:{port}" in text
    with socket.create_server(("127.0.0.1", port)) as other:  # not zenoh at all
        other.listen()
        third = Up("--stack", str(stack), "--rig", "t", "--router", "--base-port", str(port))
        assert third.wait() == 2
    assert f"tcp/127.0.0.1:{port} is taken by another program" in "\n".join(third.lines)


def test_status_shows_a_service_started_twice_on_one_prefix_and_fails(tmp_path):
    stack = write_stack(tmp_path / "stack.toml", heartbeat_rows(["hb1", "hb2"]))
    up = Up("--stack", str(stack), "--rig", "t", "--router")
    twin = None
    try:
        up.wait_for(r"ready: ")
        ep = up.wait_for(r"endpoint (tcp/\S+)")[1]
        twin = subprocess.Popen([PY, "-m", "slipguard.testing.heartbeat", "--name", "hb2",
                                 "--rig", "t", "--mode", "client", "--connect", ep,
                                 "--no-listen"])  # fmt: skip
        end = time.monotonic() + WAIT_S
        while True:  # until the twin answers too (it may import for long)
            status = tool("status", "--connect", ep, "--rig", "t")
            if status.returncode != 0 or time.monotonic() > end:
                break
            time.sleep(0.5)
    finally:
        if twin is not None:
            twin.terminate()
            twin.wait(WAIT_S)
        up.finish(signal.SIGINT)
    rows = [ln.split() for ln in status.stdout.splitlines()[1:] if ln[:1] != " "]
    assert [r[0] for r in rows].count("hb2") == 2, status.stdout
    assert str(twin.pid) in {r[1] for r in rows if r[0] == "hb2"}
    assert status.returncode == 1 and "duplicated: 2 processes answer as hb2" in status.stderr


def test_a_service_killed_while_running_is_restarted_and_rejoins_until_its_limit(tmp_path):
    names = ["hb1", "hb2"]
    stack = write_stack(tmp_path / "stack.toml", heartbeat_rows(names))
    up = Up("--stack", str(stack), "--rig", "t", "--restarts", "1")
    try:
        up.wait_for(r"ready: ")
        first = up.child_pids()["hb2"]
        os.kill(first, signal.SIGKILL)
        up.wait_for(r"hb2 exited with code -9; restarting it \(1 of 1\)")
        up.wait_for(r"hb2 is back")  # its liveliness token again: it rejoined the bus
        second = up.child_pids()["hb2"]
        assert second != first and up.proc.poll() is None  # the stack runs on
        os.kill(second, signal.SIGKILL)
        rc = up.wait()  # over the limit: the stack stops, naming who
    finally:
        up.finish(signal.SIGINT)
    text = "\n".join(up.lines)
    assert "hb2 exited with code -9; stopping the stack" in text
    assert rc != 0, text
    assert all(gone(pid) for pid in up.child_pids().values())


def test_a_service_stopped_on_purpose_is_not_restarted_and_the_stack_stops_cleanly(tmp_path):
    stack = write_stack(tmp_path / "stack.toml", heartbeat_rows(["hb1", "hb2"]))
    up = Up("--stack", str(stack), "--rig", "t", "--restarts", "3")
    try:
        up.wait_for(r"ready: ")
        os.kill(up.child_pids()["hb2"], signal.SIGTERM)  # a clean stop: the service exits 0
        rc = up.wait()
    finally:
        up.finish(signal.SIGINT)
    text = "\n".join(up.lines)
    assert "hb2 stopped (code 0: a deliberate stop); stopping the stack" in text
    assert "restarting it" not in text and rc == 0, text
    assert all(gone(pid) for pid in up.child_pids().values())


def test_a_service_that_dies_at_start_is_named_and_the_rest_are_stopped(tmp_path):
    rows = heartbeat_rows(["hb1"]) + [
        "[[service]]",
        'name = "broken"',
        'args = ["-c", "import sys; print(\'cannot open the rig\'); sys.exit(3)"]',
        "bus_args = false",
    ]
    up = Up("--stack", str(write_stack(tmp_path / "s.toml", rows)))
    rc = up.wait()
    text = "\n".join(up.lines)
    assert rc == 2, text
    assert "broken exited with code 3 before it was ready: cannot open the rig" in text
    assert all(gone(pid) for pid in up.child_pids().values())


def test_a_service_without_a_token_times_out_with_its_name(tmp_path):
    rows = heartbeat_rows(["hb1"]) + [
        "[[service]]",
        'name = "mute"',
        'args = ["-c", "import time; time.sleep(120)"]',
        "bus_args = false",
    ]
    (port,) = free_ports(1)
    up = Up("--stack", str(write_stack(tmp_path / "s.toml", rows)), "--timeout", "4",
            "--base-port", str(port), "--grace", "2")  # fmt: skip
    rc = up.wait()
    text = "\n".join(up.lines)
    assert rc == 2, text
    assert "no liveliness token from mute" in text
    assert all(gone(pid) for pid in up.child_pids().values())


def test_hz_reports_the_rate_and_no_missing_seq_of_every_live_stream(tmp_path):
    stack = write_stack(tmp_path / "stack.toml", heartbeat_rows(["hb1", "hb2"], rate=50))
    up = Up("--stack", str(stack), "--rig", "t")
    try:
        up.wait_for(r"ready: ")
        ep = up.wait_for(r"endpoint (tcp/\S+)")[1]
        hz = tool("hz", "sensor/*/frame", "--connect", ep, "--rig", "t", "--seconds", "3",
                  "--window", "1")  # fmt: skip
    finally:
        up.finish()
    assert hz.returncode == 0, hz.stdout + hz.stderr
    summary = hz.stdout.split("hz: 2 stream(s) on slipguard/t/sensor/*/frame", 1)[1]
    for finger in ("hb1", "hb2"):
        (line,) = [ln for ln in summary.splitlines() if f"/sensor/{finger}/frame:" in ln]
        assert "seq missing 0, reordered 0" in line and " Hz (" in line, line


def test_top_shows_every_service_with_its_cpu_memory_and_message_rates(tmp_path):
    stack = write_stack(tmp_path / "stack.toml", heartbeat_rows(["hb1", "hb2"], rate=50))
    up = Up("--stack", str(stack), "--rig", "t")
    try:
        up.wait_for(r"ready: ")
        ep = up.wait_for(r"endpoint (tcp/\S+)")[1]
        pids = up.child_pids()
        top = tool("top", "--connect", ep, "--rig", "t", "--every", "2", "--count", "2")
    finally:
        up.finish()
    assert top.returncode == 0, top.stdout + top.stderr
    last = top.stdout.strip().split("\n\n")[-1].splitlines()
    assert last[1].split() == ["service", "pid", "cpu", "rss_mb", "in/s", "out/s", "drop", "sup",
                               "rej", "err", "p50_ms", "p99_ms"]  # fmt: skip
    rows = {r.split()[0]: r.split() for r in last[2:]}
    assert sorted(rows) == ["hb1", "hb2"]
    for name, row in rows.items():
        assert row[1] == str(pids[name]) and row[2].endswith("%") and float(row[3]) > 0
        assert float(row[5]) > 0  # each publishes its frames (the rate's value is the machine's)
