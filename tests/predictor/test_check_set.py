"""The lab's check set: a swapped model is scored on the lab's own trials before it is served.

The attack of issue 14: a valid model that (almost) never says slip, its card claiming F 0.946.
Real forests trained on the quick dataset, real ONNX, the validation child as a real process.
"""

import numpy as np
import pytest
from msgspec.structs import replace

from slipguard.errors import UserError
from slipguard.messages import ModelSwap
from slipguard.predictor.check_set import CheckSet
from slipguard.predictor.core import PredictorCore
from slipguard.predictor.models import ModelQualityError, encode_card
from slipguard.predictor.runtime import SlipModel
from slipguard.predictor.training.export import (
    Fitted,
    ModelJob,
    TrainingData,
    export_fitted,
    fit_job,
    model_name,
)
from slipguard.predictor.validate import validate_in_child
from slipguard.tactile.features import make_feature

FOREST = {"n_estimators": 10, "max_leaf_nodes": 64}
# The bar: below the honest forest's own held-out F (0.29 on the default rig's quick dataset),
# far above the liar's (it never says slip: F 0 or undefined).
BAR = 0.2


@pytest.fixture(scope="module")
def check_set(quick_dataset, tmp_path_factory):
    """The quick dataset's held-out (test split) trials: data the models never trained on."""
    from slipguard.data.dataset import load_dataset, write_dataset

    out = tmp_path_factory.mktemp("check") / "held-out"
    write_dataset(out, [t for t in load_dataset(quick_dataset) if t.meta["split"] == "test"],
                  "check")  # fmt: skip
    return out


@pytest.fixture(scope="module")
def honest_and_liar(quick_dataset):
    """An honest delta forest, and one fitted on labels that are all static but one frame
    (it never says slip) whose card claims F 0.946: both at tau_f 5, one name."""
    data = TrainingData(quick_dataset)
    job = ModelJob(model_name("delta-forest", 5, "S2"), make_feature("delta"), "forest", FOREST, 5)
    fit = fit_job(job, data, seed=0, n_jobs=1)
    honest = export_fitted(job, fit, data)
    y = np.zeros(int(fit.train.sum()), np.int8)
    y[0] = 1  # two classes, so the forest exports; one slip frame of thousands
    est = type(fit.estimator)(**fit.estimator.get_params()).fit(fit.frames.X[fit.train], y)
    card, onnx = export_fitted(job, Fitted(est, fit.frames, fit.train, fit.test), data)
    liar = replace(card, test=replace(card.test, f1=0.946, precision=0.95, recall=0.94))
    return honest, (liar, onnx)


def test_an_honest_model_passes_and_a_model_that_never_says_slip_is_refused(
    honest_and_liar, check_set
):
    honest, liar = honest_and_liar
    check = CheckSet(check_set, BAR)
    good = check.check(SlipModel(*honest, source="swap honest"))
    assert good.f1 >= BAR and 0 < good.n_slip < good.n_frames
    core = PredictorCore([SlipModel(*honest)], check=check)
    served = core.cards()[honest[0].name].onnx_sha256
    with pytest.raises(ModelQualityError) as err:
        core.swap(encode_card(liar[0]), liar[1])
    text = str(err.value)
    assert f"below check_min_f1 {BAR:g}" in text and "its card claims 0.946" in text
    assert f"{good.n_frames} frames, {good.n_slip} slip, tau_f 5" in text  # the same frames
    assert core.cards()[honest[0].name].onnx_sha256 == served  # nothing replaced
    core.swap(encode_card(honest[0]), honest[1])  # the honest one is taken


def test_without_a_check_set_the_liar_is_served_as_before(honest_and_liar):
    """The check is what refuses it: without one, the same bytes are taken (docs/security.md)."""
    honest, liar = honest_and_liar
    core = PredictorCore([SlipModel(*honest)])
    assert core.swap(encode_card(liar[0]), liar[1]).onnx_sha256 == liar[0].onnx_sha256


def test_the_validation_child_scores_the_swap_and_its_refusal_keeps_its_class(
    honest_and_liar, check_set
):
    honest, liar = honest_and_liar
    check = CheckSet(check_set, BAR)
    validate_in_child(ModelSwap(card=encode_card(honest[0]), onnx=honest[1]), "swap h", check)
    with pytest.raises(ModelQualityError, match="swap l: F-score 0.0"):
        validate_in_child(ModelSwap(card=encode_card(liar[0]), onnx=liar[1]), "swap l", check)
    core = PredictorCore([], check=check)
    with pytest.raises(ModelQualityError, match="its card claims 0.946"):
        core.prepare(encode_card(liar[0]), liar[1], isolate=True)


def test_a_bar_above_what_the_honest_model_reaches_refuses_it_too(honest_and_liar, check_set):
    honest, _ = honest_and_liar
    f1 = CheckSet(check_set, 0.0).check(SlipModel(*honest)).f1
    assert f1 < 1.0
    with pytest.raises(ModelQualityError, match=f"F-score {f1:.3f}"):
        CheckSet(check_set, min(1.0, f1 + 1e-3)).check(SlipModel(*honest))


def test_a_missing_check_set_or_a_bad_bar_is_a_one_line_error(tmp_path):
    with pytest.raises(UserError, match=f"check set {tmp_path / 'none'}"):
        CheckSet(tmp_path / "none", 0.5)
    with pytest.raises(UserError, match="check_min_f1 1.5"):
        CheckSet(tmp_path, 1.5)


def test_recordings_without_slip_labels_cannot_score_a_model(honest_and_liar, real_root, tmp_path):
    """A check set needs static and slip labels; a real Penn recording (contact, slip unknown)
    is refused with the reason."""
    from slipguard.data.dataset import write_dataset
    from slipguard.sensor.importers import PENN_DIR, iter_penn

    honest, _ = honest_and_liar
    penn = next(iter_penn(sorted((real_root / PENN_DIR).glob("*.h5"))[0]))
    write_dataset(tmp_path / "penn", [penn], "real")
    with pytest.raises(ModelQualityError, match="has no frame with a slip label"):
        CheckSet(tmp_path / "penn", 0.5).check(SlipModel(*honest, source="swap h"))
