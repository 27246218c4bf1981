"""The surface-surveying hybrid pressure-velocity controller of eq. (9)-(10), paper §2.5.

v = v_des + N (Kp Pe + Kd dPe/dt), with Pe = Pdc_desired - Pdc (tared counts) and N the unit
contact normal (toward the object). It keeps Pdc constant while the finger follows v_des along
the object's surface; used to collect the training data (§3.2).

On the default rig the loop also integrates Pe while the finger slides (`SurveyGains.designed`):
the electrodes' normal is 6-21 degrees off the true one (Wettels' weighted average stays near
the BioTac's facet normals), so a v_des tangent to the estimate leaks 10-35% of its speed into
the surface's normal. At 20 counts the skin is pressed in 0.45 mm; a proportional loop alone
answers a 10 mm/s leak only with an error of most of its target, so it lifts off or presses in
3x. So v_des ramps in over the integral time and the loop integrates while the finger slides:
a leak that grows as a ramp leaves a PI loop a bounded error (ramp rate / ki), a P loop a
growing one. Measured on a 210-trial collection, the ramp does most of it (designed PD with the
ramp: 63% of survey frames within +-50% of the target; PID with it: 65%; PID without it: 39%;
eq. (10)'s lag-scaled PD: 38%). A leak beyond the correction's limit (5 mm/s on the 50 ms rig:
fast slides with a large normal error) still lifts off or presses in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from slipguard.constants import FRAME_DT, PDC_FLUID_TAU_S

PHASE_MARGIN_DEG = 45.0  # the designed loop's phase margin at its crossover
INTEGRAL_CORNER = 4.0  # the integral's corner this factor below the crossover
DERIVATIVE_S = 0.005  # Kd / Kp, s: the ratio of eq. (10)'s default pair (2e-6 over 4e-4)
# From reading a frame to its command's effect: the frame the command waits for on a rig whose
# frames and commands cross the network, and half the frame over which the arm holds it (a
# zero-order hold). The in-process simulator is quicker (~0.64 frame), so its margin is larger.
LOOP_DELAY_S = 1.5 * FRAME_DT


def _lead(w: float) -> float:
    """The PID's phase lead (rad) at w with the integral's corner INTEGRAL_CORNER below w."""
    return math.atan(w * DERIVATIVE_S - 1.0 / INTEGRAL_CORNER)


def _phase_lag(w: float, lag_s: float) -> float:
    """Phase (rad) the plant loses beyond its integrator at w: the servo's first-order lag, the
    sensor's fluid lag on Pdc (PDC_FLUID_TAU_S) and the loop delay."""
    return math.atan(w * lag_s) + math.atan(w * PDC_FLUID_TAU_S) + w * LOOP_DELAY_S


def crossover_rad_s(lag_s: float) -> float:
    """The crossover (rad/s) at which the PID loop around Pdc (it integrates the finger's travel
    along the normal) keeps PHASE_MARGIN_DEG: -90 deg - _phase_lag + _lead = margin - 180 deg."""
    budget = math.radians(90.0 - PHASE_MARGIN_DEG)
    return brentq(lambda w: _phase_lag(w, lag_s) - _lead(w) - budget, 1e-6, 1e6)


@dataclass(frozen=True)
class SurveyGains:
    """PD gains on the tared-Pdc error (m/s per count), the speed limit of the correction, and
    the integral time of the slide (s; 0: eq. (10)'s PD loop alone)."""

    kp: float = 4e-4
    kd: float = 2e-6
    max_correction: float = 0.03  # m/s along N, so an untouched approach does not rush in
    ti: float = 0.0

    def __post_init__(self) -> None:
        if self.kp < 0 or self.kd < 0 or self.max_correction <= 0 or self.ti < 0:
            raise ValueError(f"survey gains must be non-negative with a positive limit: {self}")

    def for_servo_lag(self, lag_s: float) -> SurveyGains:
        """These gains for an arm that follows commands with a first-order lag of `lag_s` s.

        The loop's delay grows from one frame to a frame plus the lag, so kp, kd and the
        correction limit shrink by FRAME_DT / (FRAME_DT + lag_s): the loop gain times the delay
        (its margin) and the travel past the target before the arm stops stay what they are
        without lag. Unscaled, a 50 ms lag makes the loop overshoot 2-4x and ring.
        """
        scale = FRAME_DT / (FRAME_DT + _checked_lag(lag_s))
        return SurveyGains(self.kp * scale, self.kd * scale, self.max_correction * scale, self.ti)

    @classmethod
    def designed(cls, stiffness: float, lag_s: float) -> SurveyGains:
        """The PI(D) loop for a finger whose Pdc rises `stiffness` counts per m of travel along
        the normal (skin_mechanics.fem_pdc_stiffness at the target), on an arm lagging `lag_s`:
        the open loop's gain is 1 at crossover_rad_s, the integral's corner INTEGRAL_CORNER
        below it. The correction's limit is the lag-scaled default's."""
        if not (np.isfinite(stiffness) and stiffness > 0):
            raise ValueError(f"Pdc stiffness must be a positive number of counts/m: {stiffness!r}")
        lag = _checked_lag(lag_s)
        w = crossover_rad_s(lag)
        # |kp (1 + j (w Td - 1 / (w Ti)))| x stiffness / w / |1 + j w lag| / |1 + j w tau| = 1
        lags = math.hypot(1.0, w * lag) * math.hypot(1.0, w * PDC_FLUID_TAU_S)
        kp = w * lags / (stiffness * math.hypot(1.0, math.tan(_lead(w))))
        limit = cls().for_servo_lag(lag_s).max_correction
        return cls(kp=kp, kd=kp * DERIVATIVE_S, max_correction=limit, ti=INTEGRAL_CORNER / w)


def _checked_lag(lag_s: float) -> float:
    """`lag_s` as a float, or ValueError if it is not a non-negative number of seconds."""
    if not (np.isfinite(lag_s) and lag_s >= 0.0):
        raise ValueError(f"servo lag must be a non-negative number of s, got {lag_s!r}")
    return float(lag_s)


class SurveyController:
    """Stateful eq. (10): one call per 10 ms frame; state: the previous pressure error and, once
    `integrate` is set (the slide), the integral term (m/s, held within the correction limit)."""

    def __init__(self, target_pdc: float, gains: SurveyGains = SurveyGains()) -> None:
        self.target_pdc = float(target_pdc)
        self.gains = gains
        self.integrate = False
        self._last_error: float | None = None
        self._integral = 0.0

    def pressure_error(self, tared_pdc: float) -> float:
        """P_e of eq. (9)."""
        return self.target_pdc - float(tared_pdc)

    def command(self, tared_pdc: float, normal: np.ndarray, v_des: np.ndarray) -> np.ndarray:
        """Task-space velocity of eq. (10), in the frame of `normal` and `v_des`."""
        error = self.pressure_error(tared_pdc)
        d_error = 0.0 if self._last_error is None else (error - self._last_error) / FRAME_DT
        self._last_error = error
        g = self.gains
        if self.integrate and g.ti > 0:
            limit = g.max_correction
            self._integral = float(
                np.clip(self._integral + g.kp * error * FRAME_DT / g.ti, -limit, limit)
            )
        pid = g.kp * error + g.kd * d_error + self._integral
        correction = np.clip(pid, -g.max_correction, g.max_correction)
        return np.asarray(v_des, float) + correction * np.asarray(normal, float)
