"""The classifiers of paper §2.4, built from a name and validated parameters.

- "forest": random forest (the original code's has 200 trees, no bootstrap; ours 50 trees of
  at most 256 leaves, measured below); size limits keep the exported model small.
- "svm": the linear SVM of eq. (8) on standardised features; kernel="rbf" as an option.
- "spectral": the 30-200 Hz Pac band-energy threshold (`SpectralSlipClassifier`); its X is
  the `band_energy` feature, not the feature of the other classifiers.
All are scikit-learn estimators, so they compose with its tools (clone, pipelines, CV).
"""

from __future__ import annotations

from typing import Any

from sklearn.base import BaseEstimator
from sklearn.ensemble import RandomForestClassifier
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC, LinearSVC

from slipguard.errors import UserError
from slipguard.predictor.spectral import SpectralSlipClassifier

CLASSIFIERS = ("forest", "svm", "spectral")

ORIGINAL_N_ESTIMATORS = 200  # the original code's forest, the reference of `bench forest-size`
# The original code's forest without bootstrap, but 50 trees of at most 256 leaves: a product
# decision measured by `slipguard bench forest-size` and `bench predict` (README "Forest
# size"): S3 F-score within 0.004 of 200 such trees and 0.02 above the unconstrained forest,
# 0.8 MB of ONNX instead of 3.3 (24-65 MB unconstrained), five horizons in 48 us instead of 163.
FOREST_DEFAULTS: dict[str, Any] = {
    "n_estimators": 50,
    "bootstrap": False,
    "max_features": "sqrt",
    "max_depth": None,
    "min_samples_leaf": 1,
    "max_leaf_nodes": 256,
}
SVM_DEFAULTS: dict[str, Any] = {"kernel": "linear", "C": 1.0}


class ClassifierError(UserError, ValueError):
    """An unknown classifier or parameter."""


def _merge(name: str, defaults: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    if unknown := sorted(set(params) - set(defaults)):
        raise ClassifierError(f"unknown {name} parameter(s) {unknown}; known: {sorted(defaults)}")
    return {**defaults, **params}


def make_classifier(
    name: str, seed: int = 0, n_jobs: int | None = None, **params: Any
) -> BaseEstimator:
    """An unfitted classifier by name, with the paper's defaults unless `params` change them."""
    if name == "forest":
        p = _merge(name, FOREST_DEFAULTS, params)
        return RandomForestClassifier(random_state=seed, n_jobs=n_jobs, **p)
    if name == "svm":
        p = _merge(name, SVM_DEFAULTS, params)
        if p["kernel"] == "linear":
            svm = LinearSVC(C=p["C"], random_state=seed)
        elif p["kernel"] == "rbf":
            svm = SVC(kernel="rbf", C=p["C"], random_state=seed)
        else:
            raise ClassifierError(f"svm kernel must be 'linear' or 'rbf', got {p['kernel']!r}")
        return make_pipeline(StandardScaler(), svm)
    if name == "spectral":
        return SpectralSlipClassifier(**_merge(name, {"low_hz": 30.0, "high_hz": 200.0,
                                                       "order": 2}, params))  # fmt: skip
    raise ClassifierError(f"unknown classifier {name!r}; known: {', '.join(CLASSIFIERS)}")
