"""Lead time on synthetic traces with a known onset of sliding."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from slipguard.predictor.evaluation.lead import approach_start, lead_frames, summarize
from slipguard.tactile.labels import slip_onset

#                 0   1  2  3  4  5  6  7  8  9 10 11 12 13 14 15
TRUTH = np.array([-1, -1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, -1], np.int8)
ONSET = 11  # a touch-down slide at frame 2, then an approach of 8 static frames (3-10)


def said_at(*frames: int) -> np.ndarray:
    out = np.zeros(len(TRUTH), bool)
    out[list(frames)] = True
    return out


def test_the_onset_and_the_approach_of_the_trace():
    assert slip_onset(TRUTH) == ONSET
    assert approach_start(TRUTH, ONSET) == 3


def test_lead_is_positive_ahead_of_the_onset_zero_on_it_negative_late():
    assert lead_frames(said_at(7), TRUTH, ONSET) == 4
    assert lead_frames(said_at(11), TRUTH, ONSET) == 0
    assert lead_frames(said_at(13), TRUTH, ONSET) == -2
    assert lead_frames(said_at(), TRUTH, ONSET) is None


def test_a_slip_said_on_the_touch_down_slide_is_not_a_lead():
    # the detector answering the real one-frame slide at touch-down, then the onset 1 late
    assert lead_frames(said_at(2, 12), TRUTH, ONSET) == -1


@given(first=st.integers(3, 14))
def test_a_model_that_says_slip_from_frame_k_on_leads_by_onset_minus_k(first):
    said = np.arange(len(TRUTH)) >= first
    assert lead_frames(said, TRUTH, ONSET) == ONSET - first


def test_summary_counts_misses_and_the_share_ahead():
    s = summarize([4, 0, -2, None], [8, 8, 8, 8])
    assert (s.n, s.missed, s.median, s.approach) == (4, 1, 0.0, 8.0)
    assert s.ahead == 1 / 3 and s.q1 == -1.0 and s.q3 == 2.0
    assert np.isnan(summarize([None], [8]).median)
