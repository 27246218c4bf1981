"""`slipguard realism`: simulated trials next to the real BioTac recordings (table + plots)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "realism",
        help="compare simulated trials with the real BioTac recordings (table + PNG)",
        description=(
            "Computes the same per-channel statistics (rest noise, contact and sliding ranges) "
            "on a simulated dataset and on the real recordings in ../shared/data/real, and "
            "writes realism.md with trace plots like the paper's Fig. 3."
        ),
    )
    p.add_argument("--dataset", type=Path, help="simulated dataset (default: collect --quick)")
    p.add_argument("--real", type=Path, help="real recordings (default: ../shared/data/real)")
    p.add_argument("--out", type=Path, default=Path("runs/realism"), help="report directory")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import tempfile

    from slipguard.config.files import QUICK_COLLECT
    from slipguard.data.dataset import load_dataset
    from slipguard.data.paths import real_data_dir
    from slipguard.experiments.collect import collect
    from slipguard.sensor.importers import import_real
    from slipguard.sensor.realism import write_report

    if args.dataset is None:
        tmp = Path(tempfile.mkdtemp(prefix="slipguard-realism-"))
        collect(tmp, config=QUICK_COLLECT)
        args.dataset = tmp
    sim = load_dataset(args.dataset)
    real = import_real(args.real or real_data_dir())
    report = write_report(sim, real, args.out)
    print(report.read_text())
    print(f"\nreport: {report}")
    return 0
