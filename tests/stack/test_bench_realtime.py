"""`slipguard bench realtime` on a short trial: the loop's hops are each seen by the observer
and reported beside raw zenoh (the figures belong in the note, not in an assertion)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from slipguard.experiments.bench_realtime import measure, report

pytestmark = pytest.mark.realtime


def test_a_short_realtime_trial_reports_every_hop_of_the_loop(quick_registry: Path):
    run = measure(quick_registry, seconds=3.0)
    assert run.frames >= 300 and math.isfinite(run.e2e_p50_ms)
    assert [h.split(" (")[-1] for h in run.hops] == [
        "arm stamp -> contact out", "sensor)", "predictor)", "controller)"]  # fmt: skip
    assert all(0 <= p50 <= p99 for p50, p99 in run.hops.values()), run.hops
    text = report(run)
    assert "| hop: frame -> prediction (predictor) |" in text and "four raw one-way" in text
