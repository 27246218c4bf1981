"""Tactile feature functions phi(x_{1:t}) of paper §2.3: one implementation, training and serving.

Input: tared x_t of eq. (2), `[E(19), Pac(22), Pdc, Tdc, Tac]` (44 values per 10 ms frame). A
trial is an (N, 44) array; `Feature.batch` maps it to (N, size) at once (vectorised), and
`Feature.stream()` gives a `Streamer` whose `push(x_t)` returns the same row for one frame with
O(1) state (fixed ring buffers) and constant work per frame. `batch(trial)` equals pushing the
trial's frames one by one into a fresh (or reset) streamer. Feed whole trials, including the
no-contact frames that training later drops: deltas and windows need the contiguous history.

Registry (`FEATURES`, `make_feature(name, **params)`); `version` is bumped whenever a
definition changes, and `Feature.card()` / `feature_from_card` carry it into model cards.

Conventions shared by every feature:
- History before the first frame of a trial is the first frame repeated ("edge" padding): the
  first delta is 0, and a window at t < eta - 1 holds copies of x_0.
- `channels` (subset of E, Pac, Pdc, Tdc, Tac; paper Table 1) keeps only the parts computed from
  those channels, in the feature's own order.

Definitions (sizes for all channels):
- single (eq. 3, 44): x_t.
- delta (eq. 4, 88): [x_t, x_t - x_{t-1}].
- complex (eq. 5, 27): [E, Pdc, Tdc, Tac, Omega_s, C_s, sigma_s, S_s, K_s], the five statistics
  of the frame's Pac ESD (`slipguard.tactile.pac_spectrum.esd_stats`: DC bin dropped, 11 bins
  100..1100 Hz).
- complex_delta (eq. 6, 54): [x^_t, x^_t - x^_{t-1}].
- window (eq. 7, 44 * eta): [x_{t-eta+1}, ..., x_t], oldest first; eta frames including x_t.
- chu (Chu et al. [33], 124 for window=100, degree=5): see `ChuFeature`.
- band_energy (1): Pac energy in the 30-200 Hz band for the spectral classifier (§2.4).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from slipguard.constants import FEATURE_SIZE, FRAME_DT, N_ELECTRODES, X_PAC, X_PDC, X_TAC, X_TDC
from slipguard.errors import UserError
from slipguard.tactile.pac_spectrum import (
    ESD_STATS,
    N_ESD_BINS,
    BandFilter,
    esd,
    esd_stats,
    validate_band,
)


class FeatureError(UserError, ValueError):
    """A bad feature name, parameter, card or input array."""


CHANNELS = ("E", "Pac", "Pdc", "Tdc", "Tac")  # eq. (2) order
_CHANNEL_COLUMNS = {
    "E": tuple(range(N_ELECTRODES)),
    "Pac": tuple(range(X_PAC.start, X_PAC.stop)),
    "Pdc": (X_PDC,),
    "Tdc": (X_TDC,),
    "Tac": (X_TAC,),
}
_COLUMN_NAMES = (
    *(f"E{i + 1}" for i in range(N_ELECTRODES)),
    *(f"Pac{i + 1}" for i in range(X_PAC.stop - X_PAC.start)),
    "Pdc",
    "Tdc",
    "Tac",
)


# --- input checks and small helpers ---------------------------------------------------------


def _check_trial(x: Any) -> np.ndarray:
    """A trial as float64 (N, 44); FeatureError naming the problem otherwise."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise FeatureError(f"trial is not a numeric array ({err})") from None
    if arr.ndim != 2 or arr.shape[1] != FEATURE_SIZE:
        raise FeatureError(f"trial must have shape (N, {FEATURE_SIZE}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise FeatureError("trial has non-finite values (NaN or inf)")
    return arr


def _check_frame(x_t: Any) -> np.ndarray:
    """One frame as float64 (44,); FeatureError naming the problem otherwise (state untouched)."""
    try:
        arr = np.asarray(x_t, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise FeatureError(f"frame is not a numeric array ({err})") from None
    if arr.shape != (FEATURE_SIZE,):
        raise FeatureError(f"frame must have shape ({FEATURE_SIZE},), got {arr.shape}")
    if not math.isfinite(arr.dot(arr)):  # one dot product: NaN/inf (or |x| > 1e154) -> not finite
        raise FeatureError("frame has non-finite or out-of-range values")
    return arr


def _channels(value: Any) -> tuple[str, ...]:
    """Normalise a channel subset to eq. (2) order; FeatureError on unknown or empty subsets."""
    if value is None:
        return CHANNELS
    names = (value,) if isinstance(value, str) else tuple(value)
    unknown = [c for c in names if c not in CHANNELS]
    if unknown or not names or len(set(names)) != len(names):
        raise FeatureError(
            f"channels must be a non-empty subset of {CHANNELS} without repeats, got {value!r}"
        )
    return tuple(c for c in CHANNELS if c in names)


def _int_param(name: str, value: Any, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise FeatureError(f"{name} must be an integer, got {value!r}")
    if value < low or (high is not None and value > high):
        bound = f">= {low}" if high is None else f"in {low}..{high}"
        raise FeatureError(f"{name} must be {bound}, got {value}")
    return int(value)


def _edge_history(x: np.ndarray, n: int) -> np.ndarray:
    """x with `n` copies of its first row in front (the padding convention of this module)."""
    return np.concatenate([np.repeat(x[:1], n, axis=0), x])


def _delta_rows(rows: np.ndarray) -> np.ndarray:
    """[r_t, r_t - r_{t-1}] with r_{-1} := r_0 (first delta 0)."""
    return np.hstack([rows, np.diff(rows, axis=0, prepend=rows[:1])])


def _select(channels: tuple[str, ...], order: tuple[str, ...]) -> np.ndarray:
    """Column indices of x_t for `channels`, taking channel blocks in `order`."""
    cols = [i for c in order if c in channels for i in _CHANNEL_COLUMNS[c]]
    return np.array(cols, dtype=np.intp)


# --- base classes ---------------------------------------------------------------------------


class Streamer:
    """Frame-at-a-time evaluation of one feature: `push(x_t) -> (size,)`, `reset()` per trial."""

    def __init__(self, feature: Feature) -> None:
        self.feature = feature
        self.reset()

    def reset(self) -> None:
        """Forget the history (start of a new trial)."""

    def push(self, x_t: np.ndarray) -> np.ndarray:
        """The feature row for frame x_t (44,) given all frames pushed since the last reset."""
        return self._push(_check_frame(x_t))

    def _push(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class Feature:
    """A feature function: `batch` over a whole trial, `stream` frame by frame (same values)."""

    name: str = ""

    def __init__(self, params: dict[str, Any], names: tuple[str, ...]) -> None:
        self.params = params
        self.names = names  # one column name per output value
        self.size = len(names)

    @property
    def version(self) -> int:
        """Definition version from the registry (bumped whenever the definition changes)."""
        return FEATURES[self.name].version

    def batch(self, x: np.ndarray) -> np.ndarray:
        """Feature rows (N, size) float64 for a whole trial x (N, 44), history starting at x_0."""
        x = _check_trial(x)
        if len(x) == 0:
            return np.zeros((0, self.size))
        return self._batch(x)

    def stream(self) -> Streamer:
        """A fresh streamer (its own state) for frame-by-frame evaluation."""
        raise NotImplementedError

    def _batch(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def card(self) -> dict[str, Any]:
        """What a model card records: name, version, params (JSON-able), size."""
        params = {k: list(v) if isinstance(v, tuple) else v for k, v in self.params.items()}
        return {"name": self.name, "version": self.version, "params": params, "size": self.size}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"make_feature({self.name!r}, {args})  # v{self.version}, size {self.size}"


class _LambdaStreamer(Streamer):
    """Streamer of a memoryless feature: the batch function applied to one row."""

    def _push(self, x: np.ndarray) -> np.ndarray:
        return self.feature.frame(x)


class _DeltaStreamer(Streamer):
    """[r_t, r_t - r_{t-1}] of a memoryless inner feature, r_{-1} := r_0."""

    def reset(self) -> None:
        self._prev: np.ndarray | None = None

    def _push(self, x: np.ndarray) -> np.ndarray:
        row = self.feature.inner.frame(x)
        prev = row if self._prev is None else self._prev
        self._prev = row
        return np.concatenate([row, row - prev])


# --- memoryless features (eq. 3, 5) and their deltas (eq. 4, 6) -----------------------------


class SingleFeature(Feature):
    """Single element feature (eq. 3): x_t, restricted to `channels` (eq. 2 order)."""

    name = "single"

    def __init__(self, channels: Any = None) -> None:
        chans = _channels(channels)
        self._cols = _select(chans, CHANNELS)
        super().__init__({"channels": chans}, tuple(_COLUMN_NAMES[i] for i in self._cols))

    def frame(self, x: np.ndarray) -> np.ndarray:
        """The row of one checked frame (44,)."""
        return x[self._cols]

    def _batch(self, x: np.ndarray) -> np.ndarray:
        return x[:, self._cols]

    def stream(self) -> Streamer:
        return _LambdaStreamer(self)


class ComplexFeature(Feature):
    """Complex single element feature (eq. 5): [E, Pdc, Tdc, Tac, Omega_s, C_s, sigma_s, S_s, K_s].

    The last five are `slipguard.tactile.pac_spectrum.esd_stats` of this frame's 22 Pac samples
    (ESD without the DC bin, i.e. frame mean removed; bins 100..1100 Hz; safe 0 values at zero
    energy).
    """

    name = "complex"

    def __init__(self, channels: Any = None) -> None:
        chans = _channels(channels)
        self._cols = _select(chans, ("E", "Pdc", "Tdc", "Tac"))
        self._pac = "Pac" in chans
        names = tuple(_COLUMN_NAMES[i] for i in self._cols)
        names += tuple(f"Pac_{s}" for s in ESD_STATS) if self._pac else ()
        super().__init__({"channels": chans}, names)

    def frame(self, x: np.ndarray) -> np.ndarray:
        """The row of one checked frame (44,), through the scalar `esd_stats` path."""
        if not self._pac:
            return x[self._cols]
        return np.concatenate([x[self._cols], esd_stats(esd(x[X_PAC]))])

    def _batch(self, x: np.ndarray) -> np.ndarray:
        parts = [x[:, self._cols]]
        if self._pac:
            parts.append(esd_stats(esd(x[:, X_PAC])))
        return np.hstack(parts)

    def stream(self) -> Streamer:
        return _LambdaStreamer(self)


class DeltaFeature(Feature):
    """[r_t, r_t - r_{t-1}] of a memoryless feature r: delta (eq. 4) and complex delta (eq. 6).

    The first frame of a trial has r_{-1} := r_0, so its delta half is 0.
    """

    def __init__(self, name: str, inner: SingleFeature | ComplexFeature) -> None:
        self.name = name
        self.inner = inner
        names = inner.names + tuple(f"d_{n}" for n in inner.names)
        super().__init__(dict(inner.params), names)

    def _batch(self, x: np.ndarray) -> np.ndarray:
        return _delta_rows(self.inner._batch(x))

    def stream(self) -> Streamer:
        return _DeltaStreamer(self)


# --- time window eta (eq. 7) ----------------------------------------------------------------


class _RingBuffer:
    """Last `n` rows, oldest first, as a view with no copy: every row is written twice."""

    def __init__(self, n: int, width: int) -> None:
        self.n = n
        self._buf = np.zeros((2 * n, width))
        self._pos = -1  # -1: empty

    def push(self, row: np.ndarray) -> np.ndarray:
        """Append `row`; an empty buffer is first filled with copies of it (edge padding)."""
        if self._pos < 0:
            self._buf[:] = row
            self._pos = 0
        else:
            self._pos = (self._pos + 1) % self.n
            self._buf[self._pos] = row
            self._buf[self._pos + self.n] = row
        return self._buf[self._pos + 1 : self._pos + 1 + self.n]


class _WindowStreamer(Streamer):
    def reset(self) -> None:
        f = self.feature
        self._ring = _RingBuffer(f.eta, len(f._cols))

    def _push(self, x: np.ndarray) -> np.ndarray:
        return self._ring.push(x[self.feature._cols]).flatten()  # a copy: the ring is reused


class WindowFeature(Feature):
    """Time window eta feature (eq. 7): [x_{t-eta+1}, ..., x_t] (eta frames, oldest first).

    Frames before the trial start are x_0 repeated. Size eta * (columns of `channels`).
    """

    name = "window"

    def __init__(self, eta: int = 5, channels: Any = None) -> None:
        chans = _channels(channels)
        self.eta = _int_param("eta", eta, 1)
        self._cols = _select(chans, CHANNELS)
        base = [_COLUMN_NAMES[i] for i in self._cols]
        lags = [f"[t-{self.eta - 1 - k}]" for k in range(self.eta - 1)] + ["[t]"]
        names = tuple(f"{n}{lag}" for lag in lags for n in base)
        super().__init__({"eta": self.eta, "channels": chans}, names)

    def _batch(self, x: np.ndarray) -> np.ndarray:
        padded = _edge_history(x[:, self._cols], self.eta - 1)
        win = sliding_window_view(padded, self.eta, axis=0)  # (N, cols, eta)
        return win.transpose(0, 2, 1).reshape(len(x), -1)

    def stream(self) -> Streamer:
        return _WindowStreamer(self)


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


# --- band energy for the spectral classifier (§2.4) -----------------------------------------


class _BandStreamer(Streamer):
    def reset(self) -> None:
        self._state: np.ndarray | None = None

    def _push(self, x: np.ndarray) -> np.ndarray:
        filt = self.feature.filter
        block = x[X_PAC]
        if self._state is None:
            self._state = filt.initial_state(block[0])
        y, self._state = filt.step(block, self._state)
        return np.array([y @ y])


class BandEnergyFeature(Feature):
    """Energy (counts^2) per frame of Pac band-passed low_hz..high_hz (§2.4, Fishel [36]).

    A Butterworth band-pass of `order` (2 * order poles) runs over the continuous 2.2 kHz Pac
    stream (the trial's frames end to end); its state carries across frames and starts in the
    steady state of the first sample. Frame means are not removed: that would add a 100 Hz
    staircase, inside the band; the filter removes DC itself. A per-frame FFT is not used: it
    has bins at 100 Hz spacing only, so 30-200 Hz would be the 100 and 200 Hz bins of a
    rectangular 10 ms window, which cannot resolve 30-100 Hz and leaks neighbouring tones.
    """

    name = "band_energy"

    def __init__(self, low_hz: float = 30.0, high_hz: float = 200.0, order: int = 2) -> None:
        try:
            validate_band(low_hz, high_hz, order)
        except ValueError as err:
            raise FeatureError(str(err)) from None
        self.filter = BandFilter(float(low_hz), float(high_hz), int(order))
        params = {"low_hz": float(low_hz), "high_hz": float(high_hz), "order": int(order)}
        super().__init__(params, (f"Pac_band_energy_{low_hz:g}_{high_hz:g}",))

    def _batch(self, x: np.ndarray) -> np.ndarray:
        y = self.filter.run(x[:, X_PAC])
        return np.einsum("ij,ij->i", y, y)[:, None]

    def stream(self) -> Streamer:
        return _BandStreamer(self)


# --- registry -------------------------------------------------------------------------------


@dataclass(frozen=True)
class FeatureSpec:
    """A registered feature: its constructor, definition version and default parameters."""

    name: str
    version: int
    factory: Callable[..., Feature]
    defaults: dict[str, Any] = field(default_factory=dict)
    doc: str = ""


def _delta(channels: Any = None) -> Feature:
    return DeltaFeature("delta", SingleFeature(channels))


def _complex_delta(channels: Any = None) -> Feature:
    return DeltaFeature("complex_delta", ComplexFeature(channels))


FEATURES: dict[str, FeatureSpec] = {
    spec.name: spec
    for spec in (
        FeatureSpec("single", 1, SingleFeature, {"channels": CHANNELS}, "eq. 3: x_t"),
        FeatureSpec("delta", 1, _delta, {"channels": CHANNELS}, "eq. 4: [x_t, dx_t]"),
        FeatureSpec("complex", 1, ComplexFeature, {"channels": CHANNELS}, "eq. 5"),
        FeatureSpec("complex_delta", 1, _complex_delta, {"channels": CHANNELS}, "eq. 6"),
        FeatureSpec("window", 1, WindowFeature, {"eta": 5, "channels": CHANNELS}, "eq. 7"),
        FeatureSpec(
            "chu",
            1,
            ChuFeature,
            {"window": 100, "degree": 5, "rise_span": 10, "channels": CHANNELS},
            "Chu et al. [33] over a causal window",
        ),
        FeatureSpec(
            "band_energy",
            1,
            BandEnergyFeature,
            {"low_hz": 30.0, "high_hz": 200.0, "order": 2},
            "§2.4 Pac band energy",
        ),
    )
}


def make_feature(name: str, **params: Any) -> Feature:
    """The feature `name` of FEATURES with `params` (defaults for the rest); FeatureError if bad."""
    spec = FEATURES.get(name)
    if spec is None:
        raise FeatureError(f"unknown feature {name!r}; known: {', '.join(FEATURES)}")
    unknown = sorted(set(params) - set(spec.defaults))
    if unknown:
        raise FeatureError(
            f"feature {name!r} has no parameter(s) {unknown}; it takes {sorted(spec.defaults)}"
        )
    return spec.factory(**{**spec.defaults, **params})


def feature_from_card(card: dict[str, Any]) -> Feature:
    """Rebuild the feature a model card recorded; FeatureError if its version is not current."""
    try:
        name, version, params = card["name"], card["version"], dict(card["params"])
    except (KeyError, TypeError) as err:
        raise FeatureError(f"feature card needs name, version and params ({err!r})") from None
    feature = make_feature(name, **params)
    if version != feature.version:
        raise FeatureError(
            f"feature {name!r} card has version {version}, this code has {feature.version}: "
            "the definition changed, retrain the model"
        )
    if "size" in card and card["size"] != feature.size:
        raise FeatureError(f"feature {name!r} card has size {card['size']}, code {feature.size}")
    return feature
