"""`slipguard collect`: the paper's data collection (§3.2) on the simulated rig, labelled (§3.3)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from slipguard.config.files import ConfigError


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "collect",
        help="simulate the paper's data collection (§3.2) and write a labelled dataset",
        description=(
            "Runs the slip and static trials of paper §3.2 on the simulated PA-10 + BioTac rig, "
            "labels them as §3.3 and writes a dataset directory (manifest.json + trials/*.npz). "
            "An interrupted collection resumes when run again with the same arguments."
        ),
    )
    p.add_argument("--out", type=Path, required=True, help="dataset directory to write")
    p.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    p.add_argument("--quick", action="store_true", help="a small dataset for demos and tests")
    p.add_argument("--config", type=Path, help="TOML file with [collect] settings to change")
    p.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from slipguard.config.files import QUICK_COLLECT, CollectConfig, load_config
    from slipguard.data.summary import summary_table
    from slipguard.experiments.collect import collect

    if args.quick and args.config:
        raise ConfigError("--quick and --config exclude each other")
    config = QUICK_COLLECT if args.quick else load_config(CollectConfig, args.config)
    start = time.perf_counter()
    manifest = collect(args.out, seed=args.seed, config=config, workers=args.workers)
    elapsed = time.perf_counter() - start
    print(summary_table(manifest))
    print(f"\n{len(manifest['trials'])} trials in {args.out} ({elapsed:.1f} s)")
    return 0
