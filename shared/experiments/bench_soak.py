"""`slipguard bench soak`: the real-time stack for a set time under injected faults, and what
it cost: crashes, restarts, safe-mode entries, frames lost, memory growth.

The four services run as processes under the launcher (which restarts a service that dies);
a driver runs fixed-plane trials back to back while a fault thread, every `--every` seconds,
does one of: SIGKILL a service, pause one (SIGSTOP) for 0.5-2.5 s, flood one stream key with
`--fuzz` random or truncated payloads, or forge commands (refused by the arm). A crash is an
exit nobody caused; a trial that cannot start or gets no result is counted with its reason.
Numbers for the note, from this machine as it is loaded now: nothing here is asserted.
"""

from __future__ import annotations

import argparse
import collections
import io
import os
import re
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from slipguard.errors import UserError
from slipguard.markdown import md_table
from slipguard.tools.status import service_health

SERVICES = ("sensor", "predictor", "controller", "arm")
FAULTS = ("kill", "pause", "fuzz", "forge")


@dataclass
class SoakRun:
    """What one soak measured."""

    seconds: float
    trials: collections.Counter = field(default_factory=collections.Counter)  # end -> count
    faults: collections.Counter = field(default_factory=collections.Counter)  # fault -> count
    fuzzed: dict[str, int] = field(default_factory=dict)  # key -> payloads sent
    restarts: dict[str, int] = field(default_factory=dict)
    crashes: int = 0  # exits not caused by a kill of ours
    safe_entries: int = 0
    frames_lost: int = 0  # frames of time the arm skipped after stalls
    frames_late: int = 0  # frames the arm stepped back to back to catch up
    rss_mb: dict[str, tuple[float, float]] = field(default_factory=dict)  # start, end
    restarted_rss: set[str] = field(default_factory=set)


def rss_mb(pid: int) -> float:
    """Resident memory of a process (MB), or NaN if it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            kb = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
        return kb / 1024
    except (OSError, StopIteration):
        return float("nan")


def garbage(rng: np.random.Generator, n: int) -> list[bytes]:
    """`n` payloads: random bytes of random length, and truncated or bit-flipped msgpack."""
    from slipguard.messages import BioTacFrame, encode

    valid = encode(BioTacFrame(seq=1, stamp_ns=1, electrodes=[3000] * 19, pac=[2000] * 22,
                               pdc=2000, tdc=2000, tac=2000))  # fmt: skip
    out = []
    for i in range(n):
        if i % 3 == 0:
            out.append(rng.bytes(int(rng.integers(0, 300))))
        elif i % 3 == 1:
            out.append(valid[: int(rng.integers(0, len(valid)))])
        else:
            b = bytearray(valid)
            b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
            out.append(bytes(b))
    return out


class Faults:
    """The fault thread: one fault every `every` seconds until `stop`."""

    def __init__(self, launcher, session: zenoh.Session, keys, run: SoakRun, every: float,
                 fuzz: int, seed: int, kinds: tuple[str, ...] = FAULTS) -> None:  # fmt: skip
        self.launcher, self.session, self.keys, self.run = launcher, session, keys, run
        self.every, self.n_fuzz, self.kinds = every, fuzz, kinds
        self._fuzzes = 0
        self.rng = np.random.default_rng(seed)
        self.stop = threading.Event()
        self.streams = [keys.frame("index"), keys.baseline("index"), keys.arm_state(),
                        keys.arm_contact(), keys.slip("index", "fuzz"), keys.cmd("index"),
                        keys.trial_result()]  # fmt: skip

    def loop(self) -> None:
        k = 0
        while not self.stop.wait(self.every):
            fault = self.kinds[k % len(self.kinds)]
            k += 1
            getattr(self, fault)()
            self.run.faults[fault] += 1

    def _victim(self) -> int:
        """The pid of a service drawn at random."""
        return self.launcher.procs[SERVICES[int(self.rng.integers(len(SERVICES)))]].pid

    def kill(self) -> None:
        os.kill(self._victim(), signal.SIGKILL)

    def pause(self) -> None:
        pid = self._victim()
        os.kill(pid, signal.SIGSTOP)
        time.sleep(float(self.rng.uniform(0.5, 2.5)))
        os.kill(pid, signal.SIGCONT)

    def fuzz(self) -> None:
        key = self.streams[self._fuzzes % len(self.streams)]
        self._fuzzes += 1
        for payload in garbage(self.rng, self.n_fuzz):
            self.session.put(key, payload)
        self.run.fuzzed[key] = self.run.fuzzed.get(key, 0) + self.n_fuzz

    def forge(self) -> None:
        from slipguard.messages import VelocityCommand, encode

        for seq in range(200):
            self.session.put(self.keys.cmd("index"), encode(VelocityCommand(
                seq=seq, stamp_ns=0, linear=[0.0, 0.0, 5.0], mode="done")))  # fmt: skip


def soak(registry: Path, seconds: float, every: float, fuzz: int, seed: int = 0,
         kinds: tuple[str, ...] = FAULTS) -> SoakRun:  # fmt: skip
    """Trials back to back on a real-time stack for `seconds`, a fault of `kinds` (in turn)
    every `every` s."""
    from slipguard.bus.keys import Keys
    from slipguard.stack.bringup import stack_up
    from slipguard.stack.driver import StackDriver, TrialError
    from slipguard.stack.launcher import plan_stack, slipguard_stack
    from slipguard.tools.demo import PREDICTOR
    from slipguard.trials import plane_trial

    run = SoakRun(seconds)
    plan = plan_stack(slipguard_stack(clock="realtime", registry=registry), prefix="slipguard/soak")
    out = io.StringIO()
    with stack_up(plan, out=out, restarts=10**6) as (launcher, session):
        keys = Keys(plan.prefix)
        start_rss: dict[str, float] = {}  # after the first trial: warm (worlds, sessions built)
        first_pid: dict[str, int] = {}
        supervisor = threading.Thread(target=launcher.supervise, daemon=True)
        supervisor.start()
        faults = Faults(launcher, session, keys, run, every, fuzz, seed, kinds)
        thread = threading.Thread(target=faults.loop, daemon=True)
        thread.start()
        driver = StackDriver(session, keys)
        deadline, trial = time.monotonic() + seconds, 0
        while time.monotonic() < deadline:
            spec = plane_trial(trial, "box", PREDICTOR, seed=trial, max_frames=400)
            trial += 1
            try:
                run.trials[driver.run(spec, timeout_s=30.0).end.split(":")[0]] += 1
            except TrialError as err:
                run.trials["not run: " + _reason(str(err))] += 1
                time.sleep(0.5)
            if not start_rss:
                first_pid = {n: launcher.procs[n].pid for n in SERVICES}
                start_rss = {n: rss_mb(first_pid[n]) for n in SERVICES}
        faults.stop.set()
        thread.join(10)
        launcher.stop_requested = True
        supervisor.join(10)
        driver.close()
        arm = service_health(session, keys, "arm")
        if arm is not None:
            frames = arm.keys.get("arm/frames")
            run.frames_lost = frames.dropped if frames else 0
            run.frames_late = frames.late if frames else 0
        run.rss_mb = {n: (start_rss[n], rss_mb(launcher.procs[n].pid)) for n in SERVICES}
        run.restarted_rss = {n for n in SERVICES if launcher.procs[n].pid != first_pid[n]}
        run.restarts = dict(launcher.restarts)
    text = out.getvalue()
    exits = len(re.findall(r"exited with code", text))
    run.crashes = max(0, exits - run.faults["kill"])
    run.safe_entries = len(re.findall(r"safe mode \(", text))
    return run


def _reason(message: str) -> str:
    return re.sub(r"trial \d+: ", "", message).split(" (")[0][:60]


def report(run: SoakRun) -> str:
    """The soak's tables (Markdown)."""
    growth = [
        [n, f"{a:.0f}", f"{b:.0f}", "restarted (a new process)" if n in run.restarted_rss
         else f"{b - a:+.0f}"]
        for n, (a, b) in run.rss_mb.items()
    ]  # fmt: skip
    trials = sum(run.trials.values())
    fuzzed = ", ".join(f"{_short(k)} {v}" for k, v in run.fuzzed.items())
    return "\n".join([
        f"soak: {run.seconds:.0f} s, {trials} trials, faults: "
        + ", ".join(f"{k} {v}" for k, v in run.faults.items()),
        f"fuzz: {sum(run.fuzzed.values())} payloads on {len(run.fuzzed)} keys ({fuzzed})",
        "",
        md_table(["trial ended", "count"], sorted(run.trials.items())),
        "",
        f"crashes (exits nobody caused): {run.crashes}; restarts: "
        + (", ".join(f"{k} {v}" for k, v in run.restarts.items()) or "none"),
        f"safe-mode entries: {run.safe_entries}; arm frames lost to stalls: {run.frames_lost}, "
        f"stepped late to catch up: {run.frames_late}",
        "",
        md_table(["service", "RSS after the first trial MB", "at end MB", "growth MB"], growth),
    ])  # fmt: skip


def _short(key: str) -> str:
    """A key without its prefix (the last three chunks at most)."""
    return "/".join(key.split("/")[-3:])


def run_bench(args: argparse.Namespace) -> int:
    from slipguard.tools.demo import prepare

    kinds = tuple(k.strip() for k in args.faults.split(",") if k.strip())
    if not kinds or any(k not in FAULTS for k in kinds):
        raise UserError(f"--faults {args.faults!r}: a comma list of {', '.join(FAULTS)}")
    if args.seconds <= 0 or args.every <= 0 or args.fuzz < 1:
        raise UserError("--seconds and --every must be > 0, --fuzz >= 1")
    run = soak(prepare(args.out), args.seconds, args.every, args.fuzz, args.seed, kinds)
    print(report(run))
    return 0


def add_parser(bsub: argparse._SubParsersAction) -> None:
    """`slipguard bench soak` (registered by slipguard.experiments.bench)."""
    p = bsub.add_parser(
        "soak",
        help="the real-time stack under kills, stops, floods and fuzz: what it cost",
        description=" ".join(__doc__.split("\n\n", 1)[1].split()),
    )
    p.add_argument("--seconds", type=float, default=300.0, help="soak length (default 300)")
    p.add_argument("--every", type=float, default=4.0, help="seconds between faults (default 4)")
    p.add_argument("--fuzz", type=int, default=10_000,
                   help="payloads per fuzz fault on one key (default 10000)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="the faults' random seed")
    p.add_argument("--faults", default=",".join(FAULTS),
                   help=f"which faults, in turn (default {','.join(FAULTS)}; without kill the "
                   "memory growth of long-lived processes shows)")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("runs/demo"),
                   help="the demo's dataset and models (made once; default runs/demo)")  # fmt: skip
    p.set_defaults(run=run_bench)
