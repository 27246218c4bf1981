"""`slipguard trial` on a stack that is already up: the same trial as in-process, printed."""

import json
import subprocess
import sys

import msgspec
import pytest
from msgspec.structs import replace
from stackutil import FOLLOWED, running_stack

from slipguard.messages import TrialResult
from slipguard.predictor.core import PredictorCore
from slipguard.predictor.runtime import load_registry
from slipguard.stack.runner import run_trial
from slipguard.trials import plane_trial

pytestmark = pytest.mark.stack


def test_the_trial_command_runs_the_in_process_trial_on_a_running_stack(quick_registry, tmp_path):
    spec = plane_trial(0, "box", FOLLOWED, seed=2, max_frames=400)
    want = run_trial(spec, PredictorCore(load_registry(quick_registry))).result
    out = tmp_path / "results.json"
    with running_stack(quick_registry, "lockstep") as stack:
        done = subprocess.run(
            [sys.executable, "-m", "slipguard", "trial", "--connect", stack.plan.endpoint,
             "--prefix", stack.plan.prefix, "--objects", "box", "--model", FOLLOWED,
             "--seed", "2", "--max-frames", "400", "--out", str(out)],
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    (got,) = [msgspec.convert(r, TrialResult) for r in json.loads(out.read_text())]
    assert replace(got, run=0) == replace(want, run=0)
    held = "held" if not want.dropped else "dropped"
    assert f"trial 0: box, {FOLLOWED}: {want.end}, {held} after {want.frames} frames" in done.stdout
    assert "held / trials" in done.stdout  # the success table
