"""`slipguard demo`: the whole system in one command (README).

Collects a small simulated dataset and trains two slip models on it (once; both are kept in
`--out`), starts the four services as processes over zenoh, runs fixed-plane trials (§3.6)
with the predictor (tau_f = 10 frames, 100 ms ahead) and with the detector (tau_f = 0) steering
the controller, prints the success table with each controller's timing (how soon after the exit
it pressed, and how far ahead of the skin's true sliding) and stops the stack.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from slipguard.bus.keys import Keys, prefix_for
from slipguard.config.files import CollectConfig
from slipguard.errors import UserError
from slipguard.experiments.campaigns import trace_arrays
from slipguard.experiments.stats import ExitTiming, exit_timing
from slipguard.markdown import md_table
from slipguard.messages import RigPhysics, TrialResult
from slipguard.stack.bringup import stack_up
from slipguard.stack.driver import StackDriver
from slipguard.stack.launcher import plan_stack, slipguard_stack
from slipguard.trials import plane_trial

PREDICTOR = "delta-forest-t10-S2"  # slipguard train --quick makes both
DETECTOR = "delta-forest-t00-S2"
DEMO_OBJECTS = ("box", "tape", "ball")  # the objects of `collect --quick`
# Trials per object and model: at 2 (6 a controller) the table ranked the two by chance (the
# demo's models, in process over 10 a object: prediction held 16/30, detection 3/30); at 5
# through the stack 5/15 against 2/15, in ~3 min once the models exist.
DEMO_TRIALS = 5


def prepare(out: Path, collection: CollectConfig | None = None) -> Path:
    """The demo's model registry, made the first time from a dataset collected in `out` with
    `collection` (default DEMO_COLLECT: the quick objects at the campaigns' loads)."""
    from slipguard.config.files import DEMO_COLLECT
    from slipguard.experiments.collect import collect
    from slipguard.predictor.models import Registry
    from slipguard.predictor.training.export import TrainingData
    from slipguard.predictor.training.train import QUICK_TRAIN, plan_jobs, train_to_registry

    registry, collection = out / "models", collection or DEMO_COLLECT
    if {PREDICTOR, DETECTOR} <= set(Registry(registry).names()):
        _check_rig(out / "dataset", collection.physics)
        return registry
    print(f"demo: collecting a small dataset and training two models in {out} (once)")
    collect(out / "dataset", seed=0, config=collection)
    data = TrainingData(out / "dataset")
    train_to_registry(plan_jobs(QUICK_TRAIN, data.objects), data, Registry(registry), 0, 2)
    return registry


def _check_rig(dataset: Path, physics: RigPhysics) -> None:
    """UserError when the kept models learned another rig than the one the demo runs (a
    `runs/demo` made before the default rig changed): their trials would test the wrong sensor."""
    from slipguard.experiments.collect import dataset_physics
    from slipguard.experiments.report import rig_name

    stored = dataset_physics(dataset)
    if stored != physics:
        raise UserError(
            f"{dataset.parent}: its models were trained on another rig ({rig_name(stored)}) "
            f"than the demo runs ({rig_name(physics)}); delete it or pass another --out"
        )


def success_table(results: list[TrialResult], timings: list[ExitTiming]) -> str:
    """Markdown: per model and object, trials held (not dropped) out of trials run, and the
    closed-loop timing: frames from the exit to the first slip said, and its lead on the true
    onset of sliding (medians over the trials that have them)."""
    cells: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for r, t in zip(results, timings, strict=True):
        cells[r.model][r.object].append((not r.dropped, t))
    rows = []
    for model, per_object in cells.items():
        role = "prediction, 100 ms" if model == PREDICTOR else "detection"
        every = [c for cs in per_object.values() for c in cs]
        for obj, cs in [*per_object.items(), ("all", every)]:
            held = sum(h for h, _ in cs)
            rows.append([f"{model} ({role})", obj, f"{held} / {len(cs)}",
                         f"{held / len(cs):.0%}", _median([t.response for _, t in cs]),
                         _median([t.lead for _, t in cs])])  # fmt: skip
    header = ["controller follows", "object", "held / trials", "success",
              "exit to slip said (frames)", "lead on sliding (frames)"]  # fmt: skip
    return md_table(header, rows)


def _median(values: list[int | None]) -> str:
    got = [v for v in values if v is not None]
    return f"{round(float(np.median(got))):+d} (n={len(got)})" if got else "-"


def run_demo(args: argparse.Namespace) -> int:
    registry = prepare(args.out)
    objects = [o.strip() for o in args.objects.split(",") if o.strip()]
    plan = plan_stack(
        slipguard_stack(clock=args.clock, registry=registry),
        prefix=prefix_for("demo"),
        router=args.router,
    )
    results: list[TrialResult] = []
    timings: list[ExitTiming] = []
    with open(args.out / "stack.log", "w") as log, stack_up(plan, out=log) as (launcher, session):
        print(f"demo: stack up ({len(plan.nodes)} processes), endpoint {plan.endpoint}")
        driver = StackDriver(session, Keys(plan.prefix), record="controller")
        jobs = [(m, o, k) for m in (PREDICTOR, DETECTOR) for o in objects
                for k in range(args.trials)]  # fmt: skip
        for i, (model, obj, k) in enumerate(tqdm(jobs, desc="trials", unit="trial")):
            results.append(driver.run(plane_trial(i, obj, model, seed=args.seed + k)))
            modes = trace_arrays(driver.trace, model)["mode"]
            timings.append(exit_timing(modes, results[-1].slide_onset))
        driver.close()
    codes = launcher.codes
    print()
    print(success_table(results, timings))
    print(
        "\nexit to slip said: frames from the start of the exit to the controller's first "
        "press; lead on sliding: frames from that press to the skin's first sliding "
        "(positive: before it slid; from the arm's ground truth)."
    )
    ends = defaultdict(int)
    for r in results:
        ends[r.end.split(":")[0]] += 1
    print(f"\n{len(results)} trials ({dict(ends)}); stack log: {args.out / 'stack.log'}")
    return 0 if all(rc == 0 for rc in codes.values()) else 1


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard demo`."""
    p = sub.add_parser(
        "demo",
        help="start the stack in simulation and run fixed-plane trials (prediction vs detection)",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="dataset, models, log")
    p.add_argument("--objects", default=",".join(DEMO_OBJECTS), help="comma-separated objects")
    p.add_argument("--trials", type=int, default=DEMO_TRIALS, help="trials per object and model")
    p.add_argument("--seed", type=int, default=0, help="first trial seed")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--router", action="store_true", help="a zenoh router, services as clients")
    p.set_defaults(run=run_demo)


if __name__ == "__main__":
    from slipguard.cli import main

    sys.exit(main(["demo", *sys.argv[1:]]))
