"""`slipguard sensor --source replay` as a real process: a dataset trial at full speed (once and
looping), the real slide recordings at 100 Hz, a live stream recorded to MCAP and replayed, and
bad input. The test side is a zenoh peer dialling the sensor's loopback endpoint (multicast off).
"""

from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from slipguard.bus import Keys, endpoint, free_ports, zenoh_config
from slipguard.config.files import CollectConfig
from slipguard.data.dataset import Trial, load_dataset
from slipguard.data.mcap import McapSink, read_mcap
from slipguard.experiments.collect import collect
from slipguard.messages import BioTacFrame, SensorBaseline, decode, encode
from slipguard.sensor import importers
from slipguard.sensor.replay import FRAME_PERIOD_NS, open_replay
from slipguard.tools.record import Recorder

WAIT_S = 30.0  # generous: the machine is shared and slow; nothing asserts a duration
FINGER = "index"  # the default finger chunk
REST = 20  # frames averaged into the baseline (SensorConfig.rest_frames default)
SENSOR = [sys.executable, "-m", "slipguard", "sensor"]
_PREFIXES = itertools.count()


# -- helpers ---------------------------------------------------------------------------------
def wait_until(cond, timeout: float = WAIT_S) -> bool:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


class Sensor:
    """`python -m slipguard sensor ARGS` listening on a fresh loopback port, own prefix."""

    def __init__(self, *args: str | Path) -> None:
        self.ep = endpoint(free_ports(1)[0])
        self.keys = Keys(f"slipguard/tss{os.getpid()}x{next(_PREFIXES)}")
        bus = ["--name", "sensor", "--prefix", self.keys.prefix, "--mode", "peer"]
        cmd = [*SENSOR, *map(str, args), *bus, "--listen", self.ep]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.err: list[str] = []
        self._reader = threading.Thread(target=lambda: self.err.extend(self.proc.stderr))
        self._reader.daemon = True
        self._reader.start()

    def log(self) -> str:
        return "".join(self.err)

    def wait(self) -> int:
        """Its exit code once it stops by itself."""
        try:
            rc = self.proc.wait(WAIT_S)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the sensor did not stop: {self.log()}") from None
        self._reader.join(WAIT_S)  # its whole stderr is in
        return rc

    def interrupt(self) -> int:
        """SIGINT (Ctrl-C) and its exit code."""
        self.proc.send_signal(signal.SIGINT)
        return self.wait()

    def __enter__(self) -> Sensor:
        return self

    def __exit__(self, *_exc: object) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(WAIT_S)


class Listener:
    """A test session on the sensor's endpoint: every frame and baseline, in arrival order."""

    def __init__(self, sensor: Sensor) -> None:
        self.keys = sensor.keys
        self.session = zenoh.open(zenoh_config("peer", [], [sensor.ep]))
        self.events: list[BioTacFrame | SensorBaseline] = []  # one subscriber: one order
        frame_key = self.keys.frame(FINGER)

        def on_sample(s: zenoh.Sample) -> None:
            kind = BioTacFrame if str(s.key_expr) == frame_key else SensorBaseline
            self.events.append(decode(kind, s.payload.to_bytes()))

        self.session.declare_subscriber(self.keys.sensor(FINGER), on_sample)

    @property
    def frames(self) -> list[BioTacFrame]:
        return [e for e in list(self.events) if isinstance(e, BioTacFrame)]

    @property
    def baselines(self) -> list[SensorBaseline]:
        return [e for e in list(self.events) if isinstance(e, SensorBaseline)]

    def query_baseline(self) -> list[SensorBaseline]:
        replies = self.session.get(self.keys.baseline(FINGER), timeout=10.0)
        return [decode(SensorBaseline, r.ok.payload.to_bytes()) for r in replies if r.ok]

    def __enter__(self) -> Listener:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.session.close()


def counts(frames: list[BioTacFrame]) -> np.ndarray:
    return np.array([f.vector() for f in frames])


def check_baseline(baseline: SensorBaseline, raw: np.ndarray) -> None:
    """The mean of the first REST frames, stamped with the last of them."""
    assert baseline.frames == REST
    assert baseline.stamp_ns == (REST - 1) * FRAME_PERIOD_NS
    np.testing.assert_allclose(baseline.values, raw[:REST].mean(axis=0), rtol=0, atol=1e-9)


def replay_trial(dataset: Path, trial: Trial) -> tuple:
    """The sensor options that replay one trial of a dataset."""
    return ("--source", "replay", "--replay", dataset, "--trial", trial.meta["id"])


def check_frames(frames: list[BioTacFrame], raw: np.ndarray) -> None:
    """Seq 0, 1, ... stamped every 10 ms, counts equal to `raw`'s rows."""
    assert [f.seq for f in frames] == list(range(len(raw)))
    assert [f.stamp_ns for f in frames] == [s * FRAME_PERIOD_NS for s in range(len(raw))]
    np.testing.assert_array_equal(counts(frames), raw)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A two-trial simulated dataset (~2 s to collect)."""
    out = tmp_path_factory.mktemp("dataset")
    config = CollectConfig(
        objects=["ball", "tape"], target_pdc=[50.0], repetitions=1, procedures=["slip"]
    )
    collect(out, seed=0, config=config, workers=2, progress=False)
    return out


@pytest.fixture(scope="module")
def trial(dataset) -> Trial:
    """The dataset's second trial: replayed by --trial, not as the default first."""
    trials = load_dataset(dataset)
    assert len(trials) == 2 and len(trials[1].raw()) > 2 * REST
    return trials[1]


# -- 1. a dataset trial as fast as possible ---------------------------------------------------
def test_full_speed_replay_sends_every_frame_in_order_then_stops_by_itself(dataset, trial):
    raw = trial.raw()
    with Sensor(*replay_trial(dataset, trial), "--rate", "0") as sensor, Listener(sensor) as got:
        assert sensor.wait() == 0, sensor.log()
        assert wait_until(lambda: len(got.frames) >= len(raw)), (len(got.frames), sensor.log())
        events = list(got.events)
    frames = [e for e in events if isinstance(e, BioTacFrame)]
    check_frames(frames, raw)
    baselines = [i for i, e in enumerate(events) if isinstance(e, SensorBaseline)]
    assert baselines == [REST], "one baseline, right after the rest frames"
    check_baseline(events[REST], raw)
    assert sensor.log().count("replay finished") == 1, sensor.log()


def test_looping_replay_repeats_the_trial_and_keeps_one_baseline_it_answers(dataset, trial):
    raw = trial.raw()
    n = len(raw)
    looping = Sensor(*replay_trial(dataset, trial), "--rate", "0", "--loop")
    with looping as sensor, Listener(sensor) as got:
        assert wait_until(lambda: len(got.frames) >= 2 * n + REST), sensor.log()
        answered = got.query_baseline()
        rc = sensor.interrupt()
    assert rc == 0, sensor.log()
    frames = got.frames[: 2 * n + REST]  # two passes and the rest frames of a third
    assert [f.seq for f in frames] == [s % n for s in range(len(frames))]
    np.testing.assert_array_equal(counts(frames), np.concatenate([raw, raw, raw[:REST]]))
    assert len(got.baselines) == 1, "a loop replays the same rest: the baseline stays"
    check_baseline(got.baselines[0], raw)
    assert answered == got.baselines, "the queryable answers the published baseline"


# -- 2. the real recordings at 100 Hz ---------------------------------------------------------
@pytest.fixture(scope="module")
def slide_file(real_root: Path) -> Path:
    """A short biotac-slide sample (~600 frames, tared counts) of the real recordings."""
    files = sorted((real_root / importers.SLIDE_DIR).glob("*/*_bio.csv"))
    assert files, f"no biotac-slide *_bio.csv under {real_root}"
    return files[0]


def test_real_slide_recording_replays_at_about_100_hz(slide_file):
    expected = open_replay(slide_file).counts  # what the file holds, as whole counts
    with Sensor("--replay", slide_file) as sensor, Listener(sensor) as got:  # default 100 Hz
        assert wait_until(lambda: len(got.frames) >= REST + 5), sensor.log()
        n0, t0 = len(got.frames), time.monotonic()
        time.sleep(1.0)
        n1, t1 = len(got.frames), time.monotonic()
        answered = got.query_baseline()
        rc = sensor.interrupt()
    assert rc == 0, sensor.log()
    rate = (n1 - n0) / (t1 - t0)
    print(f"real slide replay: {rate:.1f} frames/s over {t1 - t0:.2f} s")
    assert 50 <= rate <= 150, f"{rate:.1f} frames/s, expected about 100"
    frames = got.frames
    assert len(frames) < len(expected), "stopped by SIGINT before the file's end"
    check_frames(frames, expected[: len(frames)])
    assert len(answered) == 1 and answered == got.baselines
    check_baseline(answered[0], expected)


# -- 3. record a live stream, replay the recording ---------------------------------------------
def test_a_recorded_live_stream_replays_the_same_frames_renumbered(dataset, trial, tmp_path):
    raw, out = trial.raw(), tmp_path / "live.mcap"
    streaming = Sensor(*replay_trial(dataset, trial), "--rate", "100", "--loop")
    with streaming as live, Listener(live) as watcher:
        assert wait_until(lambda: len(watcher.frames) >= 30), live.log()  # join mid-stream
        key = live.keys.frame(FINGER)
        with Recorder(out, live.keys.prefix, config=zenoh_config("peer", [], [live.ep])) as rec:
            assert wait_until(lambda: rec.stats().written[key] >= 60), rec.stats()
        assert live.interrupt() == 0, live.log()
    recorded = [m for k, m in read_mcap(out) if k == key]
    seqs = np.array([f.seq for f in recorded])
    assert seqs[0] > 0, "the recording should start mid-stream"
    assert np.all(np.diff(seqs) % len(raw) == 1), f"gaps in the recording: {seqs}"
    np.testing.assert_array_equal(counts(recorded), raw[seqs])

    with (
        Sensor("--source", "replay", "--replay", out, "--rate", "0") as again,
        Listener(again) as got,
    ):
        assert again.wait() == 0, again.log()
        assert wait_until(lambda: len(got.frames) >= len(recorded)), again.log()
    check_frames(got.frames, raw[seqs])  # same counts, seq from 0
    assert len(got.baselines) == 1
    check_baseline(got.baselines[0], raw[seqs])


# -- 4. bad input -----------------------------------------------------------------------------
def test_bad_input_is_a_one_line_error_and_exit_code_2(dataset, tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap recording")
    good = tmp_path / "good.mcap"
    sink = McapSink(good, "slipguard/bad")
    frame = open_replay(dataset).frame(0)
    sink.write("slipguard/bad/sensor/index/frame", encode(frame), 1)
    sink.close()
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(good.read_bytes().replace(b'"seq":', b'"seX":'))
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[sensor]\nnope = 1\n")
    cases = {  # arguments -> what the one line must say
        ("--replay", "/nonexistent"): "/nonexistent: no such file or directory",
        ("--source", "replay", "--replay", junk): "junk.mcap: not an MCAP file",
        ("--source", "replay", "--replay", broken): "broken.mcap: .*bad BioTacFrame",
        ("--source", "replay"): "sensor source replay needs `replay`",
        ("--source", "sim", "--replay", dataset): "--replay .*: needs --source replay",
        ("--config", bad_toml): r"bad.toml: .*unknown field `nope`",
    }
    running = {args: Sensor(*args) for args in cases}  # all at once: they are mostly start-up
    for args, sensor in running.items():
        with sensor:
            rc = sensor.wait()
        err = sensor.log()
        lines = err.strip().splitlines()
        assert rc == 2, (args, err)
        assert len(lines) == 1, (args, err)
        assert lines[0].startswith("slipguard sensor: error: "), (args, err)
        assert re.search(cases[args], lines[0]), (args, lines[0])


# -- 5. help --------------------------------------------------------------------------------
def test_help_describes_the_replay_source():
    done = subprocess.run([*SENSOR, "--help"], capture_output=True, text=True, timeout=WAIT_S)
    assert done.returncode == 0, done.stderr
    assert "--replay" in done.stdout and "--rate" in done.stdout and "--loop" in done.stdout
    assert "replay" in done.stdout.split("options:")[0], "the description explains replay"
