"""A simulated BioTac driver that misbehaves on purpose, for the sensor's `source = "driver"`.

It sends rest frames at `rate_hz` with its own seq, and on schedule: skips seqs (`skip`), sends
an old frame again after a newer one (`late`), repeats a frame (`duplicate`), goes silent for
`stall_s` before frame `stall_at`, sends impossible counts (`bad`), and finally fails
(`fail_after`: its read raises) or just stops sending. It stands in for a lab's Cheetah or
serial driver in tests (tests/sensor/test_hardware.py) and shows what such a class looks like.
"""

from __future__ import annotations

import time

import msgspec

from slipguard.messages import BioTacFrame
from slipguard.testing.heartbeat import rest_frame


class FlakyDriver:
    """A FrameDriver (slipguard.sensor.hardware) with scheduled faults."""

    def __init__(
        self,
        frames: int = 300,
        rate_hz: float = 100.0,
        skip: list[int] | None = None,
        late: list[int] | None = None,
        duplicate: list[int] | None = None,
        stall_at: int = -1,
        stall_s: float = 0.0,
        fail_after: bool = False,
        bad: list[int] | None = None,
    ) -> None:
        self.schedule = self._schedule(frames, set(skip or ()), set(late or ()),
                                       set(duplicate or ()))  # fmt: skip
        self.period_s, self.stall_at, self.stall_s = 1.0 / rate_hz, stall_at, stall_s
        self.fail_after = fail_after
        self.bad = set(bad or ())  # seqs sent with a Pdc over the 12-bit ADC (a broken read)
        self.opened = self.closed = False
        self._next = 0
        self._due = 0.0

    @staticmethod
    def _schedule(n: int, skip: set[int], late: set[int], duplicate: set[int]) -> list[int]:
        """The seqs it sends, in order: skipped ones left out, a late one after its successor,
        a duplicated one twice."""
        out: list[int] = []
        for seq in range(n):
            if seq in skip:
                continue
            if seq - 1 in late:
                out += [seq, seq - 1]
                continue
            if seq in late:
                continue
            out += [seq, seq] if seq in duplicate else [seq]
        return out

    def open(self) -> None:
        self.opened = True
        self._due = time.monotonic()

    def read(self, timeout_s: float) -> BioTacFrame | None:
        if self._next >= len(self.schedule):
            if self.fail_after:
                raise OSError("the board stopped answering (simulated)")
            time.sleep(timeout_s)
            return None
        seq = self.schedule[self._next]
        if seq == self.stall_at and self.stall_s > 0:
            self._due += self.stall_s
            self.stall_at = -1  # once
        wait = self._due - time.monotonic()
        if wait > timeout_s:
            time.sleep(timeout_s)
            return None
        time.sleep(max(wait, 0.0))
        self._due += self.period_s
        self._next += 1
        frame = rest_frame(seq, time.time_ns(), sensor_id="flaky")
        if seq in self.bad:  # as a driver's code builds it: no constraint checked
            frame = BioTacFrame(**{**msgspec.structs.asdict(frame), "pdc": 5000})
        return frame

    def close(self) -> None:
        self.closed = True
