"""A continuous run on a running stack (issue 15): the controller stabilizes whenever slip is
predicted in contact, with no exit and no end of its own, until the arm is stopped."""

import contextlib
import os
import queue
import signal
import subprocess
import sys
import threading
import time

import pytest
from msgspec.structs import replace
from stackutil import FOLLOWED, by_seq, running_stack

from slipguard.constants import NOVEL_OBJECT
from slipguard.predictor.core import PredictorCore
from slipguard.predictor.runtime import load_registry
from slipguard.stack.runner import run_trial
from slipguard.trials import continuous_trial

pytestmark = pytest.mark.stack


def test_a_continuous_run_on_the_stack_is_the_in_process_run(quick_registry):
    spec = continuous_trial(NOVEL_OBJECT, FOLLOWED, seed=4, seconds=7.0)
    want = run_trial(spec, PredictorCore(load_registry(quick_registry)))
    modes = [c.mode for c in want.commands]
    assert {"hold", "stabilize"} <= set(modes) and not {"exit", "done"} & set(modes)
    assert want.result.end in ("max_frames", "dropped")
    with running_stack(quick_registry, "lockstep") as stack:
        result = stack.driver.run(spec)
        got = stack.driver.trace
    assert replace(result, run=0) == replace(want.result, run=0)
    assert by_seq(got.arm) == want.arm
    assert [replace(c, run=0) for c in by_seq(got.commands)] == want.commands


@pytest.mark.realtime
def test_the_trial_command_runs_continuously_until_ctrl_c_stops_the_arm(quick_registry, tmp_path):
    """In real time: the stop must come before the partner lets the cup fall (17-28 s into
    a run for seeds 0-5 in-process), however slowly this machine answers; lockstep would race."""
    lines: queue.Queue[str] = queue.Queue()
    err = tmp_path / "stderr.txt"
    with running_stack(quick_registry, "realtime") as stack, err.open("w") as err_file:
        tool = subprocess.Popen(
            [sys.executable, "-m", "slipguard", "trial", "--continuous", "--connect",
             stack.plan.endpoint, "--prefix", stack.plan.prefix, "--model", FOLLOWED,
             "--seconds", "3600", "--status-every", "0.5", "--seed", "5"],
            stdout=subprocess.PIPE, stderr=err_file, text=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),  # as a script's
        )  # fmt: skip  # background job inherits it: the tool must still take Ctrl-C
        reader = threading.Thread(target=lambda: [lines.put(ln) for ln in tool.stdout], daemon=True)
        reader.start()
        seen: list[str] = []
        try:
            deadline = time.monotonic() + 600  # a busy machine imports slowly: wait for lines
            while not any(" mode " in ln for ln in seen) and time.monotonic() < deadline:
                with contextlib.suppress(queue.Empty):
                    seen.append(lines.get(timeout=1.0))
            tool.send_signal(signal.SIGINT)
            tool.wait(timeout=300)
        finally:
            if tool.poll() is None:
                os.kill(tool.pid, signal.SIGKILL)
        reader.join(30)
        health = stack.session.get(stack.keys.health("arm"), timeout=10.0)
        arm_state = [r.ok.payload.to_bytes() for r in health if r.ok is not None]
    text = "".join(seen) + "".join(lines.queue)
    why = err.read_text()[-2000:]
    assert f"continuous run: {NOVEL_OBJECT}, {FOLLOWED}, up to 3600 s" in text, why
    assert "stopping: trial 0 stopped" in text, why
    assert "ended: stopped;" in text, why
    assert tool.returncode == 0, why  # held: stopped before the cup fell
    assert arm_state and b"trial 0 stopped" in arm_state[0]  # the arm's own last_result
