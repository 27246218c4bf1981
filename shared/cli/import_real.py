"""`slipguard import-real`: the real recordings converted to the dataset format."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "import-real",
        help="convert the real recordings (Penn HDF5, BioTac-slide CSV) to a dataset directory",
    )
    p.add_argument("--real", type=Path, help="recordings root (default: ../shared/data/real)")
    p.add_argument("--out", type=Path, required=True, help="dataset directory to write")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from slipguard.data.dataset import write_dataset
    from slipguard.data.paths import real_data_dir
    from slipguard.sensor.importers import import_real

    trials = import_real(args.real or real_data_dir())
    write_dataset(args.out, trials, source="real")
    print(f"{len(trials)} real trials written to {args.out}")
    return 0
