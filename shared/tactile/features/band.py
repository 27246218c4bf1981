"""Pac band energy for the spectral classifier (§2.4)."""

from __future__ import annotations

import numpy as np

from slipguard.constants import X_PAC
from slipguard.tactile.features.base import (
    Feature,
    FeatureError,
    Streamer,
)
from slipguard.tactile.pac_spectrum import (
    BandFilter,
    validate_band,
)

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
