"""Memoryless features of one frame (eq. 3, 5) and their deltas (eq. 4, 6)."""

from __future__ import annotations

from typing import Any

import numpy as np

from slipguard.constants import X_PAC
from slipguard.tactile.features.base import (
    _COLUMN_NAMES,
    CHANNELS,
    Feature,
    Streamer,
    _channels,
    _delta_rows,
    _DeltaStreamer,
    _LambdaStreamer,
    _select,
)
from slipguard.tactile.pac_spectrum import (
    ESD_STATS,
    esd,
    esd_stats,
)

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
