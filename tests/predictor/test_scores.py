"""Slip-class scores: one rule for an undefined F-score, shared by model cards and evaluation."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from slipguard.predictor.models import ScoreCard
from slipguard.predictor.scores import card_value, scores_of, shown

labels = st.lists(st.integers(0, 1), min_size=0, max_size=60)


@given(labels, st.randoms())
def test_scores_are_in_unit_range_and_undefined_exactly_without_a_slip_frame(y, rnd):
    y = np.array(y, int)
    pred = np.array([rnd.randint(0, 1) for _ in y], int)
    s = scores_of(y, pred)
    undefined = not (y == 1).any()
    for key in ("f1", "precision", "recall"):
        assert math.isnan(s[key]) == undefined, (key, s)
        assert undefined or 0.0 <= s[key] <= 1.0
    if not undefined:
        p, r = s["precision"], s["recall"]
        assert math.isclose(s["f1"], 0.0 if p + r == 0 else 2 * p * r / (p + r), abs_tol=1e-12)


def test_an_undefined_score_is_none_on_a_card_and_a_dash_in_a_table():
    s = scores_of(np.zeros(5, int), np.array([0, 1, 0, 0, 0]))
    card = ScoreCard(f1=card_value(s["f1"]), precision=card_value(s["precision"]),
                     recall=card_value(s["recall"]), n_frames=5, objects=["tape"])  # fmt: skip
    assert card.f1 is None and shown(card.f1) == "-" and shown(s["recall"]) == "-"
    assert shown(card_value(scores_of(np.ones(4, int), np.ones(4, int))["f1"])) == "1.000"
