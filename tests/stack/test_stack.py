"""The distributed stack: four service processes over zenoh give the in-process runner's trial,
in a peer mesh and through a router; a model swap mid-trial misses and doubles no frame."""

import hashlib
import threading
import time

import pytest
import zenoh
from msgspec.structs import replace
from stackutil import FOLLOWED, by_seq, running_stack, without_latency

from slipguard.constants import NOVEL_OBJECT
from slipguard.messages import ModelSwap, SlipPrediction, decode, encode
from slipguard.predictor.core import PredictorCore
from slipguard.predictor.models import encode_card
from slipguard.predictor.runtime import load_registry
from slipguard.predictor.training.export import ModelJob, TrainingData, export_fitted, fit_job
from slipguard.stack.driver import TrialError
from slipguard.stack.runner import run_trial
from slipguard.tactile.features import make_feature
from slipguard.tools.status import health_rows
from slipguard.trials import partner_trial, plane_trial

pytestmark = pytest.mark.stack


@pytest.fixture(scope="module")
def models(quick_dataset, quick_registry):
    return quick_dataset, quick_registry


def in_process(spec, registry):
    return run_trial(spec, PredictorCore(load_registry(registry)))


def same_result(got, want):
    """Equal but for the attempt id the driver gives every run."""
    return got is not None and got.run != 0 and replace(got, run=0) == replace(want, run=0)


def assert_same_trial(got, want):
    assert same_result(got.result, want.result)
    assert by_seq(got.frames) == want.frames
    assert by_seq(got.arm) == want.arm
    assert without_latency(got.predictions) == without_latency(want.predictions)
    assert len(got.predictions) == len(want.predictions)  # none twice
    assert [replace(c, run=0) for c in by_seq(got.commands)] == want.commands
    assert replace(got.baseline, run=0) == want.baseline
    run = got.result.run  # what was tared in this attempt says so, baseline and predictions
    assert got.baseline.run == run and {p.run for p in got.predictions} == {run}
    assert {c.run for c in got.commands} == {run}  # the arm takes no other attempt's


@pytest.mark.parametrize(
    ("router", "scenario"),
    [(False, "plane"), (True, "plane"), (False, "partner")],
    ids=["peer-mesh", "router-clients", "partner"],
)
def test_lockstep_stack_equals_the_in_process_trial(models, router, scenario):
    _, registry = models
    if scenario == "plane":
        spec = plane_trial(0, "box", FOLLOWED, seed=2, max_frames=400)  # slip said, held
    else:  # the human partner (§3.7) with the novel cup and the ramped delta of §4.6
        spec = partner_trial(0, NOVEL_OBJECT, FOLLOWED, seed=4, ramp=0.05, max_frames=600)
    want = in_process(spec, registry)
    assert len(want.commands) > 100  # a real trial, not a stub
    assert {"stabilize"} <= {c.mode for c in want.commands}
    with running_stack(registry, "lockstep", router=router) as stack:
        result = stack.driver.run(spec)
        got = stack.driver.trace  # what the four streams carried
        kept = stack.driver.fetch_trace()  # what the controller kept (campaigns record so)
        rows = dict(health_rows(stack.session, stack.keys, 30.0))
    assert same_result(result, want.result)
    # lockstep's backpressure is its protocol: nobody sends frame t+1 before the step that
    # answers frame t, so a lane holds at most two frames' messages (a prediction per model),
    # never near its 4096 bound (measured: 4, one frame's, with 4 models)
    n_models = len({p.model for p in want.predictions})
    peaks = {n: h.queued_peak for n, h in rows.items()}
    assert set(peaks) >= {"sensor", "predictor", "controller", "arm"}, peaks
    assert all(peaks.values()) and max(v for p in peaks.values() for v in p.values()) <= 2 * max(
        n_models, 2
    ), peaks
    assert rows["predictor"].state["fused"] == "2"  # delta and band energy: one call each
    assert_same_trial(got, want)
    kept.result = result
    assert_same_trial(kept, want)


def test_a_retried_trial_number_is_not_answered_by_its_earlier_attempt(models):
    """A trial given up on (the driver's wait timed out) and started again under the same
    number: the arm aborts the first attempt, and that abort is not taken for the retry's
    result; the first attempt's messages still in flight are not taken for the retry's (the
    sensor's tare, the controller's join), so the retry is the in-process trial."""
    _, registry = models
    spec = plane_trial(7, "box", FOLLOWED, seed=3)
    long = replace(spec, max_frames=2000, trial_max_s=60.0, no_slip_end_s=60.0)
    retry = replace(spec, max_frames=120)
    want = in_process(retry, registry)
    with running_stack(registry, "lockstep") as stack:
        with pytest.raises(TrialError, match="no trial was run"):
            stack.driver.fetch_trace()
        (reply,) = stack.session.get(stack.keys.trace(), timeout=5.0)
        assert "no trial has started" in reply.err.payload.to_string()
        with pytest.raises(TrialError, match="no result"):
            stack.driver.run(long, timeout_s=0.5)  # still running when the driver gives up
        result = stack.driver.run(retry)
        kept = stack.driver.fetch_trace()  # the retry's own, not the first attempt's
    assert (result.trial, result.end, result.frames) == (7, "max_frames", 120), result
    kept.result = result
    assert_same_trial(kept, want)


def new_version(dataset, name, seed):
    """Another fit of the model `name` (delta forest, tau 10): same name, other weights (a
    coarse forest, so that its probabilities differ from the served one's on most frames)."""
    data = TrainingData(dataset)
    coarse = {"n_estimators": 3, "max_leaf_nodes": 4}
    job = ModelJob(name, make_feature("delta"), "forest", coarse, 10)
    return export_fitted(job, fit_job(job, data, seed=seed, n_jobs=1), data)


def swap_query(session, keys, name, card, onnx):
    payload = encode(ModelSwap(card=encode_card(card), onnx=onnx))
    replies = list(session.get(f"{keys.models(name)}?op=swap", payload=payload, timeout=10.0))
    assert len(replies) == 1
    reply = replies[0]
    return None if reply.ok is not None else reply.err.payload.to_string()


def test_swap_mid_trial_answers_every_frame_once_and_refuses_bad_models(models):
    dataset, registry = models
    card, onnx = new_version(dataset, FOLLOWED, seed=7)
    data = TrainingData(dataset)
    job = ModelJob("single-model", make_feature("single"), "forest", {"n_estimators": 5}, 10)
    _, single_onnx = export_fitted(job, fit_job(job, data, seed=0, n_jobs=1), data)
    corrupt = onnx[: len(onnx) // 2]
    broken = {
        "bad sha256": (replace(card, onnx_sha256="0" * 64), onnx),
        "corrupt ONNX": (replace(card, onnx_sha256=hashlib.sha256(corrupt).hexdigest()), corrupt),
        "wrong input size": (
            replace(  # a 44-input model under the card of an 88-wide delta model
                card,
                onnx_sha256=hashlib.sha256(single_onnx).hexdigest(),
                onnx_bytes=len(single_onnx),
            ),
            single_onnx,
        ),
    }
    # no exit: the tape stays pinned and in contact for the whole 7 s, whatever the models
    # say (an exit made it a chaotic trial that a change of the rig could end early)
    spec = replace(plane_trial(0, "tape", FOLLOWED, seed=5, max_frames=700),
                   exit_velocity=[0.0, 0.0, 0.0], no_slip_end_s=7.0)  # fmt: skip
    seen: list[SlipPrediction] = []
    with running_stack(registry, "lockstep") as stack:
        keys = stack.keys

        def on_pred(sample: zenoh.Sample) -> None:
            seen.append(decode(SlipPrediction, sample.payload.to_bytes()))

        sub = stack.session.declare_subscriber(keys.slip("index", FOLLOWED), on_pred)
        runner = threading.Thread(target=lambda: stack.driver.run(spec), daemon=True)
        runner.start()
        while len(seen) < 150:
            time.sleep(0.01)
        swapped_at = seen[-1].seq
        assert swap_query(stack.session, keys, FOLLOWED, card, onnx) is None
        errors = {}
        for what, (bad_card, bad_onnx) in broken.items():
            errors[what] = swap_query(stack.session, keys, FOLLOWED, bad_card, bad_onnx)
        listed = list(stack.session.get(keys.models(FOLLOWED), timeout=5.0))
        runner.join(60.0)
        sub.undeclare()
        trace = stack.driver.trace
    assert not runner.is_alive() and trace.result is not None
    served = decode_listed(listed)
    assert served == card.onnx_sha256  # the good swap is served; the refused ones are not
    assert all(errors.values()), errors
    assert "sha256" in errors["bad sha256"]
    assert "size" in errors["wrong input size"] or "input" in errors["wrong input size"]
    seqs = [p.seq for p in trace.predictions if p.model == FOLLOWED]
    assert sorted(seqs) == list(range(min(seqs), trace.result.frames))  # none missed, none twice
    # predictions after the swap come from the new fit: they differ from the in-process run
    # of the old model on the same frames at some frame past the swap
    want = in_process(spec, registry)
    old = {p.seq: p.probability for p in want.predictions if p.model == FOLLOWED}
    new = {p.seq: p.probability for p in trace.predictions if p.model == FOLLOWED}
    before = [s for s in new if s <= swapped_at]
    assert all(new[s] == pytest.approx(old[s], abs=1e-6) for s in before)
    assert any(new[s] != pytest.approx(old[s], abs=1e-6) for s in new if s > swapped_at + 5)


def decode_listed(replies) -> str:
    import msgspec

    from slipguard.predictor.models import ModelCard

    (reply,) = replies
    return msgspec.json.decode(reply.ok.payload.to_bytes(), type=ModelCard).onnx_sha256
