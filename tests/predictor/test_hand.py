"""A hand of fingers on one predictor (hand.py): each finger's features apart, the models shared
and swapped together, one fused session for the whole hand."""

from __future__ import annotations

import numpy as np
import pytest
from msgspec.structs import replace
from test_predictor_core import baseline_of, frames_of

from slipguard.predictor.core import PredictorCore
from slipguard.predictor.hand import HandCore
from slipguard.predictor.models import Registry, RegistryError, encode_card
from slipguard.predictor.runtime import SlipModel, load_registry
from slipguard.predictor.training.export import ModelJob, TrainingData, export_fitted, fit_job
from slipguard.tactile.features import make_feature

FOREST = {"n_estimators": 8, "max_leaf_nodes": 32}
FINGERS = ["thumb", "index", "middle"]


@pytest.fixture(scope="module")
def hand_setup(quick_dataset, tmp_path_factory):
    """Two delta horizons and a single-feature model; three slip trials, one per finger; a
    second fit of the tau 5 model (for swaps)."""
    data = TrainingData(quick_dataset)
    reg = Registry(tmp_path_factory.mktemp("hand"))
    made = {}
    for name, feature, tau, seed in [("delta-t00", "delta", 0, 0), ("delta-t05", "delta", 5, 0),
                                     ("single-t05", "single", 5, 0),
                                     ("delta-t05-b", "delta", 5, 3)]:  # fmt: skip
        job = ModelJob(name, make_feature(feature), "forest", FOREST, tau)
        made[name] = export_fitted(job, fit_job(job, data, seed=seed, n_jobs=1), data, seed)
        if not name.endswith("-b"):
            reg.write(*made[name])
    trials = [t for t in data.trials if t.label.max() == 1][:3]
    assert len(trials) == 3
    return reg, made, trials


def alone(reg: Registry, trial, models=None) -> list:
    """The predictions of one PredictorCore that only ever saw this trial."""
    core = PredictorCore(models or load_registry(reg.root))
    core.on_baseline(baseline_of(trial))
    return [p for f in frames_of(trial) for p in core.on_frame(f)]


def interleaved(hand: HandCore, trials) -> dict[str, list]:
    """Each finger's predictions, its frames interleaved with the other fingers' frame by frame."""
    out: dict[str, list] = {f: [] for f in hand.fingers}
    for finger, trial in zip(hand.fingers, trials, strict=True):
        hand.on_baseline(finger, baseline_of(trial))
    streams = [list(frames_of(t)) for t in trials]
    for i in range(max(map(len, streams))):
        for finger, frames in zip(hand.fingers, streams, strict=True):
            if i < len(frames):
                out[finger] += hand.on_frame(finger, frames[i])
    return out


def test_interleaved_fingers_answer_as_each_finger_alone(hand_setup):
    reg, _, trials = hand_setup
    hand = HandCore(FINGERS, load_registry(reg.root))
    got = interleaved(hand, trials)
    for finger, trial in zip(FINGERS, trials, strict=True):
        assert got[finger] == alone(reg, trial), finger
    assert len({tuple(p.probability for p in got[f]) for f in FINGERS}) == 3  # unlike trials
    assert hand.fused == 3  # delta's two horizons, fused once a finger


def test_the_hand_shares_its_models_sessions_and_one_fused_session(hand_setup):
    reg, _, _ = hand_setup
    hand = HandCore(FINGERS, load_registry(reg.root))
    runs = [g.fused for core in hand.cores.values() for g in core._stream._groups.values()
            if g.fused is not None]  # fmt: skip
    assert len(runs) == 3 and len({id(r.session) for r in runs}) == 1
    assert len({id(r.binding) for r in runs}) == 3  # each finger its own buffers


def test_a_swap_reaches_every_finger_between_two_frames(hand_setup):
    reg, made, trials = hand_setup
    hand = HandCore(FINGERS, load_registry(reg.root))
    card_b, onnx_b = made["delta-t05-b"]
    card = replace(card_b, name="delta-t05")
    hand.install(hand.prepare(encode_card(card), onnx_b))
    assert hand.fused == 0  # falls back to a call per model until fused again
    assert hand.adopt(hand.fusion().build()) == 3
    new = load_registry(reg.root, ["delta-t00"]) + [SlipModel(card, onnx_b, "b")]
    new += load_registry(reg.root, ["single-t05"])
    got = interleaved(hand, trials)
    for finger, trial in zip(FINGERS, trials, strict=True):
        assert got[finger] == alone(reg, trial, new), finger
    assert hand.rollback("delta-t05").onnx_sha256 == made["delta-t05"][0].onnx_sha256
    assert all(c.cards()["delta-t05"] == made["delta-t05"][0] for c in hand.cores.values())
    with pytest.raises(RegistryError, match="no earlier version"):
        hand.rollback("delta-t05")
    hand.remove("single-t05")
    assert all(c.names == ["delta-t00", "delta-t05"] for c in hand.cores.values())


def test_a_hand_needs_distinct_fingers(hand_setup):
    reg, _, _ = hand_setup
    for fingers in ([], ["index", "index"]):
        with pytest.raises(ValueError, match="distinct finger names"):
            HandCore(fingers, load_registry(reg.root))


def batched(hand: HandCore, trials, skip_baseline: str | None = None) -> dict[str, list]:
    """Each finger's predictions, every tick's frames answered together (on_frames)."""
    out: dict[str, list] = {f: [] for f in hand.fingers}
    for finger, trial in zip(hand.fingers, trials, strict=True):
        if finger != skip_baseline:
            hand.on_baseline(finger, baseline_of(trial))
    streams = [list(frames_of(t)) for t in trials]
    for i in range(max(map(len, streams))):
        tick = [(f, s[i]) for f, s in zip(hand.fingers, streams, strict=True) if i < len(s)]
        for (finger, _), predictions in zip(tick, hand.on_frames(tick), strict=True):
            out[finger] += predictions
    return out


@pytest.mark.parametrize("fuse", [True, False])
def test_a_tick_answered_in_one_batch_equals_each_finger_alone(hand_setup, fuse):
    reg, _, trials = hand_setup
    hand = HandCore(FINGERS, load_registry(reg.root), fuse=fuse)
    assert hand.fused == (3 if fuse else 0)
    got = batched(hand, trials)
    for finger, trial in zip(FINGERS, trials, strict=True):
        assert got[finger] == alone(reg, trial), finger  # bit for bit: same probabilities
    assert len({tuple(p.probability for p in got[f]) for f in FINGERS}) == 3


def test_a_batch_skips_a_finger_without_baseline_and_refuses_a_finger_twice(hand_setup):
    reg, _, trials = hand_setup
    hand = HandCore(FINGERS, load_registry(reg.root))
    got = batched(hand, trials, skip_baseline="index")
    assert got["index"] == [] and got["thumb"] == alone(reg, trials[0])
    frame = next(iter(frames_of(trials[0])))
    with pytest.raises(ValueError, match="one frame per finger"):
        hand.on_frames([("thumb", frame), ("thumb", frame)])


def test_a_batch_after_a_swap_on_every_finger_uses_the_new_model(hand_setup):
    reg, made, trials = hand_setup
    hand = HandCore(FINGERS, load_registry(reg.root))
    card_b, onnx_b = made["delta-t05-b"]
    card = replace(card_b, name="delta-t05")
    hand.install(hand.prepare(encode_card(card), onnx_b))  # unfused until fused again
    new = load_registry(reg.root, ["delta-t00"]) + [SlipModel(card, onnx_b, "b")]
    new += load_registry(reg.root, ["single-t05"])
    got = batched(hand, trials)
    for finger, trial in zip(FINGERS, trials, strict=True):
        assert got[finger] == alone(reg, trial, new), finger


def test_the_fingers_of_a_hand_batch_and_streams_of_other_models_do_not(hand_setup):
    from slipguard.predictor.runtime import _same_models

    reg, _, _ = hand_setup
    for fuse in (True, False):
        hand = HandCore(FINGERS, load_registry(reg.root), fuse=fuse)
        assert _same_models([c.stream for c in hand.cores.values()])
    other = PredictorCore(load_registry(reg.root, ["delta-t00"]))
    assert not _same_models([hand.cores["thumb"].stream, other.stream])


def test_a_model_that_takes_one_row_at_a_time_still_answers_every_finger(hand_setup):
    """A graph whose input's batch dimension is fixed at 1 refuses a batch: its group falls
    back to one call per finger, with the same answers."""
    import onnx

    from slipguard.predictor.models import sha256_hex

    reg, made, trials = hand_setup
    card, onnx_bytes = made["delta-t00"]
    graph = onnx.load_model_from_string(onnx_bytes)
    graph.graph.input[0].type.tensor_type.shape.dim[0].dim_value = 1
    fixed = graph.SerializeToString()
    model = SlipModel(replace(card, onnx_sha256=sha256_hex(fixed), onnx_bytes=len(fixed)), fixed)
    with pytest.raises(Exception, match="Expected: 1|dimension"):
        model.predict(np.zeros((2, model.size), np.float32))
    hand = HandCore(FINGERS, [model])
    got = batched(hand, trials)
    for finger, trial in zip(FINGERS, trials, strict=True):
        assert got[finger] == alone(reg, trial, [model]), finger
