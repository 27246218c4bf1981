"""`slipguard record`: real zenoh sessions on loopback (explicit endpoints, multicast off), real
MCAP files read back by our reader and by the `mcap` package's own, schemas checked as JSON
Schema, a recorder process killed with SIGKILL or stopped with SIGTERM/SIGINT.
"""

import json
import queue
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import jsonschema
import msgspec
import pytest
import zenoh
from mcap.reader import make_reader

from slipguard.bus import Health, KeyExprError, Keys, endpoint, free_ports, zenoh_config
from slipguard.bus.health import KeyCounters
from slipguard.bus.keys import STREAM_TYPES, resolve_type
from slipguard.data.mcap import (
    MAGIC,
    McapFileError,
    McapSink,
    RecordError,
    json_schema,
    mcap_info,
    read_mcap,
    recover_mcap,
)
from slipguard.messages import (
    ArmState,
    BioTacFrame,
    ContactState,
    Material,
    SensorBaseline,
    SlipPrediction,
    TrialResult,
    VelocityCommand,
    decode,
    encode,
)
from slipguard.sensor.replay import open_replay
from slipguard.tools.info import format_info
from slipguard.tools.record import Recorder, main

WAIT_S = 30.0  # generous: the machine is shared and slow; no test asserts a duration
PREFIX = "slipguard/rec"
KEYS = Keys(PREFIX)


# -- helpers ---------------------------------------------------------------------------------
def listening_session() -> tuple[zenoh.Session, str]:
    """A peer session listening on a fresh loopback port, and that endpoint."""
    for attempt in range(3):  # a just-freed port can be taken by someone's outgoing connection
        ep = endpoint(free_ports(1)[0])
        try:
            return zenoh.open(zenoh_config("peer", [ep], [])), ep
        except zenoh.ZError:
            if attempt == 2:
                raise
    raise AssertionError("unreachable")


def dialler(ep: str) -> zenoh.Config:
    """A peer that listens nowhere and connects to `ep`."""
    return zenoh_config("peer", [], [ep])


def publishers(session: zenoh.Session, keys) -> dict[str, zenoh.Publisher]:
    """One publisher per key, each waited on until a subscriber matches it."""
    pubs = {k: session.declare_publisher(k) for k in dict.fromkeys(keys)}
    end = time.monotonic() + WAIT_S
    for pub in pubs.values():
        while not pub.matching_status.matching:
            assert time.monotonic() < end, "no subscriber matched the publisher"
            time.sleep(0.02)
    return pubs


def wait_until(cond, timeout: float = WAIT_S) -> bool:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


def frame(seq: int, base: int = 1000) -> BioTacFrame:
    return BioTacFrame(
        seq=seq,
        stamp_ns=seq * 10_000_000 + 7,
        sensor_id="bt-ff",
        electrodes=[(base + 13 * seq + i) % 4096 for i in range(19)],
        pac=[(2000 + 3 * seq + i) % 4096 for i in range(22)],
        pdc=800 + seq,
        tdc=2500,
        tac=2400 - seq,
    )


def sample_messages() -> list[tuple[str, msgspec.Struct]]:
    """(key, message) of seven message types, as a running stack publishes them."""
    mat = Material(
        name="tape", friction=0.61, texture_wavelength_m=1e-3, roughness=0.2, effusivity=900.0
    )
    sub = [[0.1 * i, -0.2, 1e-3] for i in range(22)]
    contact = ContactState(
        seq=4, stamp_ns=40_000_000, normal_force=[0.5 + i / 7 for i in range(22)],
        tangential_force=sub, point=sub, normal=[[0.0, 0.0, 1.0]] * 22, slip_velocity=sub,
        motor_speed=[0.0] * 22, material=mat,
    )  # fmt: skip
    arm = [
        ArmState(seq=s, stamp_ns=s * 10_000_000, joints=[0.1 * s, 0.2, -0.3, 0.4, 0.5, 0.6, 1 / 3],
                 tip_position=[0.5, 0.0, 0.3 + s / 100], tip_orientation=[0.0, 0.0, 0.0, 1.0],
                 tip_velocity=[0.0, 0.0, -0.01], object_position=None if s else [0.5, 0.0, 0.2])
        for s in range(3)
    ]  # fmt: skip
    health = Health(
        service="sensor", pid=123, zid="abc", mode="peer", stamp_ns=1_700_000_000_000_000_000,
        uptime_s=1.5, received=10, rejected=1, published=20, late=0, dropped=0, errors=0,
        latency_n=10, latency_p50_ms=0.1, latency_p90_ms=0.2, latency_p99_ms=0.3,
        keys={"slipguard/rec/sensor/ff/frame": KeyCounters(published=20)},
    )  # fmt: skip
    return [
        *((KEYS.frame("ff"), frame(s)) for s in range(5)),
        (KEYS.frame("mf"), frame(0, base=3000)),
        *((KEYS.arm_state(), a) for a in arm),
        (KEYS.arm_contact(), contact),
        (KEYS.cmd("ff"), VelocityCommand(seq=4, stamp_ns=40_000_000, linear=[0.0, 0.0, 0.02])),
        (KEYS.cmd("ff"), VelocityCommand(seq=5, stamp_ns=50_000_000, linear=[0.1, 0, 0],
                                         mode="stabilize")),
        (KEYS.slip("ff", "forest-t5"), SlipPrediction(seq=4, stamp_ns=40_000_000,
         model="forest-t5", horizon_frames=5, probability=0.75, slip=True, latency_ns=120_000)),
        (KEYS.baseline("ff"), SensorBaseline(stamp_ns=0, values=[float(i) for i in range(44)],
                                             frames=20)),
        (KEYS.trial_result(), TrialResult(trial=0, object="tape", model="forest-t5", frames=300,
                                          dropped=False, end="done", pinned_force=1.25)),
        (KEYS.health("sensor"), health),
    ]  # fmt: skip


def by_key(pairs) -> dict[str, list]:
    out: dict[str, list] = {}
    for key, message in pairs:
        out.setdefault(key, []).append(message)
    return out


def publish_all(session: zenoh.Session, pairs) -> None:
    pubs = publishers(session, [k for k, _ in pairs])
    for key, message in pairs:
        pubs[key].put(encode(message))


# -- recording over zenoh --------------------------------------------------------------------
def test_recorded_messages_read_back_identical_with_our_reader_and_the_mcap_package(tmp_path):
    out = tmp_path / "run.mcap"
    pairs = sample_messages()
    session, ep = listening_session()
    with session, Recorder(out, PREFIX, config=dialler(ep)) as rec:  # default: every stream
        publish_all(session, pairs)
        assert rec.wait_for(len(pairs), WAIT_S), f"recorded only {rec.stats().written}"
        start_ns = rec.started_ns
    stats = rec.stats()
    assert stats.written == {k: len(v) for k, v in by_key(pairs).items()}
    assert not stats.rejected and not stats.unknown
    assert by_key(read_mcap(out)) == by_key(pairs)  # same types, same values, same order per key

    with open(out, "rb") as f:  # the mcap package's own (seeking) reader, summary and all
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(pairs)
        assert {c.topic for c in summary.channels.values()} == {k for k, _ in pairs}
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        decoded: list[tuple[str, msgspec.Struct]] = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            kind = resolve_type(schema.name)
            value = msgspec.json.decode(message.data, type=kind)
            decoded.append((channel.topic, value))
            stamp = getattr(value, "stamp_ns", None)
            assert message.publish_time == (message.log_time if stamp is None else stamp)
            assert message.log_time >= start_ns
            # Foxglove needs a JSON Schema with "type": "object" that the data conforms to
            body = json.loads(schema.data)
            assert body["type"] == "object" and body["title"] == schema.name
            jsonschema.Draft202012Validator.check_schema(body)
            jsonschema.validate(json.loads(message.data), body)
        assert by_key(decoded) == by_key(pairs)


def test_malformed_and_unknown_payloads_are_counted_never_written(tmp_path):
    out = tmp_path / "bad.mcap"
    good = frame(3)
    short = msgspec.structs.asdict(good) | {"electrodes": [1] * 18}  # 18 electrodes, not 19
    high = msgspec.structs.asdict(good) | {"pdc": 5000}  # beyond the 12-bit range
    bad = [b"\x00\x01garbage", msgspec.msgpack.encode(short), msgspec.msgpack.encode(high)]
    unknown_key = f"{PREFIX}/misc/thing"
    session, ep = listening_session()
    # "**" and an overlapping frame key: each sample is kept once, the overlap counted
    with session, Recorder(out, PREFIX, ["**", "sensor/ff/frame"], config=dialler(ep)) as rec:
        pubs = publishers(session, [KEYS.frame("ff"), unknown_key])
        for payload in bad:
            pubs[KEYS.frame("ff")].put(payload)
        pubs[KEYS.frame("ff")].put(encode(good))
        pubs[unknown_key].put(b"anything")

        def settled():
            s = rec.stats()
            return s.total == 1 and sum(s.unknown.values()) == 1 and s.duplicates == 4

        assert wait_until(settled), f"stats {rec.stats()}"
    stats = rec.stats()
    assert stats.rejected == {KEYS.frame("ff"): 3}
    assert stats.unknown == {unknown_key: 1}
    assert "bad BioTacFrame" in stats.last_error
    assert list(read_mcap(out)) == [(KEYS.frame("ff"), good)]
    with open(out, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 1


# -- a recorder process: SIGKILL leaves a readable file, SIGTERM/SIGINT finish it ------------
def start_recorder(out: Path, ep: str, *keys: str) -> tuple[subprocess.Popen, queue.Queue]:
    """`python -m slipguard.tools.record` dialling `ep`; returns it and its stderr lines."""
    cmd = [sys.executable, "-m", "slipguard.tools.record", "--out", str(out), "--connect", ep]
    cmd += ["--mode", "peer", "--prefix", PREFIX, *(a for k in keys for a in ("--key", k))]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stderr], daemon=True).start()
    try:
        line = lines.get(timeout=WAIT_S)
    except queue.Empty:
        proc.kill()
        raise AssertionError("the recorder never said it was recording") from None
    assert line.startswith("recording"), line
    return proc, lines


def test_a_recorder_killed_with_sigkill_leaves_every_message_readable(tmp_path):
    out = tmp_path / "killed.mcap"
    pairs = [(KEYS.frame("ff"), frame(s)) for s in range(40)]
    pairs += [(KEYS.arm_state(), m) for k, m in sample_messages() if k == KEYS.arm_state()]
    session, ep = listening_session()
    with session:
        proc, _ = start_recorder(out, ep, "sensor/ff/frame", "arm/state")
        try:
            publish_all(session, pairs)
            # read the growing file until it holds everything (never an error mid-write)
            assert wait_until(lambda: len(list(read_mcap(out))) == len(pairs))
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(WAIT_S)
    assert proc.returncode == -signal.SIGKILL
    data = out.read_bytes()
    assert not data.endswith(MAGIC)  # no footer: the recorder never finished the file
    assert by_key(read_mcap(out)) == by_key(pairs)
    replay = open_replay(out)  # and the sensor service can replay it
    assert replay.name == KEYS.frame("ff") and replay.n_frames == 40
    assert not mcap_info(out).complete and mcap_info(out).messages == len(pairs)
    assert main(["--recover", str(out)]) == 0  # a whole copy for mcap's readers and Foxglove
    whole = tmp_path / "killed.recovered.mcap"
    assert out.read_bytes() == data  # the killed recorder's file is left as it was
    with open(whole, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == len(pairs)
        f.seek(0)
        got = [(c.topic, m.data) for _, c, m in make_reader(f).iter_messages()]
    assert [(k, msgspec.json.encode(m)) for k, m in read_mcap(out)] == got
    text = format_info(mcap_info(whole))
    assert f"{len(pairs)} messages on 2 channels, complete" in text, text
    assert f"| {KEYS.frame('ff')} | BioTacFrame | 40 |" in text, text


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_finish_the_file_and_print_a_summary(tmp_path, sig):
    out = tmp_path / "stopped.mcap"
    pairs = [(KEYS.frame("ff"), frame(s)) for s in range(3)]
    pairs += [(KEYS.cmd("ff"), VelocityCommand(seq=1, stamp_ns=1, linear=[0.0, 0.0, 0.01]))]
    session, ep = listening_session()
    with session:
        proc, lines = start_recorder(out, ep)  # default keys: every stream
        try:
            publish_all(session, pairs)
            assert wait_until(lambda: len(list(read_mcap(out))) == len(pairs))
            proc.send_signal(sig)
            stdout, _ = proc.communicate(timeout=WAIT_S)
        finally:
            proc.kill()
    assert proc.returncode == 0, list(lines.queue)
    assert "recorded 4 messages" in stdout
    assert "sensor/ff/frame 3" in stdout and "controller/ff/cmd 1" in stdout
    assert out.read_bytes().endswith(MAGIC)  # footer written
    with open(out, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == 4


# -- the file format, without zenoh -----------------------------------------------------------
def test_every_cut_of_an_unfinished_file_reads_the_complete_messages_before_it(tmp_path):
    """What SIGKILL can leave: the data up to any byte. Every complete message is read."""
    path = tmp_path / "growing.mcap"
    sink = McapSink(path, PREFIX)
    sizes = [path.stat().st_size]  # bytes on disk after 0, 1, 2 ... messages (flushed each)
    sent = [frame(s) for s in range(4)]
    for i, m in enumerate(sent):
        sink.write(KEYS.frame("ff"), encode(m), 1_000 + i)
        sizes.append(path.stat().st_size)
    data = path.read_bytes()
    sink.close()
    cut_path = tmp_path / "cut.mcap"
    for cut in range(len(MAGIC), len(data) + 1):
        cut_path.write_bytes(data[:cut])
        complete = max((i for i, size in enumerate(sizes) if size <= cut), default=0)
        got = [m for _, m in read_mcap(cut_path)]
        assert got == sent[:complete], f"cut at byte {cut}"
        if cut % 17 == 0 or cut in sizes:  # made whole, mcap's own reader reads the same
            recover_mcap(cut_path, tmp_path / "whole.mcap", force=True)
            with open(tmp_path / "whole.mcap", "rb") as f:
                msgs = [m.data for _, _, m in make_reader(f).iter_messages()]
            assert msgs == [msgspec.json.encode(m) for m in got], f"cut at byte {cut}"


def test_unreadable_files_raise_one_line_errors_naming_them(tmp_path):
    with pytest.raises(McapFileError, match="missing.mcap: cannot read"):
        list(read_mcap(tmp_path / "missing.mcap"))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(McapFileError, match="junk.mcap: not an MCAP file"):
        list(read_mcap(junk))

    good = tmp_path / "good.mcap"
    sink = McapSink(good, PREFIX)
    schema_at = good.stat().st_size  # the schema record comes with the first message
    sink.write(KEYS.frame("ff"), encode(frame(1)), 1)
    sink.close()
    data = good.read_bytes()
    assert data[schema_at] == 0x03  # Schema opcode (MCAP spec)
    wrong_field = tmp_path / "wrong-field.mcap"
    wrong_field.write_bytes(data.replace(b'"seq":', b'"seX":'))
    with pytest.raises(McapFileError, match="wrong-field.mcap: .*bad BioTacFrame"):
        list(read_mcap(wrong_field))
    broken = bytearray(data)
    name_len = schema_at + 9 + 2  # opcode, record length, schema id, then the name's length
    broken[name_len : name_len + 4] = (0xFFFFFFF0).to_bytes(4, "little")
    (tmp_path / "broken.mcap").write_bytes(broken)
    with pytest.raises(McapFileError, match="broken.mcap: corrupt SCHEMA record"):
        list(read_mcap(tmp_path / "broken.mcap"))


@pytest.mark.parametrize("type_name", sorted({name for _, name in STREAM_TYPES}))
def test_every_stream_type_has_a_valid_object_json_schema(type_name):
    kind = resolve_type(type_name)
    schema = json.loads(json_schema(kind))
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["type"] == "object" and schema["title"] == type_name
    assert set(kind.__struct_fields__) == set(schema["properties"])


def test_the_schema_rejects_what_strict_decoding_rejects():
    schema = json.loads(json_schema(BioTacFrame))
    instance = json.loads(msgspec.json.encode(frame(2)))
    jsonschema.validate(instance, schema)
    for bad in ({"electrodes": [1] * 18}, {"pdc": 5000}, {"extra": 1}):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(instance | bad, schema)


def test_recorder_and_command_line_errors_are_one_line(tmp_path, capsys):
    taken = tmp_path / "taken.mcap"
    taken.write_bytes(b"keep me")
    with pytest.raises(RecordError, match="taken.mcap: already exists"):
        Recorder(taken, PREFIX, config=dialler(endpoint(1))).start()
    assert taken.read_bytes() == b"keep me"
    with pytest.raises(RecordError, match="exactly one of"):
        Recorder(tmp_path / "x.mcap", PREFIX)
    with pytest.raises(KeyExprError, match="key expression"):
        Recorder(tmp_path / "x.mcap", PREFIX, ["sensor/**/**/"], config=dialler(endpoint(1)))
    rec = Recorder(tmp_path / "x.mcap", PREFIX, ["sensor/*/frame", "slipguard/other/arm/state"],
                   config=dialler(endpoint(1)))  # fmt: skip
    assert rec.keys == [f"{PREFIX}/sensor/*/frame", "slipguard/other/arm/state"]
    assert main(["--out", str(tmp_path / "y.mcap"), "--duration", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "slipguard record: error: --duration -1.0: must be > 0 seconds"


def test_recover_never_overwrites_the_file_it_reads_nor_another(tmp_path, capsys):
    path = tmp_path / "a.mcap"
    sink = McapSink(path, PREFIX)
    sink.write(KEYS.frame("ff"), encode(frame(0)), 1)
    before = path.read_bytes()
    with pytest.raises(RecordError, match="must not overwrite"):
        recover_mcap(path, path)
    (tmp_path / "b.mcap").write_bytes(b"keep")
    assert main(["--recover", str(path), "--out", str(tmp_path / "b.mcap")]) == 2
    assert "b.mcap" in capsys.readouterr().err
    assert (tmp_path / "b.mcap").read_bytes() == b"keep" and path.read_bytes() == before
    sink.close()


# -- replay: every recorded stream back onto the bus -----------------------------------------
def recording(path: Path, step_ns: int = 20_000_000) -> list[tuple[str, msgspec.Struct]]:
    """A recording of sample_messages(), one every `step_ns` of log time."""
    pairs = sample_messages()
    sink = McapSink(path, PREFIX)
    for i, (key, message) in enumerate(pairs):
        sink.write(key, encode(message), 1_700_000_000_000_000_000 + i * step_ns)
    sink.close()
    return pairs


def replayed(path: Path, to: str, **options) -> tuple[list[tuple[str, bytes]], Counter, float]:
    """What a subscriber under `to` receives from a replay of `path` over loopback zenoh."""
    from slipguard.tools.replay import replay

    got: list[tuple[str, bytes]] = []
    session, ep = listening_session()
    with session, zenoh.open(dialler(ep)) as player:
        session.declare_subscriber(
            f"{to}/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes()))
        )
        start = time.monotonic()
        sent = replay(player, path, PREFIX, to_prefix=to, **options)
        seconds = time.monotonic() - start
        assert wait_until(lambda: len(got) == sum(sent.values()))
    return got, sent, seconds


def test_replay_puts_every_stream_back_in_order_under_another_prefix(tmp_path):
    pairs = recording(tmp_path / "trial.mcap")
    got, sent, _ = replayed(tmp_path / "trial.mcap", "slipguard/again", speed=0)
    moved = [(k.replace(PREFIX, "slipguard/again", 1), m) for k, m in pairs]
    assert [(k, decode(type(m), p)) for (k, p), (_, m) in zip(got, pairs, strict=True)] == moved
    assert sum(sent.values()) == len(pairs)


def test_replay_keeps_the_recorded_pace_and_only_the_streams_asked_for(tmp_path):
    pairs = recording(tmp_path / "trial.mcap", step_ns=20_000_000)
    frames = [(k, m) for k, m in pairs if k == KEYS.frame("ff")]
    got, _, seconds = replayed(tmp_path / "trial.mcap", "slipguard/again", speed=1.0,
                               keys=[KEYS.frame("ff")])  # fmt: skip
    assert [p for _, p in got] == [encode(m) for _, m in frames]
    assert seconds >= (len(frames) - 1) * 0.020  # the frames' log times span 80 ms: never less


def test_recordings_of_two_machines_merge_by_time_with_shared_messages_once(tmp_path):
    from slipguard.data.mcap import iter_mcap

    pairs = sample_messages()
    a, b = McapSink(tmp_path / "a.mcap", PREFIX), McapSink(tmp_path / "b.mcap", PREFIX)
    t0 = 1_700_000_000_000_000_000
    for i, (key, message) in enumerate(pairs):  # each machine saw its own half, in turns
        (a if i % 2 else b).write(key, encode(message), t0 + i * 1_000_000)
    a.write(KEYS.trial_result(), encode(pairs[-2][1]), t0 + len(pairs) * 1_000_000)
    b.write(KEYS.trial_result(), encode(pairs[-2][1]), t0 + len(pairs) * 1_000_000 + 3)
    a.close()
    b.close()
    out = tmp_path / "both.mcap"
    assert main(["--merge", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "--out",
                 str(out)]) == 0  # fmt: skip
    merged = list(iter_mcap(out))
    assert [m.log_time for m in merged] == sorted(m.log_time for m in merged)
    assert [k for k, _ in read_mcap(out)] == [k for k, _ in pairs] + [KEYS.trial_result()]
    with open(out, "rb") as f:  # whole: mcap's own reader and its summary
        assert make_reader(f).get_summary().statistics.message_count == len(pairs) + 1


def test_a_bad_source_is_one_line_and_leaves_no_file_behind(tmp_path, capsys):
    from slipguard.cli import main as slipguard

    good, bad = tmp_path / "a.mcap", tmp_path / "b.mcap"
    recording(good)
    bad.write_bytes(b"not an mcap file at all")
    out = tmp_path / "c.mcap"
    assert main(["--merge", str(good), str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "b.mcap: not an MCAP file" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap", "b.mcap"]  # no .part left
    # replay names the file, before it tries the bus (nothing listens on port 1)
    assert slipguard(["replay", str(tmp_path / "nope.mcap"), "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "nope.mcap: cannot read" in capsys.readouterr().err
