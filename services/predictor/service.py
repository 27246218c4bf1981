"""`slipguard predictor`: slip predictions for every frame from the served ONNX models (issue 4).

It serves one finger, or every finger of a hand (`[predictor] fingers`, hand.py): each finger's
frames, baseline and features apart, the models shared. Each BioTac frame on
`<prefix>/sensor/<finger>/frame` is tared with the sensor's baseline and
pushed through every model (streamed features, §2.3; ONNX forests, one per horizon or feature);
each model's answer goes out on `<prefix>/predictor/<finger>/slip/<model>` with the frame's seq
and stamp and the latency from frame received to prediction published (real time: a frame
with a newer one already waiting is only added to the features' history, counted superseded).
The models of one feature answer in one onnxruntime call (fused.py); after a swap, rollback
or removal the changed feature is fused again in a thread beside the loop, and until then its
models answer one call each, with the same probabilities. Models are listed,
inspected, swapped and rolled back through `<prefix>/predictor/models[/<name>]` between two
frames. A TrialSpec on `<prefix>/predictor/trial` checks that the trial's model is served and
forgets the last trial's baseline; at start the predictor asks the sensor for its baseline.
"""

from __future__ import annotations

import argparse
import logging
import time
from concurrent.futures import Future, ThreadPoolExecutor
from functools import partial
from pathlib import Path

from msgspec.structs import replace

from slipguard.bus.service_main import add_service_parser, run_service, service_main, stack_config
from slipguard.bus.shell import QueryRequest, ServiceShell
from slipguard.config.stack import StackConfig, inbox_capacity
from slipguard.messages import BioTacFrame, MessageError, SensorBaseline, TrialSpec, decode
from slipguard.predictor.check_set import CheckSet
from slipguard.predictor.hand import HandCore
from slipguard.predictor.model_service import ModelService
from slipguard.predictor.models import RegistryError
from slipguard.predictor.runtime import Fusion, load_registry
from slipguard.predictor.signing import load_public_key

log = logging.getLogger("slipguard.predictor")
BASELINE_QUERY_S = 0.5


class PredictorService:
    """The predictor's shell around a HandCore (one finger, or every finger of a hand)."""

    def __init__(self, shell: ServiceShell, config: StackConfig) -> None:
        c = config.predictor
        self.shell, self.fingers = shell, c.hand
        self.registry, self.per_trial = Path(c.registry), c.serve == "trial"
        self.trusted = load_public_key(Path(c.trusted_key)) if c.trusted_key else None
        models = [] if self.per_trial else load_registry(self.registry, c.models or None,
                                                         self.trusted)  # fmt: skip
        if not self.per_trial and not models:  # serving nothing, the controller waits forever
            raise RegistryError(f"no model in the registry {c.registry} (is the models volume "
                                "mounted? `slipguard train --registry DIR` makes one)")  # fmt: skip
        check = CheckSet(Path(c.check_set), c.check_min_f1) if c.check_set else None
        self.core = HandCore(self.fingers, models, self.trusted, check, fuse=False)  # see refuse
        log.info("serving %s from %s to %s", ", ".join(self.core.names) or "no model",
                 c.registry, ", ".join(self.fingers))  # fmt: skip
        keys = shell.keys
        self.realtime = config.clock == "realtime"
        cap = inbox_capacity(config.clock)
        for finger in self.fingers:
            sensor = {
                keys.frame(finger): (BioTacFrame, partial(self.on_frame, finger)),
                keys.baseline(finger): (SensorBaseline, partial(self.on_baseline, finger)),
            }  # one subscription a finger: its baseline comes exactly between its frames
            shell.subscribe_ordered(keys.sensor(finger), sensor, capacity=cap)
        shell.queryable(keys.trial("predictor"), self.on_trial)
        ModelService(self.core).declare(shell)
        self._batch: list[tuple[str, BioTacFrame, int]] | None = None  # fingers of this tick
        self._sensor_keys = {f: keys.sensor(f) for f in self.fingers}
        self._slip_keys: dict[tuple[str, str], str] = {}
        self._fuser = ThreadPoolExecutor(1, thread_name_prefix="fuse")
        self._fusing: Future[Fusion] | None = None
        self._fused_generation: tuple | None = None
        self.refuse()  # starts fusing now; the first frames may still answer a call per model
        for finger in self.fingers:
            self.ask_baseline(finger)
        shell.state["models"] = ",".join(self.core.names)

    def ask_baseline(self, finger: str) -> None:
        """A (re)started predictor mid-trial: the sensor's current baseline, if it has one."""
        for reply in self.shell.query(self.shell.keys.baseline(finger), timeout=BASELINE_QUERY_S):
            if reply.ok and reply.payload is not None:
                try:
                    self.on_baseline(finger, decode(SensorBaseline, reply.payload))
                except MessageError as err:
                    log.warning("sensor baseline reply rejected: %s", err)

    def on_trial(self, req: QueryRequest) -> TrialSpec:
        if req.payload is None:
            raise ValueError("a trial query needs a TrialSpec payload")
        spec = decode(TrialSpec, req.payload)
        if self.per_trial and self.core.names != [spec.model]:
            self.core.serve_only(load_registry(self.registry, [spec.model], self.trusted))
            self.shell.state["models"] = spec.model
        if spec.model not in self.core.names:
            raise LookupError(f"model {spec.model!r} is not served ({', '.join(self.core.names)})")
        self.core.reset()
        self.shell.state["trial"] = str(spec.trial)
        return spec

    def on_baseline(self, finger: str, baseline: SensorBaseline) -> None:
        self.core.on_baseline(finger, baseline)

    def refuse(self) -> None:
        """At start and after a change of the served set, fuse its features off the loop (a
        restarted predictor answers before that is done); install the result here, between
        two frames (a run built for a set since changed is dropped)."""
        if self._fusing is None and self.core.generation == self._fused_generation:
            return  # the usual frame: nothing changed, nothing being fused
        if self._fusing is not None:
            if not self._fusing.done():
                return
            fusing, self._fusing = self._fusing, None
            try:
                self.core.adopt(fusing.result())
            except Exception as err:  # the models still answer, one call each
                log.warning("fusing the served models failed: %s", err)
        if self.core.generation != self._fused_generation:
            self._fused_generation = self.core.generation
            fusion = self.core.fusion()
            if fusion:
                self._fusing = self._fuser.submit(fusion.build)
        self.shell.state["fused"] = str(self.core.fused)

    def on_frame(self, finger: str, frame: BioTacFrame) -> None:
        """Predict this finger's frame with every model. Real time: if a newer message of that
        finger is already waiting, this frame only enters its features' history (counted
        superseded), so a predictor that fell behind answers the newest frame, not a backlog;
        and the frames already waiting from the hand's other fingers are answered with it, one
        inference call for them all (HandCore.on_frames)."""
        self.refuse()
        received = self.shell.received_ns
        lane = self._sensor_keys[finger]
        if self.realtime and self.core.has_baseline(finger) and self.shell.queued(lane):
            self.core.on_frame(finger, frame, infer=False)
            self.shell.counters.add(self.shell.keys.frame(finger), "superseded")
            return
        if self._batch is not None:  # delivered by the batch below: answered with it
            self._batch.append((finger, frame, received))
            return
        self._batch = [(finger, frame, received)]
        try:
            if self.realtime and len(self.fingers) > 1:
                self.shell.deliver_queued(k for f, k in self._sensor_keys.items() if f != finger)
        finally:
            batch, self._batch = self._batch, None
        answers = self.core.on_frames([(f, fr) for f, fr, _ in batch])
        for (f, _, received), predictions in zip(batch, answers, strict=True):
            for pred in predictions:
                latency = max(time.perf_counter_ns() - received, 0)
                self.shell.publish(self._slip_key(f, pred.model),
                                   replace(pred, latency_ns=latency))  # fmt: skip

    def _slip_key(self, finger: str, model: str) -> str:
        """`predictor/<finger>/slip/<model>`, built (and checked) once per pair."""
        key = self._slip_keys.get((finger, model))
        if key is None:
            key = self._slip_keys[finger, model] = self.shell.keys.slip(finger, model)
        return key


def add_subcommand(sub: argparse._SubParsersAction) -> None:
    """`slipguard predictor`."""
    p = add_service_parser(
        sub,
        "predictor",
        help="serve slip predictions from ONNX models, with hot swap",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--registry", help="model registry directory (default runs/models)")
    p.add_argument("--model", action="append", dest="models", help="serve only this, repeatable")
    p.add_argument(
        "--serve", choices=("all", "trial"), help="all models at once (default) or each trial's"
    )
    p.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    flags = {"registry": args.registry, "models": args.models, "serve": args.serve}
    return run_service(args, stack_config(args, "predictor", **flags), PredictorService)


if __name__ == "__main__":
    raise SystemExit(service_main(add_subcommand))
