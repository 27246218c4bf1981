"""The arm's own safety layer: whatever commands arrive, the arm moves within its limits.

Two pure parts, no I/O, no clock (the arm service and the in-process runner share them):
- `CommandGate`: which commands the arm takes at all. Only this trial's (TrialSpec.run), and
  only for a frame in [pending - expiry, pending + 1]: a command far ahead (a forged seq of
  2^62 kept as "the newest" would take the arm over for the rest of a trial) or long expired
  is refused, and the reason counted. A late "done" or "safe" (hold still) is still taken.
- `MotionLimits`: what any taken command may do. The commanded twist is clipped to a speed
  and an angular speed, its change per frame to an acceleration and an angular acceleration
  (so a real arm is never told to spin up or stop turning at once), and motion that would leave
  the trial's workspace (a sphere around the tip's position at the trial's start) is cut at
  the border, after the acceleration limit (a hard stop there).
  Non-finite commands become zero velocity.

The speed limit is ISO 10218-1's reduced speed for collaborative operation (250 mm/s at the
tool centre point); the acceleration limit (20 m/s^2: 0.2 m/s per frame) is above any step the
§3.6 exit or the eq. (11) response commands (the exit's three Gaussians pass 0.2 m/s in under
1% of draws), so it cuts only commands no trial sends; no controller here turns the tip, and
the angular acceleration limit (10 rad/s^2) takes the angular speed limit's 1 rad/s in 0.1 s,
a ramp of ten frames. The press limit, a force, is applied last (`ScenarioCore.press_limited`):
no other limit can make the arm press harder.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from slipguard.config.stack import ArmConfig
from slipguard.constants import FRAME_DT, ISO_10218_REDUCED_SPEED_M_S, PRESS_LIMIT_N
from slipguard.messages import TrialSpec, VelocityCommand


@dataclass(frozen=True)
class SafetyLimits:
    """The arm's limits; set from the arm's config (`ArmConfig`), never by the controller."""

    max_press_force_n: float = PRESS_LIMIT_N  # no pressing at this normal force, backing off above
    max_speed_m_s: float = ISO_10218_REDUCED_SPEED_M_S
    max_accel_m_s2: float = 20.0
    max_angular_rad_s: float = 1.0
    max_angular_accel_rad_s2: float = 10.0
    workspace_radius_m: float = 0.5  # around the tip's position at the trial's start
    command_expiry_frames: int = 5  # a command older than this many frames is not used

    def __post_init__(self) -> None:
        values = (self.max_press_force_n, self.max_speed_m_s, self.max_accel_m_s2,
                  self.max_angular_rad_s, self.max_angular_accel_rad_s2,
                  self.workspace_radius_m)  # fmt: skip
        if not all(np.isfinite(v) and v > 0 for v in values) or self.command_expiry_frames < 0:
            raise ValueError(f"safety limits must be positive (expiry >= 0): {self}")


DEFAULT_LIMITS = SafetyLimits()


def safety_limits(config: ArmConfig) -> SafetyLimits:
    """The arm's limits from its config section."""
    return SafetyLimits(
        max_press_force_n=config.max_press_force_n,
        max_speed_m_s=config.max_speed_m_s,
        max_accel_m_s2=config.max_accel_m_s2,
        max_angular_rad_s=config.max_angular_rad_s,
        max_angular_accel_rad_s2=config.max_angular_accel_rad_s2,
        workspace_radius_m=config.workspace_radius_m,
        command_expiry_frames=config.hold_frames,
    )


class CommandGate:
    """Takes only this trial's commands for frames near the one the arm waits on."""

    def __init__(self, run: int, limits: SafetyLimits = DEFAULT_LIMITS) -> None:
        self.run, self.expiry = run, limits.command_expiry_frames

    def refusal(self, cmd: VelocityCommand, pending: int) -> str | None:
        """Why `cmd` is refused while the arm waits on frame `pending` (None: taken)."""
        if cmd.run != self.run:
            return "refused_run"  # another trial's (or a forger's) command
        if cmd.seq > pending + 1:
            return "refused_seq"  # far ahead of the arm
        if cmd.seq < pending - self.expiry and cmd.mode not in ("done", "safe"):
            return "refused_seq"  # expired (a late "done" or a hold still counts)
        return None


class MotionLimits:
    """Clips each frame's commanded twist; state: the twist last allowed and the start point."""

    def __init__(self, start: np.ndarray, limits: SafetyLimits = DEFAULT_LIMITS) -> None:
        self.limits = limits
        self.start = np.asarray(start, float)
        self.twist = np.zeros(6)  # (linear m/s, angular rad/s) allowed last frame
        self.cut: dict[str, int] = {}  # which limit cut how many frames

    def __call__(
        self,
        v: np.ndarray,
        w: np.ndarray,
        tip: np.ndarray,
        last: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The allowed (linear, angular) velocity for a commanded (v, w) at tip position `tip`;
        `last` (the press limit) cuts the linear part after every other limit."""
        lim = self.limits
        v, w = self._finite(v, "non_finite"), self._finite(w, "non_finite")
        v, w = self._bounded(v), self._bounded(w)
        v = self._norm_capped(v, lim.max_speed_m_s, "speed")
        w = self._norm_capped(w, lim.max_angular_rad_s, "angular_speed")
        v = self._ramped(v, self.twist[:3], lim.max_accel_m_s2, "acceleration")
        w = self._ramped(w, self.twist[3:], lim.max_angular_accel_rad_s2, "angular_acceleration")
        v = self._in_workspace(v, np.asarray(tip, float))  # hard, as the press limit: no braking
        if last is not None:
            v = last(v)
        self.twist = np.concatenate([v, w])
        return v.copy(), w

    def count(self, what: str) -> None:
        """One more frame cut by the limit `what` (the press limit counts its own here)."""
        self.cut[what] = self.cut.get(what, 0) + 1

    def _finite(self, x: np.ndarray, what: str) -> np.ndarray:
        x = np.asarray(x, float)
        if np.all(np.isfinite(x)):
            return x
        self.count(what)
        return np.zeros(3)

    @staticmethod
    def _bounded(x: np.ndarray) -> np.ndarray:
        """Components within +-1 km/s (any real command is far below): the norm stays finite."""
        return np.clip(x, -1e3, 1e3)

    def _ramped(self, x: np.ndarray, last: np.ndarray, accel: float, what: str) -> np.ndarray:
        """`x` whose change from `last` is at most `accel` per second over one frame (a step
        within rounding of the limit reaches `x`: a ramp ends on its target, not 1e-17 off)."""
        step, dx = accel * FRAME_DT, x - last
        if np.linalg.norm(dx) <= step * (1 + 1e-9):
            return x
        return last + self._norm_capped(dx, step, what)

    def _norm_capped(self, x: np.ndarray, cap: float, what: str) -> np.ndarray:
        n = float(np.linalg.norm(x))
        if n <= cap:
            return x
        self.count(what)
        return x * (cap / n)

    def _in_workspace(self, v: np.ndarray, tip: np.ndarray) -> np.ndarray:
        """`v` cut so that one frame ends inside the workspace sphere (or, from outside it, no
        farther out than it starts): the end point is pulled back onto that sphere, so motion
        along the border cannot creep outward."""
        offset = tip - self.start
        limit = max(self.limits.workspace_radius_m, float(np.linalg.norm(offset)))
        end = offset + v * FRAME_DT
        reach = float(np.linalg.norm(end))
        if reach <= limit:
            return v
        self.count("workspace")
        return (end * (limit / reach) - offset) / FRAME_DT


def check_stop(payload: bytes | None, spec: TrialSpec) -> None:
    """A stop ends the running trial if it names its attempt (run id) or names none: an
    operator's stop of one run never ends another driver's trial (ValueError, one line)."""
    if not payload:
        return
    try:
        run = int(payload.decode())
    except (UnicodeDecodeError, ValueError):
        raise ValueError(f"a stop's payload is a run id, not {payload[:40]!r}") from None
    if run != spec.run:
        raise ValueError(f"trial {spec.trial} is another attempt (run {spec.run}), not run "
                         f"{run}: not stopped")  # fmt: skip
