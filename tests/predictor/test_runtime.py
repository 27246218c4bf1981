"""Serving runtime: model validation errors and streaming inference equal to batch + sklearn."""

from __future__ import annotations

import json

import msgspec
import numpy as np
import pytest

from slipguard.predictor.classifiers import make_classifier
from slipguard.predictor.models import (
    CARD_FILE,
    MODEL_FILE,
    ModelCardError,
    ModelFormatError,
    ModelInputError,
    ModelIntegrityError,
    Registry,
    RegistryError,
    encode_card,
    read_card,
    sha256_hex,
)
from slipguard.predictor.runtime import StreamingPredictor, load_model, load_registry
from slipguard.predictor.training.export import (
    ModelJob,
    TrainingData,
    export_fitted,
    fit_job,
    forest_onnx,
    model_name,
)
from slipguard.tactile.features import make_feature

FOREST = {"n_estimators": 20, "max_leaf_nodes": 128}


@pytest.fixture(scope="module")
def served(quick_dataset, tmp_path_factory):
    """A registry with delta forests at tau 5 and 10, a complex_delta forest and the spectral
    classifier, plus their fitted scikit-learn estimators."""
    data = TrainingData(quick_dataset)
    registry = Registry(tmp_path_factory.mktemp("registry"))
    spectral = make_classifier("spectral").feature()
    specs = [
        ("delta", make_feature("delta"), "forest", FOREST, 5),
        ("delta", make_feature("delta"), "forest", FOREST, 10),
        ("complex_delta", make_feature("complex_delta"), "forest", FOREST, 5),
        ("band_energy", spectral, "spectral", {}, 0),
    ]
    estimators = {}
    for fname, feature, clf, params, tau in specs:
        job = ModelJob(model_name(f"{fname}-{clf}", tau, "S2"), feature, clf, params, tau)
        fit = fit_job(job, data, seed=0, n_jobs=1)
        registry.write(*export_fitted(job, fit, data))
        estimators[job.name] = (feature, fit.estimator)
    return data, registry, estimators


def slipping_trial(data) -> np.ndarray:
    """Tared frames of a test trial that slips."""
    trial = next(t for t in data.trials if t.meta["split"] == "test" and t.label.max() == 1)
    return trial.tared()


def stream(predictor: StreamingPredictor, x: np.ndarray) -> np.ndarray:
    return np.array([predictor.push(x_t) for x_t in x])


def test_streaming_predictor_equals_batch_features_and_sklearn(served):
    data, registry, estimators = served
    models = load_registry(registry.root)
    predictor = StreamingPredictor(models)
    x = slipping_trial(data)
    streamed = stream(predictor, x)
    assert streamed.shape == (len(x), len(models))
    for i, name in enumerate(predictor.names):
        feature, est = estimators[name]
        expected = est.predict_proba(feature.batch(x).astype(np.float32))[:, 1]
        np.testing.assert_allclose(streamed[:, i], expected, atol=1e-5, rtol=0, err_msg=name)
    assert 0.05 < streamed.mean() < 0.95  # the trial slips: not a constant answer


def test_labels_are_the_sklearn_classes(served):
    data, registry, estimators = served
    name = "delta-forest-t05-S2"
    predictor = StreamingPredictor(load_registry(registry.root, [name]))
    feature, est = estimators[name]
    x = slipping_trial(data)
    labels = []
    for x_t in x:
        predictor.push(x_t)
        labels.append(predictor.labels[0])
    assert np.array_equal(labels, est.predict(feature.batch(x).astype(np.float32)))


def test_models_of_one_feature_share_a_streamer_and_match_serving_alone(served):
    data, registry, _ = served
    models = load_registry(registry.root)
    together = StreamingPredictor(models)
    assert len(together._groups) == 3  # delta (2 models), complex_delta, band_energy
    x = slipping_trial(data)[:60]
    joint = stream(together, x)
    for i, model in enumerate(models):
        alone = stream(StreamingPredictor([model]), x)[:, 0]
        np.testing.assert_array_equal(joint[:, i], alone)


def test_spectral_model_is_served_through_the_same_interface(served):
    data, registry, estimators = served
    name = "band_energy-spectral-t00-S2"
    model = load_registry(registry.root, [name])[0]
    feature, clf = estimators[name]
    x = slipping_trial(data)
    energy = feature.batch(x)
    p = stream(StreamingPredictor([model]), x)[:, 0]
    np.testing.assert_allclose(p, clf.predict_proba(energy)[:, 1], atol=1e-5, rtol=0)
    label, prob = model.predict(energy)
    assert np.mean(label == clf.predict(energy)) >= 0.99
    assert (p > 0.5).any() and (p < 0.5).any()
    assert model.predict_row(energy[0]) == pytest.approx(p[0], abs=1e-6)


def test_reset_starts_a_new_trial(served):
    data, registry, _ = served
    models = load_registry(registry.root)
    a, b = (t.tared() for t in data.trials[:2])
    predictor = StreamingPredictor(models)
    stream(predictor, a)
    predictor.reset()
    after_reset = stream(predictor, b[:30])
    fresh = stream(StreamingPredictor(models), b[:30])
    np.testing.assert_array_equal(after_reset, fresh)
    without_reset = stream(predictor, b[:30])  # b's history carries over (deltas, band-pass)
    assert not np.array_equal(without_reset, fresh)


def test_hot_swap_add_and_remove(served):
    data, registry, _ = served
    models = load_registry(registry.root)
    predictor = StreamingPredictor(models[:1])
    predictor.add(models[1])
    predictor.remove(models[0].name)
    assert predictor.names == [models[1].name]
    x = slipping_trial(data)[:20]
    np.testing.assert_array_equal(stream(predictor, x), stream(StreamingPredictor(models[1:2]), x))
    with pytest.raises(RegistryError, match="already served"):
        predictor.add(models[1])
    with pytest.raises(RegistryError, match="not served"):
        predictor.remove("nope")
    with pytest.raises(RegistryError, match="no model"):
        load_registry(registry.root, ["nope"])


def test_bad_frame_is_rejected(served):
    _, registry, _ = served
    predictor = StreamingPredictor(load_registry(registry.root))
    with pytest.raises(ValueError, match="shape"):
        predictor.push(np.zeros(43))
    with pytest.raises(ValueError, match="non-finite"):
        predictor.push(np.full(44, np.nan))


# --- validation errors ----------------------------------------------------------------------


@pytest.fixture
def model_copy(served, tmp_path):
    """A writable copy of the delta tau 5 model directory."""
    _, registry, _ = served
    src = registry.model_dir("delta-forest-t05-S2")
    dst = tmp_path / "m"
    dst.mkdir()
    for name in (MODEL_FILE, CARD_FILE):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def _set_onnx(model_dir, onnx_bytes: bytes, **card_changes) -> None:
    """Replace the ONNX bytes and record their true sha256 (and other changes) in the card."""
    (model_dir / MODEL_FILE).write_bytes(onnx_bytes)
    card = read_card(model_dir)
    card = msgspec.structs.replace(
        card, onnx_sha256=sha256_hex(onnx_bytes), onnx_bytes=len(onnx_bytes), **card_changes
    )
    (model_dir / CARD_FILE).write_bytes(encode_card(card))


def _one_line(err: pytest.ExceptionInfo) -> str:
    text = str(err.value)
    assert "\n" not in text
    return text


def test_changed_onnx_bytes_fail_the_sha256_check(model_copy):
    data = bytearray((model_copy / MODEL_FILE).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (model_copy / MODEL_FILE).write_bytes(bytes(data))
    with pytest.raises(ModelIntegrityError, match="sha256") as err:
        load_model(model_copy)
    assert str(model_copy) in _one_line(err)


def test_corrupt_onnx_file_is_a_format_error(model_copy):
    _set_onnx(model_copy, b"this is not a protobuf" * 10)
    with pytest.raises(ModelFormatError, match="not a loadable ONNX model") as err:
        load_model(model_copy)
    _one_line(err)


def test_truncated_onnx_file_is_a_format_error(model_copy):
    _set_onnx(model_copy, (model_copy / MODEL_FILE).read_bytes()[:5000])
    with pytest.raises(ModelFormatError) as err:
        load_model(model_copy)
    _one_line(err)


def test_wrong_input_size_is_an_input_error(model_copy, served):
    data, _, _ = served
    fr = data.frames(make_feature("delta"), 5)
    small = make_classifier("forest", n_estimators=3).fit(fr.X[:, :10], fr.y)
    _set_onnx(model_copy, forest_onnx(small, 10))  # the card still says 88 (delta)
    with pytest.raises(ModelInputError, match=r"\[N, 88\]") as err:
        load_model(model_copy)
    _one_line(err)


def test_card_with_an_unknown_key_is_a_card_error(model_copy):
    raw = json.loads((model_copy / CARD_FILE).read_bytes())
    raw["classifier"]["colour"] = "red"
    (model_copy / CARD_FILE).write_text(json.dumps(raw))
    with pytest.raises(ModelCardError, match="colour") as err:
        load_model(model_copy)
    _one_line(err)


def test_card_of_an_outdated_feature_version_is_a_card_error(model_copy):
    raw = json.loads((model_copy / CARD_FILE).read_bytes())
    raw["feature"]["version"] = 99
    (model_copy / CARD_FILE).write_text(json.dumps(raw))
    with pytest.raises(ModelCardError, match="retrain") as err:
        load_model(model_copy)
    _one_line(err)


def test_missing_files_are_clear_errors(model_copy):
    (model_copy / MODEL_FILE).unlink()
    with pytest.raises(ModelFormatError, match="cannot read ONNX"):
        load_model(model_copy)
    (model_copy / CARD_FILE).unlink()
    with pytest.raises(ModelCardError, match="cannot read model card"):
        load_model(model_copy)


def test_non_finite_test_inference_is_rejected(model_copy):
    import onnx

    model = onnx.load_from_string((model_copy / MODEL_FILE).read_bytes())
    node = next(n for n in model.graph.node if n.op_type == "TreeEnsembleClassifier")
    for attr in node.attribute:
        if attr.name == "class_weights":
            attr.floats[:] = [float("nan")] * len(attr.floats)
    _set_onnx(model_copy, model.SerializeToString())
    with pytest.raises(ModelFormatError, match="test inference") as err:
        load_model(model_copy)
    _one_line(err)


# --- the benchmarks run (figures are printed by `slipguard bench`, never asserted) ------------


def test_bench_predict_compares_the_same_forests_on_the_same_frames(served):
    from slipguard.experiments.bench import bench_predict, predict_markdown

    data = served[0]
    bench = bench_predict(
        data,
        "delta",
        {"n_estimators": 5},
        horizons=(0, 5),
        frames=80,
        sklearn_frames=40,
        n_jobs=1,
        progress=False,
    )
    assert [r["case"] for r in bench.rows] == [
        "1 model (tau 0)",
        "2 models, a call each",
        "2 models, one pass",
    ]
    assert all(r["max_dp"] <= 1e-5 for r in bench.rows)  # ONNX and sklearn answered alike
    assert all(r["ours"].n == 80 and r["sklearn"].n == 40 for r in bench.rows)
    assert "speed-up" in predict_markdown(bench)


def test_forest_size_table_has_a_row_per_setting_and_tree_count(served):
    from slipguard.experiments.bench import forest_size_markdown, forest_size_rows

    data = served[0]
    grid = ({"max_leaf_nodes": None}, {"max_leaf_nodes": 8})  # as SIZE_GRID: reference first
    rows = forest_size_rows(
        data, "delta", 5, ("ball", "tape"), grid, (2, 4), n_jobs=1, progress=False
    )
    assert [(r.params, r.trees) for r in rows] == [(g, k) for g in grid for k in (2, 4)]
    capped = [r for r in rows if r.params["max_leaf_nodes"]]
    assert all(r.nodes <= r.trees * 15 for r in capped)  # <= 2 * 8 - 1 nodes a tree
    assert rows[1].nodes > rows[0].nodes and rows[1].onnx_mb > rows[0].onnx_mb
    table = forest_size_markdown(rows, "delta", 5)
    assert table.count("\n| ") == len(rows) + 1 and "F1 tape" in table


def test_served_choice_is_the_fastest_row_within_the_margin_of_the_served_default():
    from slipguard.experiments.bench import Latency, SizeRow, served_choice

    def row(params, trees, us, f1):
        return SizeRow(params, trees, 0.0, 0.0, Latency.of(np.full(4, int(us * 1e3))), f1)

    rows = [
        row({"max_leaf_nodes": None}, 200, 35.0, {"a": 0.86, "b": 0.86}),
        row({}, 200, 19.0, {"a": 0.885, "b": 0.885}),  # the original code's tree count
        row({}, 50, 5.5, {"a": 0.88, "b": 0.88}),  # -0.005: within 0.01
        row({"max_depth": 12}, 50, 5.0, {"a": 0.87, "b": 0.87}),  # -0.015: outside
    ]
    text = served_choice(rows)
    assert "original code's 200 trees, max_leaf_nodes=256: S3 F1 0.885 (+0.000)" in text, text
    assert "within 0.01: 50 trees, max_leaf_nodes=256: S3 F1 0.880 (-0.005), 5.5 us" in text
    assert "Served default (classifiers.FOREST_DEFAULTS): 50 trees, max_leaf" in text, text
    fast = served_choice(rows, within=0.02)
    assert "within 0.02: 50 trees, max_depth=12, max_leaf_nodes=256: S3 F1 0.870" in fast, fast
