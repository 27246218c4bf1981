"""The serving services on every Python the core install supports: the sensor, predictor and
controller run on each interpreter of `SLIPGUARD_SERVE_PYTHONS` (venvs with the core install
only, no pybullet: `.ci/run` makes one for Python 3.12 and 3.13 where it finds them), the
simulated arm on this one, and the lockstep trial is the in-process trial, frame for frame."""

import io
import os
import subprocess

import msgspec
import pytest
from stackutil import FOLLOWED, by_seq, without_latency

from slipguard.bus.keys import Keys
from slipguard.predictor.core import PredictorCore
from slipguard.predictor.runtime import load_registry
from slipguard.stack.bringup import stack_up
from slipguard.stack.driver import StackDriver
from slipguard.stack.launcher import Stack, plan_stack, slipguard_stack
from slipguard.stack.runner import run_trial
from slipguard.trials import plane_trial

pytestmark = pytest.mark.stack
PYTHONS = os.environ.get("SLIPGUARD_SERVE_PYTHONS", "").split()
NO_SIM = "import importlib.util, sys; assert importlib.util.find_spec('pybullet') is None; " \
         "print('%d.%d' % sys.version_info[:2])"  # fmt: skip


@pytest.mark.skipif(not PYTHONS, reason="SLIPGUARD_SERVE_PYTHONS names no interpreter "
                    "(.ci/run sets it to its Python 3.12 and 3.13 venvs)")  # fmt: skip
@pytest.mark.parametrize("python", PYTHONS)
def test_the_serving_services_on_another_python_give_the_in_process_trial(python, quick_registry):
    version = subprocess.run([python, "-c", NO_SIM], capture_output=True, text=True, check=True)
    assert version.stdout.strip() in ("3.11", "3.12", "3.13"), version.stdout
    spec = plane_trial(0, "box", FOLLOWED, seed=2, max_frames=300)
    want = run_trial(spec, PredictorCore(load_registry(quick_registry)))
    base = slipguard_stack(None, "lockstep", quick_registry)
    rows = [s if s.name == "arm" else msgspec.structs.replace(s, command=python)
            for s in base.service]  # fmt: skip
    plan = plan_stack(Stack(rows), prefix="slipguard/py" + version.stdout.strip().replace(".", ""))
    with stack_up(plan, out=io.StringIO()) as (_launcher, session):
        driver = StackDriver(session, Keys(plan.prefix), record="bus")
        try:
            got = driver.run(spec)
            trace = driver.trace
        finally:
            driver.close()
    assert msgspec.structs.replace(got, run=0) == msgspec.structs.replace(want.result, run=0)
    assert by_seq(trace.frames) == by_seq(want.frames)
    assert [msgspec.structs.replace(c, run=0) for c in by_seq(trace.commands)] == want.commands
    assert without_latency(trace.predictions) == without_latency(want.predictions)
