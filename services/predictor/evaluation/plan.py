"""What `slipguard evaluate` fits: its TOML configuration and the plan of fits (paper §4.1-4.4).

A *fit* is one trained model: (feature, classifier, horizon tau_f, strategy, object). S1 and S3
fit one model per object, S2 one model tested on every object (§3.4). `plan_fits` is the union
of what the report's analyses need: Fig. 7 (classifiers), Table 1 (channels, S2), Fig. 9
(features) and Fig. 10 (horizons). `fit_key` hashes everything a fit's result depends on, so
that results can be reused across runs.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from slipguard.config.files import load_config
from slipguard.constants import FRAME_DT, HORIZONS_FRAMES, OBJECTS
from slipguard.predictor.classifiers import FOREST_DEFAULTS
from slipguard.predictor.training.frames import STRATEGIES
from slipguard.tactile.features import CHANNELS, Feature, make_feature

# Layout of an evaluation directory (OUT):
RESULTS = "results.jsonl"  # one JSON record per fit: the source of truth
RESULTS_CSV = "results.csv"  # the same rows flattened (one per fit and tested object)
META = "evaluation.json"  # dataset fingerprint, config, run times
REPORT = "report.md"
FORMAT = 1

FIG9_FEATURES = ("single", "delta", "complex", "complex_delta", "window", "chu")
FIG10_FEATURES = ("single", "delta", "complex", "complex_delta")
TABLE1_CHANNELS = ("E", "Pac", "Pdc", "Tac", "Tdc")  # Table 1 column order
HORIZONS = HORIZONS_FRAMES  # frames (§4.4)
SPECTRAL_FEATURE = "band_energy"  # the spectral classifier's own input (§2.4)
# The evaluation's forest is the served one (FOREST_DEFAULTS), 50 trees instead of the original
# code's 200.
EVAL_N_ESTIMATORS = FOREST_DEFAULTS["n_estimators"]
EVAL_TREES_NOTE = (
    "50 trees, the served default, instead of the original code's 200; measured on the "
    "420-trial set with max_leaf_nodes 256, S3, tau_f 0, 7 objects: mean F-score 0.832 vs 0.840 "
    "(single) and 0.850 vs 0.842 (complex_delta) for 50 vs 200 trees, per object within 0.04"
)
_TABULAR = ("single", "delta", "complex", "complex_delta", "window", "chu")


# --- configuration --------------------------------------------------------------------------


class ForestParams(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """Random forest parameters: the keys of `classifiers.FOREST_DEFAULTS`."""

    n_estimators: Annotated[int, Meta(ge=1)] = EVAL_N_ESTIMATORS
    bootstrap: bool = FOREST_DEFAULTS["bootstrap"]
    max_features: str | float = FOREST_DEFAULTS["max_features"]
    max_depth: Annotated[int, Meta(ge=1)] | None = FOREST_DEFAULTS["max_depth"]
    min_samples_leaf: Annotated[int, Meta(ge=1)] = FOREST_DEFAULTS["min_samples_leaf"]
    max_leaf_nodes: Annotated[int, Meta(ge=2)] | None = FOREST_DEFAULTS["max_leaf_nodes"]


class SvmParams(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """SVM parameters (`classifiers.SVM_DEFAULTS`): eq. (8) is the linear kernel."""

    kernel: Literal["linear", "rbf"] = "linear"
    C: Annotated[float, Meta(gt=0)] = 1.0


def _listed(*items: str) -> Any:
    return msgspec.field(default_factory=lambda: list(items))


class EvaluateConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """What `slipguard evaluate` fits: features, horizons, strategies and classifier parameters.

    objects: empty = every object in the dataset (trials of other objects are dropped first, so
    S2/S3 train only on the listed ones). features: Fig. 9 (forest, tau 0). radial_features:
    Fig. 7 forest panels; svm_features: Fig. 7 SVM bars. horizon_features x horizons x
    horizon_strategies: Fig. 10. channels: Table 1 (forest, S2, one channel each). "window"
    stands for one feature per eta in window_etas.
    """

    objects: list[str] = msgspec.field(default_factory=list)
    labels: Literal["", "sliding", "tangential", "paper"] = ""  # "" = as the dataset holds them
    # Fig. 10's fits repeated under these label schemes, side by side in the report
    compare_labels: list[Literal["sliding", "tangential", "paper"]] = _listed("paper")
    strategies: list[str] = _listed(*STRATEGIES)
    horizons: list[Annotated[int, Meta(ge=0)]] = msgspec.field(
        default_factory=lambda: list(HORIZONS)
    )
    horizon_strategies: list[str] = _listed("S3")
    features: list[str] = _listed(*FIG9_FEATURES)
    radial_features: list[str] = _listed(*FIG10_FEATURES)
    horizon_features: list[str] = _listed(*FIG10_FEATURES)
    svm_features: list[str] = _listed("single", "complex_delta")
    spectral: bool = True
    channels: list[str] = _listed(*TABLE1_CHANNELS)
    window_etas: list[Annotated[int, Meta(ge=1)]] = msgspec.field(default_factory=lambda: [5])
    seed: int = 0
    # Both cores: threads inside each forest fit (measured 9-14 % faster on 2 cores than a pool
    # of 2 processes with 1 thread each, which pays ~3 s start-up); workers > 1 = a spawn pool.
    workers: Annotated[int, Meta(ge=1)] = 1  # processes; 1 = in this process
    forest_n_jobs: Annotated[int, Meta(ge=1)] = 2  # threads per forest fit
    forest: ForestParams = msgspec.field(default_factory=ForestParams)
    svm: SvmParams = msgspec.field(default_factory=SvmParams)

    def __post_init__(self) -> None:
        if bad := [o for o in self.objects if o not in OBJECTS]:
            raise ValueError(f"unknown object(s) {bad}; known: {list(OBJECTS)}")
        for name in ("strategies", "horizon_strategies"):
            if bad := [s for s in getattr(self, name) if s not in STRATEGIES]:
                raise ValueError(f"{name}: unknown strategy(ies) {bad}; known: {STRATEGIES}")
        for name in ("features", "radial_features", "horizon_features", "svm_features"):
            if bad := [f for f in getattr(self, name) if f not in _TABULAR]:
                raise ValueError(f"{name}: unknown feature(s) {bad}; known: {_TABULAR}")
        if bad := [c for c in self.channels if c not in CHANNELS]:
            raise ValueError(f"channels: unknown channel(s) {bad}; known: {CHANNELS}")
        if 0 not in self.horizons:
            raise ValueError("horizons must include 0 (slip detection, Fig. 7-9 and Table 1)")


QUICK_EVALUATE = EvaluateConfig(
    objects=["ball", "box", "tape"],
    horizons=[0, 10],
    features=["single", "complex_delta", "window", "chu"],
    radial_features=["single", "complex_delta"],
    horizon_features=["single", "complex_delta"],
    svm_features=["single"],
    window_etas=[3],
    forest=ForestParams(n_estimators=8, min_samples_leaf=2),
)  # a small variant for tests and demos: every report section, a minute at most


def load_evaluate_config(path: Path | None) -> EvaluateConfig:
    """Defaults when `path` is None, else the TOML file decoded strictly (ConfigError if bad)."""
    return load_config(EvaluateConfig, path)


def tau_ms(tau: int) -> float:
    """Horizon in milliseconds at the 100 Hz frame rate (5 frames = 50 ms)."""
    return round(tau * FRAME_DT * 1000.0, 6)


# --- the plan: which fits the analyses need -------------------------------------------------


@dataclass(frozen=True)
class FitSpec:
    """One trained model. `object` is the S1 object / S3 held-out object; None for S2."""

    feature: str  # label in the feature catalogue, e.g. "single", "window5", "single[E]"
    classifier: str  # "forest", "svm", "spectral"
    tau: int
    strategy: str
    object: str | None
    labels: str = ""  # "" = the evaluation's labels; else a scheme of compare_labels

    def tested(self, objects: Sequence[str]) -> list[str]:
        """Objects this model is scored on."""
        return list(objects) if self.object is None else [self.object]


def expand(names: Sequence[str], config: EvaluateConfig) -> list[str]:
    """Feature labels for config names: "window" becomes one "window<eta>" per eta."""
    out: list[str] = []
    for name in names:
        out += [f"window{eta}" for eta in config.window_etas] if name == "window" else [name]
    return list(dict.fromkeys(out))


def channel_label(channel: str) -> str:
    return f"single[{channel}]"


def feature_catalogue(config: EvaluateConfig) -> dict[str, Feature]:
    """Every feature the plan may use, by label."""
    cat: dict[str, Feature] = {}
    names = [*config.features, *config.radial_features, *config.horizon_features]
    for label in expand([*names, *config.svm_features, "single"], config):
        if label.startswith("window"):
            cat[label] = make_feature("window", eta=int(label[len("window") :]))
        else:
            cat[label] = make_feature(label)
    for ch in config.channels:
        cat[channel_label(ch)] = make_feature("single", channels=(ch,))
    cat[SPECTRAL_FEATURE] = make_feature(SPECTRAL_FEATURE)
    return cat


def _per_object(
    feature: str, clf: str, tau: int, strategies: Sequence[str], objects: Sequence[str]
) -> list[FitSpec]:
    specs = []
    for s in strategies:
        targets: list[str | None] = [None] if s == "S2" else list(objects)
        specs += [FitSpec(feature, clf, tau, s, o) for o in targets]
    return specs


def plan_fits(config: EvaluateConfig, objects: Sequence[str]) -> list[FitSpec]:
    """The union of the fits of Fig. 7, Table 1, Fig. 9 and Fig. 10, without repeats."""
    specs: list[FitSpec] = []
    for f in expand([*config.features, *config.radial_features], config):
        specs += _per_object(f, "forest", 0, config.strategies, objects)
    for f in expand(config.svm_features, config):
        specs += _per_object(f, "svm", 0, config.strategies, objects)
    if config.spectral:
        specs += _per_object(SPECTRAL_FEATURE, "spectral", 0, config.strategies, objects)
    for f in ["single", *(channel_label(c) for c in config.channels)]:
        specs += _per_object(f, "forest", 0, ["S2"], objects)
    for tau in config.horizons:
        for f in expand(config.horizon_features, config):
            specs += _per_object(f, "forest", tau, config.horizon_strategies, objects)
    for scheme in [s for s in config.compare_labels if s != config.labels]:
        for tau in config.horizons:
            for f in expand(config.horizon_features, config):
                alike = _per_object(f, "forest", tau, config.horizon_strategies, objects)
                specs += [replace(s, labels=scheme) for s in alike]
    return list(dict.fromkeys(specs))  # order kept: grouped by feature, then horizon


def classifier_params(config: EvaluateConfig, classifier: str) -> dict[str, Any]:
    """Parameters passed to `make_classifier` (and hashed into the fit key)."""
    if classifier == "forest":
        return msgspec.structs.asdict(config.forest)
    if classifier == "svm":
        return msgspec.structs.asdict(config.svm)
    return {}


def fit_key(spec: FitSpec, config: EvaluateConfig, catalogue: dict[str, Feature]) -> str:
    """Hash of everything a fit's result depends on (the dataset is checked separately)."""
    spec_dict = asdict(spec)
    if not spec.labels:
        del spec_dict["labels"]  # fits of the evaluation's own labels keep their earlier keys
    blob = {
        "spec": spec_dict,
        "feature": catalogue[spec.feature].card(),
        "params": classifier_params(config, spec.classifier),
        "seed": config.seed,
    }
    text = json.dumps(blob, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:20]
