"""The spectral slip classifier of paper §2.4 (after Fishel [36], as used by Reinecke et al. [13]).

Slip is signalled when the energy of Pac band-passed 30-200 Hz in the current frame exceeds a
threshold Omega_thresh chosen on the training data (here: the threshold that maximises the
F-score of the slip class on the training set). The classifier's X is one column, the
`band_energy` feature of `slipguard.tactile.features` with the same band and order
(`feature()` builds it): the band-pass needs the continuous Pac history, so the filtering lives
in the streaming feature (reset per trial, one implementation for training and serving) and
this estimator only thresholds its output.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from slipguard.tactile.features import Feature, make_feature
from slipguard.tactile.pac_spectrum import validate_band


def best_f1_threshold(energy: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(threshold, F-score) maximising the slip-class F-score of `energy > threshold` on the data.

    Candidates are the midpoints between consecutive distinct energies (and half the smallest
    energy, which flags every frame); ties go to the highest threshold. The threshold is always
    > 0, so that the probability map of `SpectralSlipClassifier` is defined.
    """
    order = np.argsort(-energy, kind="stable")
    e, pos = energy[order], y[order].astype(np.float64)
    k = np.arange(1, len(e) + 1)  # k top frames flagged as slip
    f1 = 2.0 * np.cumsum(pos) / (k + pos.sum())
    below = np.append(e[1:], -np.inf)  # next lower energy
    feasible = (e > below) & (e > 0)  # a cut between distinct levels, at a threshold > 0
    f1 = np.where(feasible, f1, -1.0)
    best = int(np.argmax(f1))
    if f1[best] <= 0.0:  # nothing separable: flag nothing
        return float(max(e[0], np.finfo(float).tiny)), 0.0
    lower = below[best] if np.isfinite(below[best]) else 0.0
    return float(max((e[best] + lower) / 2.0, np.finfo(float).tiny)), float(f1[best])


class SpectralSlipClassifier(ClassifierMixin, BaseEstimator):
    """Slip when the frame's Pac energy in [low_hz, high_hz] exceeds a trained threshold (§2.4).

    Parameters: the band edges (Hz) and the Butterworth order of the band-pass (2 * order poles).
    X: (n, 1) band energies from `self.feature()` (counts^2); y: 1 slip, 0 static (drop the
    no-contact frames, label -1, first). Fitted: `threshold_` (Omega_thresh, counts^2),
    `train_f1_`, `classes_` = [0, 1]. `predict_proba` gives p(slip) = E / (E + threshold_),
    monotone in E and 0.5 at the threshold.
    """

    def __init__(self, low_hz: float = 30.0, high_hz: float = 200.0, order: int = 2) -> None:
        self.low_hz = low_hz
        self.high_hz = high_hz
        self.order = order

    def feature(self) -> Feature:
        """The `band_energy` feature this classifier's X must come from."""
        validate_band(self.low_hz, self.high_hz, self.order)
        return make_feature("band_energy", low_hz=self.low_hz, high_hz=self.high_hz,
                            order=self.order)  # fmt: skip

    def _energy(self, X: np.ndarray, reset: bool) -> np.ndarray:
        X = validate_data(self, X, reset=reset, dtype=np.float64)
        if X.shape[1] != 1:
            raise ValueError(
                f"X must be the single band_energy column (n, 1), got {X.shape[1]} columns"
            )
        if (X < 0).any():
            raise ValueError("band energies must be >= 0 (X is not a band_energy column)")
        return X[:, 0]

    def fit(self, X: np.ndarray, y: np.ndarray) -> SpectralSlipClassifier:
        """Choose Omega_thresh maximising the training F-score of the slip class."""
        validate_band(self.low_hz, self.high_hz, self.order)
        energy = self._energy(X, reset=True)
        y = np.asarray(y)
        if y.shape != (len(energy),):
            raise ValueError(f"y must have shape ({len(energy)},), got {y.shape}")
        if not np.isin(y, (0, 1)).all():
            raise ValueError("y must be 0 (static) or 1 (slip); drop no-contact frames first")
        if not (y == 1).any():
            raise ValueError("y has no slip frames: the slip F-score and threshold are undefined")
        self.classes_ = np.array([0, 1])
        self.threshold_, self.train_f1_ = best_f1_threshold(energy, y)
        return self

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """[p(static), p(slip)] per row, p(slip) = E / (E + threshold_)."""
        check_is_fitted(self, "threshold_")
        energy = self._energy(X, reset=False)
        p = energy / (energy + self.threshold_)
        return np.column_stack([1.0 - p, p])

    def slip_probability(self, energy: float) -> float:
        """p(slip) of one frame's band energy, for the 100 Hz loop (~1 us; no sklearn checks)."""
        e = float(energy)
        if not e >= 0.0:
            raise ValueError(f"band energy must be a number >= 0, got {energy!r}")
        return e / (e + self.threshold_)

    def predict(self, X: np.ndarray) -> np.ndarray:
        """1 (slip) where the band energy exceeds threshold_, else 0."""
        check_is_fitted(self, "threshold_")
        return (self._energy(X, reset=False) > self.threshold_).astype(np.int64)
