"""Pac spectral maths shared by the feature functions (paper §2.3-2.4) and the spectral detector.

Two tools, both written so that one frame (streaming) and a whole trial (batch) run the same
arithmetic:

- `esd` / `esd_stats`: the energy spectral density of one frame's 22 Pac samples and its five
  statistics (eq. 5: total energy, centroid, variance, skewness, kurtosis; Chu et al. [33]).
  A 22-sample frame at 2.2 kHz has DFT bins at 0, 100, ..., 1100 Hz only. The DC bin (the frame
  mean) is left out: Pac is an AC channel (band ~10-1040 Hz, docs/design.md §6) and its tared
  frame mean is a slow offset, not vibration; kept, it would dominate the energy and pull the
  centroid to 0 Hz. Chu et al. likewise remove the mean before their FFT. So the ESD has 11 bins,
  100..1100 Hz, and by Parseval its total is the frame's sum of squared deviations from its mean.
- `BandFilter`: a Butterworth band-pass on the continuous 2.2 kHz Pac stream (the frames laid end
  to end), for the spectral slip classifier (§2.4, after Fishel [36] / Reinecke et al. [13]).
  Its state carries across frames. Batch runs `scipy.signal.sosfilt` over the trial; streaming
  applies the same linear filter to a 22-sample block as one precomputed matrix ("lifted" form,
  exact by linearity), because `sosfilt` costs ~30 us per call and the block matrix ~2 us.
"""

from __future__ import annotations

import math

import numpy as np

from slipguard.constants import PAC_HZ, PAC_PER_FRAME

N_ESD_BINS = PAC_PER_FRAME // 2  # bins 1..11 of a 22-point DFT (DC dropped)
ESD_FREQS_HZ = np.arange(1, N_ESD_BINS + 1) * (PAC_HZ / PAC_PER_FRAME)  # 100, 200, ..., 1100
ESD_STATS = ("energy", "centroid", "variance", "skewness", "kurtosis")
# Below this spectral variance (Hz^2; a 1e-4 fraction of the 100 Hz bin spacing, squared) the
# energy sits in one bin: skewness and kurtosis are 0/0 and are defined as 0. Rounding leaves
# ~1e-10 Hz^2 for a pure bin-centred tone; one real neighbouring bin holding a 1e-8 share of the
# energy already exceeds it.
VAR_EPS_HZ2 = 1e-4
# Below this ESD total (counts^2) a frame has no vibration and all five statistics are 0:
# rounding leaks a 12-bit DC offset into the bins at < 1e-20 counts^2, while one count of real
# vibration carries ~1 counts^2.
ENERGY_EPS = 1e-9


def _dft_power_matrices() -> tuple[np.ndarray, np.ndarray]:
    """Real DFT matrix (22, 21: cos k=1..11, sin k=1..10) and the (21, 11) one-sided ESD weights.

    `(pac @ F) ** 2 @ G` is the one-sided ESD: w_k |X_k|^2 with w = 2/N (k < N/2), 1/N (Nyquist),
    so that its sum equals sum_n (x_n - mean)^2 (Parseval). Bins k >= 1 are blind to the mean.
    """
    n = np.arange(PAC_PER_FRAME)[:, None]
    k_cos = np.arange(1, N_ESD_BINS + 1)[None, :]
    k_sin = np.arange(1, N_ESD_BINS)[None, :]  # the Nyquist sine is identically 0
    phase = 2.0 * np.pi / PAC_PER_FRAME
    dft = np.hstack([np.cos(phase * n * k_cos), np.sin(phase * n * k_sin)])
    weight = np.full(N_ESD_BINS, 2.0 / PAC_PER_FRAME)
    weight[-1] = 1.0 / PAC_PER_FRAME
    fold = np.zeros((dft.shape[1], N_ESD_BINS))
    fold[np.arange(N_ESD_BINS), np.arange(N_ESD_BINS)] = weight
    fold[N_ESD_BINS + np.arange(N_ESD_BINS - 1), np.arange(N_ESD_BINS - 1)] = weight[:-1]
    return dft, fold


_DFT, _FOLD = _dft_power_matrices()


def esd(pac: np.ndarray) -> np.ndarray:
    """One-sided energy spectral density (counts^2 per bin) of 22-sample Pac frames: (..., 11)."""
    y = pac @ _DFT
    return (y * y) @ _FOLD


def _safe_div(num: np.ndarray, den: np.ndarray, ok: np.ndarray) -> np.ndarray:
    return np.divide(num, den, out=np.zeros(np.shape(num)), where=ok)


def esd_stats(s: np.ndarray) -> np.ndarray:
    """[energy, centroid, variance, skewness, excess kurtosis] of ESDs (..., 11) -> (..., 5).

    Energy is the ESD total (counts^2); the others are the moments of the ESD as a distribution
    over frequency (Hz, Hz^2, dimensionless), as in Chu et al. [33] (Penn-haptics-bolt
    `pac_features`: SC, SV, SS, SK with SK the excess kurtosis). Zero energy: all five are 0 (no
    centroid exists; 0 Hz lies outside the 100-1100 Hz bins, so it stays distinguishable); zero
    means below ENERGY_EPS, the rounding floor. Variance below VAR_EPS_HZ2 (one bin): skewness =
    kurtosis = 0. Central moments are taken about the centroid (two passes), not from raw
    moments, whose cancellation would swamp a narrow spectrum's variance. A single spectrum
    (11,) takes a scalar path with the same formulas (~3x faster per frame).
    """
    s = np.asarray(s, dtype=np.float64)
    if s.ndim == 1:
        return np.array(_one_spectrum_stats(s))
    total = s.sum(axis=-1)
    ok = total > ENERGY_EPS
    energy = np.where(ok, total, 0.0)
    c = _safe_div(s @ ESD_FREQS_HZ, energy, ok)
    d = ESD_FREQS_HZ - c[..., None]
    d2 = d * d
    sd2 = s * d2
    var = _safe_div(sd2.sum(axis=-1), energy, ok)
    mu3 = _safe_div((sd2 * d).sum(axis=-1), energy, ok)
    mu4 = _safe_div((sd2 * d2).sum(axis=-1), energy, ok)
    spread = var > VAR_EPS_HZ2
    skew = _safe_div(mu3, var * np.sqrt(var), spread)
    kurt = np.where(spread, _safe_div(mu4, var * var, spread) - 3.0, 0.0)
    return np.stack([energy, c, var, skew, kurt], axis=-1)


def _one_spectrum_stats(s: np.ndarray) -> tuple[float, ...]:
    """`esd_stats` of one spectrum (11,): three dot products, then scalar arithmetic."""
    m0 = float(s.sum())
    if not m0 > ENERGY_EPS:
        return (0.0, 0.0, 0.0, 0.0, 0.0)
    c = float(s @ ESD_FREQS_HZ) / m0
    d = ESD_FREQS_HZ - c
    d2 = d * d
    sd2 = s * d2
    var = float(sd2.sum()) / m0
    if not var > VAR_EPS_HZ2:
        return (m0, c, var, 0.0, 0.0)
    mu3, mu4 = float(sd2 @ d) / m0, float(sd2 @ d2) / m0
    return (m0, c, var, mu3 / (var * math.sqrt(var)), mu4 / (var * var) - 3.0)


def validate_band(low_hz: float, high_hz: float, order: int) -> None:
    """ValueError unless 0 < low_hz < high_hz < Nyquist (1100 Hz) and order is an int >= 1."""
    nyquist = PAC_HZ / 2.0
    if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 1:
        raise ValueError(f"band-pass order must be an integer >= 1, got {order!r}")
    for name, val in (("low_hz", low_hz), ("high_hz", high_hz)):
        if isinstance(val, bool) or not isinstance(val, int | float | np.number):
            raise ValueError(f"band-pass {name} must be a number, got {val!r}")
    if not 0.0 < low_hz < high_hz < nyquist:
        raise ValueError(
            f"band-pass edges must satisfy 0 < low_hz < high_hz < {nyquist:g} Hz (Pac Nyquist), "
            f"got low_hz={low_hz!r}, high_hz={high_hz!r}"
        )


class BandFilter:
    """Butterworth band-pass on the continuous 2.2 kHz Pac stream, one 22-sample block at a time.

    The state is in `sosfilt` layout (n_sections, 2), flattened. A trial starts in the steady
    state for a constant input equal to its first sample (`sosfilt_zi` scaled), so the tared
    Pac offset does not ring the filter at the start of every trial.
    """

    def __init__(self, low_hz: float, high_hz: float, order: int) -> None:
        from scipy import signal  # here, not at import: serving the other features needs no scipy

        validate_band(low_hz, high_hz, order)
        self.sos = signal.butter(order, [low_hz, high_hz], btype="bandpass", fs=PAC_HZ,
                                 output="sos")  # fmt: skip
        self._zi_unit = signal.sosfilt_zi(self.sos)
        self.n_state = self._zi_unit.size
        self._lifted = self._lift()

    def _lift(self) -> np.ndarray:
        """(22 + S, 22 + S) matrix taking [block, state] to [filtered block, next state]."""
        from scipy import signal

        n, s = PAC_PER_FRAME, self.n_state
        basis = np.eye(n + s)
        cols = []
        for u in basis:  # linear in (input, state): one response per basis vector (setup only)
            y, zf = signal.sosfilt(self.sos, u[:n], zi=u[n:].reshape(self._zi_unit.shape))
            cols.append(np.concatenate([y, zf.ravel()]))
        return np.array(cols).T

    def initial_state(self, first_sample: float) -> np.ndarray:
        """Steady state for a constant input `first_sample` (flattened sosfilt zi)."""
        return (self._zi_unit * first_sample).ravel()

    def run(self, pac_frames: np.ndarray) -> np.ndarray:
        """Filter a whole trial's Pac (N, 22) as one stream; returns the filtered (N, 22)."""
        stream = np.ascontiguousarray(pac_frames, dtype=np.float64).ravel()
        if stream.size == 0:
            return np.zeros((0, PAC_PER_FRAME))
        from scipy import signal

        zi = self.initial_state(stream[0]).reshape(self._zi_unit.shape)
        y, _ = signal.sosfilt(self.sos, stream, zi=zi)
        return y.reshape(-1, PAC_PER_FRAME)

    def step(self, block: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filter one 22-sample block from `state`; returns (filtered block, next state)."""
        out = self._lifted @ np.concatenate([block, state])
        return out[:PAC_PER_FRAME], out[PAC_PER_FRAME:]
