"""What every feature shares: input checks, the Feature and Streamer contract, history helpers."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from slipguard.constants import FEATURE_SIZE, N_ELECTRODES, X_PAC, X_PDC, X_TAC, X_TDC
from slipguard.errors import UserError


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
        from slipguard.tactile.features import FEATURES  # the registry imports every family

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
