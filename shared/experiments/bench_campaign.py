"""`slipguard bench campaign`: the cost of a campaign frame through the services against the
in-process baseline, on the same trials in the same process.

Runs a slice of the fixed-plane campaign in-process (a spawn pool) and through lockstep stacks
(each frame crosses the arm, sensor, predictor and controller processes and the recording
driver), checks that both store the same rows, and prints wall time per frame, the ratio, each
service's CPU per frame (from /proc: what the messaging costs where) and what the full
1,750-trial campaign would take at that rate.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from slipguard.errors import UserError
from slipguard.experiments.campaigns import (
    PlaneCampaign,
    PlannedTrial,
    plane_trials,
    run_in_process,
    run_lockstep,
)
from slipguard.experiments.store import ResultStore
from slipguard.markdown import md_table

FULL_CAMPAIGN_FRAMES = 1_358_910  # frames of the committed 1,750-trial campaign (docs/report)
SERVICES = ("arm", "sensor", "predictor", "controller")


@dataclass(frozen=True)
class Run:
    """One way of running the slice: wall time, frames, rows, CPU seconds per process kind."""

    label: str
    seconds: float
    frames: int
    rows: list[tuple]
    cpu_s: dict[str, float]

    @property
    def ms_per_frame(self) -> float:
        return self.seconds / self.frames * 1e3


def cpu_seconds(pid: int | str) -> float:
    """CPU seconds (user + system, every thread) process `pid` has used (/proc; OSError if
    it is gone)."""
    stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")


def _service_cpu() -> dict[int, tuple[str, float]]:
    """pid -> (service, CPU seconds so far) of the running slipguard service processes."""
    out: dict[int, tuple[str, float]] = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            cpu = cpu_seconds(pid)
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in args]
        name = next((w for w in words if w in SERVICES), None)
        if "slipguard" in words and name is not None:
            out[int(pid)] = (name, cpu)
    return out


class CpuSampler:
    """Samples the services' CPU twice a second while running (their processes end with the
    stacks, so the last sample of each stands for it: at most 0.5 s of CPU unseen)."""

    def __init__(self) -> None:
        self._last: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self) -> None:
        while not self._stop.wait(0.5):
            self._last.update(_service_cpu())

    def __enter__(self) -> CpuSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def by_service(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for name, cpu in self._last.values():
            out[name] = out.get(name, 0.0) + cpu
        return out


def _rows(store: ResultStore) -> list[tuple]:
    return sorted((r["trial"], r["dropped"], r["end"], r["frames"]) for r in store.rows())


def _run(label: str, todo: list[PlannedTrial], registry: Path, n: int, lockstep: bool) -> Run:
    store = ResultStore(Path(tempfile.mkdtemp(prefix="slipguard-bench-")) / label)
    start = time.perf_counter()
    cpu: dict[str, float] = {}
    if lockstep:
        with CpuSampler() as sampler:
            left = run_lockstep(todo, registry, store, stacks=n, progress=False)
        if left:  # a row labelled n stacks must have run on n stacks
            raise RuntimeError(f"{label}: a stack left mid-bench ({'; '.join(left)})")
        cpu = sampler.by_service()
    else:
        run_in_process(todo, registry, store, workers=n, progress=False)
    seconds = time.perf_counter() - start
    frames = sum(r["frames"] for r in store.rows())
    return Run(label, seconds, frames, _rows(store), cpu)


def bench_campaign(
    registry: Path, objects: list[str], trials: int, workers: int, stacks: list[int]
) -> tuple[Run, list[Run]]:
    """The first `trials` plane trials of `objects` whose model the registry holds, in-process
    and through the services, once for each number of local stacks in `stacks`."""
    planned = plane_trials(PlaneCampaign(objects=objects, trials=1))
    todo = [p for p in planned if (Path(registry) / p.spec.model).is_dir()][:trials]
    if not todo:
        raise UserError(f"{registry}: holds no model of a plane trial of {objects} "
                         "(train them with slipguard experiment plane)")  # fmt: skip
    base = _run("in-process", todo, registry, workers, lockstep=False)
    runs = [
        _run(f"lockstep, {n} stack" + "s" * (n > 1), todo, registry, n, lockstep=True)
        for n in stacks
    ]
    if any(base.rows != r.rows for r in runs):
        raise RuntimeError("lockstep and in-process rows differ: unlike runs compared")
    return base, runs


def report(base: Run, runs: list[Run], workers: int) -> str:
    """The benchmark's table (Markdown): wall time per frame of each way, its ratio to the
    in-process run and to the first lockstep run (scaling), the full-campaign estimate."""
    first = runs[0]
    rows = [[f"in-process ({workers} workers)", f"{base.seconds:.1f}",
             f"{base.ms_per_frame:.2f}", "1.00x", "-",
             f"{FULL_CAMPAIGN_FRAMES * base.ms_per_frame / 60e3:.0f}"]]  # fmt: skip
    for r in runs:
        rows.append([r.label, f"{r.seconds:.1f}", f"{r.ms_per_frame:.2f}",
                     f"{r.ms_per_frame / base.ms_per_frame:.2f}x",
                     f"{first.ms_per_frame / r.ms_per_frame:.2f}x",
                     f"{FULL_CAMPAIGN_FRAMES * r.ms_per_frame / 60e3:.0f}"])  # fmt: skip
    lines = [
        f"{len(base.rows)} plane trials, {base.frames} frames; identical rows every way",
        "",
        md_table(
            [
                "run",
                "wall s",
                "ms per frame",
                "/ in-process",
                f"speed-up / {first.label}",
                "full campaign's trials, min",
            ],
            rows,
        ),  # fmt: skip
    ]
    for r in runs:
        if r.cpu_s:
            per = ", ".join(f"{k} {v / r.frames * 1e3:.2f}" for k, v in r.cpu_s.items())
            lines.append(f"{r.label}: CPU per frame (ms, each service's processes): {per}")
    return "\n".join(lines)


def run_bench(args: argparse.Namespace) -> int:
    if args.trials < 1 or args.workers < 1 or min(args.stacks) < 1:
        raise UserError("--trials, --workers and --stacks must be >= 1")
    objects = [o.strip() for o in args.objects.split(",") if o.strip()]
    base, runs = bench_campaign(args.registry, objects, args.trials, args.workers, args.stacks)
    print(report(base, runs, args.workers))
    return 0


def _counts(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: stack counts like 1,2,3") from None


def add_parser(bsub: argparse._SubParsersAction) -> None:
    """`slipguard bench campaign` (registered by slipguard.experiments.bench)."""
    p = bsub.add_parser(
        "campaign",
        help="campaign cost per frame: through the services against in-process",
        description=" ".join(__doc__.split("\n\n", 1)[1].split()),
    )
    p.add_argument("--registry", type=Path, default=Path("runs/plane/models"),
                   help="the plane campaign's models (default runs/plane/models)")  # fmt: skip
    p.add_argument("--objects", default="tape", help="objects, comma-separated (default tape)")
    p.add_argument("--trials", type=int, default=12, help="trials timed (default 12)")
    p.add_argument("--workers", type=int, default=2, help="in-process workers (default 2)")
    p.add_argument("--stacks", type=_counts, default=[2],
                   help="lockstep stacks, or several runs: 1,2,3 (default 2)")  # fmt: skip
    p.set_defaults(run=run_bench)
