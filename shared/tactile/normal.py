"""Contact-normal estimate from the electrodes (paper §2.5, Wettels et al.).

The normal is the normalised sum of the electrodes' outward normals, each weighted by its tared
response. Pressing the skin toward an electrode raises its impedance and lowers its count, so
the response of electrode i is max(0, baseline_i - E_i). The result points from the finger
toward the object: the direction in which pressing raises the normal force. The controller
presses along it (eq. 11); the tangential labels use it to tell sliding from pressing.
"""

from __future__ import annotations

import numpy as np

from slipguard.constants import ELECTRODE_NORMALS

MIN_RESPONSE_COUNTS = 5.0  # summed electrode response below which there is no estimate


def electrode_responses(electrodes: np.ndarray, baseline: np.ndarray) -> np.ndarray:
    """Per-electrode response (counts, >= 0) to skin compression; works on (..., 19)."""
    return np.maximum(0.0, np.asarray(baseline, float) - np.asarray(electrodes, float))


def contact_normals(
    electrodes: np.ndarray, baseline: np.ndarray, min_response: float = MIN_RESPONSE_COUNTS
) -> np.ndarray:
    """Unit contact normals in the sensor frame for (..., 19) electrodes: (..., 3), NaN where
    the electrodes respond too little for an estimate."""
    w = electrode_responses(electrodes, baseline)
    n = w @ ELECTRODE_NORMALS
    size = np.linalg.norm(n, axis=-1, keepdims=True)
    ok = (w.sum(axis=-1, keepdims=True) >= min_response) & (size > 1e-9)
    return np.where(ok, n / np.where(ok, size, 1.0), np.nan)


def contact_normal(
    electrodes: np.ndarray, baseline: np.ndarray, min_response: float = MIN_RESPONSE_COUNTS
) -> np.ndarray | None:
    """Unit contact normal in the sensor frame of one frame, or None without an estimate."""
    n = contact_normals(electrodes, baseline, min_response)
    return None if np.isnan(n).any() else n
