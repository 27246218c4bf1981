"""The stack's configuration file: one TOML file, a section per service, decoded strictly.

Every field has a default that runs the simulated stack with no set-up; a file names only what
it changes, and a service's command-line flags win over its section. Example:

    clock = "realtime"          # or "lockstep" (default): the arm steps once the command is in
    [predictor]
    registry = "runs/models"
    [arm]
    max_press_force_n = 5.0
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import msgspec
from msgspec import Meta

from slipguard.config.files import load_config
from slipguard.constants import ISO_10218_REDUCED_SPEED_M_S, PRESS_LIMIT_N, REST_FRAMES

CLOCKS = ("lockstep", "realtime")
SENSOR_SOURCES = ("sim", "replay", "driver", "ros2")
ARM_BACKENDS = ("pybullet", "ros2")
DEFAULT_FINGER = "index"
DEFAULT_REGISTRY = "runs/models"
# Real time: at most this many messages wait per subscription (oldest dropped and counted), so a
# service that fell behind catches up with fresh data; 0.3 s of the 4-model prediction stream.
REALTIME_INBOX = 128
LOCKSTEP_INBOX = 4096  # lockstep: a bound no trial reaches (issue 14: never unbounded memory)


def inbox_capacity(clock: str) -> int:
    """Per-subscription inbox bound. Lockstep: far above what a lane ever holds (the protocol
    keeps one frame in flight: its backpressure; health's `queued_peak` shows it), so only a
    flood fills it; it then evicts its oldest (counted `dropped`) and the trial aborts on its
    timeout instead of memory growing. Real time: REALTIME_INBOX."""
    return LOCKSTEP_INBOX if clock == "lockstep" else REALTIME_INBOX


class _Section(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    finger: str = DEFAULT_FINGER  # the finger chunk of the stream keys


class SensorConfig(_Section, frozen=True, kw_only=True):
    """The sensor service: simulated frames from the arm's contact, or a replay."""

    source: str = "sim"  # "sim", "replay", "driver" (a lab's FrameDriver) or "ros2" (the bridge)
    replay: str = ""  # dataset directory, real recordings, a Penn/slide file or an .mcap
    trial: str = ""  # which trial of a dataset to replay ("" = the first)
    rate_hz: Annotated[float, Meta(ge=0.0)] = 100.0  # replay pace; 0 = as fast as possible
    loop: bool = False  # replay again from the start when the source ends
    sensor_seed: Annotated[int, Meta(ge=0)] = 0  # the simulated sensor (the dataset's seed)
    rest_frames: Annotated[int, Meta(ge=1)] = REST_FRAMES  # averaged into the rest baseline
    # source "driver": the lab's FrameDriver class (module:Class, sensor/hardware.py) and the
    # keyword arguments it is built with
    driver: str = ""
    driver_options: dict[str, Any] = msgspec.field(default_factory=dict)
    stall_ms: Annotated[float, Meta(gt=0.0)] = 100.0  # driver, ros2: no frame this long = stalled

    def __post_init__(self) -> None:
        if self.source not in SENSOR_SOURCES:
            raise ValueError(f"sensor source {self.source!r}; expected {', '.join(SENSOR_SOURCES)}")
        if self.source == "replay" and not self.replay:
            raise ValueError("sensor source replay needs `replay` (a path)")
        if self.source == "driver" and not self.driver:
            raise ValueError("sensor source driver needs `driver` (module:Class)")


class PredictorConfig(_Section, frozen=True, kw_only=True):
    """The predictor service: which registry and models to serve."""

    registry: str = DEFAULT_REGISTRY
    models: list[str] = msgspec.field(default_factory=list)  # [] = every model in the registry
    # "all": serve `models` at once; "trial": serve only each trial's model, loaded from the
    # registry when the trial starts (campaigns over many models, one at a time)
    serve: str = "all"
    # an Ed25519 public key (PEM, `slipguard models keygen`): serve only models whose card it
    # signed, from the registry and by swap; "" serves unsigned models too
    trusted_key: str = ""
    # a `slipguard collect` dataset of the lab's own trials: a swapped model is served only if
    # its F-score there reaches check_min_f1 (predictor/check_set.py); "" checks nothing
    check_set: str = ""
    # never saying slip scores 0; always saying slip 2s/(1+s) at slip fraction s (< 0.5 below 1/3)
    check_min_f1: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.5
    # every finger of a hand this one predictor serves (each its own stream keys, baseline and
    # feature history; the models shared); [] serves `finger` alone
    fingers: list[str] = msgspec.field(default_factory=list)

    def __post_init__(self) -> None:
        if self.serve not in ("all", "trial"):
            raise ValueError(f"predictor serve {self.serve!r}; expected all or trial")
        if len(set(self.fingers)) != len(self.fingers) or "" in self.fingers:
            raise ValueError(f"predictor fingers {self.fingers}: names must be distinct, not empty")

    @property
    def hand(self) -> list[str]:
        """The fingers served: `fingers`, or `finger` alone."""
        return list(self.fingers) or [self.finger]


class ControllerConfig(_Section, frozen=True, kw_only=True):
    """The controller service: limits and watchdog of the eq. (11) stabilizer."""

    max_speed: Annotated[float, Meta(gt=0.0)] = 0.1  # m/s
    stale_ms: Annotated[float, Meta(gt=0.0)] = 30.0  # real time: no prediction this long -> safe
    lockstep_stale_ms: Annotated[float, Meta(gt=0.0)] = 2000.0  # lockstep: physics waits
    tick_ms: Annotated[float, Meta(gt=0.0)] = 5.0  # watchdog period
    predictor: str = "predictor"  # the service whose liveliness token it watches


class ArmConfig(_Section, frozen=True, kw_only=True):
    """The arm service: the pybullet stand-in, and the limits it keeps whatever the controller
    sends (services/arm/safety.py)."""

    # N: at this normal force the arm stops pressing, above it backs off along the normal;
    # default: twice the heaviest hold force (below an object's hold force it lets go of it)
    max_press_force_n: Annotated[float, Meta(gt=0.0)] = PRESS_LIMIT_N
    max_speed_m_s: Annotated[float, Meta(gt=0.0)] = 0.25  # ISO 10218-1 reduced speed
    max_accel_m_s2: Annotated[float, Meta(gt=0.0)] = 20.0
    max_angular_rad_s: Annotated[float, Meta(gt=0.0)] = 1.0
    max_angular_accel_rad_s2: Annotated[float, Meta(gt=0.0)] = 10.0
    workspace_radius_m: Annotated[float, Meta(gt=0.0)] = 0.5  # around the trial's start
    command_timeout_s: Annotated[float, Meta(gt=0.0)] = 5.0  # lockstep: abort the trial after
    # real time: a command is used for at most this many frames after its own (then zero
    # velocity), and with none fresh for `command_lost_s` the arm stops and aborts the trial
    hold_frames: Annotated[int, Meta(ge=1)] = 5
    command_lost_s: Annotated[float, Meta(gt=0.0)] = 2.0
    # "pybullet" (the simulated PA-10) or "ros2": a real arm behind `slipguard ros2-bridge`,
    # the same limits in front of it (services/arm/real.py)
    backend: str = "pybullet"
    command_fresh_ms: Annotated[float, Meta(gt=0.0)] = 50.0  # ros2: older commands are not used

    def __post_init__(self) -> None:
        if self.backend not in ARM_BACKENDS:
            raise ValueError(f"arm backend {self.backend!r}; expected {', '.join(ARM_BACKENDS)}")


class BridgeConfig(_Section, frozen=True, kw_only=True):
    """`slipguard ros2-bridge`: the ROS 2 topics (rmw_zenoh) it maps onto the slipguard bus."""

    domain_id: Annotated[int, Meta(ge=0, le=232)] = 0  # ROS_DOMAIN_ID
    namespace: str = ""  # the ROS 2 namespace of its node and relative topics
    node: str = "slipguard_bridge"  # its node name in `ros2 node list`
    biotac_topic: str = "biotac_pub"  # biotac_sensors/BioTacHand in (the Penn driver's name)
    twist_topic: str = "servo_node/delta_twist_cmds"  # geometry_msgs/TwistStamped out (Servo)
    twist_frame: str = "base_link"  # header.frame_id of the twists (the command's world frame)
    pose_topic: str = "ee_pose"  # geometry_msgs/PoseStamped in ("" = none)
    # the finger of each BioTacData.bt_position (0, 1, ...): the chunk of its frame key
    positions: list[str] = msgspec.field(default_factory=lambda: [DEFAULT_FINGER])
    # a last line behind the arm's own limits: no twist faster than this reaches the robot
    max_speed_m_s: Annotated[float, Meta(gt=0.0)] = ISO_10218_REDUCED_SPEED_M_S
    max_angular_rad_s: Annotated[float, Meta(gt=0.0)] = 1.0

    def __post_init__(self) -> None:
        for field in ("biotac_topic", "twist_topic"):
            if not getattr(self, field):
                raise ValueError(f"bridge {field} is empty; name the ROS 2 topic")
        if not self.positions:
            raise ValueError("bridge positions is empty; name the finger of bt_position 0")


class StackConfig(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """Every service's section and the stack's clock."""

    clock: str = "lockstep"
    sensor: SensorConfig = msgspec.field(default_factory=SensorConfig)
    predictor: PredictorConfig = msgspec.field(default_factory=PredictorConfig)
    controller: ControllerConfig = msgspec.field(default_factory=ControllerConfig)
    arm: ArmConfig = msgspec.field(default_factory=ArmConfig)
    bridge: BridgeConfig = msgspec.field(default_factory=BridgeConfig)

    def __post_init__(self) -> None:
        if self.clock not in CLOCKS:
            raise ValueError(f"clock {self.clock!r}; expected one of {', '.join(CLOCKS)}")


def load_stack_config(path: Path | None) -> StackConfig:
    """Defaults, or the TOML file decoded strictly (a wrong key is a one-line ConfigError)."""
    return load_config(StackConfig, path)
