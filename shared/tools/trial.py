"""`slipguard trial`: trials on a stack that is already up (`slipguard up`, deploy/compose).

Sends fixed-plane (§3.6) or partner (§3.7) trial specs to the running services, as `demo` and
the campaigns do on the stacks they start, and prints each result and the success table. The
same seed gives the same trial as in-process: a lab checks its deployed stack against the
simulation, or runs a slice of a campaign on it. Models default to every one the predictor
serves.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import msgspec

from slipguard.bus.keys import Keys
from slipguard.errors import UserError
from slipguard.experiments.campaigns import trace_arrays
from slipguard.experiments.stats import exit_timing
from slipguard.messages import TrialSpec
from slipguard.stack.driver import StackDriver
from slipguard.tools.bus import add_tool_bus, tool_prefix, tool_session
from slipguard.tools.demo import DEMO_OBJECTS, success_table
from slipguard.tools.models import list_models
from slipguard.trials import partner_trial, plane_trial

TIMEOUT_S = 20.0  # the models query (the predictor answers between two frames)


def specs(args: argparse.Namespace, models: list[str]) -> list[TrialSpec]:
    """The trials asked for: every model x object x trial number, seeded from --seed."""
    make = plane_trial if args.scenario == "plane" else partner_trial
    settings = {"max_frames": args.max_frames} if args.max_frames else {}
    objects = [o.strip() for o in args.objects.split(",") if o.strip()]
    jobs = [(m, o, k) for m in models for o in objects for k in range(args.trials)]
    return [make(i, obj, model, seed=args.seed + k, **settings)
            for i, (model, obj, k) in enumerate(jobs)]  # fmt: skip


def run(args: argparse.Namespace) -> int:
    keys = Keys(tool_prefix(args))
    with tool_session(args) as session:
        models = args.model or [c.name for c in list_models(session, keys, timeout=TIMEOUT_S)]
        if not models:
            raise UserError(f"the predictor on {keys.prefix} serves no model: nothing to follow")
        driver = StackDriver(session, keys, record="controller")
        results, timings = [], []
        try:
            for spec in specs(args, models):
                result = driver.run(spec)
                results.append(result)
                timings.append(exit_timing(trace_arrays(driver.trace, spec.model)["mode"],
                                           result.slide_onset))  # fmt: skip
                print(f"trial {result.trial}: {result.object}, {result.model}: {result.end}, "
                      f"{'dropped' if result.dropped else 'held'} after {result.frames} frames",
                      flush=True)  # fmt: skip
        finally:
            driver.close()
    print()
    print(success_table(results, timings))
    if args.out:
        rows = [msgspec.to_builtins(r) for r in results]
        args.out.write_text(json.dumps(rows, indent=1) + "\n")
        print(f"\n{len(results)} results written to {args.out}", file=sys.stderr)
    return 0


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard trial`."""
    p = sub.add_parser("trial", help="run trials on a stack that is already up, print results",
                       description=__doc__.split("\n\n", 1)[1])  # fmt: skip
    add_tool_bus(p)
    p.add_argument("--scenario", choices=("plane", "partner"), default="plane")
    p.add_argument("--objects", default=",".join(DEMO_OBJECTS), help="comma-separated objects")
    p.add_argument("--model", action="append", help="model to follow, repeatable (default: all "
                   "the predictor serves)")  # fmt: skip
    p.add_argument("--trials", type=int, default=1, help="trials per object and model")
    p.add_argument("--seed", type=int, default=0, help="first trial seed")
    p.add_argument("--max-frames", type=int, help="end each trial after this many frames")
    p.add_argument("--out", type=Path, help="write the TrialResults to this JSON file")
    p.set_defaults(run=run)
