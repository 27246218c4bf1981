"""Offline evaluation: strategies, horizon targets, metrics, config, and the report end to end."""

import argparse
import json
import math

import matplotlib.image
import msgspec
import numpy as np
import pytest

from slipguard.config.files import ConfigError
from slipguard.data.dataset import Trial, load_dataset
from slipguard.errors import UserError
from slipguard.predictor.classifiers import FOREST_DEFAULTS
from slipguard.predictor.evaluation.plan import (
    QUICK_EVALUATE,
    RESULTS,
    EvaluateConfig,
    FitSpec,
    ForestParams,
    feature_catalogue,
    load_evaluate_config,
    plan_fits,
)
from slipguard.predictor.evaluation.run import (
    CONFIG_EXAMPLE,
    FeatureCache,
    add_subcommand,
    dataset_objects,
    evaluate,
    read_records,
    render,
    run_fit,
)
from slipguard.predictor.scores import confusion_counts, slip_scores
from slipguard.predictor.training.frames import horizon_targets, strategy_masks

SECTIONS = (
    "## Setup",
    "## 1. Classifier comparison (Fig. 7",
    "## 2. BioTac channel relevance (Table 1",
    "## 3. Slip detection: feature comparison (Fig. 9",
    "## 4. Slip prediction: horizons (Fig. 10",
    "## 5. Lead time",
    "## 5b. Labels side by side",
    "## 6. Forest size trade-off",
    "## 7. Class balance",
    "## Appendix",
)
PNGS = ("fig7_classifiers.png", "fig7_radial.png", "table1_channels.png", "fig9_features.png",
        "fig10_horizons.png")  # fmt: skip


@pytest.fixture(scope="module")
def dataset(quick_dataset):
    return load_dataset(quick_dataset)


@pytest.fixture(scope="module")
def quick_run(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    run = evaluate(dataset, out, QUICK_EVALUATE, progress=False, dataset_name="quick")
    return out, run


def _cache(trials, config=QUICK_EVALUATE):
    return FeatureCache(trials, feature_catalogue(config))


# --- strategies ---------------------------------------------------------------------------


def test_s3_model_never_trained_on_the_held_out_object(dataset):
    objects = dataset_objects(dataset)
    by_id = {t.meta["id"]: t.meta for t in dataset}
    cache = _cache(dataset)
    frames = cache.frames("single", 0)
    for obj in objects:
        train, test = strategy_masks(frames, "S3", obj)
        assert not np.any(frames.object[train] == obj)
        assert set(frames.object[test]) == {obj} and set(frames.split[test]) == {"test"}
        result = run_fit(FitSpec("single", "forest", 0, "S3", obj), cache, QUICK_EVALUATE, objects)
        used = {by_id[i]["object"] for i in result.train_trials}  # from the trials, not frames
        expected = {i for i, m in by_id.items() if m["object"] != obj and m["split"] == "train"}
        assert obj not in used
        assert set(result.train_trials) == expected
        n_expected = sum(int(horizon_targets(t.label, 0)[1].sum()) for t in dataset
                         if t.meta["id"] in expected)  # fmt: skip
        assert result.n_train == n_expected
        assert [r["object"] for r in result.rows] == [obj]


def test_s1_and_s2_train_sets_differ_from_s3(dataset):
    objects = dataset_objects(dataset)
    by_id = {t.meta["id"]: t.meta for t in dataset}
    cache = _cache(dataset)
    obj = objects[0]
    s1 = run_fit(FitSpec("single", "forest", 0, "S1", obj), cache, QUICK_EVALUATE, objects)
    s2 = run_fit(FitSpec("single", "forest", 0, "S2", None), cache, QUICK_EVALUATE, objects)
    assert {by_id[i]["object"] for i in s1.train_trials} == {obj}
    assert {by_id[i]["object"] for i in s2.train_trials} == set(objects)
    assert all(by_id[i]["split"] == "train" for i in s1.train_trials + s2.train_trials)
    assert [r["object"] for r in s2.rows] == objects  # one S2 model scored on every object


# --- horizon targets ------------------------------------------------------------------------


def _hand_trial(label):
    n = len(label)
    zeros = np.zeros
    return Trial(
        meta={"id": "hand-r00", "object": "ball", "split": "train"},
        electrodes=zeros((n, 19), np.uint16), pac=zeros((n, 22), np.uint16),
        pdc=(100 + np.arange(n)).astype(np.uint16), tdc=zeros(n, np.uint16),
        tac=zeros(n, np.uint16), baseline=zeros(44), tip_position=zeros((n, 3)),
        label=np.asarray(label, np.int8),
    )  # fmt: skip


@pytest.mark.parametrize(
    ("tau", "kept", "target"),
    [
        (0, [1, 2, 3, 4, 6, 7, 8, 9], [0, 0, 1, 1, 0, 1, 1, 0]),
        (2, [1, 2, 4, 6, 7], [1, 1, 0, 1, 0]),  # t kept when label[t] and label[t+2] are contact
        (5, [1, 2, 3, 4], [0, 1, 1, 0]),
    ],
)
def test_targets_are_labels_shifted_by_tau(tau, kept, target):
    label = [-1, 0, 0, 1, 1, -1, 0, 1, 1, 0]
    config = msgspec.structs.replace(QUICK_EVALUATE, channels=["Pdc"])
    frames = _cache([_hand_trial(label)], config).frames("single[Pdc]", tau)
    assert frames.X[:, 0].tolist() == [100 + t for t in kept]  # Pdc encodes the frame index
    assert frames.y.tolist() == target


# --- metrics --------------------------------------------------------------------------------


def test_metrics_against_hand_counts():
    y_true = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0])
    y_pred = np.array([1, 0, 0, 0, 1, 0, 0, 0, 0])
    counts = confusion_counts(y_true, y_pred)
    assert counts == {"tp": 1, "fp": 1, "fn": 3, "tn": 4}
    s = slip_scores(**counts)
    assert s["precision"] == pytest.approx(1 / 2)
    assert s["recall"] == pytest.approx(1 / 4)
    assert s["f1"] == pytest.approx(2 * (1 / 2) * (1 / 4) / (1 / 2 + 1 / 4))  # eq. 12: 1/3
    assert s["accuracy"] == pytest.approx(5 / 9)
    assert s["slip_fraction"] == pytest.approx(4 / 9)


def test_all_not_slip_scores_zero_f_but_high_accuracy():
    y_true = np.array([1] + [0] * 9)
    s = slip_scores(**confusion_counts(y_true, np.zeros(10, int)))
    assert (s["precision"], s["recall"], s["f1"]) == (0.0, 0.0, 0.0)
    assert s["accuracy"] == pytest.approx(0.9)
    none = slip_scores(**confusion_counts(np.zeros(4, int), np.array([0, 1, 0, 0])))
    assert math.isnan(none["f1"]) and math.isnan(none["recall"])


def test_confusion_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="shape"):
        confusion_counts(np.zeros(3), np.zeros(4))


# --- configuration --------------------------------------------------------------------------


def test_forest_params_are_the_classifier_defaults():
    params = msgspec.structs.asdict(ForestParams())
    assert params == FOREST_DEFAULTS and params["n_estimators"] == 50


def test_config_file_is_decoded_strictly(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text('horizons = [0, 10]\nfeatures = ["single"]\n[forest]\nn_estimators = 200\n')
    config = load_evaluate_config(good)
    assert config.horizons == [0, 10] and config.forest.n_estimators == 200
    assert config.forest.min_samples_leaf == FOREST_DEFAULTS["min_samples_leaf"]
    cases = {
        "[forest]\nn_trees = 5\n": "n_trees",
        "horizon = [0, 5]\n": "horizon",
        'features = ["single", "fancy"]\n': "fancy",
        "horizons = [5, 10]\n": "include 0",
        'strategies = ["S4"]\n': "S4",
        "[forest]\nn_estimators = 0\n": "n_estimators",
    }
    for text, needle in cases.items():
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=needle) as err:
            load_evaluate_config(bad)
        assert "\n" not in str(err.value) and str(bad) in str(err.value)
    with pytest.raises(ConfigError, match="cannot read"):
        load_evaluate_config(tmp_path / "missing.toml")


def test_the_help_example_config_decodes(tmp_path):
    path = tmp_path / "example.toml"
    path.write_text("\n".join(line[2:] for line in CONFIG_EXAMPLE.splitlines()[1:]))
    config = load_evaluate_config(path)
    assert config.forest.n_estimators == 200 and config.window_etas == [5, 10]


def test_plan_covers_every_analysis_once():
    objects = ["ball", "box", "tape"]
    specs = plan_fits(EvaluateConfig(), objects)
    assert len(specs) == len(set(specs))
    per = {(s.feature, s.classifier, s.tau, s.strategy) for s in specs}
    for f in ("single", "delta", "complex", "complex_delta", "window5", "chu"):
        assert {(f, "forest", 0, s) for s in ("S1", "S2", "S3")} <= per  # Fig. 9
    assert {(f"single[{c}]", "forest", 0, "S2") for c in ("E", "Pac", "Pdc", "Tac", "Tdc")} <= per
    assert ("band_energy", "spectral", 0, "S1") in per and ("single", "svm", 0, "S3") in per
    assert {("delta", "forest", t, "S3") for t in (0, 5, 10, 15, 20)} <= per  # Fig. 10
    assert sum(s.strategy == "S2" for s in specs if s.feature == "chu") == 1  # one S2 model


# --- end to end -----------------------------------------------------------------------------


def test_quick_evaluation_writes_every_section_and_valid_pngs(quick_run):
    out, run = quick_run
    text = run.report.read_text()
    positions = [text.index(s) for s in SECTIONS]
    assert positions == sorted(positions)
    assert text.count("> paper") >= 6 and text.count("**here:**") >= 5
    for name in PNGS:
        assert f"]({name})" in text
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = matplotlib.image.imread(out / name)
        assert img.shape[0] > 200 and img.shape[1] > 300 and img.std() > 0.01
    assert "5 frames are 50 ms" in text and "10 (100 ms)" in text  # horizons in frames and ms


def test_quick_results_are_complete_and_consistent(quick_run, dataset):
    out, run = quick_run
    records = read_records(out)
    assert len(records) == run.planned == run.ran
    objects = dataset_objects(dataset)
    n_rows = sum(len(FitSpec(**r["spec"]).tested(objects)) for r in records.values())
    csv_lines = (out / "results.csv").read_text().strip().splitlines()
    assert len(csv_lines) == 1 + n_rows
    for rec in records.values():
        for row in rec["rows"]:
            tp, fp, fn = row["tp"], row["fp"], row["fn"]
            assert tp + fp + fn + row["tn"] == row["n_test"] > 0
            assert row["f1"] == pytest.approx(2 * tp / (2 * tp + fp + fn))
            assert row["tau_ms"] == 10 * row["tau"]


def test_rerun_reuses_every_fit_and_report_only_rerenders(quick_run, dataset):
    out, run = quick_run
    before = (out / RESULTS).read_text()
    again = evaluate(dataset, out, QUICK_EVALUATE, progress=False, report=False)
    assert (again.ran, again.reused) == (0, run.planned)
    assert (out / RESULTS).read_text() == before
    report = render(out, forest_table="| trees | F |\n|---|---|\n| 50 | 0.9 |\n")
    assert "| 50 | 0.9 |" in report.read_text()
    assert "| 50 | 0.9 |" in render(out).read_text()  # the table is kept in OUT


def test_interrupted_run_resumes_with_identical_results(quick_run, dataset, tmp_path):
    out, run = quick_run
    lines = (out / RESULTS).read_text().splitlines()
    (tmp_path / RESULTS).write_text("\n".join(lines[:10]) + "\n" + lines[10][:40])  # torn line
    (tmp_path / "evaluation.json").write_text((out / "evaluation.json").read_text())
    resumed = evaluate(dataset, tmp_path, QUICK_EVALUATE, progress=False, report=False)
    assert (resumed.ran, resumed.reused) == (run.planned - 10, 10)
    f1 = {k: [r["f1"] for r in v["rows"]] for k, v in read_records(out).items()}
    f1_resumed = {k: [r["f1"] for r in v["rows"]] for k, v in read_records(tmp_path).items()}
    assert json.dumps(f1_resumed, sort_keys=True) == json.dumps(f1, sort_keys=True)


def test_process_pool_gives_the_same_results(dataset, tmp_path):
    small = msgspec.structs.replace(QUICK_EVALUATE, features=["single"], radial_features=[],
                                    horizon_features=["single"], svm_features=["single"],
                                    channels=["E"], horizons=[0, 10])  # fmt: skip
    pooled = msgspec.structs.replace(small, workers=2, forest_n_jobs=1)
    a = evaluate(dataset, tmp_path / "a", small, progress=False, report=False)
    b = evaluate(dataset, tmp_path / "b", pooled, progress=False, report=False)
    assert a.ran == b.ran > 10
    rows = [{k: [r["f1"] for r in v["rows"]] for k, v in read_records(d).items()}
            for d in (tmp_path / "a", tmp_path / "b")]  # fmt: skip
    assert rows[0] == rows[1]


def test_feature_rows_are_computed_once_per_feature(dataset):
    objects = dataset_objects(dataset)
    cache = _cache(dataset)
    specs = [s for s in plan_fits(QUICK_EVALUATE, objects) if s.feature == "single"]
    assert len({(s.tau, s.strategy, s.classifier) for s in specs}) >= 5
    for spec in specs:
        run_fit(spec, cache, QUICK_EVALUATE, objects)
    assert cache.computed == {"single": 1}


def _cli(argv):
    parser = argparse.ArgumentParser(prog="slipguard")
    add_subcommand(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.run(args)


def test_cli_errors_are_clear(quick_run, tmp_path):
    out, _ = quick_run
    with pytest.raises(ConfigError, match="--dataset"):
        _cli(["evaluate", "--out", str(tmp_path)])
    with pytest.raises(ConfigError, match="exclude"):
        _cli(["evaluate", "--dataset", "x", "--out", str(tmp_path), "--quick", "--config", "c"])
    with pytest.raises(FileNotFoundError, match="evaluation.json"):
        _cli(["evaluate", "--out", str(tmp_path / "empty"), "--report-only"])
    assert _cli(["evaluate", "--out", str(out), "--report-only"]) == 0


def test_results_of_another_dataset_are_refused(quick_run, dataset):
    out, _ = quick_run
    other = msgspec.structs.replace(QUICK_EVALUATE, objects=["ball", "box"])
    with pytest.raises(UserError, match="another dataset"):
        evaluate(dataset, out, other, progress=False)


def test_lead_times_are_measured_on_every_slip_test_trial_of_each_forest_fit(quick_run, dataset):
    out, run = quick_run
    slip_tests = {
        o: sum(t.meta["split"] == "test" and t.meta["procedure"] == "slip" for t in dataset
               if t.meta["object"] == o)
        for o in dataset_objects(dataset)
    }  # fmt: skip
    forests = [row for r in read_records(out).values() for row in r["rows"]
               if row["classifier"] == "forest" and row["strategy"] == "S3"]  # fmt: skip
    assert forests
    for row in forests:
        assert row["lead_n"] == len(row["leads"]) == slip_tests[row["object"]] > 0
        said = [(x, a) for x, a in zip(row["leads"], row["approaches"], strict=True) if x != -999]
        assert all(x <= a for x, a in said)  # never ahead by more than the approach
    text = run.report.read_text()
    lead = text[text.index("## 5. Lead time") : text.index("## 5b.")]
    assert lead.count("| S3 |") == 4 and "tau_f 10:" in lead  # 2 features x 2 horizons


def test_the_papers_labels_are_fitted_beside_the_evaluations_own(quick_run):
    out, run = quick_run
    rows = [row for r in read_records(out).values() for row in r["rows"]]
    own = {
        (r["feature"], r["tau"], r["object"]): r
        for r in rows
        if r.get("labels", "") == "" and r["strategy"] == "S3" and r["classifier"] == "forest"
    }
    paper = {(r["feature"], r["tau"], r["object"]): r for r in rows if r.get("labels") == "paper"}
    assert paper and set(paper) <= set(own)
    # pressing and lifting are slip under the paper's label: more slip frames to train on
    assert sum(r["train_slip_fraction"] for r in paper.values()) > sum(
        own[k]["train_slip_fraction"] for k in paper
    )
    text = run.report.read_text()
    side = text[text.index("## 5b. Labels side by side") : text.index("## 6.")]
    assert "F (paper)" in side and "lead (paper)" in side and side.count("| S3 |") == 4
