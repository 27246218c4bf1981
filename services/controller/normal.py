"""Contact-normal estimate from the electrodes (paper §2.5, Wettels et al.).

The normal is the normalised sum of the electrodes' outward normals, each weighted by its tared
response. Pressing the skin toward an electrode raises its impedance and lowers its count, so
the response of electrode i is max(0, baseline_i - E_i). The result points from the finger
toward the object: the direction in which pressing raises the normal force.
"""

from __future__ import annotations

import numpy as np

from slipguard.constants import ELECTRODE_NORMALS


def electrode_responses(electrodes: np.ndarray, baseline: np.ndarray) -> np.ndarray:
    """Per-electrode response (counts, >= 0) to skin compression; works on (..., 19)."""
    return np.maximum(0.0, np.asarray(baseline, float) - np.asarray(electrodes, float))


def contact_normal(
    electrodes: np.ndarray, baseline: np.ndarray, min_response: float = 5.0
) -> np.ndarray | None:
    """Unit contact normal in the sensor frame, or None when no electrode responds enough."""
    w = electrode_responses(electrodes, baseline)
    if w.sum() < min_response:
        return None
    n = w @ ELECTRODE_NORMALS
    norm = np.linalg.norm(n)
    return n / norm if norm > 1e-9 else None
