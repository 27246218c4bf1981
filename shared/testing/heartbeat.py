"""A trivial bus service: publishes rest-like BioTac frames at a fixed rate and counts frames.

It stands in for the real services when testing the launcher, the shell and the operator tools
(status, echo), and checks a lab network end to end: `python -m slipguard.testing.heartbeat --help`.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

from slipguard.bus.config import BusConfig, add_bus_arguments
from slipguard.bus.shell import ServiceShell
from slipguard.constants import N_ELECTRODES, PAC_PER_FRAME
from slipguard.messages import BioTacFrame

REST_ELECTRODE = 3000  # plausible rest counts; the values carry no meaning here
REST_PAC = 2000
REST_PDC = 2100
REST_TDC = 2500
REST_TAC = 2000


def rest_frame(seq: int, stamp_ns: int, sensor_id: str = "heartbeat") -> BioTacFrame:
    """A constant rest frame with a given sequence number and stamp."""
    return BioTacFrame(
        seq=seq,
        stamp_ns=stamp_ns,
        sensor_id=sensor_id,
        electrodes=[REST_ELECTRODE] * N_ELECTRODES,
        pac=[REST_PAC] * PAC_PER_FRAME,
        pdc=REST_PDC,
        tdc=REST_TDC,
        tac=REST_TAC,
    )


def build_parser() -> argparse.ArgumentParser:
    """Options: the bus options plus rate, finger and the key to listen on."""
    p = argparse.ArgumentParser(
        prog="python -m slipguard.testing.heartbeat",
        description="Publish rest BioTac frames on <prefix>/sensor/<finger>/frame at --rate Hz "
        "and count the frames received on --listen-to; answers <prefix>/<name>/health.",
    )
    add_bus_arguments(p, "heartbeat")
    p.add_argument("--rate", type=float, default=100.0, help="frames per second (0: none)")
    p.add_argument("--finger", help="finger chunk of the frame key (default: the name)")
    p.add_argument("--listen-to", metavar="KEYEXPR", help="frame key expression to count")
    p.add_argument("--duration", type=float, help="exit 0 after this many seconds")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the heartbeat service until SIGINT/SIGTERM (or --duration); exit code 0."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)
    bus = BusConfig.from_args(args)
    key = bus.keys.frame(args.finger or bus.name)
    with ServiceShell(bus) as shell:
        seq = 0

        def beat() -> None:
            nonlocal seq
            shell.publish(key, rest_frame(seq, time.time_ns(), bus.name))
            seq += 1

        if args.rate > 0:
            shell.every(1.0 / args.rate, beat, name=key)
        if args.listen_to:
            shell.subscribe(args.listen_to, BioTacFrame, lambda _frame: None)
        end = None if args.duration is None else time.monotonic() + args.duration
        shell.run(until=None if end is None else (lambda: time.monotonic() >= end))
    return 0


if __name__ == "__main__":
    sys.exit(main())
