"""Training a (feature, classifier, horizon, strategy) job, ONNX export, parity check, model card.

- Forests go through skl2onnx (float32 input, no ZipMap: outputs `label` int64 (N,) and
  `probabilities` float32 (N, 2)). Two lossless edits follow: the optional TreeEnsemble
  attributes that only repeat their defaults (`nodes_hitrates` all 1,
  `nodes_missing_value_tracks_true` all 0) are dropped (~18% smaller file), and the leaves hold
  undivided p(slip) with one division by the tree count after the sum, so that exact
  scikit-learn ties (p = 0.5, common with pure leaves and an even tree count) stay ties and the
  label is sklearn's argmax (`_exact_vote_tail`). The parity check runs on the final graph.
- The spectral classifier (§2.4) is a 5-node ONNX graph built with onnx.helper:
  probabilities [thr, E] / (E + thr) (p(slip) = E / (E + Omega_thresh), the classifier's own
  map), label = argmax, i.e. E > Omega_thresh, on the band_energy column. ONNX rather than a
  format of its own so that there is one serving path: the same validation (sha256, input
  size, test inference), the same IO-bound 100 Hz loop and the same hot swap; a session run
  costs ~3 us, nothing against the 10 ms frame.
- Parity (`check_parity`): ONNX and scikit-learn labels agree on >= 99.99% of the frames and
  probabilities within 1e-5, or `ParityError`; the export never writes a model that failed.
- Test F-score: of the exported ONNX model, slip class, on the fixed test split of
  `frames.strategy_masks` (S2: the test trials of every object).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import TensorProto, helper
from sklearn.base import BaseEstimator
from sklearn.ensemble import RandomForestClassifier

import slipguard
from slipguard.constants import FRAME_DT, OBJECTS
from slipguard.data.dataset import MANIFEST, Trial, load_dataset, read_manifest
from slipguard.errors import UserError
from slipguard.predictor.classifiers import FOREST_DEFAULTS, make_classifier
from slipguard.predictor.models import (
    INPUT_NAME,
    LABEL_OUTPUT,
    MODEL_FILE,
    PROBA_OUTPUT,
    ClassifierCard,
    DatasetCard,
    FeatureCard,
    HorizonCard,
    ModelCard,
    ModelError,
    ParityCard,
    Registry,
    ScoreCard,
    TrainingCard,
    check_name,
    read_card,
    sha256_hex,
)
from slipguard.predictor.runtime import check_signature, open_session
from slipguard.predictor.scores import card_value, scores_of
from slipguard.predictor.spectral import SpectralSlipClassifier
from slipguard.predictor.training.frames import (
    FrameSet,
    build_frames,
    check_trainable,
    strategy_masks,
    trial_features,
)
from slipguard.tactile.features import Feature
from slipguard.tactile.labels import relabel, stored_scheme

LABEL_AGREEMENT_MIN = 0.9999  # parity: share of frames whose ONNX and sklearn labels agree
PROB_TOL = 1e-5  # parity: max |p_onnx - p_sklearn|
ONNX_OPSET = {"": 17, "ai.onnx.ml": 3}
_DEFAULT_ATTRS = {"nodes_hitrates": 1.0, "nodes_missing_value_tracks_true": 0}


class ExportError(ModelError):
    """An estimator that cannot be exported to ONNX."""


class ParityError(ExportError):
    """ONNX and scikit-learn disagree beyond the parity bounds: the model is not written."""


class TrainError(UserError, ValueError):
    """A training job that cannot run (unknown object, no slip frames, unexportable model)."""


# --- ONNX graphs ----------------------------------------------------------------------------


def _slim_tree_ensemble(model: onnx.ModelProto) -> None:
    """Drop TreeEnsemble attributes that only repeat the operator's defaults (in place)."""
    for node in model.graph.node:
        if node.op_type != "TreeEnsembleClassifier":
            continue
        keep = []
        for attr in node.attribute:
            default = _DEFAULT_ATTRS.get(attr.name)
            values = helper.get_attribute_value(attr) if default is not None else None
            if default is not None and all(v == default for v in values):
                continue
            keep.append(attr)
        del node.attribute[:]
        node.attribute.extend(keep)


def forest_onnx(clf: RandomForestClassifier, size: int) -> bytes:
    """A fitted binary forest as ONNX bytes via skl2onnx (float32 end to end, no ZipMap)."""
    from skl2onnx import convert_sklearn
    from skl2onnx.common.data_types import FloatTensorType

    if list(clf.classes_) != [0, 1]:
        raise ExportError(f"forest classes must be [0, 1], got {list(clf.classes_)}")
    model = convert_sklearn(
        clf,
        initial_types=[(INPUT_NAME, FloatTensorType([None, size]))],
        options={id(clf): {"zipmap": False}},
        target_opset=ONNX_OPSET,
    )
    _slim_tree_ensemble(model)
    _exact_vote_tail(model, clf)
    model.graph.name = "slipguard_forest"
    return model.SerializeToString()


def _exact_vote_tail(model: onnx.ModelProto, clf: RandomForestClassifier) -> None:
    """Sum undivided leaf fractions and divide by the tree count once, as scikit-learn does.

    skl2onnx stores p_leaf / n_trees per leaf in float32, so an exact sklearn tie (p = 0.5,
    e.g. 10 of 20 pure leaves) comes out a rounding step above or below 0.5 and the label
    flips. Pure-leaf fractions (0, 1) are exact in float32, so their float32 sum S is exact
    and one division gives exactly 0.5 at a tie. The ensemble (binary layout) yields [1 - S, S];
    probabilities = ([1 - S, S] + [n - 1, 0]) / n = [(n - S) / n, S / n], and the label is their
    ArgMax (ties to class 0, as sklearn's argmax). The ensemble's own outputs become internal.
    """
    graph = model.graph
    (node,) = [n for n in graph.node if n.op_type == "TreeEnsembleClassifier"]
    if list(node.output) != [LABEL_OUTPUT, PROBA_OUTPUT] or len(graph.node) != 1:
        raise ExportError(f"unexpected skl2onnx forest graph: {[n.op_type for n in graph.node]}")
    attrs = {a.name: a for a in node.attribute}
    if set(attrs["class_ids"].ints) != {0}:
        raise ExportError("expected the binary TreeEnsembleClassifier layout (one weight a leaf)")
    values = [e.tree_.value[:, 0, 1] for e in clf.estimators_]  # node p(slip), float64
    start = np.cumsum([0] + [len(v) for v in values[:-1]])
    at = start[np.asarray(attrs["class_treeids"].ints)] + np.asarray(attrs["class_nodeids"].ints)
    attrs["class_weights"].floats[:] = np.concatenate(values)[at].tolist()
    node.output[:] = ["tree_label", "tree_scores"]
    n = float(len(clf.estimators_))
    graph.initializer.extend(
        [
            helper.make_tensor("offset", TensorProto.FLOAT, [2], [n - 1.0, 0.0]),
            helper.make_tensor("n_trees", TensorProto.FLOAT, [], [n]),
        ]
    )
    graph.node.extend(
        [
            helper.make_node("Add", ["tree_scores", "offset"], ["votes"]),
            helper.make_node("Div", ["votes", "n_trees"], [PROBA_OUTPUT]),
            _argmax_label(),
        ]
    )


def _argmax_label() -> onnx.NodeProto:
    """label = argmax of [p(static), p(slip)] per row, ties to class 0 (as sklearn)."""
    return helper.make_node("ArgMax", [PROBA_OUTPUT], [LABEL_OUTPUT], axis=1, keepdims=0)


def spectral_onnx(clf: SpectralSlipClassifier) -> bytes:
    """The fitted spectral classifier as a small ONNX graph on the band_energy column (N, 1).

    probabilities = ([0, E] + [thr, 0]) / (E + thr) = [thr, E] / (E + thr); label = argmax,
    i.e. E > thr (§2.4).
    """
    thr = np.float32(max(float(clf.threshold_), float(np.finfo(np.float32).tiny)))
    x = helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [None, 1])
    outputs = [
        helper.make_tensor_value_info(LABEL_OUTPUT, TensorProto.INT64, [None]),
        helper.make_tensor_value_info(PROBA_OUTPUT, TensorProto.FLOAT, [None, 2]),
    ]
    inits = [
        helper.make_tensor("thr", TensorProto.FLOAT, [], [thr]),
        helper.make_tensor("pick", TensorProto.FLOAT, [2], [0.0, 1.0]),
        helper.make_tensor("thr_col", TensorProto.FLOAT, [2], [thr, 0.0]),
    ]
    nodes = [
        helper.make_node("Add", [INPUT_NAME, "thr"], ["den"]),  # (N, 1)
        helper.make_node("Mul", [INPUT_NAME, "pick"], ["e_col"]),  # [0, E]
        helper.make_node("Add", ["e_col", "thr_col"], ["num"]),  # [thr, E]
        helper.make_node("Div", ["num", "den"], [PROBA_OUTPUT]),
        _argmax_label(),
    ]
    graph = helper.make_graph(nodes, "slipguard_spectral", [x], outputs, inits)
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", ONNX_OPSET[""])], producer_name="slipguard"
    )
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model.SerializeToString()


def to_onnx(estimator: BaseEstimator, size: int) -> bytes:
    """ONNX bytes of a fitted forest or spectral classifier reading `size` features."""
    if isinstance(estimator, RandomForestClassifier):
        return forest_onnx(estimator, size)
    if isinstance(estimator, SpectralSlipClassifier):
        if size != 1:
            raise ExportError(f"the spectral classifier reads 1 band_energy column, not {size}")
        return spectral_onnx(estimator)
    raise ExportError(
        f"cannot export {type(estimator).__name__}: only forest and spectral models are served "
        "(the SVM has no probabilities)"
    )


def onnx_predict(onnx_bytes: bytes, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(labels (n,), probabilities (n, 2)) of ONNX bytes on X, one batch run."""
    session = open_session(onnx_bytes)
    name = check_signature(session, X.shape[1])
    label, prob = session.run([LABEL_OUTPUT, PROBA_OUTPUT], {name: X.astype(np.float32)})
    return label, prob


def check_parity(estimator: BaseEstimator, onnx_bytes: bytes, X: np.ndarray) -> ParityCard:
    """Compare ONNX with scikit-learn on X; ParityError beyond 99.99% labels / 1e-5 probability."""
    X = np.ascontiguousarray(X, dtype=np.float32)
    if len(X) == 0:
        raise ParityError("parity check needs at least one frame")
    label, prob = onnx_predict(onnx_bytes, X)
    agreement = float(np.mean(label == estimator.predict(X)))
    diff = float(np.max(np.abs(prob.astype(np.float64) - estimator.predict_proba(X))))
    if not (agreement >= LABEL_AGREEMENT_MIN and diff <= PROB_TOL):  # also catches NaN
        raise ParityError(
            f"ONNX export disagrees with scikit-learn on {len(X)} frames: labels agree on "
            f"{agreement:.4%} (need >= {LABEL_AGREEMENT_MIN:.2%}), max |dp| = {diff:.2e} "
            f"(need <= {PROB_TOL:.0e})"
        )
    return ParityCard(label_agreement=agreement, max_abs_prob_diff=diff, n_frames=len(X))


# --- training data --------------------------------------------------------------------------


def _ordered(objects: Iterable[str]) -> list[str]:
    """Object names, the paper's first, as plain str (numpy names would not encode in a card)."""
    present = {str(o) for o in objects}
    return [o for o in OBJECTS if o in present] + sorted(present - set(OBJECTS))


class TrainingData:
    """A dataset's trials with feature rows cached per feature card (reused across horizons)."""

    def __init__(self, root: Path, trials: list[Trial] | None = None, labels: str = "") -> None:
        """`labels`: the scheme to train on ("" = the labels the dataset was collected with)."""
        self.root = Path(root)
        manifest = read_manifest(self.root)
        trials = load_dataset(self.root) if trials is None else trials
        check_trainable(trials)
        self.trials = relabel(trials, labels)
        self.objects = _ordered(t.meta["object"] for t in self.trials)
        manifest_sha = hashlib.sha256((self.root / MANIFEST).read_bytes()).hexdigest()
        self.card = DatasetCard(
            path=str(self.root.resolve()),
            manifest_sha256=manifest_sha,
            seed=manifest.get("seed"),
            n_trials=len(self.trials),
            labels=labels or stored_scheme(self.trials),
        )
        self._rows: dict[str, list[np.ndarray]] = {}

    def frames(self, feature: Feature, tau: int) -> FrameSet:
        """Frames of every trial with a target at horizon tau (features computed once)."""
        key = json.dumps(feature.card(), sort_keys=True)
        if key not in self._rows:
            self._rows[key] = trial_features(self.trials, feature)
        return build_frames(self.trials, self._rows[key], tau)


def split_masks(frames: FrameSet, strategy: str, test_object: str | None) -> tuple[np.ndarray, ...]:
    """Train/test masks of §3.4; S2 with no object tests on every object's test trials."""
    if strategy == "S2" and test_object is None:
        return frames.split == "train", frames.split == "test"
    if test_object is None:
        raise TrainError(f"strategy {strategy} needs an object (S1: the object, S3: held out)")
    return strategy_masks(frames, strategy, test_object)


# --- jobs -----------------------------------------------------------------------------------


def model_name(prefix: str, tau: int, strategy: str, obj: str | None = None) -> str:
    """`<prefix>-t<tau:02d>-<strategy>[-<object>]`; the default prefix is <feature>-<classifier>."""
    name = f"{prefix}-t{tau:02d}-{strategy}" + ("" if obj is None else f"-{obj}")
    return check_name(name, TrainError)


@dataclass(frozen=True)
class ModelJob:
    """One model to train and export: feature, classifier, horizon tau_f, strategy (§3.4)."""

    name: str
    feature: Feature
    classifier: str
    classifier_params: dict[str, Any] = field(default_factory=dict)
    tau: int = 0
    strategy: str = "S2"
    test_object: str | None = None  # S1 object / S3 held-out object; None for S2


@dataclass
class Fitted:
    """A fitted estimator and the frames it saw / is tested on."""

    estimator: BaseEstimator
    frames: FrameSet
    train: np.ndarray
    test: np.ndarray


def fit_job(job: ModelJob, data: TrainingData, seed: int = 0, n_jobs: int | None = 2) -> Fitted:
    """Fit the job's classifier on its strategy's training frames."""
    if job.test_object is not None and job.test_object not in data.objects:
        raise TrainError(f"{job.name}: object {job.test_object!r} not in dataset {data.objects}")
    frames = data.frames(job.feature, job.tau)
    train, test = split_masks(frames, job.strategy, job.test_object)
    y = frames.y[train]
    if not (y == 1).any() or not (y == 0).any():
        raise TrainError(f"{job.name}: training frames need both slip and static frames")
    clf = make_classifier(job.classifier, seed=seed, n_jobs=n_jobs, **job.classifier_params)
    if isinstance(clf, SpectralSlipClassifier) and clf.feature().card() != job.feature.card():
        raise TrainError(f"{job.name}: the spectral classifier reads its own band_energy feature")
    return Fitted(clf.fit(frames.X[train], y), frames, train, test)


def _fitted_info(est: BaseEstimator) -> dict[str, Any]:
    if isinstance(est, RandomForestClassifier):
        trees = [e.tree_ for e in est.estimators_]
        return {
            "n_trees": len(trees),
            "n_nodes": int(sum(t.node_count for t in trees)),
            "n_leaves": int(sum(t.n_leaves for t in trees)),
            "max_depth": int(max(t.max_depth for t in trees)),
        }
    if isinstance(est, SpectralSlipClassifier):
        return {"threshold": float(est.threshold_), "train_f1": float(est.train_f1_)}
    return {}


def _params(name: str, est: BaseEstimator) -> dict[str, Any]:
    keys = FOREST_DEFAULTS if name == "forest" else est.get_params()
    return {k: est.get_params()[k] for k in keys}


def _built_params(job: ModelJob, seed: int) -> dict[str, Any]:
    """The parameters a card records for `job` (as JSON reads them back)."""
    est = make_classifier(job.classifier, seed=seed, **job.classifier_params)
    return json.loads(json.dumps(_params(job.classifier, est)))


def export_job(
    job: ModelJob, data: TrainingData, seed: int = 0, n_jobs: int | None = 2
) -> tuple[ModelCard, bytes]:
    """Train, export, check parity and score one job; its card and ONNX bytes."""
    return export_fitted(job, fit_job(job, data, seed, n_jobs), data, seed)


def export_fitted(
    job: ModelJob, fit: Fitted, data: TrainingData, seed: int = 0
) -> tuple[ModelCard, bytes]:
    """Export a fitted job to ONNX, check parity, score it on the test split; card and bytes."""
    est, frames = fit.estimator, fit.frames
    onnx_bytes = to_onnx(est, job.feature.size)
    parity_rows = frames.X[fit.test] if fit.test.any() else frames.X[fit.train]
    parity = check_parity(est, onnx_bytes, parity_rows)
    score = _score(onnx_bytes, frames.select(fit.test))
    training = TrainingCard(
        strategy=job.strategy,
        test_object=job.test_object,
        objects=_ordered(frames.object[fit.train]),
        seed=seed,
        n_frames=int(fit.train.sum()),
        slip_fraction=float(frames.y[fit.train].mean()),
        dataset=data.card,
    )
    card = ModelCard(
        name=job.name,
        feature=FeatureCard(**job.feature.card()),
        horizon=HorizonCard(frames=job.tau, ms=job.tau * FRAME_DT * 1000.0),
        classifier=ClassifierCard(
            name=job.classifier, params=_params(job.classifier, est), fitted=_fitted_info(est)
        ),
        training=training,
        test=score,
        parity=parity,
        input_size=job.feature.size,
        onnx_sha256=sha256_hex(onnx_bytes),
        onnx_bytes=len(onnx_bytes),
        slipguard_version=slipguard.__version__,
    )
    return card, onnx_bytes


def _score(onnx_bytes: bytes, test: FrameSet) -> ScoreCard:
    """Slip-class precision, recall and F-score of the ONNX model on the test frames."""
    objects = _ordered(test.object)
    label = onnx_predict(onnx_bytes, test.X)[0] if len(test.y) else np.zeros(0, np.int64)
    s = scores_of(test.y, label)
    return ScoreCard(f1=card_value(s["f1"]), precision=card_value(s["precision"]),
                     recall=card_value(s["recall"]), n_frames=len(test.y),
                     objects=objects)  # fmt: skip


def train_to_registry(
    jobs: list[ModelJob],
    data: TrainingData,
    registry: Registry,
    seed: int = 0,
    n_jobs: int | None = 2,
    progress: bool = True,
) -> list[ModelCard]:
    """Train and export every job into the registry (each model written once it passed). A
    job whose model the registry already holds, trained the same way on the same dataset, is
    not trained again: a killed run resumes where it stopped."""
    from tqdm import tqdm

    cards = []
    for job in tqdm(jobs, desc="train", unit="model", disable=not progress):
        card = already_trained(registry, job, data, seed)
        if card is None:
            card, onnx_bytes = export_job(job, data, seed, n_jobs)
            registry.write(card, onnx_bytes)
        cards.append(card)
    return cards


def already_trained(
    registry: Registry, job: ModelJob, data: TrainingData, seed: int
) -> ModelCard | None:
    """The registry's card of `job` if it was trained exactly so (dataset manifest and labels,
    seed, feature, horizon, strategy, classifier and every parameter it is built with, the
    defaults included: a changed default retrains) and its ONNX bytes are intact; None
    otherwise (train it)."""
    directory = registry.model_dir(job.name)
    try:
        card = read_card(directory)
        onnx_bytes = (directory / MODEL_FILE).read_bytes()
    except (ModelError, OSError):
        return None
    t = card.training
    same = (
        sha256_hex(onnx_bytes) == card.onnx_sha256
        and t.dataset == data.card
        and t.seed == seed
        and (t.strategy, t.test_object) == (job.strategy, job.test_object)
        and card.horizon.frames == job.tau
        and card.feature == FeatureCard(**job.feature.card())
        and card.classifier.name == job.classifier
        and card.classifier.params == _built_params(job, seed)
    )
    return card if same else None
