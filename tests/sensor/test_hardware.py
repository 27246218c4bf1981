"""A lab's BioTac driver behind the sensor (`source = "driver"`): the stream checks, the adapter
loading, and the real sensor process reading a driver that skips, repeats, sends late, stalls
and fails (slipguard.testing.flaky_driver)."""

from __future__ import annotations

import time

import pytest
import zenoh
from hypothesis import given
from hypothesis import strategies as st
from test_sensor_service import FINGER, REST, WAIT_S, Listener, Sensor, wait_until

from slipguard.bus.health import Health
from slipguard.messages import BioTacFrame, SensorBaseline, decode
from slipguard.sensor.hardware import (
    DriverError,
    DriverReader,
    FrameStream,
    TrialClock,
    load_driver,
)
from slipguard.testing.flaky_driver import FlakyDriver
from slipguard.testing.heartbeat import rest_frame

FLAKY = "slipguard.testing.flaky_driver:FlakyDriver"


def test_the_stream_drops_late_and_repeated_frames_and_counts_skipped_ones():
    stream = FrameStream(rest_frames=3, stall_ms=100)
    sent = [0, 1, 2, 4, 3, 5, 5, 6]
    out = [stream.on_frame(rest_frame(seq, 0), now_ns=i) for i, seq in enumerate(sent)]
    taken = [m.seq for msgs in out for m in msgs if not isinstance(m, SensorBaseline)]
    assert taken == [0, 1, 2, 4, 5, 6]
    assert [type(m) for m in out[2]][-1] is SensorBaseline  # after the third frame, once
    assert sum(isinstance(m, SensorBaseline) for msgs in out for m in msgs) == 1
    c = stream.counts
    assert (c.taken, c.late, c.lost) == (6, 2, 0)  # 3 came late (after 4): late, not lost


def test_a_trials_frames_go_on_the_arms_clock_from_its_frame_0_tared_anew():
    clock = TrialClock(rest_frames=2)
    clock.on_arm(57)  # the previous trial's arm state, still in flight
    assert clock.on_frame(rest_frame(900, 9000)) == []  # the arm has not started this trial
    clock.on_arm(0)
    out = [clock.on_frame(rest_frame(901, 9010))]
    clock.on_arm(1)
    clock.on_arm(2)  # a slow sensor: the arm's frame 1 gets no BioTac frame
    out.append(clock.on_frame(rest_frame(902, 9020)))
    out.append(clock.on_frame(rest_frame(903, 9030)))  # ahead by one: the arm's next frame
    out.append(clock.on_frame(rest_frame(904, 9040)))  # two ahead: dropped
    frames = [m for msgs in out for m in msgs if not isinstance(m, SensorBaseline)]
    assert [f.seq for f in frames] == [0, 2, 3]
    assert [f.stamp_ns for f in frames] == [9010, 9020, 9030]  # the driver's stamps kept
    assert clock.ahead == 1
    assert isinstance(out[1][-1], SensorBaseline) and out[1][-1].frames == 2  # this trial's rest


@given(
    st.lists(
        st.one_of(
            st.tuples(st.just("arm"), st.integers(0, 50)),
            st.tuples(st.just("frame"), st.integers(0, 10**6)),
        ),
        max_size=80,
    )
)
def test_a_trials_frame_seqs_rise_and_never_lead_the_arm_by_more_than_one(events):
    clock, arm_seen, seqs = TrialClock(rest_frames=1), None, []
    for kind, value in events:
        if kind == "arm":
            clock.on_arm(value)
            if arm_seen is not None or value == 0:
                arm_seen = value if arm_seen is None else max(arm_seen, value)
        else:
            for m in clock.on_frame(rest_frame(value, 0)):
                if isinstance(m, BioTacFrame):
                    seqs.append(m.seq)
                    assert m.seq <= arm_seen + 1
    assert seqs == sorted(set(seqs)) and (not seqs or seqs[0] == 0)


def test_a_driver_whose_seq_starts_over_is_followed_not_silenced():
    stream = FrameStream(rest_frames=1, stall_ms=100)
    for seq in range(300):
        stream.on_frame(rest_frame(seq, 0), now_ns=seq)
    assert stream.on_frame(rest_frame(5, 0), now_ns=300)  # 295 below the last: a restart
    assert stream.on_frame(rest_frame(6, 0), now_ns=301)
    assert stream.on_frame(rest_frame(3, 0), now_ns=302) == []  # a little below: late
    stream.check(10**9)  # stalled
    assert stream.on_frame(rest_frame(0, 0), now_ns=10**9)  # after a stall, any lower seq
    c = stream.counts
    assert (c.restarts, c.late, c.lost, c.taken) == (2, 1, 0, 303)


def test_a_stall_is_seen_after_stall_ms_counted_once_and_ends_with_the_next_frame():
    stream = FrameStream(rest_frames=1, stall_ms=100)
    assert not stream.check(10**12)  # no frame yet: waiting, not stalled
    stream.on_frame(rest_frame(0, 0), now_ns=0)
    assert not stream.check(99_000_000)
    assert stream.check(100_000_000) and stream.check(900_000_000)
    assert stream.counts.stalls == 1
    stream.on_frame(rest_frame(1, 0), now_ns=950_000_000)
    assert not stream.stalled and not stream.check(1_000_000_000)


def test_the_flaky_schedule():
    d = FlakyDriver(frames=10, skip=[3], late=[5], duplicate=[7])
    assert d.schedule == [0, 1, 2, 4, 6, 5, 7, 7, 8, 9]


def test_a_driver_that_cannot_be_found_or_built_is_one_line():
    for spec, match in [("nocolon", "expected module:Class"),
                        ("no_such_module_x:D", "No module named"),
                        ("slipguard.testing.flaky_driver:Nope", "has no attribute")]:  # fmt: skip
        with pytest.raises(DriverError, match=match):
            load_driver(spec, {})
    with pytest.raises(DriverError, match="driver_options {'colour': 1}"):
        load_driver(FLAKY, {"colour": 1})


def test_the_reader_hands_every_frame_over_and_closes_the_driver():
    got = []
    driver = FlakyDriver(frames=20, rate_hz=1000.0)
    reader = DriverReader(driver, got.append)
    assert wait_until(lambda: len(got) == 20)
    reader.close()
    assert [f.seq for f in got] == list(range(20)) and driver.opened and driver.closed


def write_config(path, **options) -> str:
    opts = ", ".join(f"{k} = {v!r}".replace("'", '"') for k, v in options.items())
    path.write_text(f'[sensor]\nsource = "driver"\ndriver = "{FLAKY}"\nstall_ms = 100.0\n'
                    f"driver_options = {{ {opts} }}\n".replace("True", "true"))  # fmt: skip
    return str(path)


def sensor_health(listener: Listener) -> Health:
    replies = list(listener.session.get(listener.keys.health("sensor"), timeout=10.0))
    return decode(Health, replies[0].ok.payload.to_bytes())


def test_the_sensor_process_reads_a_misbehaving_driver_and_says_what_it_did(tmp_path):
    config = write_config(tmp_path / "stack.toml", frames=300, skip=[50, 51], late=[100],
                          duplicate=[120], stall_at=200, stall_s=0.5, bad=[150])  # fmt: skip
    with Sensor("--config", config) as sensor, Listener(sensor) as listener:
        assert wait_until(lambda: sensor_health_or_none(listener, "stalls", "2"), 3 * WAIT_S), (
            sensor.log()
        )  # the mid-stream stall, then the end of the stream
        health = sensor_health(listener)
        seqs = [f.seq for f in listener.frames]
        baselines = listener.query_baseline()
        assert sensor.interrupt() == 0, sensor.log()
    s = health.state
    # 300 seqs: 2 never sent, 1 sent after its successor, 1 sent twice, 1 with an impossible
    # Pdc (rejected, so lost to the stream too)
    assert (s["taken"], s["late"], s["lost"], s["driver"]) == ("296", "2", "3", "stalled")
    frame_key = listener.keys.frame(FINGER)
    counted = health.keys[frame_key]
    # dropped counts gaps as they are seen (50, 51, 150, and 100 before it came late); the
    # state's lost, the frames that never made it
    assert (counted.late, counted.dropped, counted.rejected) == (2, 4, 1)
    # from whenever the test joined (the driver streams from the start; on a busy machine the
    # test may join late): every frame taken, in order, once, and none of the lost or late ones
    assert seqs and seqs == [q for q in range(seqs[0], 300) if q not in {50, 51, 100, 150}]
    assert [b.frames for b in baselines] == [REST] and baselines[0].sensor_id == "flaky"
    log = sensor.log()
    assert "driver skipped 2 frame(s) before seq 52" in log and "driver stalled" in log


def sensor_health_or_none(listener: Listener, field: str, value: str) -> bool:
    try:
        return sensor_health(listener).state.get(field) == value
    except (IndexError, AttributeError, zenoh.ZError):
        return False


def test_a_driver_that_fails_is_reported_and_the_sensor_keeps_answering(tmp_path):
    config = write_config(tmp_path / "stack.toml", frames=30, fail_after=True)
    with Sensor("--config", config) as sensor, Listener(sensor) as listener:
        want = "failed: OSError: the board stopped answering (simulated)"
        assert wait_until(lambda: sensor_health_or_none(listener, "driver", want), 3 * WAIT_S), (
            sensor.log()
        )
        time.sleep(0.2)
        assert sensor_health(listener).state["taken"] == "30"  # still answering
        assert sensor.interrupt() == 0
    assert "sensor driver failed: OSError" in sensor.log()


def test_a_driver_source_without_a_driver_is_a_one_line_config_error(tmp_path):
    path = tmp_path / "stack.toml"
    path.write_text('[sensor]\nsource = "driver"\n')
    with Sensor("--config", path) as sensor:
        assert sensor.wait() != 0
    assert "sensor source driver needs `driver` (module:Class)" in sensor.log()
