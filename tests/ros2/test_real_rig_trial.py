"""A trial on a real rig, end to end (issue 15): the ROS 2 bridge, the sensor streaming the
bridge's frames, the predictor, the controller and the real arm (backend ros2) as processes,
clients of this test's router. The test plays the BioTac driver (CDR BioTacHand at 100 Hz),
the robot (PoseStamped at 100 Hz) and the servo. The driver's frames go on the arm's frame
clock, so the controller joins them and every command it sends is the arm's to take; a
continuous run on the same rig runs until the operator stops it."""

import subprocess
import sys
import threading
import time

import pytest
import zenoh
from test_bridge import GID, Collected, hand_bytes, wait_alive, wait_for_tokens
from test_real_arm_loop import Robot
from test_ros2_types import FINGERS

from slipguard.bus import Keys, endpoint, free_ports, zenoh_config
from slipguard.bus.health import Health
from slipguard.messages import BioTacFrame, VelocityCommand, decode
from slipguard.ros2 import types as t
from slipguard.ros2.graph import encode_attachment, topic_key
from slipguard.stack.driver import StackDriver
from slipguard.tools.demo import PREDICTOR
from slipguard.trials import continuous_trial, plane_trial

pytestmark = pytest.mark.stack
SERVICES = ("sensor", "predictor", "controller", "arm")


class Hand:
    """A ROS 2 BioTac driver: one finger's BioTacHand at 100 Hz, its own seq, until stopped."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session, self.stop = session, threading.Event()
        self.key = topic_key(0, "biotac_pub", t.BIOTAC_HAND)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        one = [FINGERS[0][:1] + (0,) + FINGERS[0][2:]]  # the index finger at position 0
        i = 0
        while not self.stop.is_set():
            attachment = encode_attachment(5000 + i, time.time_ns(), GID)
            self.session.put(self.key, hand_bytes(time.time_ns(), one), attachment=attachment)
            i += 1
            time.sleep(0.01)


def test_a_trial_runs_on_a_real_rig_with_the_drivers_frames_on_the_arms_clock(
    tmp_path, quick_registry
):
    (port,) = free_ports(1)
    ep = endpoint(port)
    keys = Keys.for_rig("realrig")
    config = tmp_path / "stack.toml"
    config.write_text(f'clock = "realtime"\n[sensor]\nsource = "ros2"\n[arm]\nbackend = "ros2"\n'
                      f'[predictor]\nregistry = "{quick_registry}"\n')  # fmt: skip
    bus = ["--rig", "realrig", "--mode", "client", "--connect", ep, "--no-listen"]
    with zenoh.open(zenoh_config("router", listen=(ep,), connect=())) as session:
        commands = [["ros2-bridge", "--config", str(config)]]
        commands += [[name, "--config", str(config)] for name in SERVICES]
        procs = [subprocess.Popen([sys.executable, "-m", "slipguard", *cmd, *bus],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                 for cmd in commands]  # fmt: skip
        robot, hand = Robot(session), Hand(session)
        try:
            twists = Collected(session, keys.arm_twist("index"))
            servo = Collected(session, topic_key(0, "servo_node/delta_twist_cmds",
                                                 t.TWIST_STAMPED))  # fmt: skip
            wait_for_tokens(session, 4)
            for name in SERVICES:
                wait_alive(session, keys.alive(name))
            driver = StackDriver(session, keys, record="bus")
            spec = plane_trial(0, "box", PREDICTOR, seed=0, max_frames=300)
            result = driver.run(spec, timeout_s=120.0)
            trace = driver.trace
            arm = decode(Health, next(iter(session.get(keys.health("arm"), timeout=10.0)))
                         .ok.payload.to_bytes())  # fmt: skip
            sensor = decode(Health, next(iter(session.get(keys.health("sensor"), timeout=10.0)))
                            .ok.payload.to_bytes())  # fmt: skip
            out = [decode(VelocityCommand, p) for p, _ in twists.items]
            at_servo = len(servo.items)
            driver.close()  # its recording ends with the trial
            running = StackDriver(session, keys)  # a continuous run, stopped by the operator
            cont = running.start(continuous_trial("box", PREDICTOR, seed=0, seconds=3600.0))
            assert running.poll(cont, 1.0) is None  # it runs on
            assert running.stop(cont.run) == "trial 0 stopped"
            stopped = running.wait(cont, timeout_s=30.0)
            running.close()
        finally:
            robot.stop.set()
            hand.stop.set()
            for p in procs:
                p.terminate()
            logs = [p.communicate(timeout=30)[0] for p in procs]
    assert (result.end, result.frames) == ("max_frames", 300), (result, logs[-1][-2000:])
    frames = sorted(f.seq for f in trace.frames if isinstance(f, BioTacFrame))
    assert frames[0] == 0 and frames[-1] >= 290  # the trial's frames, on the arm's clock
    assert len(frames) == len(set(frames))  # each once: a trial's seq, not the driver's 5000+
    answered = {c.seq for c in trace.commands if c.run == result.run}
    assert len(answered) > 200 and answered <= set(frames), sorted(answered)[:20]
    assert {c.mode for c in trace.commands} >= {"waiting"}  # the law ran: rest, no contact
    cmd = arm.keys[keys.cmd("index")]
    assert cmd.rejected == 0 and cmd.received > 200  # every command the controller sent
    # refused: only the last frames' answers, come after the arm ended the trial
    assert cmd.refused <= 3 and arm.state.get("last_refused", "refused_idle").startswith(
        "refused_idle"
    ), arm.state
    assert {c.mode for c in out if c.run == result.run} >= {"waiting"}  # taken by the arm
    assert at_servo >= 300  # TwistStamped reached the servo every 10 ms, the trial's included
    assert sensor.state["trial"] == "-"  # the result ended the trial clock
    assert (stopped.end, stopped.run) == ("stopped", cont.run) and stopped.frames > 50
    assert all(p.returncode == 0 for p in procs), [log[-1500:] for log in logs]
