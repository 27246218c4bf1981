"""Slip model export: ONNX parity, model cards, the registry and the `slipguard train` command."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from sklearn.metrics import f1_score

from slipguard import cli
from slipguard.config.files import ConfigError
from slipguard.predictor.classifiers import make_classifier
from slipguard.predictor.models import (
    CARD_FILE,
    MODEL_FILE,
    ModelCardError,
    Registry,
    RegistryError,
    decode_card,
    encode_card,
    read_card,
)
from slipguard.predictor.runtime import load_model
from slipguard.predictor.training import train
from slipguard.predictor.training.export import (
    LABEL_AGREEMENT_MIN,
    PROB_TOL,
    ModelJob,
    ParityError,
    TrainingData,
    check_parity,
    export_fitted,
    fit_job,
    forest_onnx,
    onnx_predict,
    to_onnx,
)
from slipguard.tactile.features import make_feature

SMALL_FOREST = {"n_estimators": 15, "max_leaf_nodes": 64}


@pytest.fixture(scope="module")
def data(quick_dataset) -> TrainingData:
    return TrainingData(quick_dataset)


@pytest.fixture(scope="module")
def delta_frames(data):
    return data.frames(make_feature("delta"), 5)


# --- ONNX parity ----------------------------------------------------------------------------


def test_forest_onnx_matches_sklearn_labels_and_probabilities(delta_frames):
    fr = delta_frames
    train = fr.split == "train"
    clf = make_classifier("forest", seed=1, n_jobs=1, n_estimators=25).fit(fr.X[train], fr.y[train])
    onnx_bytes = forest_onnx(clf, fr.X.shape[1])
    X = fr.X[~train]
    label, prob = onnx_predict(onnx_bytes, X)
    assert prob.dtype == np.float32 and prob.shape == (len(X), 2)  # float32, no ZipMap
    assert np.mean(label == clf.predict(X)) >= LABEL_AGREEMENT_MIN
    np.testing.assert_allclose(prob, clf.predict_proba(X), atol=PROB_TOL, rtol=0)
    parity = check_parity(clf, onnx_bytes, X)
    assert parity.n_frames == len(X) and parity.max_abs_prob_diff <= PROB_TOL


def test_parity_check_fails_loudly_for_a_different_model(delta_frames):
    fr = delta_frames
    train = fr.split == "train"
    a = make_classifier("forest", seed=1, n_estimators=5).fit(fr.X[train], fr.y[train])
    b = make_classifier("forest", seed=2, n_estimators=5).fit(fr.X[train], fr.y[train])
    with pytest.raises(ParityError, match="disagrees with scikit-learn"):
        check_parity(a, forest_onnx(b, fr.X.shape[1]), fr.X[~train])


def test_slimmed_forest_drops_only_default_attributes(delta_frames):
    import onnx

    fr = delta_frames
    clf = make_classifier("forest", seed=0, n_estimators=3).fit(fr.X, fr.y)
    node = onnx.load_from_string(forest_onnx(clf, fr.X.shape[1])).graph.node
    attrs = {a.name for n in node if n.op_type == "TreeEnsembleClassifier" for a in n.attribute}
    assert "nodes_values" in attrs and "class_weights" in attrs
    assert not attrs & {"nodes_hitrates", "nodes_missing_value_tracks_true"}


def test_svm_is_not_exportable(delta_frames):
    fr = delta_frames
    svm = make_classifier("svm").fit(fr.X[::10], fr.y[::10])
    with pytest.raises(ValueError, match="only forest and spectral"):
        to_onnx(svm, fr.X.shape[1])


# --- cards and the registry -----------------------------------------------------------------


@pytest.fixture(scope="module")
def s3_model(data, tmp_path_factory):
    """A delta forest at tau 5 trained without the ball (S3), written to a registry."""
    job = ModelJob(
        "delta-forest-t05-S3-ball",
        make_feature("delta"),
        "forest",
        SMALL_FOREST,
        tau=5,
        strategy="S3",
        test_object="ball",
    )
    fit = fit_job(job, data, seed=3, n_jobs=1)
    card, onnx_bytes = export_fitted(job, fit, data, seed=3)
    registry = Registry(tmp_path_factory.mktemp("registry"))
    registry.write(card, onnx_bytes)
    return registry, fit, card


def test_registry_round_trip_gives_the_trained_predictions(s3_model):
    registry, fit, card = s3_model
    assert registry.names() == [card.name]
    assert read_card(registry.model_dir(card.name)) == card
    model = load_model(registry.model_dir(card.name))
    X = fit.frames.X[fit.test]
    label, p = model.predict(X)
    np.testing.assert_allclose(p, fit.estimator.predict_proba(X)[:, 1], atol=PROB_TOL, rtol=0)
    assert np.array_equal(label, fit.estimator.predict(X))


def test_card_records_horizon_strategy_and_test_score(s3_model, data):
    _, fit, card = s3_model
    assert (card.horizon.frames, card.horizon.ms) == (5, 50.0)
    assert card.training.strategy == "S3" and card.training.test_object == "ball"
    assert "ball" not in card.training.objects and set(card.training.objects) == {"box", "tape"}
    assert card.feature.name == "delta" and card.input_size == 88 == card.feature.size
    test = fit.frames.select(fit.test)
    assert set(test.object) == {"ball"} and set(test.split) == {"test"}
    expected = f1_score(test.y, fit.estimator.predict(test.X))
    assert card.test.f1 == pytest.approx(expected, abs=1e-12)
    assert card.test.n_frames == len(test.y)
    assert card.classifier.params["max_leaf_nodes"] == 64
    assert card.classifier.fitted["n_leaves"] <= 15 * 64
    assert card.training.dataset.n_trials == len(data.trials)


def test_card_json_round_trip_is_deterministic(s3_model):
    _, _, card = s3_model
    text = encode_card(card)
    assert decode_card(text) == card
    assert encode_card(decode_card(text)) == text


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda c: c.update(colour="red"), "unknown field"),
        (lambda c: c["horizon"].update(frames=7), "does not match"),
        (lambda c: c["training"].update(strategy="S9"), "strategy"),
        (lambda c: c.pop("onnx_sha256"), "onnx_sha256"),
        (lambda c: c.update(name="../evil"), "bad model name"),
    ],
)
def test_bad_cards_are_rejected_with_one_line(s3_model, edit, match):
    _, _, card = s3_model
    raw = json.loads(encode_card(card))
    edit(raw)
    with pytest.raises(ModelCardError, match=match) as err:
        decode_card(json.dumps(raw).encode(), "card.json")
    assert "\n" not in str(err.value)


def test_registry_replaces_a_model_atomically(s3_model, tmp_path):
    _, _, card = s3_model
    src = s3_model[0].model_dir(card.name)
    onnx_bytes = (src / MODEL_FILE).read_bytes()
    registry = Registry(tmp_path)
    registry.write(card, onnx_bytes)
    registry.write(card, onnx_bytes)
    assert registry.names() == [card.name]
    assert sorted(p.name for p in tmp_path.iterdir()) == [card.name]  # no temporaries left
    assert sorted(p.name for p in (tmp_path / card.name).iterdir()) == [CARD_FILE, MODEL_FILE]
    with pytest.raises(ValueError, match="do not match"):
        registry.write(card, onnx_bytes + b"x")
    with pytest.raises(RegistryError, match="bad model name"):
        registry.model_dir("a/b")


# --- slipguard train ------------------------------------------------------------------------


def test_default_config_plans_forests_and_spectral_at_five_horizons(data):
    jobs = train.plan_jobs(train.TrainConfig(), data.objects)
    names = {j.name for j in jobs}
    assert len(jobs) == 15
    for tau in (0, 5, 10, 15, 20):
        for prefix in ("delta-forest", "complex_delta-forest", "band_energy-spectral"):
            assert f"{prefix}-t{tau:02d}-S2" in names
    forest = next(j for j in jobs if j.classifier == "forest")
    assert forest.classifier_params == {}  # the size-bounded FOREST_DEFAULTS


def test_s3_config_plans_one_model_per_held_out_object(data):
    spec = train.ModelSpec(feature="delta", horizons=[0, 10], strategy="S3")
    jobs = train.plan_jobs(train.TrainConfig(models=[spec]), data.objects)
    assert sorted((j.tau, j.test_object) for j in jobs) == sorted(
        (tau, o) for tau in (0, 10) for o in ("ball", "box", "tape")
    )
    with pytest.raises(ConfigError, match="not in the dataset"):
        spec = train.ModelSpec(feature="delta", strategy="S3", objects=["cup"])
        train.plan_jobs(train.TrainConfig(models=[spec]), data.objects)
    with pytest.raises(ConfigError, match="repeat"):
        twice = [train.ModelSpec(feature="delta")] * 2
        train.plan_jobs(train.TrainConfig(models=twice), data.objects)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slipguard")
    sub = parser.add_subparsers(dest="command", required=True)
    train.add_subcommand(sub)
    return parser


def test_train_command_trains_an_s3_config_into_the_registry(data, tmp_path):
    config = tmp_path / "train.toml"
    config.write_text(
        'seed = 4\nn_jobs = 1\n[[models]]\nfeature = "delta"\nhorizons = [10]\n'
        'strategy = "S3"\nobjects = ["tape"]\n[models.params]\nn_estimators = 4\n'
        '[[models]]\nclassifier = "spectral"\nhorizons = [0]\n'
    )
    registry = tmp_path / "reg"
    argv = [
        "train",
        "--dataset",
        str(data.root),
        "--registry",
        str(registry),
        "--config",
        str(config),
    ]
    args = _parser().parse_args(argv)
    assert train.run(args) == 0
    names = Registry(registry).names()
    assert names == ["band_energy-spectral-t00-S2", "delta-forest-t10-S3-tape"]
    card = read_card(registry / "delta-forest-t10-S3-tape")
    assert card.training.seed == 4 and "tape" not in card.training.objects
    assert card.classifier.fitted["n_trees"] == 4
    assert load_model(registry / names[0]).card.feature.name == "band_energy"


def test_a_train_run_resumes_keeping_what_was_trained_the_same_way(s3_model, data, tmp_path):
    """The models already in the registry from the same dataset, seed and job are kept (not
    refitted), a changed one is trained again, a corrupt one is trained again."""
    from slipguard.predictor.training.export import already_trained, train_to_registry

    registry, _fit, card = s3_model
    job = ModelJob(card.name, make_feature("delta"), "forest", SMALL_FOREST, tau=5,
                   strategy="S3", test_object="ball")  # fmt: skip
    assert already_trained(registry, job, data, seed=3) == card
    assert already_trained(registry, job, data, seed=4) is None  # another seed
    other = ModelJob(card.name, make_feature("delta"), "forest", {**SMALL_FOREST,
                     "n_estimators": 7}, tau=5, strategy="S3", test_object="ball")  # fmt: skip
    assert already_trained(registry, other, data, seed=3) is None  # other parameters
    from slipguard.predictor import classifiers

    defaults = classifiers.FOREST_DEFAULTS
    changed = {**defaults, "min_samples_leaf": defaults["min_samples_leaf"] + 1}
    with pytest.MonkeyPatch.context() as mp:  # a new release changes a default the job omits
        mp.setattr(classifiers, "FOREST_DEFAULTS", changed)
        assert already_trained(registry, job, data, seed=3) is None
    before = (registry.model_dir(card.name) / "model.onnx").stat().st_mtime_ns
    (kept,) = train_to_registry([job], data, registry, seed=3, n_jobs=1, progress=False)
    assert kept == card
    assert (registry.model_dir(card.name) / "model.onnx").stat().st_mtime_ns == before

    copy = Registry(tmp_path / "copy")
    copy.write(card, (registry.model_dir(card.name) / "model.onnx").read_bytes())
    (copy.model_dir(card.name) / "model.onnx").write_bytes(b"corrupt")
    assert already_trained(copy, job, data, seed=3) is None  # trained again


def test_train_command_with_a_bad_config_key_is_a_one_line_error(data, tmp_path, capsys):
    config = tmp_path / "bad.toml"
    config.write_text('[[models]]\nfeature = "delta"\nhorizon = [5]\n')  # not "horizons"
    argv = [
        "train",
        "--dataset",
        str(data.root),
        "--registry",
        str(tmp_path / "r"),
        "--config",
        str(config),
    ]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "horizon" in err and err.startswith("slipguard train: error")
    assert not (tmp_path / "r").exists()
