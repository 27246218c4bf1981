"""Frames from a real BioTac: the adapter a lab writes for its driver, and the stream core that
checks what any driver delivers (issue 15).

A driver is one small class (`FrameDriver`): `open()`, `read(timeout_s)` -> the next frame or
None, `close()`. Write one for SynTouch's Cheetah SPI adapter or a serial board and name it in
the stack config, with no change to the service:

    [sensor]
    source = "driver"
    driver = "mylab.biotac:CheetahDriver"      # module:Class, built with driver_options
    driver_options = { port = "/dev/ttyUSB0" }

The service reads it on a thread of its own (reads block) and hands each frame to its loop. A
ROS 2 driver needs no class: `source = "ros2"` takes the frames `slipguard ros2-bridge`
publishes. Either way `FrameStream` keeps the stream honest: a frame whose seq is not newer than
the last one (late, duplicated) is dropped and counted late; a seq gap counts the frames the
driver lost (one that then arrives late is late, not lost); a seq far below the last, or any
lower seq after a stall, is a restarted driver and the stream goes on from it; no frame for
`stall_ms` marks the driver stalled until frames come back.

In a trial (a TrialSpec on `<prefix>/sensor/trial`) `TrialClock` numbers the checked frames on
the arm's frame clock: the real arm publishes its ArmState `seq` 100 times a second from the
trial's start, and each frame takes the arm's newest seq, so the controller joins frame k with
the arm's state k. The driver's own seq and stamp keep counting and checking the stream.
"""

from __future__ import annotations

import importlib
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import msgspec

from slipguard.errors import UserError
from slipguard.messages import BioTacFrame, SensorBaseline
from slipguard.sensor.core import RestTare

log = logging.getLogger("slipguard.sensor")
READ_TIMEOUT_S = 0.1  # a driver's read returns at least this often, so a stop is noticed


class FrameDriver(Protocol):
    """What a lab implements for its BioTac hardware."""

    def open(self) -> None:
        """Connect to the sensor (raise with a one-line reason if it cannot)."""

    def read(self, timeout_s: float) -> BioTacFrame | None:
        """The next frame, in raw counts with the driver's own seq and stamp, or None when
        none came within `timeout_s`."""

    def close(self) -> None:
        """Release the hardware (called once, also after a failed read)."""


class DriverError(UserError):
    """A driver that cannot be found, built or opened."""


def load_driver(spec: str, options: dict[str, Any]) -> FrameDriver:
    """The driver class named `module:Class`, built with `options`."""
    module_name, _, class_name = spec.partition(":")
    if not module_name or not class_name:
        raise DriverError(f"sensor driver {spec!r}: expected module:Class")
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as err:
        raise DriverError(f"sensor driver {spec!r}: {err}") from None
    try:
        return cls(**options)
    except TypeError as err:
        raise DriverError(f"sensor driver {spec!r} with driver_options {options}: {err}") from None


RESTART_BACK = 100  # a seq this far below the last one (1 s of frames): the driver restarted
MISSING_KEPT = 1000  # skipped seqs remembered, so one that arrives late is not counted lost


@dataclass
class StreamCounts:
    """What a stream of driver frames did so far."""

    taken: int = 0
    late: int = 0  # not newer than the last frame taken (reordered, repeated): dropped
    lost: int = 0  # seq numbers the driver skipped and never sent
    stalls: int = 0  # times no frame came for stall_ms
    restarts: int = 0  # the driver's seq started over (after a stall, or far below the last)


class FrameStream:
    """Driver frames in, checked frames and the rest baseline out; explicit time, no clock."""

    def __init__(self, rest_frames: int, stall_ms: float) -> None:
        self.tare = RestTare(rest_frames)
        self.stall_ns = int(stall_ms * 1e6)
        self.counts = StreamCounts()
        self.last_seq: int | None = None
        self.last_ns: int | None = None  # when the last frame was taken
        self.stalled = False
        self._missing: set[int] = set()  # recently skipped seqs

    def on_frame(self, frame: BioTacFrame, now_ns: int) -> list[BioTacFrame | SensorBaseline]:
        """The frame (and the baseline once the rest frames are in), or nothing if late."""
        last = self.last_seq
        if last is not None and frame.seq <= last:
            if self.stalled or frame.seq + RESTART_BACK < last:  # a restarted driver
                self.counts.restarts += 1
                self._missing.clear()
                last = None
            else:
                self.counts.late += 1
                if frame.seq in self._missing:  # counted lost when its successor came
                    self._missing.discard(frame.seq)
                    self.counts.lost -= 1
                return []
        if last is not None and frame.seq > last + 1:
            self.counts.lost += frame.seq - last - 1
            if frame.seq - last - 1 <= MISSING_KEPT:
                self._missing.update(range(last + 1, frame.seq))
                while len(self._missing) > MISSING_KEPT:
                    self._missing.discard(min(self._missing))
        self.last_seq, self.last_ns, self.stalled = frame.seq, now_ns, False
        self.counts.taken += 1
        baseline = self.tare.push(frame)
        return [frame] if baseline is None else [frame, baseline]

    def check(self, now_ns: int) -> bool:
        """Is the driver stalled now? A new stall is counted once."""
        if self.last_ns is None or self.stalled or now_ns - self.last_ns < self.stall_ns:
            return self.stalled
        self.stalled = True
        self.counts.stalls += 1
        return True


class TrialClock:
    """A trial on a streaming sensor: its frames renumbered on the arm's frame clock and tared
    anew over the trial's first `rest_frames` frames. Pure: arm seqs and frames in.

    The trial's first frame is frame 0 (the controller starts a trial's stream there); after it
    a frame takes the newest arm seq seen, or the one after the last frame's when the sensor
    runs ahead of the arm's clock (two frames in one arm period); a frame two ahead is dropped
    (`ahead`). A sensor slower than the arm leaves a seq without a frame, which the real-time
    controller skips. Before the arm's frame 0 of this trial (what arrives before it is the
    previous trial's, in flight) no frame is published."""

    def __init__(self, rest_frames: int) -> None:
        self.tare = RestTare(rest_frames)
        self.arm_seq: int | None = None  # the arm's newest frame of this trial
        self.last: int | None = None  # the seq the last frame was given
        self.ahead = 0  # frames dropped for running ahead of the arm's clock

    def on_arm(self, seq: int) -> None:
        if self.arm_seq is None and seq != 0:
            return  # the previous trial's arm state, still in flight
        self.arm_seq = seq if self.arm_seq is None else max(self.arm_seq, seq)

    def on_frame(self, frame: BioTacFrame) -> list[BioTacFrame | SensorBaseline]:
        """The frame on the arm's clock (and the trial's baseline once its rest is in)."""
        if self.arm_seq is None:
            return []  # the arm has not started the trial yet
        seq = 0 if self.last is None else max(self.last + 1, self.arm_seq)
        if seq > self.arm_seq + 1:
            self.ahead += 1
            return []
        self.last = seq
        frame = msgspec.structs.replace(frame, seq=seq)
        baseline = self.tare.push(frame)
        return [frame] if baseline is None else [frame, baseline]


class DriverReader:
    """A driver read on its own thread; each frame handed to `push` (the service's loop)."""

    def __init__(self, driver: FrameDriver, push: Callable[[BioTacFrame], None]) -> None:
        self.driver, self.push = driver, push
        self.error: str = ""
        self._stop = threading.Event()
        try:
            driver.open()
        except Exception as err:
            raise DriverError(f"sensor driver did not open: {type(err).__name__}: {err}") from None
        self.thread = threading.Thread(target=self._run, name="sensor-driver", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                frame = self.driver.read(READ_TIMEOUT_S)
                if frame is not None:
                    self.push(frame)
        except Exception as err:  # a broken driver stops reading; the service says why
            self.error = f"{type(err).__name__}: {err}"
            log.error("sensor driver failed: %s", self.error)
        finally:
            self.driver.close()

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5 * READ_TIMEOUT_S + 1.0)
