"""The serving services run on the core install: with the `sim`, `train` and `data` extras made
unimportable in a fresh interpreter (as on a ROS 2 Jazzy machine, Python 3.12, no pybullet
wheel), they import, build their parsers, and the predictor serves a real model; a command
that needs an extra says which in one line."""

from __future__ import annotations

import subprocess
import sys

# None in sys.modules: `import x` raises ModuleNotFoundError, importlib.util.find_spec("x") is
# None, as for a package that is not installed
BLOCKED = """
import sys
for name in ("pybullet", "pybullet_data", "sklearn", "skl2onnx", "h5py", "matplotlib"):
    sys.modules[name] = None
"""

SERVE = (
    BLOCKED
    + """
from pathlib import Path
import numpy as np
from slipguard import cli
from slipguard.messages import BioTacFrame, SensorBaseline
from slipguard.predictor.core import PredictorCore
from slipguard.predictor.runtime import load_registry
import slipguard.sensor.service, slipguard.predictor.service, slipguard.controller.service
import slipguard.ros2.service, slipguard.arm.real_service, slipguard.sensor.lab_recordings
import slipguard.experiments.collect  # `collect --connect` runs on a stack: no pybullet here
for command in ("sensor", "predictor", "controller", "arm", "ros2-bridge", "status", "echo",
                "models", "up", "import-real", "record", "secure", "collect"):
    cli.build_parser([command])  # imports the command's module, defines its options
core = PredictorCore(load_registry(Path(sys.argv[1])))
core.on_baseline(SensorBaseline(stamp_ns=0, values=[2000.0] * 44, frames=20))
frame = BioTacFrame(seq=0, stamp_ns=0, electrodes=[2000] * 19, pac=[2000] * 22, pdc=2100,
                    tdc=2000, tac=2000)
out = [core.on_frame(frame) for _ in range(5)][-1]
assert len(out) == len(core.names) > 0 and all(0.0 <= p.probability <= 1.0 for p in out)
print("served", len(out))
"""
)


def run(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          timeout=300)  # fmt: skip


def test_the_serving_services_need_none_of_the_sim_train_and_data_extras(quick_registry):
    done = run(SERVE, str(quick_registry))
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.startswith("served ")


def test_a_command_that_needs_an_extra_names_it_in_one_line():
    code = BLOCKED + "from slipguard.cli import main; sys.exit(main(sys.argv[1:]))"
    for argv, extra in ((["train", "--help"], "train"), (["demo"], "sim"), (["arm"], "sim"),
                        (["collect", "--out", "unwritten"], "sim")):  # fmt: skip
        done = run(code, *argv)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2, (argv, done.stderr[-2000:])
        assert len(lines) == 1 and f"pip install 'slipguard[{extra}]'" in lines[0], lines
