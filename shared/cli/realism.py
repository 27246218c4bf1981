"""`slipguard realism`: simulated trials next to the real BioTac recordings, per real source, and
the sim-to-real check (models trained on the simulated data, run on the real recordings).

The change column compares with a baseline: `--baseline PATH` (a realism.json), by default the
committed `docs/report/realism/realism.json` of the checkout (or of the working directory);
without one the column is empty and a note says so. The sim-to-real check is on by default (a
user asking how real the rig is wants to know whether its models transfer; about a minute on
the quick dataset); `--no-sim-to-real` skips it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from slipguard.config.files import SIM_TO_REAL_COLLECTIONS, STABILIZATION_TARGET_PDC

BASELINE = Path("docs") / "report" / "realism" / "realism.json"


CHECKOUT = Path(__file__).resolve().parents[2]  # shared/cli/realism.py -> the checkout


def default_baseline() -> Path | None:
    """The committed realism.json of the checkout (this file's repo root), else of the cwd."""
    return next((b / BASELINE for b in (CHECKOUT, Path.cwd()) if (b / BASELINE).is_file()), None)


def shown(path: Path) -> str:
    """How the report names a baseline: relative to the checkout or the cwd when inside one,
    so a committed report carries no machine's paths."""
    for root in (CHECKOUT, Path.cwd()):
        if path.resolve().is_relative_to(root.resolve()):
            return str(path.resolve().relative_to(root.resolve()))
    return str(path)


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """Register `slipguard realism`."""
    p = sub.add_parser(
        "realism",
        help="compare simulated trials with the real BioTac recordings (table + PNG)",
        description=(
            "Computes the same per-channel statistics (rest noise, contact and sliding ranges) "
            "on a simulated dataset and on each source of real recordings in ../shared/data/real"
            ", with verdicts and the change since a baseline, then trains the default models on "
            "the simulated data and reports their false alarms and hits on the real recordings. "
            "Writes realism.md, realism.json, sim_to_real.json (and, over several training "
            "collections, sim_to_real_collections.json) and trace plots like Fig. 3."
        ),
    )
    p.add_argument(
        "--dataset",
        type=Path,
        help="simulated dataset (default: a quick collection at the real sources' loads)",
    )
    p.add_argument(
        "--train-dataset",
        type=Path,
        action="append",
        help="sim-to-real: a simulated dataset the models learn from; repeat it for the "
        "figures' spread over datasets (default: N collections, --collections, at the loads "
        "the served models of the demo and the campaigns learn, "
        f"{min(STABILIZATION_TARGET_PDC):g}-{max(STABILIZATION_TARGET_PDC):g} tared counts)",
    )
    p.add_argument(
        "--collections",
        type=_at_least_one,
        default=SIM_TO_REAL_COLLECTIONS,
        metavar="N",
        help="sim-to-real without --train-dataset or --models: the number of simulated "
        "collections (224 trials each, seeds 0..N-1) the models learn from in turn; the report "
        "adds their figures' median [min, max] (default %(default)s; each adds ~2-3 min)",
    )
    p.add_argument("--real", type=Path, help="real recordings (default: ../shared/data/real)")
    p.add_argument("--out", type=Path, default=Path("runs/realism"), help="report directory")
    p.add_argument(
        "--baseline",
        type=Path,
        help=f"previous realism.json (default: the checkout's {BASELINE}, if any)",
    )
    p.add_argument("--no-baseline", action="store_true", help="no change column")
    p.add_argument(
        "--no-sim-to-real",
        dest="sim_to_real",
        action="store_false",
        help="skip the sim-to-real check (no training)",
    )
    p.add_argument(
        "--models",
        type=Path,
        help="sim-to-real: apply this registry's models instead of training them",
    )
    p.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    p.add_argument("--n-jobs", type=int, default=2, help="training processes (default 2)")
    p.set_defaults(run=run)  # fmt: skip


def _at_least_one(text: str) -> int:
    """argparse type: an int >= 1 (checked before any work)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n}: must be at least 1")
    return n


def _baseline(args: argparse.Namespace) -> tuple[Path, dict] | None:
    """The baseline file and its payload, read once, before any work (a bad one fails there)."""
    from slipguard.sensor.realism import read_baseline

    if args.no_baseline:
        return None
    path = args.baseline or default_baseline()
    return None if path is None else (path, read_baseline(path))


def _sim_to_real(args: argparse.Namespace, real: list, tmp: Path) -> str:
    """The sim-to-real section (and sim_to_real.json; over several training collections also
    sim_to_real_collections.json, which a single one removes from the report directory)."""
    import json

    from slipguard.errors import UserError
    from slipguard.experiments import sim_to_real as s2r
    from slipguard.predictor.runtime import load_registry
    from slipguard.sensor.realism import json_safe

    loads, how = None, ""
    if args.models is not None:
        models = [load_registry(args.models)]
        if not models[0]:
            raise UserError(f"--models {args.models}: no models in that registry")
        names = [str(args.models)]
    else:
        if args.train_dataset:
            datasets, names = args.train_dataset, [str(d) for d in args.train_dataset]
        else:
            datasets = _collections(args.collections, tmp)
            names = [d.name for d in datasets]
            how = " (one collection's settings, other seeds: other rotations, speeds, directions)"
        loads = _loads(datasets[0])
        models = [s2r.train_models(d, seed=args.seed, n_jobs=args.n_jobs) for d in datasets]
    runs = [s2r.score_files(m, real) for m in models]
    args.out.mkdir(parents=True, exist_ok=True)
    payload = json_safe(s2r.payload(runs[0]))
    (args.out / "sim_to_real.json").write_text(json.dumps(payload, indent=1))
    per_run = args.out / "sim_to_real_collections.json"
    per_run.unlink(missing_ok=True)  # a previous report's, not this one's
    if len(runs) == 1:
        return s2r.sim_to_real_markdown(models[0], runs[0], loads)
    model_names = [m.name for m in models[0]]
    figures = json_safe(s2r.collections_payload(runs, model_names, names))
    per_run.write_text(json.dumps(figures, indent=1))
    spread = s2r.collection_markdown(runs, model_names, names, how)
    return s2r.sim_to_real_markdown(models[0], runs[0], loads, spread)


def _collections(n: int, tmp: Path) -> list[Path]:
    """`n` sim-to-real collections (seeds 0..n-1) for this report, removed with it."""
    from slipguard.config.files import SIM_TO_REAL_COLLECT
    from slipguard.experiments.collect import collect

    out = []
    for seed in range(n):
        out.append(tmp / f"sim-to-real-collect-seed{seed}")
        collect(out[-1], seed=seed, config=SIM_TO_REAL_COLLECT)
    return out


def _loads(dataset: Path) -> list[float] | None:
    """The target pressures a dataset was collected at (its manifest's), if it says."""
    from slipguard.data.dataset import read_manifest

    return read_manifest(dataset).get("config", {}).get("target_pdc")


def run(args: argparse.Namespace) -> int:
    """Write the report and print it."""
    import dataclasses
    import tempfile

    from slipguard.config.files import REALISM_COLLECTS
    from slipguard.data.dataset import load_dataset
    from slipguard.data.paths import real_data_dir
    from slipguard.experiments.collect import collect
    from slipguard.sensor.importers import import_real
    from slipguard.sensor.realism import COLLECTED_FOR, load_baselines, write_report

    baseline = _baseline(args)  # a bad baseline fails before any work
    with tempfile.TemporaryDirectory(prefix="slipguard-realism-") as tmp:
        if args.dataset is None:  # collected for this report, one per source, removed with it
            sim = []
            for source, config in REALISM_COLLECTS.items():
                collect(Path(tmp) / f"realism-{source}", config=config)
                sim += [dataclasses.replace(t, meta={**t.meta, COLLECTED_FOR: source})
                        for t in load_dataset(Path(tmp) / f"realism-{source}")]  # fmt: skip
        else:
            sim = load_dataset(args.dataset)
        real = import_real(args.real or real_data_dir())
        sources = sorted({str(t.meta.get("source")) for t in real})
        path, payload = baseline or (None, None)
        baselines = None if path is None else load_baselines(path, sources, payload)
        appendix = _sim_to_real(args, real, Path(tmp)) if args.sim_to_real else ""
        named = None if path is None else shown(path)
        report = write_report(sim, real, args.out, baselines, named, appendix)
    print(report.read_text())
    print(f"\nreport: {report}")
    if baseline is None:
        print("note: no baseline realism.json found: the change column is empty")
    return 0
