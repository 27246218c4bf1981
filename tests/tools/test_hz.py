"""`slipguard hz`: the statistics of arrivals (property tests) and the tool on live streams."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from slipguard.tools.hz import GAP_FACTOR, rate


@given(st.integers(3, 500), st.floats(1e-3, 1.0), st.floats(0, 1e4))
def test_evenly_spaced_arrivals_have_their_rate_and_no_gap(n, period, t0):
    r = rate(t0 + period * np.arange(n), np.arange(n))
    assert r.count == n and r.hz == pytest.approx(1 / period, rel=1e-6)
    assert r.period_ms == pytest.approx(period * 1e3, rel=1e-6)
    assert r.gaps == 0 and r.missing == 0 and r.reordered == 0
    assert r.jitter_ms == pytest.approx(0, abs=1e-6 * period * 1e3 + 1e-9)


@given(st.integers(10, 200), st.data())
def test_dropped_messages_show_as_gaps_and_missing_seqs(n, data):
    # at most a quarter dropped: most inter-arrivals stay one period, the median too
    dropped = data.draw(st.sets(st.integers(1, n - 2), min_size=1, max_size=n // 4))
    keep = np.array([i for i in range(n) if i not in dropped])
    r = rate(0.01 * keep, keep)
    assert r.missing == len(dropped) and r.reordered == 0
    runs = np.sum(np.diff(keep) > 1)  # consecutive drops make one gap
    assert r.gaps == runs and r.max_gap_ms >= 20 - 1e-6
    assert r.period_ms == pytest.approx(10) and r.max_gap_ms > GAP_FACTOR * 10


def test_reordered_seqs_are_counted_and_a_message_without_seq_has_none():
    r = rate([0.0, 0.01, 0.02, 0.03], [0, 2, 1, 3])
    assert r.reordered == 1 and r.missing == 0  # late, not lost
    assert rate([0.0, 0.01, 0.03], None).missing is None
    assert rate([0.0], [0]) is None
