"""The real-time loop: 60 s at 100 Hz wall clock through the four processes, no frame dropped;
prints the end-to-end latency (frame stamped -> command received at the arm) next to a raw
zenoh round trip measured in the same run."""

import numpy as np
import pytest
from stackutil import FOLLOWED, make_registry, running_stack

from slipguard.bus.bench import round_trips
from slipguard.bus.health import Health
from slipguard.constants import FRAME_HZ
from slipguard.messages import decode
from slipguard.trials import plane_trial

SECONDS = 60
REST = 20


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    return make_registry(tmp_path_factory.mktemp("realtime"))


def health(stack, name) -> Health:
    (reply,) = list(stack.session.get(stack.keys.health(name), timeout=5.0))
    return decode(Health, reply.ok.payload.to_bytes())


def test_realtime_loop_holds_100_hz_for_60_s_without_dropping_a_frame(models, capsys):
    _, registry = models
    frames = SECONDS * FRAME_HZ + REST
    spec = plane_trial(
        0, "box", FOLLOWED, seed=2, trial_max_s=SECONDS + 5, no_slip_end_s=SECONDS + 5,
        max_frames=frames,
    )  # fmt: skip
    rtt_before = round_trips("raw", 300)
    with running_stack(registry, "realtime") as stack:
        result = stack.driver.run(spec, timeout_s=SECONDS + 60)
        trace = stack.driver.trace
        arm, ctl, pred = (health(stack, n) for n in ("arm", "controller", "predictor"))
    rtt_after = round_trips("raw", 300)
    assert result.end == "max_frames" and result.frames == frames
    seqs = [f.seq for f in trace.frames]
    elapsed = (trace.frames[-1].stamp_ns - trace.frames[0].stamp_ns) / 1e9 + 1 / FRAME_HZ
    assert seqs == list(range(frames))  # every frame published once, in order
    followed = sorted(p.seq for p in trace.predictions if p.model == FOLLOWED)
    assert followed == list(range(REST, frames))  # a prediction for every frame after the rest
    answered = sorted({c.seq for c in trace.commands})
    assert answered == list(range(frames))  # a command for every frame, none missing
    # besides one answer per frame, only the watchdog speaks (a stale stream -> "safe")
    extra = len(trace.commands) - frames
    safe = [c.seq for c in trace.commands if c.mode == "safe"]
    assert 0 <= extra <= len(safe)
    for h in (arm, ctl, pred):
        assert h.dropped == 0 and h.rejected == 0 and h.errors == 0, h
    frames_late = arm.keys["arm/frames"].late if "arm/frames" in arm.keys else 0
    frames_lost = arm.keys["arm/frames"].dropped if "arm/frames" in arm.keys else 0
    e2e = (float(arm.state["e2e_p50_ms"]), float(arm.state["e2e_p99_ms"]))
    rtt = np.concatenate([rtt_before, rtt_after]) / 1e3
    with capsys.disabled():
        print(
            f"\n[realtime] {frames} frames in {elapsed:.2f} s at {FRAME_HZ} Hz: stepped late to "
            f"catch up {frames_late}, lost to stalls {frames_lost}, commands not in time for "
            f"their frame {arm.keys[stack.keys.cmd('index')].late}, watchdog safe entries "
            f"{extra} (at frames {sorted(set(safe))[:10]}); end-to-end (frame stamped"
            f" -> command at the arm) p50 {e2e[0]:.2f} ms p99 {e2e[1]:.2f} ms; raw zenoh round "
            f"trip p50 {np.percentile(rtt, 50):.2f} ms p99 {np.percentile(rtt, 99):.2f} ms; "
            f"predictor handler p50 {pred.latency_p50_ms:.2f} ms p99 {pred.latency_p99_ms:.2f} ms"
        )
    assert frames_lost == 0  # the 100 Hz clock never gave up on a frame
    assert elapsed == pytest.approx(frames / FRAME_HZ, rel=0.01)  # 100 Hz held over 60 s
