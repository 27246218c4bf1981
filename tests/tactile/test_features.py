"""Feature functions of paper §2.3: hand-computed values, streaming == batch, registry, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from slipguard.constants import FEATURE_SIZE, FRAME_DT, PAC_HZ, PAC_PER_FRAME, X_PAC, X_PDC, X_TAC
from slipguard.tactile.features import (
    CHANNELS,
    FEATURES,
    FeatureError,
    _chu_weights,
    feature_from_card,
    make_feature,
)
from slipguard.tactile.pac_spectrum import VAR_EPS_HZ2, esd, esd_stats

T_PAC = np.arange(PAC_PER_FRAME) / PAC_HZ  # sample times within one frame (s)
SMALL_PARAMS = {  # every feature, with windows small enough for short hypothesis trials
    "single": {},
    "delta": {},
    "complex": {},
    "complex_delta": {},
    "window": {"eta": 4},
    "chu": {"window": 6, "degree": 2, "rise_span": 2},
    "band_energy": {},
}


def stream_all(feature, x: np.ndarray) -> np.ndarray:
    """Push every frame of x into a fresh streamer; rows kept as returned (no copies)."""
    streamer = feature.stream()
    rows = [streamer.push(row) for row in x]
    return np.array(rows).reshape(len(x), feature.size)


def assert_same(a: np.ndarray, b: np.ndarray) -> None:
    """Equal up to rounding, column by column (columns differ in scale by many decades)."""
    assert a.shape == b.shape
    scale = np.maximum(np.abs(b).max(axis=0, initial=0.0), 1.0)
    err = np.abs(a - b) / scale
    assert np.all(err <= 1e-7), (
        f"max scaled error {err.max():.3g} at {np.unravel_index(err.argmax(), err.shape)}"
    )


def frames_with_pac(pac: np.ndarray, rest: float = 0.0) -> np.ndarray:
    """Trial (N, 44) whose Pac rows are `pac` (N, 22), every other channel `rest`."""
    x = np.full((len(pac), FEATURE_SIZE), rest)
    x[:, X_PAC] = pac
    return x


def tone(freq_hz: float, amp: float, n_frames: int = 1, phase: float = 0.3) -> np.ndarray:
    """A sinusoid on the continuous 2.2 kHz Pac stream, cut into (n_frames, 22) frames."""
    t = np.arange(n_frames * PAC_PER_FRAME) / PAC_HZ
    return (amp * np.sin(2 * np.pi * freq_hz * t + phase)).reshape(n_frames, PAC_PER_FRAME)


@pytest.fixture(scope="module")
def real_trial(real_root) -> np.ndarray:
    """Tared x_t (N, 44) of the first BioTac-slide recording."""
    from slipguard.sensor.importers import import_slide_sample

    return import_slide_sample(real_root / "biotac-slide" / "mat1" / "mat1_1_bio.csv").tared()


# --- registry, sizes, names, cards ----------------------------------------------------------


def test_registry_sizes_match_the_paper():
    sizes = {name: make_feature(name).size for name in FEATURES}
    assert sizes == {"single": 44, "delta": 88, "complex": 27, "complex_delta": 54,
                     "window": 5 * 44, "chu": 19 * 6 + 5 + 3 + 1 + 1, "band_energy": 1}  # fmt: skip
    assert make_feature("window", eta=3).size == 132
    for name in FEATURES:
        f = make_feature(name)
        assert len(f.names) == len(set(f.names)) == f.size
        assert f.batch(np.zeros((3, FEATURE_SIZE))).shape == (3, f.size)


@pytest.mark.parametrize(
    ("channel", "single", "complex_", "chu"),
    [("E", 19, 19, 114), ("Pac", 22, 5, 5), ("Pdc", 1, 1, 3), ("Tdc", 1, 1, 1), ("Tac", 1, 1, 1)],
)
def test_per_channel_subsets_of_table_1(channel, single, complex_, chu):
    x = np.random.default_rng(3).normal(size=(12, FEATURE_SIZE))
    assert make_feature("single", channels=(channel,)).size == single
    assert make_feature("delta", channels=channel).size == 2 * single
    assert make_feature("complex", channels=(channel,)).size == complex_
    assert make_feature("window", eta=2, channels=(channel,)).size == 2 * single
    f = make_feature("chu", window=8, degree=5, rise_span=3, channels=(channel,))
    assert f.size == chu
    assert_same(stream_all(f, x), f.batch(x))


def test_channel_subset_takes_columns_in_eq2_order():
    x = np.random.default_rng(0).normal(size=(5, FEATURE_SIZE))
    f = make_feature("single", channels=("Tac", "Pdc"))
    assert f.names == ("Pdc", "Tac")
    np.testing.assert_array_equal(f.batch(x), x[:, [X_PDC, X_TAC]])
    np.testing.assert_array_equal(make_feature("single", channels=("E",)).batch(x), x[:, :19])


def test_card_round_trip_and_version_check():
    f = make_feature("chu", window=20, degree=3, channels=("E", "Pdc"))
    card = f.card()
    g = feature_from_card(card)
    assert (g.name, g.params, g.size, g.names) == (f.name, f.params, f.size, f.names)
    with pytest.raises(FeatureError, match="version"):
        feature_from_card({**card, "version": card["version"] + 1})
    with pytest.raises(FeatureError, match="size"):
        feature_from_card({**card, "size": 3})


@pytest.mark.parametrize(
    ("name", "params", "match"),
    [
        ("nope", {}, "unknown feature"),
        ("single", {"eta": 3}, "no parameter"),
        ("single", {"channels": ("E", "X")}, "channels"),
        ("single", {"channels": ()}, "channels"),
        ("window", {"eta": 0}, "eta"),
        ("window", {"eta": 2.5}, "eta"),
        ("chu", {"window": 5, "degree": 5}, "degree"),
        ("chu", {"window": 5, "degree": 2, "rise_span": 5}, "rise_span"),
        ("band_energy", {"low_hz": 300.0, "high_hz": 200.0}, "low_hz"),
        ("band_energy", {"high_hz": 1500.0}, "Nyquist"),
        ("band_energy", {"order": 0}, "order"),
    ],
)
def test_bad_names_and_parameters_are_rejected(name, params, match):
    with pytest.raises(FeatureError, match=match):
        make_feature(name, **params)


def test_bad_input_is_rejected_without_touching_state():
    f = make_feature("delta")
    with pytest.raises(FeatureError, match="shape"):
        f.batch(np.zeros((4, 43)))
    with pytest.raises(FeatureError, match="non-finite"):
        f.batch(np.full((2, FEATURE_SIZE), np.nan))
    s = f.stream()
    first = np.ones(FEATURE_SIZE)
    s.push(first)
    with pytest.raises(FeatureError, match="shape"):
        s.push(np.ones(22))
    bad = first.copy()
    bad[X_PAC.start] = np.inf
    with pytest.raises(FeatureError, match="non-finite"):
        s.push(bad)
    np.testing.assert_array_equal(s.push(3 * first)[FEATURE_SIZE:], 2 * first)


# --- hand-computed values -------------------------------------------------------------------


def test_delta_of_a_ramp_is_its_slope_and_zero_at_the_first_frame():
    t = np.arange(6)[:, None]
    slope = np.linspace(-2.0, 3.0, FEATURE_SIZE)[None, :]
    x = 7.0 + slope * t
    d = make_feature("delta").batch(x)
    np.testing.assert_array_equal(d[:, :FEATURE_SIZE], x)
    np.testing.assert_array_equal(d[0, FEATURE_SIZE:], 0.0)
    np.testing.assert_allclose(d[1:, FEATURE_SIZE:], np.repeat(slope, 5, axis=0), atol=1e-12)


def test_esd_energy_is_the_frame_sum_of_squared_deviations():
    pac = np.random.default_rng(1).integers(-500, 500, size=(20, PAC_PER_FRAME)).astype(float)
    dev = pac - pac.mean(axis=1, keepdims=True)
    np.testing.assert_allclose(esd(pac).sum(axis=1), (dev**2).sum(axis=1), rtol=1e-12)
    np.testing.assert_allclose(esd(pac + 1000.0), esd(pac), rtol=1e-9, atol=1e-6)  # DC removed


def test_complex_pure_200hz_tone_has_centroid_200_and_no_spread():
    pac = 40.0 + tone(200.0, 10.0)  # the offset is the DC bin, which is left out
    row = make_feature("complex", channels=("Pac",)).batch(frames_with_pac(pac))[0]
    energy, centroid, var, skew, kurt = row
    assert energy == pytest.approx(PAC_PER_FRAME * 10.0**2 / 2)  # 2 whole periods in 10 ms
    assert centroid == pytest.approx(200.0)
    assert abs(var) < VAR_EPS_HZ2
    assert (skew, kurt) == (0.0, 0.0)


def test_complex_two_tones_give_the_moments_of_a_two_point_spectrum():
    # ESD 3:1 at 100 and 400 Hz: a two-point distribution with p = 1/4 on 400 Hz.
    pac = tone(100.0, np.sqrt(3.0)) + tone(400.0, 1.0, phase=1.1)
    _, c, var, skew, kurt = esd_stats(esd(pac))[0]
    p = 0.25
    assert c == pytest.approx(100.0 + 300.0 * p)
    assert var == pytest.approx(300.0**2 * p * (1 - p))
    assert skew == pytest.approx((1 - 2 * p) / np.sqrt(p * (1 - p)))
    assert kurt == pytest.approx((1 - 6 * p * (1 - p)) / (p * (1 - p)))  # excess kurtosis


def test_complex_statistics_are_zero_without_vibration_and_at_nyquist_all_energy_is_1100hz():
    for offset in (5.0, 0.1, -4095.0, 3999.7):  # rounding leaks the DC offset into the bins
        flat = make_feature("complex").batch(np.full((1, FEATURE_SIZE), offset))[0]
        np.testing.assert_array_equal(flat[-5:], 0.0)
    nyq = esd_stats(esd(np.resize([3.0, -3.0], PAC_PER_FRAME)))
    np.testing.assert_allclose(nyq[:3], [PAC_PER_FRAME * 9.0, 1100.0, 0.0], atol=1e-6)


def test_complex_keeps_e_pdc_tdc_tac_and_complex_delta_differences_it():
    x = np.random.default_rng(2).normal(size=(4, FEATURE_SIZE)) * 30
    c = make_feature("complex").batch(x)
    np.testing.assert_array_equal(c[:, :22], x[:, [*range(19), 41, 42, 43]])
    cd = make_feature("complex_delta").batch(x)
    np.testing.assert_array_equal(cd[:, :27], c)
    np.testing.assert_array_equal(cd[0, 27:], 0.0)
    np.testing.assert_allclose(cd[1:, 27:], np.diff(c, axis=0))


def test_window_pads_the_trial_start_with_the_first_frame():
    x = np.arange(5)[:, None] + np.zeros((1, FEATURE_SIZE))  # frame t is all t
    w = make_feature("window", eta=3).batch(x).reshape(5, 3, FEATURE_SIZE)[:, :, 0]
    np.testing.assert_array_equal(w, [[0, 0, 0], [0, 0, 1], [0, 1, 2], [1, 2, 3], [2, 3, 4]])
    assert make_feature("window", eta=2, channels=("Pdc",)).names == ("Pdc[t-1]", "Pdc[t]")


def test_chu_on_ramps_gives_area_max_rise_slope_and_exact_polynomial_coefficients():
    n, w, s = 40, 10, 3
    t = np.arange(n, dtype=float)
    x = np.zeros((n, FEATURE_SIZE))
    x[:, 0] = 2.0 + 0.5 * t - 0.01 * t**2  # electrode 1: a parabola
    x[:, X_PDC] = 4.0 * t  # Pdc ramp: 4 counts per frame
    x[:, X_PDC + 1] = -1.5 * t  # Tdc ramp
    x[:, X_TAC] = 6.0  # constant Tac
    x[:, X_PAC] = 25.0 + tone(200.0, 8.0, n)
    f = make_feature("chu", window=w, degree=4, rise_span=s)
    row = dict(zip(f.names, f.batch(x)[-1], strict=True))
    win = t[-w:]
    assert row["Pdc_area"] == pytest.approx(np.trapezoid(4.0 * win, dx=FRAME_DT))
    assert row["Pdc_max"] == pytest.approx(4.0 * t[-1])
    assert row["Pdc_rise"] == pytest.approx(4.0 / FRAME_DT)
    assert row["Tdc_slope"] == pytest.approx(-1.5 / FRAME_DT)
    assert row["Tac_area"] == pytest.approx(6.0 * (w - 1) * FRAME_DT)
    assert row["Pac_centroid"] == pytest.approx(200.0)
    assert row["Pac_energy"] == pytest.approx(PAC_PER_FRAME * 8.0**2 / 2)
    coef = np.array([row[f"E1_c{j}"] for j in range(5)])
    assert coef[0] == pytest.approx(x[-w:, 0].mean())
    np.testing.assert_allclose(coef[3:], 0.0, atol=1e-9)  # a parabola has no cubic/quartic part
    np.testing.assert_allclose(w * _chu_weights(w, 4)[:, :5] @ coef, x[-w:, 0], rtol=1e-10)


def test_chu_at_the_trial_start_sees_the_first_frame_repeated():
    x = np.random.default_rng(4).normal(size=(3, FEATURE_SIZE)) * 20
    f = make_feature("chu", window=8, degree=2, rise_span=2)
    padded = np.vstack([np.repeat(x[:1], 7, axis=0), x])
    np.testing.assert_allclose(f.batch(x), f.batch(padded)[7:], rtol=1e-12, atol=1e-9)
    assert f.batch(x)[0][f.names.index("Pdc_rise")] == 0.0


def test_band_energy_passes_100hz_and_rejects_10hz_and_500hz():
    f = make_feature("band_energy")
    energy = {hz: f.batch(frames_with_pac(500.0 + tone(hz, 20.0, 60)))[20:, 0] for hz in
              (10.0, 100.0, 500.0)}  # fmt: skip
    assert energy[100.0].mean() == pytest.approx(PAC_PER_FRAME * 20.0**2 / 2, rel=0.05)
    assert energy[10.0].max() < 0.02 * energy[100.0].min()
    assert energy[500.0].max() < 0.02 * energy[100.0].min()
    assert f.batch(frames_with_pac(np.full((5, PAC_PER_FRAME), 500.0)))[:, 0] == pytest.approx(0)


# --- streaming == batch ---------------------------------------------------------------------

counts = st.integers(-2000, 2000).map(float)
trials = st.integers(1, 30).flatmap(
    lambda n: arrays(np.float64, (n, FEATURE_SIZE), elements=counts)
)


@settings(max_examples=40, deadline=None)
@given(x=trials, name=st.sampled_from(sorted(FEATURES)))
def test_streaming_equals_batch_on_random_frames(x, name):
    f = make_feature(name, **SMALL_PARAMS[name])
    assert_same(stream_all(f, x), f.batch(x))


@settings(max_examples=25, deadline=None)
@given(a=trials, b=trials, name=st.sampled_from(sorted(FEATURES)))
def test_reset_starts_a_new_trial(a, b, name):
    f = make_feature(name, **SMALL_PARAMS[name])
    s = f.stream()
    for row in a:
        s.push(row)
    s.reset()
    assert_same(np.array([s.push(row) for row in b]), f.batch(b))


spectra = st.integers(1, 8).flatmap(
    lambda n: arrays(np.float64, (n, 11), elements=st.floats(0, 1e6))
)


@settings(max_examples=30, deadline=None)
@given(s=spectra)
def test_one_spectrum_and_many_spectra_give_the_same_statistics(s):
    many = esd_stats(s)
    one = np.array([esd_stats(row) for row in s])
    assert_same(one, many)


@pytest.mark.parametrize("name", sorted(FEATURES))
def test_streaming_equals_batch_on_a_real_trial(name, real_trial):
    x = real_trial[:300]
    f = make_feature(name)
    assert_same(stream_all(f, x), f.batch(x))


def test_all_channels_of_a_subset_stream_like_batch_on_a_real_trial(real_trial):
    x = real_trial[:120]
    for name in ("single", "delta", "complex", "complex_delta", "window"):
        for ch in CHANNELS:
            f = make_feature(name, channels=(ch,))
            assert_same(stream_all(f, x), f.batch(x))
