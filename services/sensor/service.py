"""`slipguard sensor`: BioTac frames on `<prefix>/sensor/<finger>/frame` (docs/design.md §4).

Sources:
- sim (default): each ContactState of the arm stand-in becomes one frame of the BioTac model;
  a TrialSpec query on `<prefix>/sensor/trial` starts a trial's sensor (seeded noise).
- replay: frames of a dataset trial, the real recordings or an .mcap file, at `rate_hz`
  (100 by default, 0 = as fast as possible), optionally looping; `--replay PATH` alone implies
  it. The replay starts once a frame subscriber is there (frames put to nobody are lost).
- driver: a lab's FrameDriver class (`driver = "module:Class"`, sensor/hardware.py), read on a
  thread; ros2: the frames of `slipguard ros2-bridge` (`<prefix>/bridge/<finger>/frame`). Both
  are checked: late and duplicated frames dropped, skipped seqs counted, stalls reported. Out
  of a trial the frames keep the driver's seq; a TrialSpec query on `<prefix>/sensor/trial`
  puts them on the arm's frame clock (its ArmState seq, `TrialClock`) and tares them anew
  until the trial's result: the finger must be out of contact when a trial starts.
Every way the first `rest_frames` frames are averaged into the rest baseline, published once
on `<prefix>/sensor/<finger>/baseline` and answered there as a queryable (a restarted
predictor asks for it).
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import replace
from pathlib import Path

import msgspec

from slipguard.bus.service_main import add_service_parser, run_service, service_main, stack_config
from slipguard.bus.shell import QueryRequest, ServiceShell
from slipguard.config.files import ConfigError
from slipguard.config.stack import LOCKSTEP_INBOX, REALTIME_INBOX, SENSOR_SOURCES, StackConfig
from slipguard.messages import (
    ArmState,
    BioTacFrame,
    ContactState,
    SensorBaseline,
    TrialResult,
    TrialSpec,
    decode,
)
from slipguard.sensor.core import RestTare
from slipguard.sensor.factory import sensor_core
from slipguard.sensor.hardware import DriverReader, FrameStream, TrialClock, load_driver

log = logging.getLogger("slipguard.sensor")
REPLAY_BATCH = 50  # frames published per loop pass when replaying as fast as possible


class SensorService:
    """The sensor's shell: contact (sim) or a file (replay) in, frames and the baseline out."""

    def __init__(self, shell: ServiceShell, config: StackConfig) -> None:
        self.shell, self.config = shell, config.sensor
        keys, finger = shell.keys, self.config.finger
        self.key_frame, self.key_baseline = keys.frame(finger), keys.baseline(finger)
        self.baseline: SensorBaseline | None = None
        self.core = None
        self.started = False  # has the trial's frame 0 arrived (contacts before it are stale)
        self.run = 0  # the trial attempt (TrialSpec.run) the baseline belongs to
        self.probe = None  # replay: a publisher that tells when a frame subscriber appears
        shell.queryable(self.key_baseline, self.on_baseline_query)
        self.reader: DriverReader | None = None
        self.clock: TrialClock | None = None  # streaming a driver: the running trial's clock
        if self.config.source == "sim":
            # every contact is one frame of the stream, in either clock: the features downstream
            # need them all, and a frame costs far less than a period, so a stall drains fast
            shell.subscribe(
                keys.arm_contact(), ContactState, self.on_contact, capacity=LOCKSTEP_INBOX
            )
            shell.queryable(keys.trial("sensor"), self.on_trial)
        elif self.config.source == "replay":
            self.start_replay()
        else:
            self.start_stream(keys.bridge_frame(finger))
            shell.queryable(keys.trial("sensor"), self.on_trial)
            shell.subscribe(keys.arm_state(), ArmState, self.on_arm, capacity=REALTIME_INBOX)
            shell.subscribe(keys.trial_result(), TrialResult, self.on_result)

    # --- sim ----------------------------------------------------------------------------------
    def on_trial(self, req: QueryRequest) -> TrialSpec:
        """A new trial: a fresh simulated sensor seeded for it (or, streaming a driver, its
        frames on the arm's clock), no baseline until its rest."""
        if req.payload is None:
            raise ValueError("a trial query needs a TrialSpec payload")
        spec = decode(TrialSpec, req.payload)
        c = self.config
        if c.source == "sim":
            self.core = sensor_core(spec, c.sensor_seed, rest_frames=c.rest_frames)
        else:
            self.clock = TrialClock(c.rest_frames)
        self.baseline, self.started, self.run = None, False, spec.run
        self.shell.state["trial"] = str(spec.trial)
        return spec

    def on_contact(self, contact: ContactState) -> None:
        if self.core is None:
            return  # no trial yet: contact without a sensor to feel it
        if not self.started and contact.seq != 0:  # a previous attempt's, still in flight
            self.shell.count_late(self.shell.keys.arm_contact())
            return
        self.started = True
        for msg in self.core.on_contact(contact):
            if isinstance(msg, SensorBaseline):
                self.publish_baseline(msg)
            else:
                self.shell.publish(self.key_frame, msg)

    def publish_baseline(self, baseline: SensorBaseline) -> None:
        """Publish (and keep, for the queryable) the baseline, stamped with the trial attempt:
        what is tared with it can be told from a previous attempt's messages still in flight."""
        baseline = msgspec.structs.replace(baseline, run=self.run)
        self.baseline = baseline
        self.shell.publish(self.key_baseline, baseline)

    def on_baseline_query(self, _req: QueryRequest) -> SensorBaseline | None:
        """The current baseline; no reply before the rest frames are in."""
        return self.baseline

    # --- driver, ros2 -------------------------------------------------------------------------
    def start_stream(self, bridge_key: str) -> None:
        """Frames of a lab's driver (read on a thread) or of the ROS 2 bridge, checked."""
        c = self.config
        self.stream = FrameStream(c.rest_frames, c.stall_ms)
        if c.source == "ros2":
            self.shell.subscribe(bridge_key, BioTacFrame, self.on_driver_frame,
                                 capacity=REALTIME_INBOX)  # fmt: skip
        else:
            push = self.shell.feed("driver", self.on_driver_frame, capacity=REALTIME_INBOX)
            self.reader = DriverReader(load_driver(c.driver, c.driver_options), push)
        self.shell.every(c.stall_ms / 4e3, self.check_stall, name="driver-stall")
        self.shell.state["driver"] = "waiting"

    def on_arm(self, state: ArmState) -> None:
        if self.clock is not None:
            self.clock.on_arm(state.seq)

    def on_result(self, result: TrialResult) -> None:
        """The trial ended: frames go back to the driver's own seq."""
        if self.clock is not None and result.run == self.run:
            self.shell.state["ahead"] = str(self.clock.ahead)
            self.clock = None
            self.shell.state["trial"] = "-"

    def on_driver_frame(self, frame: BioTacFrame) -> None:
        try:  # a lab's driver builds frames in code: every constraint checked here, once
            frame = msgspec.convert(msgspec.to_builtins(frame), BioTacFrame)
        except (msgspec.ValidationError, TypeError, ValueError) as err:
            self.shell.reject(self.key_frame, f"driver frame rejected: {err}")
            return
        before = replace(self.stream.counts)
        for msg in self.stream.on_frame(frame, time.monotonic_ns()):
            if self.clock is None:
                self.publish_stream(msg)
            elif isinstance(msg, BioTacFrame):
                for trial_msg in self.clock.on_frame(msg):
                    self.publish_stream(trial_msg)
        counts = self.stream.counts
        if counts.late > before.late:
            self.shell.count_late(self.key_frame)
        if counts.lost > before.lost:
            self.shell.counters.add(self.key_frame, "dropped", counts.lost - before.lost)
            log.warning("driver skipped %d frame(s) before seq %d", counts.lost - before.lost,
                        frame.seq)  # fmt: skip
        self._show_stream()

    def publish_stream(self, msg: BioTacFrame | SensorBaseline) -> None:
        if isinstance(msg, SensorBaseline):
            self.publish_baseline(msg)
        else:
            self.shell.publish(self.key_frame, msg)

    def check_stall(self) -> None:
        was = self.stream.stalled
        if self.stream.check(time.monotonic_ns()) and not was:
            log.warning("driver stalled: no frame for %g ms", self.config.stall_ms)
        if self.reader is not None and self.reader.error:
            self.shell.state["driver"] = f"failed: {self.reader.error}"[:200]
            return
        self._show_stream()

    def _show_stream(self) -> None:
        c, state = self.stream.counts, self.shell.state
        if c.taken:
            state["driver"] = "stalled" if self.stream.stalled else "streaming"
        state.update(taken=str(c.taken), late=str(c.late), lost=str(c.lost), stalls=str(c.stalls),
                     restarts=str(c.restarts))  # fmt: skip

    def close(self) -> None:
        if self.reader is not None:
            self.reader.close()

    # --- replay -------------------------------------------------------------------------------
    def start_replay(self) -> None:
        from slipguard.sensor.replay import open_replay

        c = self.config
        self.source = open_replay(Path(c.replay), c.trial or None)
        log.info("replaying %s (%d frames) at %s", self.source.name, self.source.n_frames,
                 f"{c.rate_hz:g} Hz" if c.rate_hz else "full speed")  # fmt: skip
        self.shell.state["replay"] = self.source.name
        self.tare = RestTare(c.rest_frames)  # once: a loop replays the same rest frames
        self.restart_replay()
        # Frames put while nobody subscribes are lost (all of them at full speed): the replay
        # starts once a frame subscriber matches this probe publisher.
        self.probe = self.shell.session.declare_publisher(self.key_frame)
        if c.rate_hz > 0:
            self.shell.every(1.0 / c.rate_hz, self.replay_tick, name=self.key_frame)
        else:
            self.shell.every(1e-3, self.replay_batch, name=self.key_frame)

    def subscribed(self) -> bool:
        """Is there a frame subscriber yet? Checked until the first one appears."""
        if self.probe is not None:
            if not self.probe.matching_status.matching:
                return False
            self.probe.undeclare()
            self.probe = None
            log.info("a frame subscriber is there: replay starts")
        return True

    def replay_tick(self) -> None:
        """One frame per timer period (`rate_hz`), once someone listens."""
        if self.subscribed():
            self.replay_one()

    def replay_batch(self) -> None:
        """As fast as possible: REPLAY_BATCH frames a pass, none after the replay ended."""
        if not self.subscribed():
            return
        for _ in range(REPLAY_BATCH):
            if self.shell.stopping:
                return
            self.replay_one()

    def restart_replay(self) -> None:
        """The frames from the first again (the baseline stays: same source, same rest)."""
        self.frames = iter(self.source)

    def replay_one(self) -> None:
        frame: BioTacFrame | None = next(self.frames, None)
        if frame is None:
            if not self.config.loop:
                log.info("replay finished")
                self.shell.stop()
                return
            self.restart_replay()
            frame = next(self.frames, None)
            if frame is None:
                return
        self.shell.publish(self.key_frame, frame)
        baseline = self.tare.push(frame)
        if baseline is not None:
            self.publish_baseline(baseline)


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard sensor`."""
    p = add_service_parser(
        sub,
        "sensor",
        help="publish BioTac frames: simulated from the arm's contact, or replayed",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--source", choices=SENSOR_SOURCES, help="frame source (default sim)")
    p.add_argument("--replay", help="replay: dataset dir, real recordings, Penn/slide file, .mcap")
    p.add_argument("--trial", help="replay: dataset trial id (default the first)")
    p.add_argument("--rate", type=float, dest="rate_hz", help="replay Hz (0 = as fast as possible)")
    p.add_argument("--loop", action="store_true", default=None, help="replay: start over at end")
    p.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    flags = {k: getattr(args, k) for k in ("source", "replay", "trial", "rate_hz", "loop")}
    if args.replay is not None:  # a replay path means the replay source
        if args.source == "sim":
            raise ConfigError(f"--replay {args.replay}: needs --source replay, not sim")
        flags["source"] = "replay"
    return run_service(args, stack_config(args, "sensor", **flags), SensorService)


if __name__ == "__main__":
    raise SystemExit(service_main(add_subcommand))
