"""The arm's response to velocity commands: the first-order lag of a position servo.

A servo position loop of gain Kp follows a step in commanded velocity as v(t) = v_cmd
(1 - exp(-Kp t)), a first-order lag of time constant 1 / Kp. Servo-drive manuals give Kp for
articulated robots with harmonic gear reducers (the PA-10's joints) of 10-20 1/s (Yaskawa
Sigma II user's manual §6.4.4, "machines with low rigidity") and 10-30 1/s (Omron G5 manual,
position loop gain 1, "industrial robots"); the PA-10's own servo figures were not found.
SERVO_TIME_CONSTANT_S (constants.py) = 1 / 20 s sits where both ranges overlap.

A trial's `physics.servo_lag_s` (World(servo_lag_s=...)) puts every command through it; the
default rig (messages.RigPhysics) lags by SERVO_TIME_CONSTANT_S. The collection's pressure loop
is designed for it (controller/survey.py, SurveyGains.designed, and a guarded descent): with
the FE tip (the default) every target settles; with the stiffer Hertz tip a 20-count target
overshoots 2-3x at touch-down.
"""

from __future__ import annotations

import math

import numpy as np

from slipguard.constants import FRAME_DT, SERVO_TIME_CONSTANT_S


class ServoLag:
    """First-order lag of a twist command, integrated exactly over one frame; state: the twist."""

    def __init__(self, tau: float = SERVO_TIME_CONSTANT_S, dt: float = FRAME_DT) -> None:
        if not (math.isfinite(tau) and tau > 0.0):
            raise ValueError(f"servo time constant must be a positive number of s, got {tau!r}")
        self.tau = tau
        self._decay = math.exp(-dt / tau)
        self._spread = tau * (1.0 - self._decay)  # integral of exp(-t/tau) over the frame
        self._dt = dt
        self.twist = np.zeros(6)  # linear (m/s) and angular (rad/s) velocity the arm has now

    def reset(self) -> None:
        """Come to rest (after a teleport)."""
        self.twist = np.zeros(6)

    def command_cap(self, axis: np.ndarray, displacement: float) -> float:
        """The largest command along the unit linear `axis` (m/s) that moves the arm at most
        `displacement` (m) along it this frame, the twist it still has included (may be < 0:
        only backing off keeps it within)."""
        carried = float(self.twist[:3] @ axis) * self._spread
        return (displacement - carried) / (self._dt - self._spread)

    def step(self, command: np.ndarray) -> np.ndarray:
        """Displacement (6,: m and rad) over one frame toward `command` (6,); advances the twist."""
        lag = self.twist - command
        moved = command * self._dt + lag * self._spread
        self.twist = command + lag * self._decay
        return moved
