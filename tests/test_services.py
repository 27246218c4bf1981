"""The service classes through a fake shell (slipguard.testing.fake_shell): their join, real-time
and watchdog rules without a bus, processes or a clock to wait for (beyond a few ms)."""

from __future__ import annotations

import time

import msgspec
import numpy as np
import pytest

from slipguard.config.stack import StackConfig
from slipguard.controller.service import TRACE_WINDOW, ControllerService
from slipguard.messages import (
    ArmState,
    BioTacFrame,
    SensorBaseline,
    SlipPrediction,
    TrialResult,
    TrialSpec,
)
from slipguard.testing.fake_shell import FakeShell
from slipguard.trials import continuous_trial, plane_trial

FINGER = "index"
MODEL = "delta-forest-t10-S2"
BASE = np.array([3300.0] * 19 + [2040.0] * 22 + [800.0, 1940.0, 2040.0])
STALE_S = 0.06  # twice the real-time stale_ms (30 ms): enough to be stale, however slow


def arm(seq: int) -> ArmState:
    return ArmState(seq=seq, stamp_ns=seq, joints=[0.0] * 7, tip_position=[0.0] * 3,
                    tip_orientation=[0.0, 0.0, 0.0, 1.0], tip_velocity=[0.0] * 3)  # fmt: skip


def frame_of(seq: int, x: np.ndarray) -> BioTacFrame:
    x = x.astype(int)
    return BioTacFrame(seq=seq, stamp_ns=seq, electrodes=x[:19].tolist(), pac=x[19:41].tolist(),
                       pdc=int(x[41]), tdc=int(x[42]), tac=int(x[43]))  # fmt: skip


def frame(seq: int) -> BioTacFrame:
    return frame_of(seq, BASE)


def pred(seq: int) -> SlipPrediction:
    return SlipPrediction(seq=seq, stamp_ns=seq, model=MODEL, horizon_frames=10,
                          probability=0.1, slip=False)  # fmt: skip


class Controller:
    """A ControllerService on a fake shell, in a trial of `frames` frames, baseline known."""

    def __init__(self, clock: str, frames: int = 50, spec: TrialSpec | None = None) -> None:
        self.shell = FakeShell()
        self.service = ControllerService(self.shell, StackConfig(clock=clock))
        k = self.shell.keys
        self.key_cmd = k.cmd(FINGER)
        self.spec = spec or plane_trial(0, "box", MODEL, seed=0, max_frames=frames)
        self.shell.ask(k.trial("controller"), self.spec)
        self.shell.deliver(k.baseline(FINGER), SensorBaseline(stamp_ns=0, values=BASE.tolist(),
                                                              frames=20))  # fmt: skip

    def give(self, seq: int, *, prediction: bool = True) -> None:
        k = self.shell.keys
        self.shell.deliver(k.arm_state(), arm(seq))
        self.shell.deliver(k.frame(FINGER), frame(seq))
        if prediction:
            self.shell.deliver(k.slip(FINGER, MODEL), pred(seq))

    def answered(self) -> list[tuple[int, str]]:
        return [(c.seq, c.mode) for c in self.shell.sent(self.key_cmd)]

    def superseded(self) -> int:
        return self.shell.counters.get(self.key_cmd, "superseded")


def test_lockstep_answers_every_frame_once_its_three_inputs_are_in():
    c = Controller("lockstep")
    k = c.shell.keys
    c.shell.deliver(k.frame(FINGER), frame(0))
    c.shell.deliver(k.slip(FINGER, MODEL), pred(0))
    assert c.answered() == []  # the arm state is missing
    c.shell.deliver(k.arm_state(), arm(0))
    for seq in range(1, 5):
        c.give(seq)
    assert [s for s, _ in c.answered()] == [0, 1, 2, 3, 4]
    assert c.superseded() == 0


def test_real_time_answers_only_the_newest_complete_frame_of_a_backlog():
    c = Controller("realtime")
    c.give(0)
    c.shell.waiting = 1  # a backlog: more input is already in the inbox
    for seq in range(1, 9):
        c.give(seq)
    assert [s for s, _ in c.answered()] == [0]  # taken in, not answered yet
    c.shell.waiting = 0
    c.shell.tick()  # the inbox is empty now (the watchdog's tick looks too): answer the newest
    assert [s for s, _ in c.answered()] == [0, 8]
    assert c.superseded() == 7


def test_real_time_gives_up_a_frame_whose_prediction_a_later_complete_frame_overtook():
    c = Controller("realtime")
    c.give(0, prediction=False)
    c.give(1)
    assert [s for s, _ in c.answered()] == [1] and c.superseded() == 1


def test_the_watchdog_enters_safe_mode_only_while_a_frame_waits_for_its_prediction():
    c = Controller("realtime", frames=3)
    c.give(0)
    c.give(1, prediction=False)  # frame 1 waits
    time.sleep(STALE_S)
    c.shell.tick()
    assert c.answered()[-1][1] == "safe" and c.shell.state["safe_reason"] == "stale predictions"
    c.shell.deliver(c.shell.keys.slip(FINGER, MODEL), pred(1))  # fresh again: safe mode ends
    c.give(2)  # the trial's last frame, answered
    assert c.answered()[-1] == (2, c.service.ctl.mode) and c.service.ctl.mode != "safe"
    sent = len(c.answered())
    time.sleep(STALE_S)  # no frame waits: the end of the predictions is not a stale predictor
    c.shell.tick()
    assert len(c.answered()) == sent


def test_no_stale_verdict_while_inputs_wait_in_the_controllers_own_inbox():
    """A controller that was itself stalled judges staleness after taking in what waits."""
    c = Controller("realtime")
    c.give(0)
    c.give(1, prediction=False)
    time.sleep(STALE_S)
    c.shell.waiting = 2  # its own inbox holds input (the prediction of frame 1, perhaps)
    c.shell.tick()
    assert all(mode != "safe" for _, mode in c.answered())
    c.shell.waiting = 0
    c.shell.tick()
    assert c.answered()[-1][1] == "safe"


def test_a_put_off_frame_is_answered_when_another_models_prediction_comes_last():
    c = Controller("realtime")
    k = c.shell.keys
    c.shell.waiting = 1  # the detector's prediction of frame 0 still waits behind this one
    c.give(0)
    assert c.answered() == []
    c.shell.waiting = 0
    other = SlipPrediction(seq=0, stamp_ns=0, model="delta-forest-t00-S2", horizon_frames=0,
                           probability=0.1, slip=False)  # fmt: skip
    c.shell.deliver(k.slip(FINGER, other.model), other)
    assert [s for s, _ in c.answered()] == [0]


def test_frames_the_arm_ended_the_trial_before_are_counted_superseded():
    c = Controller("realtime", frames=10)
    for seq in range(4):
        c.give(seq)
    result = c.spec.trial, c.spec.run
    c.shell.deliver(c.shell.keys.trial_result(), TrialResult(
        trial=result[0], object="box", model=MODEL, frames=6, dropped=False, end="max_frames",
        pinned_force=0.0, run=result[1]))  # fmt: skip
    assert c.service.ctl is None and c.superseded() == 2  # frames 4 and 5 never answered


@pytest.mark.parametrize("lost", [False, True], ids=["every-frame", "trim-frames-lost"])
def test_a_continuous_run_keeps_a_window_of_its_trace_not_the_whole_day(lost):
    c = Controller("realtime", spec=continuous_trial("box", MODEL, seed=0, seconds=3600.0))
    last = 3 * TRACE_WINDOW + 10
    skipped = {TRACE_WINDOW, 2 * TRACE_WINDOW, 3 * TRACE_WINDOW} if lost else set()
    for seq in range(last + 1):
        if seq not in skipped:  # a frame lost on the way must not skip a trim
            c.give(seq)
    assert [s for s, _ in c.answered()] == [s for s in range(last + 1) if s not in skipped]
    trace = c.shell.ask(c.shell.keys.trace())
    for kept in (trace.frames, trace.arm, trace.predictions, trace.commands):
        seqs = [m.seq for m in kept]
        assert seqs == [s for s in range(seqs[0], last + 1) if s not in skipped]  # the newest
        assert TRACE_WINDOW <= last - seqs[0] < 2 * TRACE_WINDOW


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_trace_query_before_any_trial_is_a_one_line_refusal(clock):
    shell = FakeShell()
    ControllerService(shell, StackConfig(clock=clock))
    with pytest.raises(ValueError, match="no trial has started"):
        shell.ask(shell.keys.trace())


def test_a_real_time_predictor_skips_inference_for_a_frame_a_newer_one_waits_behind(
    quick_registry,
):
    from slipguard.config.stack import PredictorConfig
    from slipguard.predictor.service import PredictorService

    shell = FakeShell()
    config = StackConfig(clock="realtime", predictor=PredictorConfig(
        registry=str(quick_registry), models=[MODEL]))  # fmt: skip
    PredictorService(shell, config)
    k = shell.keys
    shell.ask(k.trial("predictor"), plane_trial(0, "box", MODEL, seed=0))
    shell.deliver(k.baseline(FINGER), SensorBaseline(stamp_ns=0, values=BASE.tolist(), frames=20))
    shell.deliver(k.frame(FINGER), frame(0))
    shell.waiting = 3  # newer frames already wait: this one only feeds the features
    shell.deliver(k.frame(FINGER), frame(1))
    shell.waiting = 0
    shell.deliver(k.frame(FINGER), frame(2))
    assert [p.seq for p in shell.sent(k.slip(FINGER, MODEL))] == [0, 2]
    assert shell.counters.get(k.frame(FINGER), "superseded") == 1


def test_a_previous_attempts_baseline_and_predictions_are_refused_by_run_id():
    """A retried trial: what the aborted attempt's predictor or sensor still had in flight
    (another run id) neither enters the trace nor answers a frame."""
    shell = FakeShell()
    service = ControllerService(shell, StackConfig(clock="lockstep"))
    k = shell.keys
    spec = msgspec.structs.replace(plane_trial(0, "box", MODEL, seed=0, max_frames=5), run=7)
    shell.ask(k.trial("controller"), spec)
    old = SensorBaseline(stamp_ns=0, values=BASE.tolist(), frames=20, run=3)
    shell.deliver(k.baseline(FINGER), old)
    assert service.trace.baseline is None and service.ctl.baseline is None
    shell.deliver(k.baseline(FINGER), msgspec.structs.replace(old, run=7))
    shell.deliver(k.arm_state(), arm(0))
    shell.deliver(k.frame(FINGER), frame(0))
    shell.deliver(k.slip(FINGER, MODEL), pred(0))  # run 0: tared with another baseline
    assert service.trace.predictions == [] and shell.sent(k.cmd(FINGER)) == []
    shell.deliver(k.slip(FINGER, MODEL), msgspec.structs.replace(pred(0), run=7))
    assert [c.seq for c in shell.sent(k.cmd(FINGER))] == [0]
    assert shell.counters.get(k.slip(FINGER), "late") == 1
    assert shell.counters.get(k.baseline(FINGER), "late") == 1


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_every_services_inboxes_are_bounded_in_both_clocks(clock, quick_registry):
    """No lane grows without bound (issue 14): a flood evicts (counted), memory stays put."""
    from slipguard.arm.service import ArmService
    from slipguard.config.stack import PredictorConfig
    from slipguard.predictor.service import PredictorService
    from slipguard.sensor.service import SensorService

    config = StackConfig(clock=clock, predictor=PredictorConfig(registry=str(quick_registry)))
    for kind in (SensorService, PredictorService, ControllerService, ArmService):
        shell = FakeShell()
        service = kind(shell, config)
        assert shell.capacity, kind.__name__
        assert all(c is not None and c <= 4096 for c in shell.capacity.values()), (
            kind.__name__, shell.capacity)  # fmt: skip
        getattr(service, "close", lambda: None)()


def test_a_predictor_with_an_empty_registry_refuses_to_start_with_one_line(tmp_path):
    """Serving nothing, the controller would wait forever (compose: an unmounted volume)."""
    from slipguard.config.stack import PredictorConfig
    from slipguard.predictor.models import RegistryError
    from slipguard.predictor.service import PredictorService

    for registry in (tmp_path, tmp_path / "missing"):
        config = StackConfig(predictor=PredictorConfig(registry=str(registry)))
        with pytest.raises(RegistryError, match=f"no model in the registry {registry} "):
            PredictorService(FakeShell(), config)
    per_trial = StackConfig(predictor=PredictorConfig(registry=str(tmp_path), serve="trial"))
    PredictorService(FakeShell(), per_trial)  # campaigns load each trial's model: no refusal


def test_one_predictor_serves_every_finger_of_a_hand_each_apart(quick_registry):
    """`[predictor] fingers`: each finger's stream keys, baseline and features apart; a finger
    answers as a predictor serving it alone would."""
    from slipguard.config.stack import PredictorConfig
    from slipguard.predictor.service import PredictorService

    def run(fingers: list[str], moves: dict[str, float]) -> dict[str, list[float]]:
        shell = FakeShell()
        config = StackConfig(clock="lockstep", predictor=PredictorConfig(
            registry=str(quick_registry), models=[MODEL], fingers=fingers))  # fmt: skip
        PredictorService(shell, config)
        k = shell.keys
        for finger in fingers:
            shell.deliver(k.baseline(finger),
                          SensorBaseline(stamp_ns=0, values=BASE.tolist(), frames=20))  # fmt: skip
        for seq in range(30):
            for finger in fingers:  # interleaved, frame by frame
                x = BASE + moves[finger] * min(seq, 15) * np.r_[np.ones(19), np.zeros(25)]
                x[41] += 200.0  # in contact
                shell.deliver(k.frame(finger), frame_of(seq, x))
        return {f: [p.probability for p in shell.sent(k.slip(f, MODEL))] for f in fingers}

    moves = {"thumb": 0.0, "index": 6.0, "middle": -9.0}
    hand = run(list(moves), moves)
    for finger in moves:
        assert hand[finger] == run([finger], moves)[finger], finger
        assert len(hand[finger]) == 30
    assert hand["thumb"] != hand["index"]  # the fingers' frames differ: so do their answers


def test_a_hand_naming_a_finger_twice_is_a_one_line_config_error(tmp_path):
    from slipguard.config.files import ConfigError, load_config

    path = tmp_path / "stack.toml"
    path.write_text('[predictor]\nfingers = ["index", "middle", "index"]\n')
    with pytest.raises(ConfigError, match=r"fingers \['index', 'middle', 'index'\]: names must"):
        load_config(StackConfig, path)
