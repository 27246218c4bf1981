"""`slipguard bench hand` on a short real-time run with two fingers: the predictor process
answers both streams and the report holds a row per run (the figures belong in the note)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from slipguard.experiments.bench_hand import _frames, measure, report
from slipguard.predictor.models import Registry

pytestmark = pytest.mark.realtime


def test_two_fingers_are_answered_and_reported_against_one(quick_registry: Path,
                                                           quick_dataset: Path):  # fmt: skip
    raw = _frames(quick_dataset)
    served = len(Registry(quick_registry).names())
    runs = [measure(quick_registry, raw, n, seconds=1.0) for n in (1, 2)]
    for run in runs:
        assert run.frames == run.fingers * 100  # 1 s at 100 Hz for every finger
        assert run.models == served and run.answered > 0 and run.answered <= run.frames
        assert math.isfinite(run.p50_ms) and run.p50_ms <= run.p99_ms and run.cpu > 0
    text = report(runs)
    assert f"| 2 | {served} | 200 |" in text and "2 fingers / 1 finger: p50" in text, text
