"""Helpers for the multi-process stack tests: a small model registry and a running stack."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import msgspec
import zenoh

from slipguard.bus.config import zenoh_config
from slipguard.bus.keys import Keys
from slipguard.collect import collect
from slipguard.config import QUICK_COLLECT
from slipguard.driver import StackDriver
from slipguard.launcher import Launcher, Plan, plan_stack, slipguard_stack
from slipguard.predictor.export import TrainingData
from slipguard.predictor.models import Registry
from slipguard.predictor.train import QUICK_TRAIN, plan_jobs, train_to_registry

FOLLOWED = "delta-forest-t10-S2"  # a model QUICK_TRAIN makes
DETECTOR = "delta-forest-t00-S2"


def make_registry(root: Path) -> tuple[Path, Path]:
    """A quick dataset and the QUICK_TRAIN models trained on it: (dataset, registry)."""
    data_dir, registry = root / "dataset", root / "models"
    collect(data_dir, seed=0, config=QUICK_COLLECT, workers=2, progress=False)
    data = TrainingData(data_dir)
    train_to_registry(plan_jobs(QUICK_TRAIN, data.objects), data, Registry(registry), 0, 2)
    return data_dir, registry


@dataclass
class RunningStack:
    launcher: Launcher
    plan: Plan
    session: zenoh.Session
    driver: StackDriver
    out: io.StringIO

    @property
    def keys(self) -> Keys:
        return Keys(self.plan.prefix)

    def log(self) -> str:
        return self.out.getvalue()


@contextlib.contextmanager
def running_stack(
    registry: Path, clock: str = "lockstep", *, router: bool = False, config: Path | None = None
) -> Iterator[RunningStack]:
    """The four services as processes (peer mesh, or router + clients), and a driver session."""
    stack = slipguard_stack(config, clock, registry)
    plan = plan_stack(stack, prefix="slipguard/test", router=router)
    out = io.StringIO()
    launcher = Launcher(plan, out=out, grace_s=5.0)
    launcher.start()
    try:
        conf = zenoh_config("client", [], [plan.endpoint])
        with zenoh.open(conf) as session:
            sub = launcher.watch(session)
            launcher.wait_ready(60.0)
            driver = StackDriver(session, Keys(plan.prefix), record=True)
            try:
                yield RunningStack(launcher, plan, session, driver, out)
            finally:
                driver.close()
                sub.undeclare()
    finally:
        codes = launcher.stop()
        assert all(rc == 0 for rc in codes.values()), (codes, out.getvalue()[-3000:])


def without_latency(preds: list) -> dict:
    """Predictions keyed by (seq, model), latency zeroed (it is wall-clock measured)."""
    return {(p.seq, p.model): msgspec.structs.replace(p, latency_ns=0) for p in preds}


def by_seq(messages: list) -> list:
    return sorted(messages, key=lambda m: m.seq)
