"""The surface-surveying hybrid pressure-velocity controller of eq. (9)-(10), paper §2.5.

v = v_des + N (Kp Pe + Kd dPe/dt), with Pe = Pdc_desired - Pdc (tared counts) and N the unit
contact normal (toward the object). It keeps Pdc constant while the finger follows v_des along
the object's surface; used to collect the training data (§3.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slipguard.constants import FRAME_DT


@dataclass(frozen=True)
class SurveyGains:
    """PD gains on the tared-Pdc error (m/s per count) and the speed limit of the correction."""

    kp: float = 4e-4
    kd: float = 2e-6
    max_correction: float = 0.03  # m/s along N, so an untouched approach does not rush in

    def __post_init__(self) -> None:
        if self.kp < 0 or self.kd < 0 or self.max_correction <= 0:
            raise ValueError(f"survey gains must be non-negative with a positive limit: {self}")

    def for_servo_lag(self, lag_s: float) -> SurveyGains:
        """These gains for an arm that follows commands with a first-order lag of `lag_s` s.

        The loop's delay grows from one frame to a frame plus the lag, so kp, kd and the
        correction limit shrink by FRAME_DT / (FRAME_DT + lag_s): the loop gain times the delay
        (its margin) and the travel past the target before the arm stops stay what they are
        without lag. Unscaled, a 50 ms lag makes the loop overshoot 2-4x and ring.
        """
        if not (np.isfinite(lag_s) and lag_s >= 0.0):
            raise ValueError(f"servo lag must be a non-negative number of s, got {lag_s!r}")
        scale = FRAME_DT / (FRAME_DT + lag_s)
        return SurveyGains(self.kp * scale, self.kd * scale, self.max_correction * scale)


class SurveyController:
    """Stateful eq. (10): one call per 10 ms frame; state is the previous pressure error."""

    def __init__(self, target_pdc: float, gains: SurveyGains = SurveyGains()) -> None:
        self.target_pdc = float(target_pdc)
        self.gains = gains
        self._last_error: float | None = None

    def pressure_error(self, tared_pdc: float) -> float:
        """P_e of eq. (9)."""
        return self.target_pdc - float(tared_pdc)

    def command(self, tared_pdc: float, normal: np.ndarray, v_des: np.ndarray) -> np.ndarray:
        """Task-space velocity of eq. (10), in the frame of `normal` and `v_des`."""
        error = self.pressure_error(tared_pdc)
        d_error = 0.0 if self._last_error is None else (error - self._last_error) / FRAME_DT
        self._last_error = error
        g = self.gains
        correction = np.clip(g.kp * error + g.kd * d_error, -g.max_correction, g.max_correction)
        return np.asarray(v_des, float) + correction * np.asarray(normal, float)
