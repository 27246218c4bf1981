"""`slipguard bench realtime`: the real-time loop's rate and latency, next to raw zenoh.

Runs one fixed-plane trial of `--seconds` through the four services on the 100 Hz wall clock
(the demo's models) and prints what the tests do not assert: frames per second held, the
end-to-end latency (frame stamped by the arm -> command received by the arm) beside a raw zenoh
round trip measured in the same process before and after, the time each hop of the loop adds
(an observer here stamps the arrival of each frame's contact, BioTac frame, prediction and
command; the difference between two arrivals is one service's work plus one hop), the arm's
catch-up steps and lost frames, each service's superseded messages (real time answers the
newest frame) and the watchdog's safe entries. Numbers for the note, from this machine as it
is loaded now.
"""

from __future__ import annotations

import argparse
import io
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slipguard.bus.health import Health
from slipguard.constants import FRAME_HZ, REST_FRAMES
from slipguard.errors import UserError
from slipguard.markdown import md_table
from slipguard.messages import (
    BioTacFrame,
    ContactState,
    SlipPrediction,
    VelocityCommand,
    decode,
)

SERVICES = ("sensor", "predictor", "controller", "arm")


@dataclass(frozen=True)
class RealtimeRun:
    """What one real-time trial measured."""

    frames: int
    elapsed_s: float
    e2e_p50_ms: float
    e2e_p99_ms: float
    rtt_p50_ms: float
    rtt_p99_ms: float
    caught_up: int  # frames the arm stepped back to back after a stall
    lost: int  # frames of time the arm skipped after a stall of more than MAX_CATCH_UP
    late_cmds: int  # frames the arm stepped without their own command
    superseded: dict[str, int]
    safe_commands: int
    hops: dict[str, tuple[float, float]]  # hop -> (p50 ms, p99 ms), seen by an observer

    @property
    def one_way_p50_ms(self) -> float:
        return self.rtt_p50_ms / 2

    @property
    def rate_hz(self) -> float:
        return self.frames / self.elapsed_s


def measure(registry: Path, seconds: float) -> RealtimeRun:
    """One real-time trial of `seconds` on a stack brought up here; raw zenoh round trips
    before and after it as the baseline."""
    from slipguard.bus.keys import Keys
    from slipguard.stack.bringup import stack_up
    from slipguard.stack.driver import StackDriver
    from slipguard.stack.launcher import plan_stack, slipguard_stack
    from slipguard.testing.rtt import round_trips
    from slipguard.tools.demo import PREDICTOR
    from slipguard.tools.status import service_health
    from slipguard.trials import plane_trial

    frames = int(seconds * FRAME_HZ) + REST_FRAMES
    spec = plane_trial(0, "box", PREDICTOR, seed=2, trial_max_s=seconds + 5,
                       no_slip_end_s=seconds + 5, max_frames=frames)  # fmt: skip
    rtt = [round_trips("raw", 300)]
    seen = Arrivals()
    plan = plan_stack(slipguard_stack(clock="realtime", registry=registry), prefix="slipguard/rt")
    with stack_up(plan, out=io.StringIO()) as (_, session):
        keys = Keys(plan.prefix)
        driver = StackDriver(session, keys, record="bus")
        watch = [session.declare_subscriber(key, seen.on(stage, kind))
                 for stage, (key, kind) in seen.streams(keys, PREDICTOR).items()]  # fmt: skip
        driver.run(spec, timeout_s=seconds + 120)
        for sub in watch:
            sub.undeclare()
        trace = driver.trace
        driver.close()
        health = {n: service_health(session, keys, n) for n in SERVICES}
    if missing := [n for n, h in health.items() if h is None]:
        raise UserError(f"no health reply from the {', '.join(missing)} after the run")
    rtt.append(round_trips("raw", 300))
    arm = health["arm"]
    stamps = [f.stamp_ns for f in trace.frames]
    ms = np.concatenate(rtt) / 1e3
    return RealtimeRun(
        frames=len(stamps),
        elapsed_s=(stamps[-1] - stamps[0]) / 1e9 + 1 / FRAME_HZ,
        e2e_p50_ms=float(arm.state.get("e2e_p50_ms", "nan")),
        e2e_p99_ms=float(arm.state.get("e2e_p99_ms", "nan")),
        rtt_p50_ms=float(np.percentile(ms, 50)),
        rtt_p99_ms=float(np.percentile(ms, 99)),
        caught_up=_count(arm, "arm/frames", "late"),
        lost=_count(arm, "arm/frames", "dropped"),
        late_cmds=_count(arm, keys.cmd("index"), "late"),
        superseded={n: h.superseded for n, h in health.items()},
        safe_commands=sum(c.mode == "safe" for c in trace.commands),
        hops=seen.hops(),
    )


class Arrivals:
    """When each stage's message of a frame (keyed by the frame's stamp) arrived here."""

    STAGES = ("arm", "sensor", "predictor", "controller")

    def __init__(self) -> None:
        self.at: dict[str, dict[int, int]] = {s: {} for s in self.STAGES}

    @staticmethod
    def streams(keys, model: str) -> dict[str, tuple[str, type]]:
        return {"arm": (keys.arm_contact(), ContactState),
                "sensor": (keys.frame("index"), BioTacFrame),
                "predictor": (keys.slip("index", model), SlipPrediction),
                "controller": (keys.cmd("index"), VelocityCommand)}  # fmt: skip

    def on(self, stage: str, kind: type):
        at = self.at[stage]

        def seen(sample) -> None:
            now = time.time_ns()  # the stamps are the arm's wall clock, as here
            at.setdefault(decode(kind, sample.payload.to_bytes()).stamp_ns, now)

        return seen

    def hops(self) -> dict[str, tuple[float, float]]:
        """p50/p99 ms of each hop: the arm's stamp to its contact here, then stage to stage."""
        out = {}
        names = {"arm": "arm stamp -> contact out", "sensor": "contact -> frame (sensor)",
                 "predictor": "frame -> prediction (predictor)",
                 "controller": "prediction -> command (controller)"}  # fmt: skip
        for i, stage in enumerate(self.STAGES):
            after = self.at[stage]
            before = self.at[self.STAGES[i - 1]] if i else {k: k for k in after}
            ms = np.array([(t - before[k]) / 1e6 for k, t in after.items() if k in before])
            if len(ms):
                out[names[stage]] = (float(np.percentile(ms, 50)), float(np.percentile(ms, 99)))
        return out


def _count(h: Health, key: str, field: str) -> int:
    return getattr(h.keys[key], field) if key in h.keys else 0


def report(run: RealtimeRun) -> str:
    """The benchmark's table (Markdown)."""
    sup = ", ".join(f"{k} {v}" for k, v in run.superseded.items())
    return "\n".join([
        f"{run.frames} frames in {run.elapsed_s:.2f} s: {run.rate_hz:.2f} Hz "
        f"({run.rate_hz / FRAME_HZ:.1%} of {FRAME_HZ} Hz)",
        "",
        md_table(["latency", "p50 ms", "p99 ms"], [
            ["end to end (frame stamped -> command at the arm)", f"{run.e2e_p50_ms:.2f}",
             f"{run.e2e_p99_ms:.2f}"],
            *([f"hop: {h}", f"{p50:.2f}", f"{p99:.2f}"] for h, (p50, p99) in run.hops.items()),
            ["raw zenoh round trip (same machine, same load)", f"{run.rtt_p50_ms:.2f}",
             f"{run.rtt_p99_ms:.2f}"],
            ["raw zenoh one way (half the round trip)", f"{run.rtt_p50_ms / 2:.2f}",
             f"{run.rtt_p99_ms / 2:.2f}"],
        ]),
        "",
        f"end to end / raw round trip (p50): {run.e2e_p50_ms / run.rtt_p50_ms:.1f}x; "
        f"/ four raw one-way hops (arm -> sensor -> predictor -> controller -> arm): "
        f"p50 {run.e2e_p50_ms / (4 * run.one_way_p50_ms):.1f}x, "
        f"p99 {run.e2e_p99_ms / (2 * run.rtt_p99_ms):.1f}x",
        f"arm: {run.caught_up} frames stepped back to back to catch up, {run.lost} frames of "
        f"time lost to stalls, {run.late_cmds} frames stepped without their own command",
        f"superseded (a newer message was already there): {sup}",
        f"watchdog: {run.safe_commands} safe commands",
    ])  # fmt: skip


def run_bench(args: argparse.Namespace) -> int:
    from slipguard.tools.demo import prepare

    if args.seconds <= 0:
        raise UserError("--seconds must be > 0")
    print(report(measure(prepare(args.out), args.seconds)))
    return 0


def add_parser(bsub: argparse._SubParsersAction) -> None:
    """`slipguard bench realtime` (registered by slipguard.experiments.bench)."""
    p = bsub.add_parser(
        "realtime",
        help="the real-time loop: rate held, end-to-end latency against raw zenoh",
        description=" ".join(__doc__.split("\n\n", 1)[1].split()),
    )
    p.add_argument("--seconds", type=float, default=60.0, help="trial length (default 60)")
    p.add_argument("--out", type=Path, default=Path("runs/demo"),
                   help="the demo's dataset and models (made once; default runs/demo)")  # fmt: skip
    p.set_defaults(run=run_bench)
