"""Tactile feature functions phi(x_{1:t}) of paper §2.3: one implementation, training and serving.

Input: tared x_t of eq. (2), `[E(19), Pac(22), Pdc, Tdc, Tac]` (44 values per 10 ms frame). A
trial is an (N, 44) array; `Feature.batch` maps it to (N, size) at once (vectorised), and
`Feature.stream()` gives a `Streamer` whose `push(x_t)` returns the same row for one frame with
O(1) state (fixed ring buffers) and constant work per frame. `batch(trial)` equals pushing the
trial's frames one by one into a fresh (or reset) streamer. Feed whole trials, including the
no-contact frames that training later drops: deltas and windows need the contiguous history.

One module per family: `base` (the Feature/Streamer contract, checks, history helpers),
`frame` (single, complex and their deltas), `window`, `chu`, `band`; this package holds the
registry (`FEATURES`, `make_feature(name, **params)`); `version` is bumped whenever a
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

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from slipguard.tactile.features.band import BandEnergyFeature
from slipguard.tactile.features.base import CHANNELS, Feature, FeatureError, Streamer
from slipguard.tactile.features.chu import ChuFeature, _chu_weights
from slipguard.tactile.features.frame import ComplexFeature, DeltaFeature, SingleFeature
from slipguard.tactile.features.window import WindowFeature

__all__ = [
    "CHANNELS", "FEATURES", "BandEnergyFeature", "ChuFeature", "ComplexFeature", "DeltaFeature",
    "Feature", "FeatureError", "FeatureSpec", "SingleFeature", "Streamer", "WindowFeature",
    "_chu_weights", "feature_from_card", "make_feature",
]  # fmt: skip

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
