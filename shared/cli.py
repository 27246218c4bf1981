"""The `slipguard` command: one entry point, one subcommand per job.

Each subcommand keeps its options few; longer settings live in a TOML file (`--config`).
Errors a user can fix (a wrong config key, a corrupt file) are printed as one line, exit 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from slipguard.config import ConfigError

USER_ERRORS = (ConfigError, ValueError, OSError)


def _add_collect(sub: argparse._SubParsersAction) -> None:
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
    p.set_defaults(run=_run_collect)


def _run_collect(args: argparse.Namespace) -> int:
    from slipguard.collect import collect
    from slipguard.config import QUICK_COLLECT, CollectConfig, load_config
    from slipguard.report import summary_table

    if args.quick and args.config:
        raise ConfigError("--quick and --config exclude each other")
    config = QUICK_COLLECT if args.quick else load_config(CollectConfig, args.config)
    start = time.perf_counter()
    manifest = collect(args.out, seed=args.seed, config=config, workers=args.workers)
    elapsed = time.perf_counter() - start
    print(summary_table(manifest))
    print(f"\n{len(manifest['trials'])} trials in {args.out} ({elapsed:.1f} s)")
    return 0


def _add_realism(sub: argparse._SubParsersAction) -> None:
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
    p.set_defaults(run=_run_realism)


def _run_realism(args: argparse.Namespace) -> int:
    import tempfile

    from slipguard.collect import collect
    from slipguard.config import QUICK_COLLECT
    from slipguard.dataset import load_dataset
    from slipguard.paths import real_data_dir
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


def _add_import(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "import-real",
        help="convert the real recordings (Penn HDF5, BioTac-slide CSV) to a dataset directory",
    )
    p.add_argument("--real", type=Path, help="recordings root (default: ../shared/data/real)")
    p.add_argument("--out", type=Path, required=True, help="dataset directory to write")
    p.set_defaults(run=_run_import)


def _run_import(args: argparse.Namespace) -> int:
    from slipguard.dataset import write_dataset
    from slipguard.paths import real_data_dir
    from slipguard.sensor.importers import import_real

    trials = import_real(args.real or real_data_dir())
    write_dataset(args.out, trials, source="real")
    print(f"{len(trials)} real trials written to {args.out}")
    return 0


# Subcommands defined next to the code they run (each module's `add_subcommand`), imported
# only when asked for, so that starting one service does not import every library.
EXTERNAL = {
    "train": "slipguard.predictor.train",
    "evaluate": "slipguard.predictor.evaluate",
    "bench": "slipguard.predictor.bench",
    "up": "slipguard.launcher",
    "status": "slipguard.ops",
    "echo": "slipguard.ops",
    "sensor": "slipguard.sensor.service",
    "predictor": "slipguard.predictor.service",
    "controller": "slipguard.controller.service",
    "arm": "slipguard.arm.service",
    "models": "slipguard.models_cli",
    "record": "slipguard.record",
    "demo": "slipguard.demo",
    "experiment": "slipguard.experiment_cli",
    "report": "slipguard.report_cli",
}


def _external_adders(argv: list[str]) -> list:
    import importlib

    wanted = [a for a in argv if not a.startswith("-")][:1]
    modules = [EXTERNAL[wanted[0]]] if wanted and wanted[0] in EXTERNAL else EXTERNAL.values()
    return [importlib.import_module(m).add_subcommand for m in dict.fromkeys(modules)]


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slipguard",
        description="Tactile slip prediction and grip stabilization (Veiga et al. 2018).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_collect, _add_realism, _add_import, *_external_adders(argv or [])):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(argv).parse_args(argv)
    try:
        return args.run(args)
    except USER_ERRORS as err:
        print(f"slipguard {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"slipguard {args.command}: interrupted; run again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
