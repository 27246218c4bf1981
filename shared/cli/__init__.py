"""The `slipguard` command: one entry point, one subcommand per job, registered lazily.

The table below names each command's module and its one-line help. `slipguard --help`, a typo
or an unknown command import none of them (no scikit-learn, onnxruntime, pybullet or zenoh);
`slipguard COMMAND ...` imports only COMMAND's module, whose `add_subcommand(sub)` defines its
options and sets `run`. Errors a user can fix are one line and exit 2 (slipguard.errors).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from slipguard.errors import run_cli
from slipguard.extras import MissingExtraError, need_extra

# command: (module defining add_subcommand, one-line help shown by `slipguard --help`)
COMMANDS: dict[str, tuple[str, str]] = {
    "collect": ("slipguard.cli.collect",
                "the paper's data collection (§3.2), simulated or on a running stack, written "
                "as a labelled dataset"),
    "realism": ("slipguard.cli.realism",
                "compare simulated trials with the real BioTac recordings (table + PNG)"),
    "import-real": ("slipguard.cli.import_real",
                    "convert the real recordings (Penn HDF5, BioTac-slide CSV) to a dataset "
                    "directory"),
    "train": ("slipguard.predictor.training.train",
              "train slip models and export them (ONNX + model card) to a registry"),
    "evaluate": ("slipguard.predictor.evaluation.run",
                 "offline evaluation of the slip predictors (paper §4.1-4.4) and its report"),
    "bench": ("slipguard.experiments.bench", "benchmarks of the served slip models"),
    "up": ("slipguard.stack.launcher",
           "start the stack on this machine as separate processes over zenoh"),
    "status": ("slipguard.tools.status", "list the live services and their health counters"),
    "echo": ("slipguard.tools.echo",
             "print the messages on a key expression, decoded by the key's message type"),
    "top": ("slipguard.tools.top",
            "the services of a running stack live: CPU, memory, message rates, drops, latency"),
    "hz": ("slipguard.tools.hz", "rate, jitter and gaps of the streams on a key expression"),
    "sensor": ("slipguard.sensor.service",
               "publish BioTac frames: simulated from the arm's contact, or replayed"),
    "predictor": ("slipguard.predictor.service",
                  "serve slip predictions from ONNX models, with hot swap"),
    "controller": ("slipguard.controller.service",
                   "run the eq. (11) grip stabilizer as a service, with its watchdog"),
    "arm": ("slipguard.arm.command",
            "run the arm as a service: the simulated PA-10 (pybullet), or a real arm (ros2)"),
    "ros2-bridge": ("slipguard.ros2.service",
                    "bridge a ROS 2 graph on rmw_zenoh (BioTacHand in, TwistStamped out) and "
                    "the bus"),
    "models": ("slipguard.tools.models",
               "list, inspect, hot-swap, roll back or remove the predictor's served models"),
    "secure": ("slipguard.bus.secure",
               "make the credentials and access control files of a lab's rig"),
    "record": ("slipguard.tools.record",
               "record streams of a running stack into an MCAP file (opens in Foxglove Studio)"),
    "view": ("slipguard.tools.view",
             "the running stack live in Foxglove (a Foxglove WebSocket server)"),
    "replay": ("slipguard.tools.replay",
               "play a recording's streams back onto the bus (recorded pace, faster, or "
               "stepped)"),
    "info": ("slipguard.tools.info",
             "channels, message counts, duration and time range of an MCAP recording"),
    "trial": ("slipguard.tools.trial",
              "run trials on a stack that is already up (up, compose) and print the results"),
    "demo": ("slipguard.tools.demo",
             "start the stack in simulation and run fixed-plane trials (prediction vs "
             "detection)"),
    "experiment": ("slipguard.cli.experiment",
                   "grip-stabilization campaigns on the simulated rig (§3.6 fixed plane)"),
    "report": ("slipguard.experiments.report",
               "one Markdown report of the stored campaigns next to the paper's findings"),
}  # fmt: skip


# the optional extras (slipguard.extras) a command needs beyond the core install
COMMAND_EXTRAS: dict[str, tuple[str, ...]] = {
    "realism": ("sim", "train", "data"), "train": ("train",),  # collect: in-process only
    "evaluate": ("train", "data"), "bench": ("sim", "train"), "demo": ("sim", "train"),
    "experiment": ("sim", "train", "data"), "report": ("data",),
}  # fmt: skip


def _command_of(argv: Sequence[str]) -> str | None:
    """The first word that is not an option (the command), if any."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The top-level parser: every command listed with its help; only the command named in
    `argv` (if it is one) gets its real options, from its module."""
    parser = argparse.ArgumentParser(
        prog="slipguard",
        description="Tactile slip prediction and grip stabilization (Veiga et al. 2018).",
        epilog="`slipguard COMMAND --help` explains each command's options.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = _command_of(argv)
    loaded: set[str] = set()
    if wanted in COMMANDS:
        for extra in COMMAND_EXTRAS.get(wanted, ()):
            need_extra(extra, f"slipguard {wanted}")
        module = importlib.import_module(COMMANDS[wanted][0])
        module.add_subcommand(sub)
        loaded = set(sub.choices)
    for name, (_, help_) in COMMANDS.items():
        if name not in loaded:
            sub.add_parser(name, help=help_, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """`slipguard ...`: parse, import only the command asked for, run it (exit code)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(argv)
    except MissingExtraError as err:
        print(f"slipguard: error: {err}", file=sys.stderr)
        return 2
    args, extra = parser.parse_known_args(argv)
    if extra:  # the command's own usage, not the top level's (`demo --trails 3`)
        _innermost(parser, argv).error(f"unrecognized arguments: {' '.join(extra)}")
    return run_cli(args.command, args.run, args)


def _innermost(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.ArgumentParser:
    """The deepest (sub)command parser `argv` names (`experiment plane`), to print its usage."""
    for word in argv:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if subs and word in subs[0].choices:
            parser = subs[0].choices[word]
    return parser


if __name__ == "__main__":
    sys.exit(main())
