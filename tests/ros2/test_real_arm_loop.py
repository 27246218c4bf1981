"""A real arm over ROS 2, end to end: `slipguard arm` (backend ros2) and `slipguard ros2-bridge`
as processes, clients of this test's router. The test plays the robot (PoseStamped at 100 Hz),
MoveIt Servo (reads TwistStamped), a controller and a forger (VelocityCommands on the bus).
Only limited, fresh commands of the running trial reach the servo."""

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh
from test_bridge import Collected, pose_bytes, wait_alive, wait_for_tokens

from slipguard.bus import Keys, endpoint, free_ports, zenoh_config
from slipguard.messages import ArmState, TrialResult, TrialSpec, VelocityCommand, decode, encode
from slipguard.ros2 import types as t
from slipguard.ros2.graph import topic_key

pytestmark = pytest.mark.stack


class Robot:
    """Publishes the end-effector pose at 100 Hz until stopped."""

    def __init__(self, session: zenoh.Session) -> None:
        self.key = topic_key(0, "ee_pose", t.POSE_STAMPED)
        self.session, self.stop = session, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            self.session.put(self.key, pose_bytes(time.time_ns(), (0.0, 0.0, 0.4)))
            time.sleep(0.01)


def test_forged_wild_and_stale_commands_never_reach_the_servo_unlimited(tmp_path):
    (port,) = free_ports(1)
    ep = endpoint(port)
    keys = Keys.for_rig("realarm")
    config = tmp_path / "stack.toml"
    config.write_text('clock = "realtime"\n[arm]\nbackend = "ros2"\ncommand_lost_s = 1.0\n')
    bus = ["--rig", "realarm", "--mode", "client", "--connect", ep, "--no-listen"]
    with zenoh.open(zenoh_config("router", listen=(ep,), connect=())) as session:
        procs = [subprocess.Popen([sys.executable, "-m", "slipguard", *cmd, *bus],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                 for cmd in (["ros2-bridge", "--config", str(config)],
                             ["arm", "--config", str(config)])]  # fmt: skip
        robot = Robot(session)
        try:
            twists = Collected(session, topic_key(0, "servo_node/delta_twist_cmds",
                                                  t.TWIST_STAMPED))  # fmt: skip
            states = Collected(session, keys.arm_state())
            results = Collected(session, keys.trial_result())
            wait_for_tokens(session, 4)
            wait_alive(session, keys.alive("arm"))
            idle = len(twists.wait(5))  # the arm holds the robot still while no trial runs
            spec = TrialSpec(trial=3, object="box", seed=0, model="m", run=11,
                             exit_velocity=[0.0, 0.0, 0.0], max_frames=100_000)  # fmt: skip
            reply = next(iter(session.get(keys.trial("arm"), payload=encode(spec), timeout=20.0)))
            assert reply.ok is not None, reply.err.payload.to_bytes()
            sent = 0
            end = time.monotonic() + 1.0
            while time.monotonic() < end:  # a second of a controller gone wild, and a forger
                seq = decode(ArmState, states.wait(1)[-1][0]).seq
                for run, v in ((11, 5.0), (99, -3.0)):
                    session.put(
                        keys.cmd("index"),
                        encode(
                            VelocityCommand(
                                seq=seq, stamp_ns=time.time_ns(), linear=[v, 0.0, 0.0], run=run
                            )
                        ),
                    )
                sent += 1
                time.sleep(0.01)
            result = decode(TrialResult, results.wait(1)[0][0])  # then silence: aborted
            out = [t.decode(p, t.TWIST_STAMPED).twist.linear for p, _ in twists.wait(idle + 50)]
        finally:
            robot.stop.set()
            for p in procs:
                p.terminate()
            logs = [p.communicate(timeout=30)[0] for p in procs]
    x = np.array([v.x for v in out])
    assert sent > 20 and x.max() == pytest.approx(0.25) and x.min() >= 0.0, x  # never the forger's
    assert np.all(np.abs(np.diff(x)) <= 0.2 + 1e-9), x  # no step over the acceleration limit
    assert x[-1] == 0.0  # stale, then the trial ended: the robot holds still
    assert (result.trial, result.run) == (3, 11)
    assert result.end.startswith("aborted: no command taken for 1.0 s"), result
    assert all(p.returncode == 0 for p in procs), logs
