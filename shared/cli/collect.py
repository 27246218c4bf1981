"""`slipguard collect`: the paper's data collection (§3.2), labelled (§3.3): in-process on the
simulated rig, or with `--connect` through the services of a running stack (a lab's own arm)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from slipguard.config.files import ConfigError
from slipguard.extras import need_extra
from slipguard.tools.bus import add_tool_bus, tool_prefix, tool_session


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "collect",
        help="simulate the paper's data collection (§3.2) and write a labelled dataset",
        description=(
            "Runs the slip and static trials of paper §3.2 on the simulated PA-10 + BioTac rig, "
            "labels them as §3.3 and writes a dataset directory (manifest.json + trials/*.npz). "
            "An interrupted collection resumes when run again with the same arguments. "
            "With --connect the trials run through the services of a stack that is already up "
            "(`slipguard up`, deploy/compose, a real arm behind `slipguard ros2-bridge`): the "
            "controller runs the procedures, the arm moves, and the frames and arm states are "
            "recorded from the bus. On the simulated stack the same seed gives the same dataset "
            "as in-process; a real rig has no sliding-speed truth, so collect it with "
            'labels = "tangential" (or "paper") in --config.'
        ),
    )
    p.add_argument("--out", type=Path, required=True, help="dataset directory to write")
    p.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    p.add_argument("--quick", action="store_true", help="a small dataset for demos and tests")
    p.add_argument("--config", type=Path, help="TOML file with [collect] settings to change")
    p.add_argument("--workers", type=int, help="worker processes (default: all cores; "
                   "in-process only)")  # fmt: skip
    add_tool_bus(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from slipguard.config.files import QUICK_COLLECT, CollectConfig, load_config
    from slipguard.data.summary import summary_table
    from slipguard.experiments.collect import collect

    if args.quick and args.config:
        raise ConfigError("--quick and --config exclude each other")
    config = QUICK_COLLECT if args.quick else load_config(CollectConfig, args.config)
    start = time.perf_counter()
    if args.connect:
        manifest = _collect_on_stack(args, config)
    else:
        need_extra("sim", "slipguard collect (in-process; --connect runs on a stack)")
        manifest = collect(args.out, seed=args.seed, config=config, workers=args.workers)
    elapsed = time.perf_counter() - start
    print(summary_table(manifest))
    print(f"\n{len(manifest['trials'])} trials in {args.out} ({elapsed:.1f} s)")
    return 0


def _collect_on_stack(args: argparse.Namespace, config) -> dict:
    """The collection through the services on the bus `--connect` reaches."""
    from slipguard.bus.keys import Keys
    from slipguard.experiments.collect import collect
    from slipguard.stack.driver import StackDriver

    if args.workers is not None:
        raise ConfigError("--workers: a stack runs one trial at a time (not with --connect)")
    keys = Keys(tool_prefix(args))
    with tool_session(args) as session:
        driver = StackDriver(session, keys, record="controller", watch=True, contacts=True)
        try:
            return collect(args.out, seed=args.seed, config=config, driver=driver)
        finally:
            driver.close()
