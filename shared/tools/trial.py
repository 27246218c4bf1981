"""`slipguard trial`: trials on a stack that is already up (`slipguard up`, deploy/compose).

Sends fixed-plane (§3.6) or partner (§3.7) trial specs to the running services, as `demo` and
the campaigns do on the stacks they start, and prints each result and the success table. The
same seed gives the same trial as in-process: a lab checks its deployed stack against the
simulation, or runs a slice of a campaign on it. Models default to every one the predictor
serves.

With --continuous, one run as a rig runs all day: the controller stabilizes whenever slip is
predicted in contact (no exit, no end of its own), a status line every --status-every seconds,
until --seconds have passed, the object fell, or Ctrl-C or SIGTERM (the arm is stopped and
brakes to zero).
On the simulated rig a partner moves the object against the finger (§3.7's scene).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

import msgspec

from slipguard.bus.keys import NOT_RUNNING, Keys
from slipguard.constants import FRAME_DT, NOVEL_OBJECT
from slipguard.errors import UserError
from slipguard.experiments.campaigns import trace_arrays
from slipguard.experiments.stats import exit_timing
from slipguard.messages import TrialResult, TrialSpec
from slipguard.stack.driver import StackDriver
from slipguard.tools.bus import add_tool_bus, tool_prefix, tool_session
from slipguard.tools.demo import DEMO_OBJECTS, success_table
from slipguard.tools.models import list_models
from slipguard.tools.status import service_health
from slipguard.trials import continuous_trial, partner_trial, plane_trial

TIMEOUT_S = 20.0  # the models query (the predictor answers between two frames)


def _objects(args: argparse.Namespace) -> list[str]:
    default = NOVEL_OBJECT if args.continuous else ",".join(DEMO_OBJECTS)
    return [o.strip() for o in (args.objects or default).split(",") if o.strip()]


def specs(args: argparse.Namespace, models: list[str]) -> list[TrialSpec]:
    """The trials asked for: every model x object x trial number, seeded from --seed."""
    make = partner_trial if args.scenario == "partner" else plane_trial
    settings = {"max_frames": args.max_frames} if args.max_frames else {}
    objects = _objects(args)
    jobs = [(m, o, k) for m in models for o in objects for k in range(args.trials or 1)]
    return [make(i, obj, model, seed=args.seed + k, **settings)
            for i, (model, obj, k) in enumerate(jobs)]  # fmt: skip


def _check_continuous(args: argparse.Namespace) -> None:
    """--continuous options that cannot apply, refused before connecting (one line)."""
    if args.seconds <= 0 or args.status_every <= 0:
        raise UserError("--seconds and --status-every must be positive")
    given = {"--scenario": args.scenario, "--max-frames": args.max_frames, "--out": args.out,
             "--trials": args.trials}  # fmt: skip
    if ignored := [flag for flag, value in given.items() if value]:
        raise UserError(f"--continuous runs one run: {', '.join(ignored)} do not apply")


def run(args: argparse.Namespace) -> int:
    if args.continuous:
        _check_continuous(args)
    keys = Keys(tool_prefix(args))
    with tool_session(args) as session:
        models = args.model or [c.name for c in list_models(session, keys, timeout=TIMEOUT_S)]
        if not models:
            raise UserError(f"the predictor on {keys.prefix} serves no model: nothing to follow")
        if args.continuous:
            return run_continuous(args, session, keys, models)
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


def run_continuous(args: argparse.Namespace, session, keys: Keys, models: list[str]) -> int:
    """One continuous run: status lines while it runs, Ctrl-C stops the arm, then a summary."""
    objects = _objects(args)
    if len(objects) != 1:
        raise UserError(f"a continuous run holds one object, not {len(objects)}: --objects X")
    if len(models) != 1:
        raise UserError(f"a continuous run follows one model; the predictor serves "
                        f"{', '.join(models)}: name it with --model")  # fmt: skip
    spec = continuous_trial(objects[0], models[0], seed=args.seed, seconds=args.seconds)
    driver = StackDriver(session, keys)
    result = None
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            spec, started = driver.start(spec), time.monotonic()
            print(f"continuous run: {spec.object}, {spec.model}, up to {args.seconds:g} s; "
                  f"Ctrl-C stops it", flush=True)  # fmt: skip
            while result is None:
                result = driver.poll(spec, args.status_every)
                if result is None:
                    print(_status_line(session, keys, started=started), flush=True)
        except KeyboardInterrupt:
            result = _stop(driver)
    finally:
        driver.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if result is None:
        return 1
    print(_status_line(session, keys, result.frames))
    print(f"ended: {result.end}; {'dropped' if result.dropped else 'held'} after "
          f"{result.frames * FRAME_DT:.1f} s ({result.frames} frames)")  # fmt: skip
    return 1 if result.dropped else 0


def _interrupt(_signum: int, _frame: object) -> None:
    """Ctrl-C or SIGTERM stop the run, even where SIGINT was inherited ignored (a script's
    background job)."""
    raise KeyboardInterrupt


def _stop(driver: StackDriver) -> TrialResult | None:
    """Ctrl-C: stop this run on the arm and wait for its result (None: the arm had not
    started it). A second Ctrl-C is ignored meanwhile: the arm must be stopped."""
    ignored = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        spec = driver.spec
        answer = driver.stop(spec.run)
        print(f"stopping: {answer}", flush=True)
        return None if answer.startswith(NOT_RUNNING) else driver.wait(spec, timeout_s=TIMEOUT_S)
    finally:
        for sig, handler in ignored.items():
            signal.signal(sig, handler)


def _status_line(session, keys: Keys, frames: int | None = None, started: float = 0.0) -> str:
    """Where the run is: its time (the simulated arm's frame; a real arm's: since `started`),
    the controller's mode and its stabilizations."""
    ctl, arm = service_health(session, keys, "controller"), service_health(session, keys, "arm")
    if frames is None:
        frame = arm.state.get("frame", "") if arm else ""
        seconds = int(frame) * FRAME_DT if frame.isdigit() else time.monotonic() - started
    else:
        seconds = frames * FRAME_DT
    state = ctl.state if ctl else {}
    return (f"{seconds:8.1f} s  mode {state.get('mode', '?')}, stabilized "
            f"{state.get('stabilizations', '0')} times")  # fmt: skip


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard trial`."""
    p = sub.add_parser("trial", help="run trials on a stack that is already up, print results",
                       description=__doc__.split("\n\n", 1)[1])  # fmt: skip
    add_tool_bus(p)
    p.add_argument("--scenario", choices=("plane", "partner"), help="default plane")
    p.add_argument("--objects", help=f"comma-separated objects (default: {','.join(DEMO_OBJECTS)}"
                   f"; continuous: {NOVEL_OBJECT})")  # fmt: skip
    p.add_argument("--model", action="append", help="model to follow, repeatable (default: all "
                   "the predictor serves)")  # fmt: skip
    p.add_argument("--trials", type=int, help="trials per object and model (default 1)")
    p.add_argument("--seed", type=int, default=0, help="first trial seed")
    p.add_argument("--max-frames", type=int, help="end each trial after this many frames")
    p.add_argument("--out", type=Path, help="write the TrialResults to this JSON file")
    g = p.add_argument_group("continuous run")
    g.add_argument("--continuous", action="store_true", help="one run that stabilizes whenever "
                   "slip is predicted, until --seconds, a drop or Ctrl-C")  # fmt: skip
    g.add_argument("--seconds", type=float, default=8 * 3600.0, help="end it after this long "
                   "(default: 8 h, a working day)")  # fmt: skip
    g.add_argument(
        "--status-every",
        type=float,
        default=10.0,
        metavar="S",
        help="print a status line every S seconds (default 10)",
    )
    p.set_defaults(run=run)
