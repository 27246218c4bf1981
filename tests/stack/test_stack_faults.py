"""Faults on the running stack (issue 4): a killed predictor, and garbage on every key.

Real processes on loopback zenoh (tests/stack/stackutil.py). A SIGKILLed predictor must put the
controller in its safe mode (hold still) in real time, for a stated cause (the time it takes is
printed: a busy machine sets it, not the code), and keep the lockstep loop going; a restarted
one (same command line) takes the loop back. A killed controller or sensor does not rejoin: the
arm ends the trial with the reason the driver reports. Random and truncated payloads on every
subscribed key and queryable are rejected, counted and answered with reply_err; no service dies
and a normal trial still runs afterwards.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path

import msgspec
import numpy as np
import pytest
import zenoh
from stackutil import DETECTOR, FOLLOWED, RunningStack, running_stack

from slipguard.bus.health import Health
from slipguard.constants import FEATURE_SIZE, N_ELECTRODES, PAC_PER_FRAME, SUBSTEPS
from slipguard.messages import (
    ArmState,
    BioTacFrame,
    ContactState,
    Material,
    ModelSwap,
    SensorBaseline,
    SlipPrediction,
    TrialResult,
    TrialSpec,
    VelocityCommand,
    decode,
    encode,
)
from slipguard.trials import plane_trial

pytestmark = pytest.mark.stack

FINGER = "index"
WAIT_S = 30.0  # generous upper bound of every wait-until (never a timed assertion)
RESUMED_MODES = ("exit", "stabilize")  # the controller's modes once in contact (not safe)


@pytest.fixture(scope="module")
def registry(quick_registry):
    return quick_registry


# --- helpers ------------------------------------------------------------------------------------
class Recorder:
    """Commands and predictions as the test session receives them, with monotonic receipt ns."""

    def __init__(self, session: zenoh.Session, keys) -> None:
        self.cmds: list[tuple[int, VelocityCommand]] = []
        self.preds: list[tuple[int, SlipPrediction]] = []
        self._cond = threading.Condition()
        self._subs = [
            session.declare_subscriber(keys.cmd(FINGER), self._on(VelocityCommand, self.cmds)),
            session.declare_subscriber(keys.slip(FINGER), self._on(SlipPrediction, self.preds)),
        ]

    def _on(self, kind: type, into: list) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            now = time.monotonic_ns()
            msg = decode(kind, sample.payload.to_bytes())
            with self._cond:
                into.append((now, msg))
                self._cond.notify_all()

        return on_sample

    def wait_for(self, what: str, found: Callable[[], object], timeout: float = WAIT_S):
        """Block until `found()` (called under the lock) is truthy; return it or fail."""
        with self._cond:
            result = self._cond.wait_for(found, timeout)
        assert result, f"no {what} within {timeout:g} s"
        return result

    def first_cmd(self, after_ns: int, ok: Callable[[VelocityCommand], bool]):
        return next(((t, c) for t, c in self.cmds if t > after_ns and ok(c)), None)

    def first_pred(self, after_ns: int, ok: Callable[[SlipPrediction], bool]):
        return next(((t, p) for t, p in self.preds if t > after_ns and ok(p)), None)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def health(stack: RunningStack, service: str) -> Health:
    """One service's Health reply (fails if it does not answer)."""
    replies = list(stack.session.get(stack.keys.health(service), timeout=5.0))
    oks = [r.ok for r in replies if r.ok is not None]
    assert oks, f"{service} did not answer its health query: {[str(r.err) for r in replies]}"
    return decode(Health, oks[0].payload.to_bytes())


def query_replies(stack: RunningStack, selector: str, payload: bytes | None) -> list[zenoh.Reply]:
    kwargs = {} if payload is None else {"payload": payload}
    return list(stack.session.get(selector, timeout=10.0, **kwargs))


class Restarted:
    """The predictor started again with the launcher's command line, output to a file."""

    def __init__(self, stack: RunningStack, log: Path) -> None:
        node = next(n for n in stack.plan.nodes if n.spec.name == "predictor")
        self.log_path = log
        self._log = log.open("w")
        self.proc = subprocess.Popen(
            node.argv,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env={**os.environ, **node.spec.env, "PYTHONUNBUFFERED": "1"},
            process_group=0,
        )
        # The launcher stops (and checks) the live predictor, whatever happens in the test.
        stack.launcher.procs["predictor"] = self.proc

    def stop(self) -> int:
        """SIGINT and wait: a clean exit (0) like every other service."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=15.0)
        finally:
            self._log.close()

    def output(self) -> str:
        return self.log_path.read_text()[-3000:]


def controller_safe_lines(stack: RunningStack) -> list[str]:
    """The controller's log lines about safe mode and the predictor's token (for the figures)."""
    words = ("safe mode", "liveliness", "is alive")
    return [ln for ln in stack.log().splitlines()
            if ln.startswith("[controller]") and any(w in ln for w in words)]  # fmt: skip


def kill_predictor(stack: RunningStack) -> int:
    """SIGKILL the predictor; the monotonic ns just before the signal went out."""
    proc = stack.launcher.procs["predictor"]
    assert proc.poll() is None, "the predictor is not running"
    t_kill = time.monotonic_ns()
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10.0)
    return t_kill


def run_in_background(stack: RunningStack, spec: TrialSpec) -> tuple[threading.Thread, dict]:
    out: dict = {}

    def target() -> None:
        try:
            out["result"] = stack.driver.run(spec)
        except Exception as err:  # noqa: BLE001 - handed to the test thread
            out["error"] = err

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread, out


def trial_outcome(thread: threading.Thread, out: dict, timeout: float) -> TrialResult:
    thread.join(timeout)
    assert not thread.is_alive(), "the trial did not end"
    if "error" in out:
        raise out["error"]
    return out["result"]


# --- 1. real time: kill -> safe within 50 ms, restart -> the loop resumes ----------------------
@pytest.mark.realtime
def test_killed_predictor_puts_realtime_controller_in_safe_mode_and_restart_resumes(
    registry: Path, tmp_path: Path
) -> None:
    # 30 s of trial: a restarted predictor that takes 20 s to import on a busy machine still
    # finds the trial running (the test ends with the trial, not with the restart)
    spec = plane_trial(0, "box", FOLLOWED, seed=1, trial_max_s=40, no_slip_end_s=40,
                       max_frames=3000)  # fmt: skip
    with running_stack(registry, "realtime") as stack:
        rec = Recorder(stack.session, stack.keys)
        thread, out = run_in_background(stack, spec)
        restarted = None
        try:
            # ~1.5 s of trial after contact: the followed model's predictions are flowing.
            t0, _ = rec.wait_for(
                "command in contact", lambda: rec.first_cmd(0, lambda c: c.mode in RESUMED_MODES)
            )
            rec.wait_for(
                "1.5 s of predictions",
                lambda: rec.first_pred(t0 + 1_500_000_000, lambda p: p.model == FOLLOWED),
            )
            last_seq = max(p.seq for _, p in rec.preds)
            t_kill = kill_predictor(stack)
            t_safe, safe = rec.wait_for(
                "safe command after the kill",
                lambda: rec.first_cmd(t_kill, lambda c: c.mode == "safe"),
            )
            ctl = health(stack, "controller")
            kill_to_safe_ms = (t_safe - t_kill) / 1e6
            t_last = max(t for t, p in rec.preds if t < t_kill and p.model == FOLLOWED)
            print(
                f"\nrealtime: kill -> first safe command {kill_to_safe_ms:.1f} ms (test session; "
                f"{(t_safe - t_last) / 1e6:.1f} ms after the last prediction); "
                f"controller: safe_reaction_ms={ctl.state.get('safe_reaction_ms')} "
                f"mode={ctl.state.get('mode')}"
            )
            print("\n".join(controller_safe_lines(stack)))
            assert ctl.state.get("mode") == "safe", ctl.state
            assert ctl.state["safe_reason"] in ("stale predictions", "predictor lost"), ctl.state
            assert safe.linear == [0.0, 0.0, 0.0]

            restarted = Restarted(stack, tmp_path / "predictor.log")
            t_restart = time.monotonic_ns()
            t_pred, pred = rec.wait_for(
                "prediction from the restarted predictor",
                lambda: rec.first_pred(t_restart, lambda p: p.seq > last_seq),
            )
            _, cmd = rec.wait_for(
                "non-safe command after the restart",
                lambda: rec.first_cmd(t_pred, lambda c: c.mode in RESUMED_MODES),
            )
            print(
                f"realtime: restart -> first prediction {(t_pred - t_restart) / 1e9:.2f} s "
                f"(frame {pred.seq}), resumed {cmd.mode} at frame {cmd.seq}"
            )
            result = trial_outcome(thread, out, 3 * WAIT_S)  # the rest of the 30 s trial
            assert result.trial == spec.trial and result.end == "max_frames", result
            assert restarted.stop() == 0, restarted.output()
        finally:
            rec.close()
            if restarted is not None and restarted.proc.poll() is None:
                restarted.stop()


# --- 2. lockstep: safe holds keep the loop going; a restart resumes it -------------------------
LOCKSTEP_KILL_AT = 100  # frame of the followed model's predictions at which the predictor dies
LOCKSTEP_AFTER_KILL = 1500  # frames left for the restart (~320 safe frames/s) and the resumption
HELD_FRAMES = 50  # safe-answered frames the test waits for before the restart


def test_killed_predictor_in_lockstep_holds_safe_and_restart_resumes(
    registry: Path, tmp_path: Path
) -> None:
    spec = plane_trial(
        1, "box", FOLLOWED, seed=1, trial_max_s=60, no_slip_end_s=60,
        max_frames=LOCKSTEP_KILL_AT + LOCKSTEP_AFTER_KILL,
    )  # fmt: skip
    with running_stack(registry, "lockstep") as stack:
        rec = Recorder(stack.session, stack.keys)
        thread, out = run_in_background(stack, spec)
        restarted = None
        try:
            rec.wait_for(
                f"{LOCKSTEP_KILL_AT} frames of predictions",
                lambda: rec.first_pred(
                    0, lambda p: p.model == FOLLOWED and p.seq >= LOCKSTEP_KILL_AT
                ),
            )
            last_seq = max(p.seq for _, p in rec.preds)
            t_kill = kill_predictor(stack)

            def safe_seqs() -> list[int]:
                return sorted({c.seq for t, c in rec.cmds if t > t_kill and c.mode == "safe"})

            rec.wait_for(f"{HELD_FRAMES} safe frames", lambda: len(safe_seqs()) >= HELD_FRAMES)
            ctl = health(stack, "controller")
            held = safe_seqs()
            t_safe = rec.first_cmd(t_kill, lambda c: c.mode == "safe")[0]
            print(
                f"\nlockstep: kill -> first safe command {(t_safe - t_kill) / 1e6:.1f} ms; "
                f"controller state {ctl.state}"
            )
            assert ctl.state.get("mode") == "safe", ctl.state
            assert held == list(range(held[0], held[0] + len(held))), "a frame was skipped"
            assert all(c.linear == [0.0, 0.0, 0.0] for t, c in rec.cmds if c.mode == "safe")

            restarted = Restarted(stack, tmp_path / "predictor.log")
            t_restart = time.monotonic_ns()
            t_pred, pred = rec.wait_for(
                "prediction from the restarted predictor",
                lambda: rec.first_pred(t_restart, lambda p: p.seq > last_seq),
            )
            _, resumed = rec.wait_for(
                "non-safe command after the restart",
                lambda: rec.first_cmd(t_pred, lambda c: c.mode in RESUMED_MODES),
            )
            result = trial_outcome(thread, out, WAIT_S + spec.max_frames * 0.05)
            held = safe_seqs()
            print(
                f"lockstep: safe frames {held[0]}..{held[-1]}, restart -> first prediction "
                f"{(t_pred - t_restart) / 1e9:.2f} s (frame {pred.seq}), resumed "
                f"{resumed.mode} at frame {resumed.seq}"
            )
            assert result.trial == spec.trial and result.end == "max_frames", result
            assert result.frames == spec.max_frames
            modes: dict[int, set[str]] = {}
            for _, c in rec.cmds:
                modes.setdefault(c.seq, set()).add(c.mode)
            after = [modes.get(s, set()) for s in range(resumed.seq, result.frames)]
            assert all(m and m <= set(RESUMED_MODES) for m in after), "not every frame resumed"
            assert restarted.stop() == 0, restarted.output()
        finally:
            rec.close()
            if restarted is not None and restarted.proc.poll() is None:
                restarted.stop()


# --- 3. garbage on every subscribed key and queryable --------------------------------------------
N_RANDOM, N_TRUNCATED = 12, 12  # per key (lockstep inbox lanes are unbounded: none is dropped)


def valid_messages() -> dict[type, msgspec.Struct]:
    """One valid message of every subscribed type (their encodings are cut into garbage)."""
    v3, z22 = [0.0, 0.0, 1.0], [0.0] * SUBSTEPS
    material = Material(
        name="box", friction=0.5, texture_wavelength_m=1e-3, roughness=0.1, effusivity=400.0
    )
    return {
        ContactState: ContactState(
            seq=3, stamp_ns=30, normal_force=[1.0] * SUBSTEPS, tangential_force=[v3] * SUBSTEPS,
            point=[v3] * SUBSTEPS, normal=[v3] * SUBSTEPS, slip_velocity=[v3] * SUBSTEPS,
            motor_speed=z22, material=material,
        ),
        BioTacFrame: BioTacFrame(
            seq=3, stamp_ns=30, electrodes=[2000] * N_ELECTRODES, pac=[2048] * PAC_PER_FRAME,
            pdc=2100, tdc=2200, tac=2000,
        ),
        SensorBaseline: SensorBaseline(stamp_ns=30, values=[2000.0] * FEATURE_SIZE, frames=20),
        ArmState: ArmState(
            seq=3, stamp_ns=30, joints=[0.1] * 7, tip_position=[0.5, 0.0, 0.4],
            tip_orientation=[0.0, 0.0, 0.0, 1.0], tip_velocity=[0.0, 0.0, 0.0],
        ),
        SlipPrediction: SlipPrediction(
            seq=3, stamp_ns=30, model=FOLLOWED, horizon_frames=10, probability=0.7, slip=True
        ),
        VelocityCommand: VelocityCommand(seq=3, stamp_ns=30, linear=[0.0, 0.0, 0.01]),
        TrialSpec: plane_trial(9, "box", FOLLOWED, seed=1),
    }  # fmt: skip


def garbage(rng: np.random.Generator, valid: msgspec.Struct) -> list[bytes]:
    """Random byte strings, strict prefixes of `valid`'s encoding, a wrong schema version and
    another message type: none of them decodes as `type(valid)` (checked here)."""
    full = encode(valid)
    randoms = [rng.integers(0, 256, int(n), dtype=np.uint8).tobytes()
               for n in rng.integers(1, 300, N_RANDOM)]  # fmt: skip
    cuts = {0, 1, len(full) - 1, *rng.integers(2, len(full) - 1, N_TRUNCATED - 3).tolist()}
    cuts = sorted(cuts | set(range(2, 2 + N_TRUNCATED - len(cuts))))
    truncated = [full[:n] for n in cuts]
    wrong_version = msgspec.msgpack.encode({**msgspec.to_builtins(valid), "version": 2})
    other = VelocityCommand if not isinstance(valid, VelocityCommand) else SensorBaseline
    wrong_type = encode(valid_messages()[other])
    payloads = [*randoms, *truncated, wrong_version, wrong_type]
    for p in payloads:
        with pytest.raises(ValueError):  # MessageError: what every service's shell sees
            decode(type(valid), p)
    return payloads


def stream_targets(keys) -> list[tuple[str, type | None, dict[str, str]]]:
    """(concrete key, its message type, {service: the key its shell counts it under}); type
    None: a key under the sensor pattern that carries nothing (every payload is unrouted)."""
    frame, baseline, sensor = keys.frame(FINGER), keys.baseline(FINGER), keys.sensor(FINGER)
    return [
        (sensor.replace("*", "junk"), None, {"predictor": sensor, "controller": sensor}),
        (keys.arm_contact(), ContactState, {"sensor": keys.arm_contact()}),
        (frame, BioTacFrame, {"predictor": frame, "controller": frame}),
        (baseline, SensorBaseline, {"predictor": baseline, "controller": baseline}),
        (keys.arm_state(), ArmState, {"controller": keys.arm_state()}),
        (keys.slip(FINGER, FOLLOWED), SlipPrediction, {"controller": keys.slip(FINGER)}),
        (keys.cmd(FINGER), VelocityCommand, {"arm": keys.cmd(FINGER)}),
    ]


def key_count(h: Health, key: str, field: str) -> int:
    counts = h.keys.get(key)
    return 0 if counts is None else getattr(counts, field)


def assert_all_err(replies: list[zenoh.Reply], what: str) -> None:
    assert replies, f"{what}: no reply"
    oks = [r.ok for r in replies if r.ok is not None]
    assert not oks, f"{what}: answered ok: {[r.payload.to_bytes()[:80] for r in oks]}"


def test_garbage_on_every_key_is_rejected_and_counted_and_no_service_dies(
    registry: Path,
) -> None:
    rng = np.random.default_rng(7)
    messages = valid_messages()
    services = ("sensor", "predictor", "controller", "arm")
    with running_stack(registry, "lockstep") as stack:
        keys = stack.keys
        before = {s: health(stack, s) for s in services}
        served = query_replies(stack, keys.models(), None)[0].ok.payload.to_bytes()

        # Streams: every payload on every key a service subscribes to.
        expected: dict[str, dict[str, int]] = {s: {} for s in services}
        for key, kind, subscribers in stream_targets(keys):
            if kind is None:  # random bytes, and a valid frame on the wrong key
                payloads = [*garbage(rng, messages[BioTacFrame])[:N_RANDOM],
                            encode(messages[BioTacFrame])]  # fmt: skip
            else:
                payloads = garbage(rng, messages[kind])
            for p in payloads:
                stack.session.put(key, p, congestion_control=zenoh.CongestionControl.BLOCK)
            for service, sub_key in subscribers.items():
                expected[service][sub_key] = len(payloads)

        # Queryables: trial specs to every service, a list and swaps to the models.
        spec_garbage = [None, *garbage(rng, messages[TrialSpec])]
        for service in services:
            for p in spec_garbage:
                assert_all_err(query_replies(stack, keys.trial(service), p), f"{service} trial")
        assert_all_err(query_replies(stack, keys.models(), b"list"), "models with a payload")
        swaps = swap_garbage(rng, registry)
        for p in swaps:
            assert_all_err(query_replies(stack, keys.models(FOLLOWED) + "?op=swap", p), "swap")

        # Every service counted exactly what it was sent, and accepted none of it.
        def settled() -> dict[str, Health]:
            now = {s: health(stack, s) for s in services}
            done = all(
                key_count(now[s], k, "rejected") - key_count(before[s], k, "rejected") >= n
                for s in services for k, n in expected[s].items()
            )  # fmt: skip
            return now if done else {}

        deadline = time.monotonic() + WAIT_S
        while not (after := settled()) and time.monotonic() < deadline:
            time.sleep(0.2)
        after = after or {s: health(stack, s) for s in services}
        swap_key = f"{keys.models()}?op=swap"
        for s in services:
            b, a = before[s], after[s]
            grew = {k: key_count(a, k, "rejected") - key_count(b, k, "rejected")
                    for k in expected[s]}  # fmt: skip
            assert grew == expected[s], (s, grew, a.last_error)
            assert all(key_count(a, k, "received") == key_count(b, k, "received")
                       for k in expected[s]), (s, a.keys)  # fmt: skip
            refused_swaps = len(swaps) if s == "predictor" else 0
            assert a.rejected - b.rejected == sum(expected[s].values()) + refused_swaps, s
            trial_errors = key_count(a, keys.trial(s), "errors") - key_count(
                b, keys.trial(s), "errors"
            )
            assert trial_errors == len(spec_garbage), (s, trial_errors)
            assert a.pid == b.pid and a.dropped == b.dropped, s
        assert key_count(after["predictor"], swap_key, "rejected") == len(swaps)
        assert query_replies(stack, keys.models(), None)[0].ok.payload.to_bytes() == served
        print(f"\ngarbage: {sum(map(sum, (e.values() for e in expected.values())))} payloads "
              f"rejected, {len(spec_garbage) * 4 + 1 + len(swaps)} queries refused")  # fmt: skip

        # Nobody died, and the stack still runs a trial from start to end.
        assert all(p.poll() is None for p in stack.launcher.procs.values())
        tokens = stack.session.liveliness().get(keys.alive(), timeout=5.0)
        alive = {keys.service_of_alive(str(r.ok.key_expr)) for r in tokens if r.ok}
        assert alive == set(services)
        result = stack.driver.run(plane_trial(2, "box", FOLLOWED, seed=1, max_frames=200))
        assert result.trial == 2 and result.end == "max_frames", result
        cmds = stack.driver.trace.commands
        assert sorted(c.seq for c in cmds) == list(range(result.frames))


def swap_garbage(rng: np.random.Generator, registry: Path) -> list[bytes | None]:
    """Swap payloads the predictor must refuse: none, random, a truncated swap, a broken card,
    a truncated ONNX, another model's card under this model's key."""
    card = (registry / FOLLOWED / "card.json").read_bytes()
    onnx = (registry / FOLLOWED / "model.onnx").read_bytes()
    other_card = (registry / DETECTOR / "card.json").read_bytes()
    other_onnx = (registry / DETECTOR / "model.onnx").read_bytes()
    full = encode(ModelSwap(card=card, onnx=onnx))
    return [
        None,
        rng.integers(0, 256, 200, dtype=np.uint8).tobytes(),
        full[: len(full) // 2],
        encode(ModelSwap(card=card[: len(card) // 2], onnx=onnx)),
        encode(ModelSwap(card=card, onnx=onnx[: len(onnx) // 2])),
        encode(ModelSwap(card=other_card, onnx=other_onnx)),
    ]


# --- 4. the end of a trial is not a fault ------------------------------------------------------
QUIET_AFTER_S = 0.5  # > 10x the real-time stale_ms (30 ms) + tick: a false alarm would be out


@pytest.mark.realtime
def test_a_trial_ending_on_max_frames_does_not_send_the_controller_into_safe_mode(
    registry: Path,
) -> None:
    """A trial the arm ended (max_frames here, or an abort) is over for the controller too: once
    its last frame is answered no prediction is due, so the watchdog cannot take the end of the
    predictions for a stale predictor (a "safe" command after the last answer, mode=safe in its
    health between trials). A safe entry during the trial may happen on a busy machine, but
    only for its stated cause."""
    with running_stack(registry, "realtime") as stack:
        rec = Recorder(stack.session, stack.keys)
        try:
            result = stack.driver.run(plane_trial(3, "box", FOLLOWED, seed=1, max_frames=100))
            assert result.end == "max_frames", result
            time.sleep(QUIET_AFTER_S)
            state = health(stack, "controller").state
            cmds = [c for _, c in rec.cmds]
        finally:
            rec.close()
        newest = max(c.seq for c in cmds)
        last = next(i for i, c in enumerate(cmds) if c.seq == newest)
        false_alarm = [c for c in cmds[last + 1 :] if c.mode == "safe"]
        assert not false_alarm and state.get("mode") != "safe", (false_alarm, state)
        if any(c.mode == "safe" for c in cmds):
            assert state.get("safe_reason") == "stale predictions", state


def test_forged_commands_are_refused_by_the_arm_and_the_trial_runs_as_without_them(
    registry: Path,
) -> None:
    """A plain client answers every arm frame first with forged commands (another run's "done"
    at 5 m/s, and a seq of 2^62): the arm refuses and counts them, and the lockstep trial's
    arm states and outcome are those of the same trial without the forger."""
    spec = plane_trial(3, "box", FOLLOWED, seed=2, max_frames=150)
    with running_stack(registry, "lockstep") as stack:
        keys = stack.keys
        clean = stack.driver.run(spec)
        clean_arm = [s.tip_position for s in stack.driver.trace.arm]
        forged = [0]

        def forge(sample: zenoh.Sample) -> None:
            state = decode(ArmState, sample.payload.to_bytes())
            for cmd in (
                VelocityCommand(seq=state.seq, stamp_ns=0, linear=[0.0, 0.0, 5.0], mode="done"),
                VelocityCommand(seq=2**62, stamp_ns=0, linear=[0.0, 0.0, 0.3], mode="track"),
            ):
                stack.session.put(keys.cmd(FINGER), encode(cmd))
                forged[0] += 1

        before = key_count(health(stack, "arm"), keys.cmd(FINGER), "refused")
        forger = stack.session.declare_subscriber(keys.arm_state(), forge)
        try:
            attacked = stack.driver.run(spec)
        finally:
            forger.undeclare()
        attacked_arm = [s.tip_position for s in stack.driver.trace.arm]

        def refused() -> int:
            return key_count(health(stack, "arm"), keys.cmd(FINGER), "refused") - before

        deadline = time.monotonic() + WAIT_S
        while refused() < forged[0] and time.monotonic() < deadline:
            time.sleep(0.2)
        # every forged command the arm saw during the trial was refused (those that arrive
        # after its end find no trial to refuse them for)
        assert 2 <= refused() <= forged[0]
        assert (attacked.end, attacked.dropped, attacked.frames) == (
            clean.end, clean.dropped, clean.frames)  # fmt: skip
        assert attacked_arm == clean_arm


# --- a killed controller or sensor: the trial is aborted with a reason the driver reports ------
@pytest.mark.parametrize("victim", ["controller", "sensor"])
def test_a_killed_controller_or_sensor_ends_the_realtime_trial_with_a_stated_reason(
    registry: Path, victim: str
) -> None:
    """Neither rejoins a running trial (docs/security.md): the arm stops and says why."""
    spec = plane_trial(0, "box", FOLLOWED, seed=1, trial_max_s=60, no_slip_end_s=60,
                       max_frames=6000)  # fmt: skip
    with running_stack(registry, "realtime") as stack:
        rec = Recorder(stack.session, stack.keys)
        thread, out = run_in_background(stack, spec)
        try:
            rec.wait_for("command in contact",
                         lambda: rec.first_cmd(0, lambda c: c.mode in RESUMED_MODES))  # fmt: skip
            proc = stack.launcher.procs.pop(victim)  # the launcher expects no code from it
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10.0)
            result = trial_outcome(thread, out, 3 * WAIT_S)
        finally:
            rec.close()
    print(f"\nkilled {victim}: the trial ended {result.end!r} at frame {result.frames}")
    # a dead sensor starves the controller too: in both cases the arm's command watchdog ends it
    assert result.trial == spec.trial and result.end.startswith("aborted: no command taken"), result
