"""The time window of eta frames (eq. 7)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from slipguard.tactile.features.base import (
    _COLUMN_NAMES,
    CHANNELS,
    Feature,
    Streamer,
    _channels,
    _edge_history,
    _int_param,
    _select,
)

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
