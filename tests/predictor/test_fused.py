"""One pass for the models of a feature (fused.py): the same answers as one session per model,
through swaps, removals and a fusion that went stale while it was being built."""

from __future__ import annotations

import numpy as np
import pytest
from msgspec.structs import replace

from slipguard.predictor.core import PredictorCore
from slipguard.predictor.fused import fuse_onnx
from slipguard.predictor.models import Registry
from slipguard.predictor.runtime import SlipModel, StreamingPredictor, load_model, load_registry
from slipguard.predictor.training.export import ModelJob, TrainingData, export_fitted, fit_job
from slipguard.tactile.features import make_feature

FOREST = {"n_estimators": 12, "max_leaf_nodes": 64}
HORIZONS = (0, 5, 10)


@pytest.fixture(scope="module")
def registry(quick_dataset, tmp_path_factory) -> tuple[TrainingData, Registry]:
    """delta forests at three horizons, a second delta forest at tau 5 (another seed, for
    swaps) and a complex_delta forest."""
    data = TrainingData(quick_dataset)
    reg = Registry(tmp_path_factory.mktemp("fused"))
    jobs = [(f"delta-t{tau:02d}", "delta", tau, 0) for tau in HORIZONS]
    jobs += [("complex_delta-t05", "complex_delta", 5, 0), ("delta-t05-b", "delta", 5, 1)]
    for name, feature, tau, seed in jobs:
        job = ModelJob(name, make_feature(feature), "forest", FOREST, tau)
        reg.write(*export_fitted(job, fit_job(job, data, seed=seed, n_jobs=1), data, seed))
    return data, reg


def trial(data: TrainingData) -> np.ndarray:
    """The tared frames of the first slip trial."""
    return next(t for t in data.trials if t.meta["procedure"] == "slip").tared()


def answers(predictor: StreamingPredictor, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    probs, labels = [], []
    for x_t in x:
        probs.append(predictor.push(x_t))
        labels.append(predictor.labels)
    return np.array(probs), np.array(labels)


def served(reg: Registry) -> list:
    return load_registry(reg.root, ["delta-t00", "delta-t05", "complex_delta-t05", "delta-t10"])


def test_one_call_per_feature_gives_every_models_answer_bit_for_bit(registry):
    data, reg = registry
    x = trial(data)
    separate = StreamingPredictor(served(reg))
    fused = StreamingPredictor(served(reg))
    assert (separate.fused, fused.fuse(), fused.fused) == (0, 1, 1)  # complex_delta serves alone
    p_sep, l_sep = answers(separate, x)
    p_fused, l_fused = answers(fused, x)
    np.testing.assert_array_equal(p_fused, p_sep)
    np.testing.assert_array_equal(l_fused, l_sep)
    assert (p_sep > 0.5).any() and (p_sep < 0.5).any()  # the trial slips: not a constant


def load_as(reg: Registry, name: str, as_name: str) -> SlipModel:
    """Registry model `name` served under `as_name` (a swap's new version of that model)."""
    model = load_model(reg.model_dir(name))
    return SlipModel(replace(model.card, name=as_name), model.onnx, "swap")


def test_the_core_serves_each_feature_fused(registry):
    _, reg = registry
    assert PredictorCore(served(reg)).fused == 1


def test_a_swap_falls_back_to_one_call_per_model_until_fused_again(registry):
    data, reg = registry
    x = trial(data)  # the whole trial: its first frames are the rest, where both forests say 0
    stream = StreamingPredictor(served(reg))
    stream.fuse()
    before = answers(stream, x)[0]
    stream.replace(load_as(reg, "delta-t05-b", "delta-t05"))
    assert stream.fused == 0  # the changed feature answers one call per model
    stream.reset()
    unfused = answers(stream, x)[0]
    assert stream.adopt(stream.fusion().build()) == 1 and stream.fused == 1
    stream.reset()
    np.testing.assert_array_equal(answers(stream, x)[0], unfused)
    assert not np.array_equal(unfused[:, 1], before[:, 1])  # the swap took effect
    np.testing.assert_array_equal(unfused[:, [0, 2, 3]], before[:, [0, 2, 3]])


def test_a_fusion_built_for_a_set_that_changed_meanwhile_is_dropped(registry):
    data, reg = registry
    x = trial(data)[:60]
    stream = StreamingPredictor(served(reg))
    fusion = stream.fusion().build()  # off the loop, while...
    stream.remove("delta-t10")  # ...the loop serves a swap
    assert stream.adopt(fusion) == 0 and stream.fused == 0
    expected = StreamingPredictor(load_registry(reg.root, ["delta-t00", "delta-t05",
                                                           "complex_delta-t05"]))  # fmt: skip
    np.testing.assert_array_equal(answers(stream, x)[0], answers(expected, x)[0])
    assert stream.fuse() == 1


def test_only_graphs_that_read_the_same_input_are_fused(registry):
    _, reg = registry
    delta = load_model(reg.model_dir("delta-t00"))
    complex_delta = load_model(reg.model_dir("complex_delta-t05"))
    with pytest.raises(ValueError, match="member 1 reads another input"):
        fuse_onnx([delta.onnx, complex_delta.onnx])
