"""The spectral slip classifier of §2.4 and the streaming band-pass behind its band_energy input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.metrics import f1_score

from slipguard.constants import FEATURE_SIZE, PAC_HZ, PAC_PER_FRAME, X_PAC
from slipguard.predictor.spectral import SpectralSlipClassifier, best_f1_threshold
from slipguard.tactile.features import make_feature
from slipguard.tactile.pac_spectrum import BandFilter


def frames_with_pac(pac_stream: np.ndarray, offset: float = 300.0) -> np.ndarray:
    """A trial whose Pac is `pac_stream` (n * 22 samples at 2.2 kHz) cut into frames."""
    pac = pac_stream.reshape(-1, PAC_PER_FRAME)
    x = np.zeros((len(pac), FEATURE_SIZE))
    x[:, X_PAC] = offset + pac
    return x


def burst_trial(
    freq_hz: float, rng: np.random.Generator, amp: float = 15.0, n: int = 80, on=(30, 50)
) -> tuple[np.ndarray, np.ndarray]:
    """Pac noise (1 count) with a tone burst in frames on[0]..on[1]-1; labels 1 inside a 100 Hz
    burst (the slip class of this synthetic set), else 0."""
    t = np.arange(n * PAC_PER_FRAME) / PAC_HZ
    pac = rng.normal(0.0, 1.0, t.size)
    inside = slice(on[0] * PAC_PER_FRAME, on[1] * PAC_PER_FRAME)
    pac[inside] += amp * np.sin(2 * np.pi * freq_hz * t[inside] + rng.uniform(0, 2 * np.pi))
    y = np.zeros(n, dtype=int)
    if freq_hz == 100.0:
        y[on[0] : on[1]] = 1
    return frames_with_pac(pac), y


def dataset(clf: SpectralSlipClassifier, trials) -> tuple[np.ndarray, np.ndarray]:
    """Band energies (one feature run per trial, so the filter restarts) and labels."""
    feature = clf.feature()
    return np.vstack([feature.batch(x) for x, _ in trials]), np.concatenate([y for _, y in trials])


# --- the streaming band-pass ----------------------------------------------------------------


def test_filter_state_carries_across_frames_like_filtering_the_whole_signal():
    t = np.arange(40 * PAC_PER_FRAME) / PAC_HZ
    pac = 300.0 + 12.0 * np.sin(2 * np.pi * 120.0 * t) + 5.0 * np.sin(2 * np.pi * 37.0 * t)
    sos = signal.butter(2, [30.0, 200.0], btype="bandpass", fs=PAC_HZ, output="sos")
    whole, _ = signal.sosfilt(sos, pac, zi=signal.sosfilt_zi(sos) * pac[0])
    expected = (whole.reshape(-1, PAC_PER_FRAME) ** 2).sum(axis=1)
    feature = make_feature("band_energy", low_hz=30.0, high_hz=200.0, order=2)
    streamer = feature.stream()
    streamed = np.array([streamer.push(row)[0] for row in frames_with_pac(pac, 0.0)])
    np.testing.assert_allclose(streamed, expected, rtol=1e-9)
    np.testing.assert_allclose(feature.batch(frames_with_pac(pac, 0.0))[:, 0], expected, rtol=1e-9)
    # Restarting the filter every frame (no carried state) gives different energies.
    restarted = [feature.batch(row[None])[0, 0] for row in frames_with_pac(pac, 0.0)]
    assert not np.allclose(restarted, expected, rtol=0.05)


def test_lifted_block_step_equals_sosfilt_for_other_orders_and_bands():
    rng = np.random.default_rng(5)
    stream = rng.normal(0, 50, 30 * PAC_PER_FRAME)
    for low, high, order in ((20.0, 700.0, 1), (30.0, 200.0, 4), (100.0, 1000.0, 3)):
        bf = BandFilter(low, high, order)
        state, blocks = bf.initial_state(stream[0]), []
        for block in stream.reshape(-1, PAC_PER_FRAME):
            y, state = bf.step(block, state)
            blocks.append(y)
        np.testing.assert_allclose(np.array(blocks), bf.run(stream.reshape(-1, 22)), atol=1e-9)


def test_constant_offset_does_not_ring_the_filter_at_the_trial_start():
    energy = make_feature("band_energy").batch(frames_with_pac(np.zeros(10 * 22), 2000.0))
    assert np.abs(energy).max() < 1e-12


# --- threshold choice -----------------------------------------------------------------------


def test_threshold_separates_separable_training_data_at_the_midpoint():
    e = np.array([1.0, 2.0, 3.0, 10.0, 11.0, 12.0])
    y = np.array([0, 0, 0, 1, 1, 1])
    assert best_f1_threshold(e, y) == (6.5, 1.0)
    assert best_f1_threshold(10 * e, y) == (65.0, 1.0)  # chosen on the data, not fixed


@settings(max_examples=60, deadline=None)
@given(
    data=st.lists(
        st.tuples(st.integers(0, 20).map(float), st.integers(0, 1)), min_size=1, max_size=40
    ).filter(lambda d: any(lab for _, lab in d))
)
def test_threshold_maximises_the_training_f_score(data):
    e = np.array([v for v, _ in data])
    y = np.array([lab for _, lab in data])
    thr, f1 = best_f1_threshold(e, y)
    assert thr > 0
    assert f1 == pytest.approx(f1_score(y, e > thr, zero_division=0.0))
    levels = np.unique(np.concatenate([e, [-1.0]]))
    candidates = (levels[:-1] + levels[1:]) / 2
    feasible = [c for c in candidates if c > 0 or e.min() > 0]  # thresholds must stay > 0
    best = max((f1_score(y, e > c, zero_division=0.0) for c in feasible), default=0.0)
    assert f1 == pytest.approx(best)


# --- the classifier -------------------------------------------------------------------------


def test_fires_on_100hz_bursts_and_not_on_10hz_or_500hz_bursts_of_the_same_amplitude():
    rng = np.random.default_rng(7)
    clf = SpectralSlipClassifier()
    train = [burst_trial(f, rng) for f in (100.0, 10.0, 500.0, 100.0, 10.0, 500.0)]
    clf.fit(*dataset(clf, train))
    assert clf.train_f1_ > 0.9
    noise_e = dataset(clf, [burst_trial(100.0, rng, amp=0.0)])[0]
    assert clf.threshold_ > noise_e.max()  # learnt from the data: above the noise floor
    for freq, fires in ((100.0, True), (10.0, False), (500.0, False)):
        x, _ = burst_trial(freq, rng)
        pred = clf.predict(clf.feature().batch(x))
        assert pred[34:50].all() == fires, freq  # frames after the filter's rise time
        assert not pred[:30].any() and not pred[55:].any()


def test_streaming_feature_gives_the_same_decisions_as_batch():
    rng = np.random.default_rng(8)
    clf = SpectralSlipClassifier(low_hz=40.0, high_hz=180.0, order=3)
    clf.fit(*dataset(clf, [burst_trial(100.0, rng), burst_trial(500.0, rng)]))
    x, _ = burst_trial(100.0, rng)
    streamer = clf.feature().stream()
    live = np.array([clf.predict(streamer.push(row)[None])[0] for row in x])
    np.testing.assert_array_equal(live, clf.predict(clf.feature().batch(x)))


def test_sklearn_basics_clone_params_shapes_and_proba():
    clf = SpectralSlipClassifier(low_hz=25.0, high_hz=250.0, order=3)
    assert clf.get_params() == {"low_hz": 25.0, "high_hz": 250.0, "order": 3}
    twin = clone(clf)
    assert twin is not clf and twin.get_params() == clf.get_params()
    assert twin.set_params(order=1).order == 1 and clf.order == 3
    assert clf.feature().params == {"low_hz": 25.0, "high_hz": 250.0, "order": 3}
    x = np.array([[0.0], [1.0], [4.0], [9.0], [50.0], [60.0]])
    y = np.array([0, 0, 0, 0, 1, 1])
    assert clf.fit(x, y) is clf
    assert clf.threshold_ == 29.5 and list(clf.classes_) == [0, 1] and clf.n_features_in_ == 1
    proba = clf.predict_proba(np.array([[0.0], [29.5], [1e9]]))
    assert proba.shape == (3, 2)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    np.testing.assert_allclose(proba[:, 1], [0.0, 0.5, 1.0], atol=1e-6)
    assert clf.predict(x).shape == (6,)
    np.testing.assert_array_equal(clf.predict(x), clf.predict_proba(x)[:, 1] > 0.5)
    assert clf.score(x, y) == 1.0
    energies = [0.0, 3.0, 29.5, 31.0, 1e4]
    fast = [clf.slip_probability(e) for e in energies]
    np.testing.assert_allclose(fast, clf.predict_proba(np.array(energies)[:, None])[:, 1])
    with pytest.raises(ValueError, match=">= 0"):
        clf.slip_probability(float("nan"))


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"low_hz": 200.0, "high_hz": 30.0}, "low_hz"),
        ({"high_hz": 2000.0}, "Nyquist"),
        ({"order": 0}, "order"),
        ({"order": 2.5}, "order"),
    ],
)
def test_invalid_parameters_are_rejected_in_fit(params, match):
    clf = SpectralSlipClassifier(**params)  # sklearn convention: no validation in __init__
    with pytest.raises(ValueError, match=match):
        clf.fit(np.ones((4, 1)), np.array([0, 1, 0, 1]))


def test_bad_x_and_y_are_rejected():
    clf = SpectralSlipClassifier()
    with pytest.raises(NotFittedError):
        clf.predict(np.ones((2, 1)))
    with pytest.raises(ValueError, match="single band_energy column"):
        clf.fit(np.ones((4, 2)), np.array([0, 1, 0, 1]))
    with pytest.raises(ValueError, match=">= 0"):
        clf.fit(-np.ones((4, 1)), np.array([0, 1, 0, 1]))
    with pytest.raises(ValueError, match="no-contact"):
        clf.fit(np.ones((3, 1)), np.array([0, 1, -1]))
    with pytest.raises(ValueError, match="no slip frames"):
        clf.fit(np.ones((3, 1)), np.array([0, 0, 0]))
    clf.fit(np.arange(4.0)[:, None], np.array([0, 0, 1, 1]))
    with pytest.raises(ValueError, match="features"):
        clf.predict(np.ones((2, 3)))
