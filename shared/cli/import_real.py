"""`slipguard import-real`: the real recordings converted to the dataset format."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "import-real",
        help="convert the real recordings (Penn HDF5, BioTac-slide CSV) or a lab's own (rosbag2, "
        "CSV) to a dataset directory",
        description="Converts the real BioTac recordings to the dataset format (one .npz per "
        "trial and a manifest), read in place, never copied.",
    )
    p.add_argument(
        "--real",
        type=Path,
        help="the recordings' folder, its penn-haptics/ or biotac-slide/ folder, or one .h5 or "
        "*_bio.csv file (default: ../shared/data/real or $SLIPGUARD_REAL_DATA)",
    )
    p.add_argument("--out", type=Path, required=True, help="dataset directory to write")
    lab = p.add_argument_group("a lab's own recordings (instead of --real)")
    lab.add_argument(
        "--rosbag",
        type=Path,
        action="append",
        metavar="DIR",
        help="a rosbag2 (MCAP or sqlite3) with biotac_sensors/BioTacHand and, for "
        "labels, a geometry_msgs/PoseStamped end-effector topic; repeatable",
    )
    lab.add_argument("--biotac-topic", help="the BioTacHand topic (when a bag has several)")
    lab.add_argument("--pose-topic", help="the PoseStamped topic (when a bag has several)")
    lab.add_argument(
        "--csv",
        type=Path,
        action="append",
        metavar="FILE",
        help="a CSV: t, e1..e19, pac1..pac22, pdc, tdc, tac[, x, y, z]; repeatable",
    )
    lab.add_argument("--object", default="unknown", help="the object held in these recordings")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Import every recording first, then write: a bad file leaves --out as it was."""
    from slipguard.data.dataset import rectified_warning, write_dataset
    from slipguard.sensor.importers import import_real
    from slipguard.sensor.lab_recordings import import_lab_csv, import_rosbag

    if args.rosbag or args.csv:
        trials = [t for bag in args.rosbag or () for t in import_rosbag(
            bag, args.biotac_topic, args.pose_topic, args.object)]  # fmt: skip
        trials += [import_lab_csv(f, args.object) for f in args.csv or ()]
    else:
        trials = import_real(args.real)
    if note := rectified_warning(trials):
        print(f"slipguard import-real: {note}", file=sys.stderr)
    write_dataset(args.out, trials, source="real")
    print(f"{len(trials)} real trials written to {args.out}")
    return 0
