"""The real-time loop through the four processes: what holds on any machine, busy or not.

Every frame is published once and in order; every frame after the rest is predicted or, when a
newer frame was already waiting, counted superseded (or dropped, past a full inbox); every
frame is answered by the controller or counted superseded; every command the controller sent
reached the arm or was superseded there by a newer one; safe mode is entered only for stale
predictions. A stalled predictor or controller (SIGSTOP) does not work through its backlog when
it resumes: it answers the newest frame. The rate and latency figures are `slipguard bench
realtime`'s, not asserted here.
"""

from __future__ import annotations

import signal
import threading
import time

import pytest
from stackutil import FOLLOWED, RunningStack, running_stack

from slipguard.bus.health import Health
from slipguard.constants import FRAME_HZ
from slipguard.data.trace import Trace
from slipguard.messages import BioTacFrame, decode
from slipguard.trials import plane_trial

pytestmark = [pytest.mark.stack, pytest.mark.realtime]

FINGER = "index"
REST = 20
SECONDS = 20
STALL_S = 1.0  # SIGSTOP -> SIGCONT: 100 frames go by meanwhile
WAIT_S = 60.0  # generous bound of a wait-until (never a timed assertion)


@pytest.fixture(scope="module")
def registry(quick_registry):
    return quick_registry


def health(stack: RunningStack, name: str) -> Health:
    (reply,) = list(stack.session.get(stack.keys.health(name), timeout=5.0))
    return decode(Health, reply.ok.payload.to_bytes())


def counter(h: Health, key: str, field: str) -> int:
    return getattr(h.keys[key], field) if key in h.keys else 0


def long_trial(seconds: float):
    frames = int(seconds * FRAME_HZ) + REST
    return plane_trial(
        0, "box", FOLLOWED, seed=2, trial_max_s=seconds + 5, no_slip_end_s=seconds + 5,
        max_frames=frames,
    )  # fmt: skip


def check_accounting(stack: RunningStack, trace: Trace, frames: int) -> dict[str, Health]:
    """Every frame, prediction and command accounted for (see the module docstring)."""
    h = {n: health(stack, n) for n in ("sensor", "predictor", "controller", "arm")}
    keys = stack.keys
    assert [f.seq for f in trace.frames] == list(range(frames))  # once each, in order
    assert [a.seq for a in trace.arm] == list(range(frames))
    followed = [p.seq for p in trace.predictions if p.model == FOLLOWED]
    assert followed == sorted(set(followed)) and set(followed) <= set(range(REST, frames))
    superseded = counter(h["predictor"], keys.frame(FINGER), "superseded")
    dropped = counter(h["predictor"], keys.frame(FINGER), "dropped")  # a stall beyond 1.28 s
    assert len(followed) + superseded + dropped == frames - REST  # each one counted
    answered = {c.seq for c in trace.commands}  # a watchdog's command repeats an answered seq
    assert answered <= set(range(frames))
    given_up = counter(h["controller"], keys.cmd(FINGER), "superseded")
    assert len(answered) + given_up == frames  # answered or superseded, none forgotten
    sent = counter(h["controller"], keys.cmd(FINGER), "published")
    at_arm = h["arm"].keys[keys.cmd(FINGER)]
    assert at_arm.received + at_arm.superseded + at_arm.dropped == sent == len(trace.commands)
    for name, hh in h.items():
        assert hh.rejected == 0 and hh.errors == 0, (name, hh)
    return h


def check_safe_entries(trace: Trace, ctl: Health) -> list[int]:
    """Safe mode only for a stated cause (stale predictions: the predictor never left), never
    after the trial's last frame was answered, and not the controller's mode after the trial."""
    safe = [c.seq for c in trace.commands if c.mode == "safe"]
    if safe:
        assert ctl.state.get("safe_reason") == "stale predictions", ctl.state
    newest = max(c.seq for c in trace.commands)  # the trial's last answered frame
    last = next(i for i, c in enumerate(trace.commands) if c.seq == newest)
    assert all(c.mode != "safe" for c in trace.commands[last + 1 :]), trace.commands[last:]
    assert ctl.state.get("mode") != "safe", ctl.state
    return safe


def test_a_realtime_trial_accounts_for_every_frame_and_ends_without_a_false_alarm(
    registry, capsys
) -> None:
    spec = long_trial(SECONDS)
    with running_stack(registry, "realtime") as stack:
        result = stack.driver.run(spec, timeout_s=SECONDS + 120)
        assert result.end == "max_frames" and result.frames == spec.max_frames, result
        time.sleep(0.5)  # a false alarm after the end would come within stale_ms
        h = check_accounting(stack, stack.driver.trace, spec.max_frames)
        safe = check_safe_entries(stack.driver.trace, h["controller"])
    with capsys.disabled():
        print(
            f"\n[realtime] {spec.max_frames} frames; superseded: predictor "
            f"{h['predictor'].superseded}, controller {h['controller'].superseded}, arm "
            f"{h['arm'].superseded}; watchdog safe commands {len(safe)}"
        )


@pytest.mark.parametrize("stalled", ["predictor", "controller"])
def test_a_stalled_service_answers_the_newest_frame_when_it_resumes(
    registry, stalled: str, capsys
) -> None:
    """SIGSTOP for STALL_S mid-trial, then SIGCONT: the frames that went by meanwhile are
    superseded (features still see them), not answered one by one seconds late."""
    spec = long_trial(8.0)
    with running_stack(registry, "realtime") as stack:
        proc = stack.launcher.procs[stalled]
        seen: list[int] = []  # seqs of the sensor frames as the test session saw them
        sub = stack.session.declare_subscriber(
            stack.keys.frame(FINGER),
            lambda s: seen.append(decode(BioTacFrame, s.payload.to_bytes()).seq),
        )
        out: dict = {}
        thread = threading.Thread(target=lambda: out.update(r=stack.driver.run(spec)))
        thread.start()
        try:
            deadline = time.monotonic() + WAIT_S
            while len(seen) < REST + 300 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert len(seen) >= REST + 300, "the trial did not get going"
            proc.send_signal(signal.SIGSTOP)
            first = seen[-1] + 1
            time.sleep(STALL_S)
            last = seen[-1] + 1
            proc.send_signal(signal.SIGCONT)
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
            thread.join(WAIT_S + spec.max_frames / FRAME_HZ)
            sub.undeclare()
        assert "r" in out and out["r"].end == "max_frames", out
        trace = stack.driver.trace
        h = check_accounting(stack, trace, spec.max_frames)
        check_safe_entries(trace, h["controller"])
    missed = range(first, last)  # frames published while the service was stopped
    if stalled == "predictor":
        done = {p.seq for p in trace.predictions if p.model == FOLLOWED}
    else:
        done = {c.seq for c in trace.commands if c.mode != "safe"}
    late = len(done.intersection(missed))
    with capsys.disabled():
        print(
            f"\n[realtime] {stalled} stopped {STALL_S:g} s: {len(missed)} frames went by, "
            f"{late} of them answered after the resume; superseded {h[stalled].superseded}"
        )
    assert len(missed) >= 0.5 * STALL_S * FRAME_HZ  # the stall really stopped the service
    assert late <= len(missed) // 2  # it did not work through the backlog
