"""Chu et al. [33] features over a causal window."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from slipguard.constants import FRAME_DT, N_ELECTRODES, X_PAC, X_PDC, X_TAC, X_TDC
from slipguard.tactile.features.base import (
    Feature,
    Streamer,
    _channels,
    _edge_history,
    _int_param,
)
from slipguard.tactile.features.window import _RingBuffer
from slipguard.tactile.pac_spectrum import (
    ESD_STATS,
    N_ESD_BINS,
    esd,
    esd_stats,
)

# --- Chu et al. [33] over a causal window ---------------------------------------------------


def _chu_weights(window: int, degree: int) -> np.ndarray:
    """(window, degree + 3) fixed linear maps of a window: polynomial coefficients, area, slope.

    Columns 0..degree: discrete orthogonal polynomials on the window's frames (QR of the
    Vandermonde matrix on t in [-1, 1], sign fixed so q_j grows like t^j), scaled so that the
    coefficient c_j = mean_k q_j(t_k) e_k and c_0 is the window mean. Column degree + 1:
    trapezoidal area in units * s (dt = 10 ms). Column degree + 2: least-squares slope in
    units / s.
    """
    t = np.linspace(-1.0, 1.0, window)
    q, r = np.linalg.qr(np.vander(t, degree + 1, increasing=True))
    q = q * np.sign(np.diag(r))[None, :] / np.sqrt(window)
    trap = np.full(window, FRAME_DT)
    trap[[0, -1]] = FRAME_DT / 2.0
    sec = (np.arange(window) - (window - 1) / 2.0) * FRAME_DT
    slope = sec / (sec @ sec)
    return np.column_stack([q, trap, slope])


# Per-frame row kept in the Chu window: [E(19), Pdc, Tdc, Tac, ESD(11)].
_CHU_PDC, _CHU_TDC, _CHU_TAC = N_ELECTRODES, N_ELECTRODES + 1, N_ELECTRODES + 2
_CHU_ESD = slice(N_ELECTRODES + 3, N_ELECTRODES + 3 + N_ESD_BINS)
_CHU_ROW = _CHU_ESD.stop
_CHU_ROW_COLS = np.array([*range(N_ELECTRODES), X_PDC, X_TDC, X_TAC], dtype=np.intp)


class _ChuStreamer(Streamer):
    def reset(self) -> None:
        self._ring = _RingBuffer(self.feature.window, _CHU_ROW)

    def _push(self, x: np.ndarray) -> np.ndarray:
        f = self.feature
        win = self._ring.push(np.concatenate([x[_CHU_ROW_COLS], esd(x[X_PAC])]))  # oldest first
        lin = win.T @ f._weights  # (33, degree + 3)
        out = np.empty(f.size)
        out[f._lin_pos] = lin.ravel()[f._lin_src]
        if f._pac_at is not None:
            out[f._pac_at : f._pac_at + 5] = esd_stats(lin[_CHU_ESD, 0])
        if f._pdc_at is not None:
            pdc = win[:, _CHU_PDC]
            out[f._pdc_at + 1] = pdc.max()
            out[f._pdc_at + 2] = (pdc[f.rise_span :] - pdc[: -f.rise_span]).max() / f._rise_dt
        return out


class ChuFeature(Feature):
    """The features of Chu et al. [33], made causal over the last `window` frames (default 1 s).

    Source: Chu et al., "Robotic learning of haptic adjectives through physical interaction"
    (RAS 2015; ICRA 2013), whose features are in IanTheEngineer/Penn-haptics-bolt,
    `static_features_penn.py`: per exploratory procedure, Pdc area (trapz), Pdc max, Pdc rise
    (max slope of the smoothed Pdc), Pac ESD energy/centroid/variance/skewness/excess kurtosis,
    Tac area (trapz), Tdc exponential-fit time constant, and 5th-order polynomial fits of the
    first 4 PCA components of the electrodes (gripper and arm-height features have no
    counterpart here). Adaptation, one row per frame over the window w = x_{t-window+1..t}
    (edge-padded at the trial start), fixed definitions with no fitted state:
    - E (19 * (degree+1)): per electrode, the coefficients of its least-squares polynomial of
      `degree` (default 5, as Chu) over the window in an orthonormal basis (c_0 = window mean).
      Per electrode instead of Chu's 4 PCA components: PCA would be state fitted on data.
    - Pac (5): `esd_stats` of the window's mean per-frame ESD (Bartlett's average of the 22-sample
      frame ESDs, frame means removed; bins 100..1100 Hz). Chu filter 20-700 Hz, smooth one long
      spectrum and keep f <= 100 Hz; 22-sample frames have no bin below 100 Hz, so the whole
      100-1100 Hz range is kept, and frame averaging is the smoothing.
    - Pdc (3): trapezoidal area (counts * s), max (counts), rise = max over the window of
      (Pdc_k - Pdc_{k-rise_span}) / (rise_span * 10 ms): the max slope of a boxcar-smoothed Pdc
      (Chu: max of diff of a Hann-smoothed Pdc).
    - Tdc (1): least-squares slope over the window (counts/s), a linear stand-in for Chu's
      exponential time constant (no iterative fit per frame).
    - Tac (1): trapezoidal area (counts * s).
    Order: E coefficients (electrode-major), Pac, Pdc, Tdc, Tac. All linear statistics (and
    the mean ESD, which is c_0) come from one product of the window with `_chu_weights`.
    """

    name = "chu"

    def __init__(
        self, window: int = 100, degree: int = 5, rise_span: int = 10, channels: Any = None
    ) -> None:
        chans = _channels(channels)
        self.window = _int_param("window", window, 2)
        self.degree = _int_param("degree", degree, 0, self.window - 1)
        self.rise_span = _int_param("rise_span", rise_span, 1, self.window - 1)
        self._rise_dt = self.rise_span * FRAME_DT
        self._weights = _chu_weights(self.window, self.degree)
        names = self._layout(chans)
        params = {"window": self.window, "degree": self.degree, "rise_span": self.rise_span,
                  "channels": chans}  # fmt: skip
        super().__init__(params, tuple(names))

    def _layout(self, chans: tuple[str, ...]) -> list[str]:
        """Column names, and where each output comes from (shared by batch and streaming)."""
        k = self.degree + 3
        area, slope = self.degree + 1, self.degree + 2
        names: list[str] = []
        lin_pos: list[int] = []
        lin_src: list[int] = []

        def linear(name: str, row: int, col: int) -> None:
            lin_pos.append(len(names))
            lin_src.append(row * k + col)
            names.append(name)

        if "E" in chans:
            for e in range(N_ELECTRODES):
                for j in range(self.degree + 1):
                    linear(f"E{e + 1}_c{j}", e, j)
        self._pac_at = len(names) if "Pac" in chans else None
        names += [f"Pac_{s}" for s in ESD_STATS] if "Pac" in chans else []
        self._pdc_at = len(names) if "Pdc" in chans else None
        if "Pdc" in chans:
            linear("Pdc_area", _CHU_PDC, area)
            names += ["Pdc_max", "Pdc_rise"]
        if "Tdc" in chans:
            linear("Tdc_slope", _CHU_TDC, slope)
        if "Tac" in chans:
            linear("Tac_area", _CHU_TAC, area)
        self._lin_pos = np.array(lin_pos, dtype=np.intp)
        self._lin_src = np.array(lin_src, dtype=np.intp)
        return names

    def _batch(self, x: np.ndarray) -> np.ndarray:
        rows = np.hstack([x[:, _CHU_ROW_COLS], esd(x[:, X_PAC])])
        padded = _edge_history(rows, self.window - 1)
        win = sliding_window_view(padded, self.window, axis=0)  # (N, 33, window), no copy
        lin = np.matmul(win, self._weights)  # (N, 33, degree + 3)
        out = np.empty((len(x), self.size))
        out[:, self._lin_pos] = lin.reshape(len(x), -1)[:, self._lin_src]
        if self._pac_at is not None:
            out[:, self._pac_at : self._pac_at + 5] = esd_stats(lin[:, _CHU_ESD, 0])
        if self._pdc_at is not None:
            pdc = padded[:, _CHU_PDC]
            steps = pdc[self.rise_span :] - pdc[: -self.rise_span]
            out[:, self._pdc_at + 1] = win[:, _CHU_PDC].max(-1)
            out[:, self._pdc_at + 2] = (
                sliding_window_view(steps, self.window - self.rise_span).max(-1) / self._rise_dt
            )
        return out

    def stream(self) -> Streamer:
        return _ChuStreamer(self)
