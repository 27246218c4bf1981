"""`slipguard collect --connect`: the §3.2 procedures through the services of a running stack
(the controller commands the arm over the bus; the driver records the trial) give, for the
same seed, the dataset the in-process collection gives, byte for byte, when the stack's
simulated sensor is the dataset's (`[sensor] sensor_seed`, the seed in-process)."""

import json
import subprocess
import sys

import pytest
from stackutil import running_stack

from slipguard.config.files import CollectConfig, load_config
from slipguard.data.dataset import read_manifest
from slipguard.experiments.collect import collect

pytestmark = pytest.mark.stack

CONFIG = """objects = ["box", "tape"]
procedures = ["slip", "static"]
target_pdc = [50.0]
repetitions = 1
"""


def test_the_same_seed_collects_the_in_process_dataset_through_the_services(
    quick_registry, tmp_path
):
    toml, stack_toml = tmp_path / "collect.toml", tmp_path / "stack.toml"
    toml.write_text(CONFIG)
    stack_toml.write_text("[sensor]\nsensor_seed = 3\n")
    want = collect(tmp_path / "in-process", seed=3, config=load_config(CollectConfig, toml),
                   workers=1, progress=False)  # fmt: skip
    out = tmp_path / "on-stack"
    with running_stack(quick_registry, "lockstep", config=stack_toml) as stack:
        done = subprocess.run(
            [sys.executable, "-m", "slipguard", "collect", "--connect", stack.plan.endpoint,
             "--prefix", stack.plan.prefix, "--seed", "3", "--config", str(toml),
             "--out", str(out)],
            capture_output=True, text=True, timeout=900,
        )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    got = read_manifest(out)
    assert got["complete"] and got["stack"] == stack.plan.prefix
    assert {t["id"]: t["sha256"] for t in got["trials"]} == {
        t["id"]: t["sha256"] for t in want["trials"]
    }
    assert json.dumps(got["summary"]) == json.dumps(want["summary"])
    assert got["summary"]["slip"]["slip_sliding"] > 0  # the survey slid: a real slip trial
    assert "4 trials in" in done.stdout
