"""Lead time on synthetic traces with a known onset of sliding."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from slipguard.predictor.evaluation.lead import (
    approach_start,
    lead_frames,
    summarize,
    window_start,
)
from slipguard.tactile.labels import slip_onset

#                 0   1  2  3  4  5  6  7  8  9 10 11 12 13 14 15
TRUTH = np.array([-1, -1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, -1], np.int8)
ONSET = 11  # a touch-down slide at frame 2, then an approach of 8 static frames (3-10)


def said_at(*frames: int) -> np.ndarray:
    out = np.zeros(len(TRUTH), bool)
    out[list(frames)] = True
    return out


def test_the_onset_the_approach_and_the_window_of_the_trace():
    assert slip_onset(TRUTH) == ONSET
    assert approach_start(TRUTH, ONSET) == 3
    assert window_start(TRUTH, ONSET, 5) == 6  # tau_f 5: read from 5 frames before the onset
    assert window_start(TRUTH, ONSET, 20) == 3  # a long horizon: the whole approach
    assert window_start(TRUTH, ONSET, 0) == ONSET  # a detector: from the onset on


def test_lead_is_positive_ahead_of_the_onset_zero_on_it_negative_late():
    assert lead_frames(said_at(7), TRUTH, ONSET, 10) == 4
    assert lead_frames(said_at(11), TRUTH, ONSET, 10) == 0
    assert lead_frames(said_at(13), TRUTH, ONSET, 10) == -2
    assert lead_frames(said_at(), TRUTH, ONSET, 10) is None


def test_a_slip_said_before_the_window_is_a_false_alarm_not_a_lead():
    # the detector answering the real one-frame slide at touch-down, then the onset 1 late
    assert lead_frames(said_at(2, 12), TRUTH, ONSET, 0) == -1
    # a model that says slip on every frame leads by its horizon, not by the whole approach
    always = np.ones(len(TRUTH), bool)
    assert lead_frames(always, TRUTH, ONSET, 5) == 5
    assert lead_frames(always, TRUTH, ONSET, 0) == 0
    assert lead_frames(said_at(7), TRUTH, ONSET, 2) is None  # said early, then never again


@given(first=st.integers(3, 14), horizon=st.integers(0, 20))
def test_a_model_that_says_slip_from_frame_k_on_leads_by_onset_minus_k_capped_by_tau(
    first, horizon
):
    said = np.arange(len(TRUTH)) >= first
    want = min(ONSET - first, horizon, ONSET - approach_start(TRUTH, ONSET))
    assert lead_frames(said, TRUTH, ONSET, horizon) == want


def test_summary_counts_misses_and_the_share_ahead():
    s = summarize([4, 0, -2, None], [8, 8, 8, 8])
    assert (s.n, s.missed, s.median, s.approach) == (4, 1, 0.0, 8.0)
    assert s.ahead == 1 / 3 and s.q1 == -1.0 and s.q3 == 2.0
    assert np.isnan(summarize([None], [8]).median)
